# CORL's TD3+BC on hopper-random: CORL configs/offline/td3_bc/hopper/random_v2.yaml (defaults, α = 2.5)
{}
