# CORL's BC on halfcheetah-medium-replay: CORL configs/offline/bc/halfcheetah/medium_replay_v2.yaml (frac 1.0: all data)
{}
