# naive offline SAC on halfcheetah-medium-replay: CVP-SAC with α = 0 (SACConfig defaults).
{}
