# naive offline SAC on hopper-medium: CVP-SAC with α = 0 (SACConfig defaults and CORL's per-task base settings).
reward_normalization: corl   # CORL: normalize_reward true in configs/offline/cql/hopper/medium_v2.yaml (App. G: the base algorithm's settings)
