# CORL's IQL on walker2d-expert: CORL configs/offline/iql/walker2d/expert_v2.yaml
{}
