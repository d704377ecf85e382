# CORL's BC on halfcheetah-medium: CORL configs/offline/bc/halfcheetah/medium_v2.yaml (frac 1.0: all data)
{}
