# CORL's BC on halfcheetah-medium-expert: CORL configs/offline/bc/halfcheetah/medium_expert_v2.yaml (frac 1.0: all data)
{}
