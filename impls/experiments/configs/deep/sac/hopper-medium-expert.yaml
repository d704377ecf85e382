# naive offline SAC on hopper-medium-expert: CVP-SAC with α = 0 (SACConfig defaults).
{}
