# CORL's IQL on halfcheetah-expert: CORL configs/offline/iql/halfcheetah/expert_v2.yaml
{}
