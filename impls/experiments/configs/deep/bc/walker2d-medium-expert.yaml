# CORL's BC on walker2d-medium-expert: CORL configs/offline/bc/walker2d/medium_expert_v2.yaml (frac 1.0: all data)
{}
