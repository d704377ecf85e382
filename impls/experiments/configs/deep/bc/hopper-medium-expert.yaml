# CORL's BC on hopper-medium-expert: CORL configs/offline/bc/hopper/medium_expert_v2.yaml (frac 1.0: all data)
{}
