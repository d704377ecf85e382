# CORL's CQL on walker2d-medium-replay: CORL configs/offline/cql/walker2d/medium_replay_v2.yaml
cql_alpha: 10.0        # CORL (cql_min_q_weight / cql_alpha 10 in every locomotion yaml)
