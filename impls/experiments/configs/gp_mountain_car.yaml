# Exact-inference CVP on the sparse-reward mountain car: Section 5.2 and Appendix D.
# Values marked "paper" are stated there; "ours" are choices the paper leaves open.
lengthscales: [0.02, 0.008, 0.5]   # paper: RBF lengthscales of position, velocity, action
kernel_variance: 1.0               # paper: prior N(0, 1) -- unit variance
mu_q: 0.0                          # paper: zero prior mean (RP guideline; rewards are 0/1)
sigma_r2: 1.0e-5                   # paper: observation noise variance
gamma: 0.99                        # ours: the paper does not state gamma for mountain car
hidden: [256, 256]                 # paper: actor with two hidden layers of 256
steps: 500                         # paper: 500 Adam steps
lr: 1.0e-3                         # paper: learning rate 1e-3
seeds: [0, 1, 2]                   # ours: actor initialisation seeds (torch)
agreement_seed: 0                  # ours: seed trained in both torch and jax from the same init
n_trajectories: 4                  # paper: 4 expert trajectories
dataset_seed: 0                    # ours: start states of the 4 expert episodes (Gymnasium reset seed)
expert: proportional               # ours: physics-based expert standing in for the SB3 SAC agent
                                   # (a = clip(v / 0.01, -1, 1); see the sensitivity study for the others)
actor_input: normalised            # ours: the actor sees (x + 0.3) / 0.9 and v / 0.07 (the GP kernel is
                                   # unchanged: lengthscales are rescaled with the states); "raw" = paper-literal
state_centre: [-0.3, 0.0]          # ours: centre of the position / velocity ranges
state_half_range: [0.9, 0.07]      # ours: half-widths of Gymnasium's position / velocity ranges
n_eval_starts: 15                  # paper: 15 uniformly spaced start states
td3_steps: 50000                   # paper: naive TD3, 50,000 full-batch steps (the deep TD3 agent, impls.experiments.td3_naive)
td3_seeds: []                      # ours: none in the default profile (one run is 50,000 full-batch updates,
                                   # about 30 min of one core here); profile full runs full.td3_seeds
sweep_kappas: [0.2, 0.25, 0.5, 1.0, 2.0, 5.0, 6.0]   # paper: Fig. 6 / App. D multiples of (0.02, 0.008)
sweep_seeds: [0]                   # ours (kappa = 1 also has the main seeds)
sensitivity:                       # ours: which unstated choices the outcome depends on (kappa = 1)
  experts: [bang_bang, bang_bang_left, proportional]
  actor_inputs: [raw, normalised]
  seeds: [0]                       # ours: one seed a cell in the default profile (reproduce gp in 20 min on
                                   # 2 cores); profile full has full.sensitivity_seeds of every cell
map_grid: [80, 80]                 # ours: resolution of the value / std maps (position x velocity)
full:                              # ours: the extended sensitivity study (reproduce gp --profile full only)
  sensitivity_seeds: [0, 1, 2]     # ours: actor seeds of each expert x actor input x actor init cell
  actor_inits: [random, bc]        # ours: random = mlp_init as in every other run; bc = first fitted to the
                                   # dataset's actions (behaviour cloning, full-batch Adam on the MSE), then Alg. 1
  bc_steps: 300                    # ours: Adam steps of the behaviour-cloning warm start
  bc_lr: 1.0e-3                    # ours: its learning rate
  sweep_seeds: [0, 1, 2, 3, 4]     # ours: actor seeds per kappa of the lengthscale sweep
  sweep_actor_inputs: [raw, normalised]   # ours: the sweep under the paper-literal inputs and ours
  td3_seeds: [0, 1, 2]             # ours: naive TD3 with App. D's settings (td3_steps steps)
  td3_variant_seeds: [0, 1, 2]     # ours
  td3_variants:                    # ours: naive TD3 with one setting changed (compared with the App. D runs at
                                   # the same step, from their loss histories)
    lr_1e-3: {steps: 10000, overrides: {lr_actor: 1.0e-3, lr_critic: 1.0e-3}}   # App. D: 3e-4
    no_target_noise: {steps: 10000, overrides: {policy_noise: 0.0}}           # App. D: 0.2 (clip 0.5)
    width_64: {steps: 20000, overrides: {hidden: [64, 64]}}                   # App. D: 2 x 256
    trajectories_8: {steps: 5000, n_trajectories: 8}                          # App. D: 4 trajectories
