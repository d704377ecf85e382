# CORL's TD3+BC on walker2d-medium-replay: CORL configs/offline/td3_bc/walker2d/medium_replay_v2.yaml (defaults, α = 2.5)
{}
