# naive offline SAC on halfcheetah-medium-expert: CVP-SAC with α = 0 (SACConfig defaults).
{}
