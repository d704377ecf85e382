# CORL's BC on halfcheetah-expert: CORL configs/offline/bc/halfcheetah/expert_v2.yaml (frac 1.0: all data)
{}
