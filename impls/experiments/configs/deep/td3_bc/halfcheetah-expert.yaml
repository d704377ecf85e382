# CORL's TD3+BC on halfcheetah-expert: CORL configs/offline/td3_bc/halfcheetah/expert_v2.yaml (defaults, α = 2.5)
{}
