# CORL's BC on hopper-expert: CORL configs/offline/bc/hopper/expert_v2.yaml (frac 1.0: all data)
{}
