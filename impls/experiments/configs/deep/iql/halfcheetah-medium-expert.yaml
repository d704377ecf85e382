# CORL's IQL on halfcheetah-medium-expert: CORL configs/offline/iql/halfcheetah/medium_expert_v2.yaml
{}
