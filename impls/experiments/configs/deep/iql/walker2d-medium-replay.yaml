# CORL's IQL on walker2d-medium-replay: CORL configs/offline/iql/walker2d/medium_replay_v2.yaml
{}
