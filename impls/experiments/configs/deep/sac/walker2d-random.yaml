# naive offline SAC on walker2d-random: CVP-SAC with α = 0 (SACConfig defaults).
{}
