# CORL's IQL on halfcheetah-random: CORL configs/offline/iql/halfcheetah/random_v2.yaml
{}
