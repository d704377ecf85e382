# CORL's TD3+BC on walker2d-random: CORL configs/offline/td3_bc/walker2d/random_v2.yaml (defaults, α = 2.5)
{}
