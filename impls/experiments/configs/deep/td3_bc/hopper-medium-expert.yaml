# CORL's TD3+BC on hopper-medium-expert: CORL configs/offline/td3_bc/hopper/medium_expert_v2.yaml (defaults, α = 2.5)
{}
