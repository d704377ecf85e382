# naive offline SAC on halfcheetah-medium: CVP-SAC with α = 0 (SACConfig defaults).
{}
