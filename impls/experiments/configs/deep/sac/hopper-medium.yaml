# naive offline SAC on hopper-medium: CVP-SAC with α = 0 (SACConfig defaults).
{}
