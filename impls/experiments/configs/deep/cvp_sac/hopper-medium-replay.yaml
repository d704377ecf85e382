# CVP-SAC on hopper-medium-replay (D4RL v2). Everything not listed: SACConfig defaults (Table 3 / CORL).
alpha: 0.0005        # paper: Table 4
mu_q: rp          # paper: Table 4 (RP = reward preprocessing, μ_Q = 0)
