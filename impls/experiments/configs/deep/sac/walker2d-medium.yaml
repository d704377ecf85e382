# naive offline SAC on walker2d-medium: CVP-SAC with α = 0 (SACConfig defaults).
{}
