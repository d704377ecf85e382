# CORL's BC on walker2d-expert: CORL configs/offline/bc/walker2d/expert_v2.yaml (frac 1.0: all data)
{}
