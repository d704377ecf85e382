# CORL's BC on halfcheetah-random: CORL configs/offline/bc/halfcheetah/random_v2.yaml (frac 1.0: all data)
{}
