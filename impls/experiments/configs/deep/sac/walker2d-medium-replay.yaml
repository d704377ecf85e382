# naive offline SAC on walker2d-medium-replay: CVP-SAC with α = 0 (SACConfig defaults).
{}
