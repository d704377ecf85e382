# CORL's IQL on walker2d-medium-expert: CORL configs/offline/iql/walker2d/medium_expert_v2.yaml
{}
