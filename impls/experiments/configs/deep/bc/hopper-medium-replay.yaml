# CORL's BC on hopper-medium-replay: CORL configs/offline/bc/hopper/medium_replay_v2.yaml (frac 1.0: all data)
{}
