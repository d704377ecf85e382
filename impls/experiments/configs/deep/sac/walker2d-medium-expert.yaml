# naive offline SAC on walker2d-medium-expert: CVP-SAC with α = 0 (SACConfig defaults).
{}
