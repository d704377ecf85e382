# CORL's TD3+BC on hopper-medium: CORL configs/offline/td3_bc/hopper/medium_v2.yaml (defaults, α = 2.5)
{}
