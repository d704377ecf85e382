# CVP-SAC on walker2d-medium-expert (D4RL v2). Everything not listed: SACConfig defaults (Table 3 / CORL).
alpha: 0.01        # paper: Table 4
mu_q: 0.0          # paper: Table 4 (μ_Q)
