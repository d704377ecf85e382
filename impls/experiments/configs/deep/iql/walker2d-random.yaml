# CORL's IQL on walker2d-random: CORL configs/offline/iql/walker2d/random_v2.yaml
{}
