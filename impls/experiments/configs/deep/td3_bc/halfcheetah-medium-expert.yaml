# CORL's TD3+BC on halfcheetah-medium-expert: CORL configs/offline/td3_bc/halfcheetah/medium_expert_v2.yaml (defaults, α = 2.5)
{}
