# D4RL reproduction, smoke profile (CI, under a minute): the whole pipeline -- plan, forge,
# train every Table 1 algorithm, evaluate, resume, report -- on a tiny forged dataset with tiny
# networks. Nothing here is a result; every value is ours.
profile: smoke
framework: torch          # ours
steps: 40                 # ours: a few updates per run
eval_every: 20            # ours
eval_episodes: 1          # ours
log_every: 10             # ours
checkpoint_every: 20      # ours
seeds: [0]                # ours
bootstrap_reps: 200       # ours: rliable bootstrap replications (the report's default: 2000)
overrides:                # ours: tiny networks and batches so that CI stays fast
  sac: {actor_hidden: [16, 16], critic_hidden: [16, 16], batch_size: 32}
  td3: {actor_hidden: [16, 16], critic_hidden: [16, 16], batch_size: 32}
  iql: {hidden: [16, 16], batch_size: 32}
  bc: {hidden: [16, 16], batch_size: 32}
datasets:
  hopper-medium: {id: forged/hopper-medium-v0, size: 2000, ref_episodes: 5}   # ours: 2,000 transitions
groups:
  table1: {tasks: [hopper-medium], algorithms: [bc, sac, cql, td3_bc, iql, cvp_sac]}
  fig10: {tasks: [hopper-medium], algorithms: [cvp_sac], sweep: {alpha: [1.0e-6, 1.0e-4, 1.0e-2]}}
  entropy_optimizer: {tasks: [hopper-medium], algorithms: [cvp_sac], sweep: {alpha_optimizer: [adam, sgd]}}
  calibration: {tasks: [hopper-medium], algorithms: [cvp_sac, sac], label: calibration, steps: 10,
                eval_episodes: 0}
claims:
  - {id: sac_collapses, rule: collapse, tasks: [hopper-medium], naive: sac, ours: cvp_sac,
     paper: "naive SAC collapses on medium data while CVP-SAC does not (Table 1)"}
  - {id: cvp_ge_cql, rule: at_least, tasks: [hopper-medium], ours: cvp_sac, baseline: cql,
     paper: "CVP-SAC scores at least as well as CQL (Table 1)"}
  - {id: fig10, rule: alpha_diagnostics, task: hopper-medium, group: fig10,
     paper: "alpha = 1e-6 diverges, 1e-2 is stable but scores lower, 1e-4 in between (Fig. 10, App. H)"}
  - {id: entropy_optimizer, rule: compare_settings, task: hopper-medium, group: entropy_optimizer,
     key: alpha_optimizer, paper: "Table 3: SGD; App. G: Adam (contradiction)"}
