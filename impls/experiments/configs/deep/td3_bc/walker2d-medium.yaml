# CORL's TD3+BC on walker2d-medium: CORL configs/offline/td3_bc/walker2d/medium_v2.yaml (defaults, α = 2.5)
{}
