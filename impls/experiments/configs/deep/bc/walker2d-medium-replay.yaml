# CORL's BC on walker2d-medium-replay: CORL configs/offline/bc/walker2d/medium_replay_v2.yaml (frac 1.0: all data)
{}
