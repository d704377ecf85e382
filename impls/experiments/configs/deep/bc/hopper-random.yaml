# CORL's BC on hopper-random: CORL configs/offline/bc/hopper/random_v2.yaml (frac 1.0: all data)
{}
