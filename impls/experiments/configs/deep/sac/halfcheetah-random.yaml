# naive offline SAC on halfcheetah-random: CVP-SAC with α = 0 (SACConfig defaults).
{}
