# CVP-SAC on hopper-medium-expert (D4RL v2). Everything not listed: SACConfig defaults (Table 3 / CORL).
alpha: 0.005        # paper: Table 4
mu_q: -10.0          # paper: Table 4 (μ_Q)
