# CORL's BC on hopper-medium: CORL configs/offline/bc/hopper/medium_v2.yaml (frac 1.0: all data)
{}
