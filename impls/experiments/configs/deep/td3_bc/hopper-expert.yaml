# CORL's TD3+BC on hopper-expert: CORL configs/offline/td3_bc/hopper/expert_v2.yaml (defaults, α = 2.5)
{}
