# CVP-SAC on halfcheetah-medium (D4RL v2). Everything not listed: SACConfig defaults (Table 3 / CORL).
alpha: 1e-05        # paper: Table 4
mu_q: 0.0          # paper: Table 4 (μ_Q)
