# CORL's CQL on hopper-medium-expert: CORL configs/offline/cql/hopper/medium_expert_v2.yaml
cql_alpha: 10.0        # CORL (cql_min_q_weight / cql_alpha 10 in every locomotion yaml)
