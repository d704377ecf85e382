# CORL's IQL on walker2d-medium: CORL configs/offline/iql/walker2d/medium_v2.yaml
{}
