# CORL's BC on walker2d-medium: CORL configs/offline/bc/walker2d/medium_v2.yaml (frac 1.0: all data)
{}
