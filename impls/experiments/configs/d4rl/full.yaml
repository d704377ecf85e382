# D4RL reproduction, full profile: the paper's protocol (Section 6.2, Appendices G-I).
# 15 tasks x Table 1's six algorithms x 5 seeds x 1M updates on the paper's backbone (Table 3) with
# Table 4's alpha and mu_Q per task and CORL's per-task settings for the baselines, plus the Fig. 3
# sweeps on halfcheetah-medium. Data: the first of each task's sources that is on this machine
# (Minari, then D4RL v2's hdf5), else the forge's stand-in (labelled 'forged' in every table), else
# the task's runs are blocked and the plan says how to get the data.
# Meant for a GPU or a cluster: python -m impls.experiments.reproduce d4rl --profile full --executor ray
profile: full
framework: torch          # paper: CORL's PyTorch backbone
steps: 1000000            # paper: 1M updates (App. G)
eval_every: 5000          # paper: every 5k updates (CORL eval_freq)
eval_episodes: 10         # paper: 10 episodes (CORL n_episodes)
log_every: 1000           # ours: Appendix H diagnostics every 1k updates
checkpoint_every: 10000   # ours
seeds: [0, 1, 2, 3, 4]    # paper: 5 seeds
overrides:
  cvp_sac:
    update_path: fused_bf16   # ours: the fastest faithful path (reports/bench: training unchanged within seed noise)
datasets:                 # in order of preference
  halfcheetah-random: [halfcheetah-random-v2, forged/halfcheetah-random-v0]
  hopper-random: [hopper-random-v2, forged/hopper-random-v0]
  walker2d-random: [walker2d-random-v2, forged/walker2d-random-v0]
  halfcheetah-medium: [mujoco/halfcheetah/medium-v0, halfcheetah-medium-v2, forged/halfcheetah-medium-v0]
  hopper-medium: [mujoco/hopper/medium-v0, hopper-medium-v2, forged/hopper-medium-v0]
  walker2d-medium: [mujoco/walker2d/medium-v0, walker2d-medium-v2, forged/walker2d-medium-v0]
  halfcheetah-medium-replay: [halfcheetah-medium-replay-v2, forged/halfcheetah-medium-replay-v0]
  hopper-medium-replay: [hopper-medium-replay-v2, forged/hopper-medium-replay-v0]
  walker2d-medium-replay: [walker2d-medium-replay-v2, forged/walker2d-medium-replay-v0]
  halfcheetah-medium-expert: [halfcheetah-medium-expert-v2, forged/halfcheetah-medium-expert-v0]
  hopper-medium-expert: [hopper-medium-expert-v2, forged/hopper-medium-expert-v0]
  walker2d-medium-expert: [walker2d-medium-expert-v2, forged/walker2d-medium-expert-v0]
  halfcheetah-expert: [mujoco/halfcheetah/expert-v0, halfcheetah-expert-v2, forged/halfcheetah-expert-v0]
  hopper-expert: [mujoco/hopper/expert-v0, hopper-expert-v2, forged/hopper-expert-v0]
  walker2d-expert: [mujoco/walker2d/expert-v0, walker2d-expert-v2, forged/walker2d-expert-v0]
groups:
  table1:                 # Table 1 (the baselines on the same backbone and data; the paper took them from Lyu et al. 2022)
    tasks: [halfcheetah-random, hopper-random, walker2d-random, halfcheetah-medium, hopper-medium, walker2d-medium, halfcheetah-medium-replay, hopper-medium-replay, walker2d-medium-replay, halfcheetah-medium-expert, hopper-medium-expert, walker2d-medium-expert, halfcheetah-expert, hopper-expert, walker2d-expert]
    algorithms: [bc, sac, cql, td3_bc, iql, cvp_sac]
  fig3_alpha:             # Fig. 3a; the grid is ours (the paper plots it without listing the values); Table 4: 1e-5
    tasks: [halfcheetah-medium]
    algorithms: [cvp_sac]
    sweep: {alpha: [1.0e-6, 1.0e-5, 1.0e-4, 1.0e-3, 1.0e-2]}
  fig3_mu:                # Fig. 3b; the grid is ours; 'rp' is the red line (App. C reward preprocessing)
    tasks: [halfcheetah-medium]
    algorithms: [cvp_sac]
    sweep: {mu_q: [-20.0, -10.0, -5.0, 0.0, 5.0, 10.0, rp]}
  fig10:                  # Fig. 10's alphas; App. H: "We take as reference the halfcheetah-medium task"
    tasks: [halfcheetah-medium]
    algorithms: [cvp_sac]
    sweep: {alpha: [1.0e-6, 1.0e-4, 1.0e-2]}
  entropy_optimizer:      # Table 3 (SGD) vs App. G (Adam)
    tasks: [halfcheetah-medium]
    algorithms: [cvp_sac]
    sweep: {alpha_optimizer: [adam, sgd]}
claims:
  - {id: sac_collapses, rule: collapse, naive: sac, ours: cvp_sac, naive_below: 10, ours_above: 20,
     tasks: [halfcheetah-medium-replay, hopper-medium, hopper-medium-replay, walker2d-medium, walker2d-medium-replay],
     paper: "naive SAC collapses on medium and medium-replay data (Table 1) while CVP-SAC does not"}
  - {id: cvp_ge_cql, rule: at_least, ours: cvp_sac, baseline: cql, over: average,
     tasks: [halfcheetah-random, hopper-random, walker2d-random, halfcheetah-medium, hopper-medium, walker2d-medium, halfcheetah-medium-replay, hopper-medium-replay, walker2d-medium-replay, halfcheetah-medium-expert, hopper-medium-expert, walker2d-medium-expert, halfcheetah-expert, hopper-expert, walker2d-expert],
     paper: "CVP-SAC scores at least as well as CQL (Table 1 averages: 76.9 vs 67.3)"}
  - {id: fig10, rule: alpha_diagnostics, task: halfcheetah-medium, group: fig10,
     paper: "alpha = 1e-6 diverges, 1e-2 is stable but scores lower, 1e-4 in between (Fig. 10, App. H)"}
  - {id: entropy_optimizer, rule: compare_settings, task: halfcheetah-medium, group: entropy_optimizer, key: alpha_optimizer,
     paper: "Table 3 says the entropy coefficient is trained with SGD; App. G says it was changed to Adam"}
