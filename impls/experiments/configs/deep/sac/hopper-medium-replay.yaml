# naive offline SAC on hopper-medium-replay: CVP-SAC with α = 0 (SACConfig defaults).
{}
