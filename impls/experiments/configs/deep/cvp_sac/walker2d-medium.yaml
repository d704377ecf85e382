# CVP-SAC on walker2d-medium (D4RL v2). Everything not listed: SACConfig defaults (Table 3 / CORL).
alpha: 0.005        # paper: Table 4
mu_q: rp          # paper: Table 4 (RP = reward preprocessing, μ_Q = 0)
