# CVP-SAC on hopper-random (D4RL v2). Everything not listed: SACConfig defaults (Table 3 / CORL).
alpha: 0.0001        # paper: Table 4
mu_q: rp          # paper: Table 4 (RP = reward preprocessing, μ_Q = 0)
