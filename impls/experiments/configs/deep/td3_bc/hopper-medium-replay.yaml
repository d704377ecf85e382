# CORL's TD3+BC on hopper-medium-replay: CORL configs/offline/td3_bc/hopper/medium_replay_v2.yaml (defaults, α = 2.5)
{}
