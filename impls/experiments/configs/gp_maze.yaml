# Exact-inference CVP on the continuous maze: Appendix F (Figs. 7b-d, 8a, 9b-d).
lengthscales: [0.25, 0.25, 0.25, 0.25]   # paper: RBF lengthscale 0.25 for state and action dims
kernel_variance: 1.0               # ours: unit prior variance, as for mountain car
mu_q: 0.0                          # paper: prior mean 0 ("for consistency with the GP implementation")
sigma_r2: 1.0e-5                   # ours: the paper does not state it for the maze; mountain car's value
gamma: 0.9                         # paper
hidden: [256, 256]                 # paper
steps: 1000                        # paper: 1000 steps
lr: 1.0e-3                         # ours: the mountain-car value (not stated for the maze)
seeds: [0, 1, 2]                   # ours
default_seeds: [0]                 # ours: the default profile's (with the agreement seed's jax run; profile
                                   # full: every seed; reproduce gp in 20 min on 2 cores)
agreement_seed: 0                  # ours
default_agreement_datasets: [goal_directed]   # ours: the default profile's torch-jax agreement runs (an
                                   # agreement run trains torch twice and jax once: all_directions's takes
                                   # 130 s of one core, so it is in profile full only)
datasets: [goal_directed, all_directions]   # paper: the 100- and 400-transition datasets (by name: impls.data.gp_datasets.MAZE_DATASETS)
max_episode_steps: 50              # ours
map_grid: [81, 61]                 # ours: x in [-0.5, 3.5], y in [-0.5, 2.5]
action_grid: 41                    # ours: resolution of the action-value map at (2.5, 1.1)
deep:                              # App. F deep rows (Figs. 7e-h, 8b-d); unlisted settings: the agents' defaults
  dataset: goal_directed           # paper: Fig. 7's dataset, the GP rows' arrays (MAZE_DATASETS["goal_directed"])
  algorithms: [cvp_sac, sac, cvp_td3, td3]   # paper: CVP-SAC (7e), SAC (7f), CVP-TD3 (7g), TD3 (7h)
  seeds: [0, 1, 2]                 # ours: the seeds of profile full (the committed runs)
  default_seeds: [0]               # ours: the default profile's (reproduce gp in about 20 min on 2 cores:
                                   # one CVP-SAC run of 3000 updates takes about 9 min of one core here)
  common:
    steps: 3000                    # ours: the paper does not state the deep maze's training length
    batch_size: 100                # ours: the whole 100-transition dataset's size (CORL: 256)
    gamma: 0.9                     # ours: the GP experiment's γ (the paper states none for the deep runs)
    log_every: 100                 # ours
    eval_every: 500                # ours: rollouts from the 75 data states and the action at (2.5, 1.1) every
                                   # 500 updates (the curves) and at the end (the rows)
    checkpoint_every: 500          # ours
  per_algorithm:
    cvp_sac: {alpha: 1.0e-3, mu_q: 0.0}   # paper: "μ_Q = 0, and ... α = 0.001 for both methods"
    cvp_td3: {alpha: 1.0e-3, mu_q: 0.0}   # paper
  entropy_study:                   # ours: the SAC rows' entropy coefficient, which the paper does not state for the maze (variants named *_ent_*)
    algorithms: [cvp_sac, sac]
    baseline: "automatic tuning as in the D4RL backbone: Adam on log α from 0 at alpha_lr 3e-5, target entropy -dim(A) = -2"
    our_configuration: ent_auto_lr_3e-3   # ours: the setting the claims table's "our configuration" rows use (automatic tuning, only its learning rate changed); its variants run in the default profile too
  variants:                        # ours: sensitivity of the deep rows (reproduce gp --profile full)
    cvp_sac_ent_auto_lr_3e-3: {algorithm: cvp_sac, overrides: {alpha_lr: 3.0e-3}}
    sac_ent_auto_lr_3e-3: {algorithm: sac, overrides: {alpha_lr: 3.0e-3}}
    cvp_sac_ent_auto_lr_3e-3_target_0: {algorithm: cvp_sac, overrides: {alpha_lr: 3.0e-3, target_entropy: 0.0}}
    sac_ent_auto_lr_3e-3_target_0: {algorithm: sac, overrides: {alpha_lr: 3.0e-3, target_entropy: 0.0}}
    cvp_sac_ent_auto_lr_3e-3_target_-4: {algorithm: cvp_sac, overrides: {alpha_lr: 3.0e-3, target_entropy: -4.0}}
    sac_ent_auto_lr_3e-3_target_-4: {algorithm: sac, overrides: {alpha_lr: 3.0e-3, target_entropy: -4.0}}
    cvp_sac_ent_fixed_0.1: {algorithm: cvp_sac, overrides: {use_automatic_entropy_tuning: false, alpha_multiplier: 0.1}}
    sac_ent_fixed_0.1: {algorithm: sac, overrides: {use_automatic_entropy_tuning: false, alpha_multiplier: 0.1}}
    cvp_sac_ent_fixed_0.03: {algorithm: cvp_sac, overrides: {use_automatic_entropy_tuning: false, alpha_multiplier: 0.03}}
    sac_ent_fixed_0.03: {algorithm: sac, overrides: {use_automatic_entropy_tuning: false, alpha_multiplier: 0.03}}
    cvp_sac_ent_fixed_0.01: {algorithm: cvp_sac, overrides: {use_automatic_entropy_tuning: false, alpha_multiplier: 0.01}}
    sac_ent_fixed_0.01: {algorithm: sac, overrides: {use_automatic_entropy_tuning: false, alpha_multiplier: 0.01}}
    cvp_sac_ent_fixed_0.001: {algorithm: cvp_sac, overrides: {use_automatic_entropy_tuning: false, alpha_multiplier: 0.001}}
    sac_ent_fixed_0.001: {algorithm: sac, overrides: {use_automatic_entropy_tuning: false, alpha_multiplier: 0.001}}
    cvp_sac_actor_lr_3e-4: {algorithm: cvp_sac, overrides: {actor_lr: 3.0e-4}, seeds: [0, 1]}     # CORL's TD3 actor lr
    sac_actor_lr_3e-4: {algorithm: sac, overrides: {actor_lr: 3.0e-4}, seeds: [0, 1]}
    cvp_td3_10k_updates: {algorithm: cvp_td3, overrides: {steps: 10000}, seeds: [0]}
    cvp_td3_alpha_1e-2: {algorithm: cvp_td3, overrides: {alpha: 1.0e-2}}
    cvp_td3_sigma_a_0.5: {algorithm: cvp_td3, overrides: {sigma_a: 0.5}}    # Alg. 2's σ_a (ours: 0.2)
    cvp_sac_bellman_sum: {algorithm: cvp_sac, overrides: {bellman_reduction: sum}, seeds: [0]}   # Eq. 4's scale
    cvp_td3_bellman_sum: {algorithm: cvp_td3, overrides: {bellman_reduction: sum}, seeds: [0, 1]}
    cvp_td3_bellman_sum_10k: {algorithm: cvp_td3, overrides: {bellman_reduction: sum, steps: 10000}, seeds: [0]}
