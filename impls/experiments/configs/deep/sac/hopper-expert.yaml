# naive offline SAC on hopper-expert: CVP-SAC with α = 0 (SACConfig defaults).
{}
