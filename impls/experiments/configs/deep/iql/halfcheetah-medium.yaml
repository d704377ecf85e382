# CORL's IQL on halfcheetah-medium: CORL configs/offline/iql/halfcheetah/medium_v2.yaml
{}
