# naive offline SAC on hopper-random: CVP-SAC with α = 0 (SACConfig defaults).
{}
