# CORL's IQL on hopper-medium-replay: CORL configs/offline/iql/hopper/medium_replay_v2.yaml
deterministic_actor: true    # CORL: iql_deterministic true
reward_normalization: corl   # CORL: normalize_reward true
tau: 0.001                   # CORL
