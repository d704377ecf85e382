# CORL's CQL on hopper-medium: CORL configs/offline/cql/hopper/medium_v2.yaml
cql_alpha: 10.0        # CORL (cql_min_q_weight / cql_alpha 10 in every locomotion yaml)
reward_normalization: corl   # CORL: normalize_reward true (only hopper-medium)
