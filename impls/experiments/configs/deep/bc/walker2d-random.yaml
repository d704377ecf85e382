# CORL's BC on walker2d-random: CORL configs/offline/bc/walker2d/random_v2.yaml (frac 1.0: all data)
{}
