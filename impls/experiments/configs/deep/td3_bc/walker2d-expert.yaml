# CORL's TD3+BC on walker2d-expert: CORL configs/offline/td3_bc/walker2d/expert_v2.yaml (defaults, α = 2.5)
{}
