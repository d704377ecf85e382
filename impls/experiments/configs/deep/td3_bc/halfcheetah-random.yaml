# CORL's TD3+BC on halfcheetah-random: CORL configs/offline/td3_bc/halfcheetah/random_v2.yaml (defaults, α = 2.5)
{}
