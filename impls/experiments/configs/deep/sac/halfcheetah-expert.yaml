# naive offline SAC on halfcheetah-expert: CVP-SAC with α = 0 (SACConfig defaults).
{}
