# CORL's IQL on halfcheetah-medium-replay: CORL configs/offline/iql/halfcheetah/medium_replay_v2.yaml
{}
