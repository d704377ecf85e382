# CORL's IQL on hopper-medium-expert: CORL configs/offline/iql/hopper/medium_expert_v2.yaml
temperature: 6.0   # CORL: beta 6.0
expectile: 0.5     # CORL: iql_tau 0.5
