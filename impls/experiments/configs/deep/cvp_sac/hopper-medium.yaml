# CVP-SAC on hopper-medium (D4RL v2). Everything not listed: SACConfig defaults (Table 3 / CORL).
alpha: 0.0005        # paper: Table 4
mu_q: 0.0          # paper: Table 4 (μ_Q)
reward_normalization: corl   # CORL: normalize_reward true in configs/offline/cql/hopper/medium_v2.yaml (App. G: the base algorithm's settings)
