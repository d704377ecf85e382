# CORL's IQL on hopper-random: CORL configs/offline/iql/hopper/random_v2.yaml
{}
