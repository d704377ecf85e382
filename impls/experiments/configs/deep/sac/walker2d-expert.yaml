# naive offline SAC on walker2d-expert: CVP-SAC with α = 0 (SACConfig defaults).
{}
