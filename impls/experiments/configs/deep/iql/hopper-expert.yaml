# CORL's IQL on hopper-expert: CORL configs/offline/iql/hopper/expert_v2.yaml
{}
