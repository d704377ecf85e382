# D4RL reproduction, quick profile: the paper's qualitative claims on forged Hopper data, Fig. 10 on forged halfcheetah-medium
# in <= 90 minutes on a 2-core Xeon with AMX (two runs at a time, one thread each); several hours of CPU on an AVX2-only one.
#
# How it was chosen (ours): Hopper was the first task with a shipped medium behaviour policy, so the
# forge can make its medium and medium-replay data here; it is also where Table 1's naive SAC
# collapses hardest (0.8 and 7.4 vs CVP-SAC's 72.2 and 100.5). Update rates measured on a Xeon with AMX (an earlier
# session's machine), one thread (3 x 128 networks): CVP-SAC (bf16 pseudo pass) ~32 updates/s, CQL ~16,
# naive SAC ~128; at the paper's 3 x 256 they are ~14, ~6 and ~60, which would leave ~7k updates
# per run in the budget -- too few for naive SAC's Q-values to run away. So this profile halves
# the width (a 4x cheaper critic pass) and gives every run 15k updates; everything else is the
# paper's backbone (Table 3) and Table 4's per-task alpha and mu_Q.
profile: quick
framework: torch          # paper: the authors' code is CORL's PyTorch
steps: 15000              # ours (paper: 1M): enough for naive SAC's Q to exceed what the data supports
eval_every: 2500          # ours (paper: every 5k of 1M)
eval_episodes: 10         # paper: 10 evaluation episodes
log_every: 250            # ours: Appendix H diagnostics every 250 updates
checkpoint_every: 2500    # ours
seeds: [0, 1]             # ours (paper: 5)
overrides:
  sac:                    # ours: 3 x 128 instead of the paper's 3 x 256 (see above)
    actor_hidden: [128, 128, 128]
    critic_hidden: [128, 128, 128]
  cvp_sac:
    update_path: fused        # ours: the fused float32 update (the faithful function, fewer passes). The bf16
                              # paths pay off only with bfloat16 matrix units (AMX): on this AVX2-only CPU they
                              # are 5-6x slower than float32 (measured at f1656b7); the sensitivity profile's
                              # precision_bf16 study keeps measuring whether bf16 changes training
datasets:
  hopper-medium: {id: forged/hopper-medium-v0, size: 1000000}   # D4RL's size; the shipped medium policy
  hopper-medium-replay: {id: forged/hopper-medium-replay-v0}    # the medium policy's SAC replay buffer (65k)
  halfcheetah-medium: {id: forged/halfcheetah-medium-v0, size: 1000000}   # Fig. 10's task (App. H); the shipped policy
groups:
  table1:                 # Table 1 rows hopper-m, hopper-m-r for the three algorithms the claims need
    tasks: [hopper-medium, hopper-medium-replay]
    algorithms: [cvp_sac, sac]
  table1_cql:             # CQL (CORL's per-task settings) on hopper-medium only: it is 2x CVP-SAC's cost
    tasks: [hopper-medium]
    algorithms: [cql]
  fig10:                  # Fig. 10's three alphas (the paper shows one exemplar run of each) on its task: App. H
    tasks: [halfcheetah-medium]   # "We take as reference the halfcheetah-medium task" (Table 4's alpha there: 1e-5)
    algorithms: [cvp_sac]
    sweep: {alpha: [1.0e-6, 1.0e-4, 1.0e-2]}
    seeds: [0]
  entropy_optimizer:      # Table 3 (SGD) vs App. G (Adam) for the entropy coefficient; adam = the table1 runs
    tasks: [hopper-medium]
    algorithms: [cvp_sac]
    sweep: {alpha_optimizer: [adam, sgd]}
  sensitivity_entropy_lr: # ours: does the slow entropy-coefficient decay (lr 3e-5, still ~0.64 after 15k updates)
    tasks: [hopper-medium] #  hold the scores back at this length? 10x its learning rate, one seed each
    algorithms: [cvp_sac, sac]
    sweep: {alpha_lr: [3.0e-4]}
    seeds: [0]
  calibration:            # update rates at the paper's widths, for the full profile's projected wall time
    tasks: [hopper-medium]
    algorithms: [cvp_sac, sac, cql, iql, td3_bc, bc]
    label: calibration
    seeds: [0]
    steps: 300
    eval_episodes: 0
    overrides:
      sac: {actor_hidden: [256, 256, 256], critic_hidden: [256, 256, 256]}
claims:
  - {id: sac_collapses, rule: collapse, tasks: [hopper-medium, hopper-medium-replay], naive: sac, ours: cvp_sac,
     naive_below: 10, ours_above: 20,
     paper: "naive SAC collapses on medium and medium-replay data (Table 1: 0.8 and 7.4 on hopper) while CVP-SAC does not (72.2 and 100.5)"}
  - {id: cvp_ge_cql, rule: at_least, tasks: [hopper-medium], ours: cvp_sac, baseline: cql,
     paper: "CVP-SAC scores at least as well as CQL on the same data (Table 1, hopper-m: 72.2 vs 53.0)"}
  - {id: fig10, rule: alpha_diagnostics, task: halfcheetah-medium, group: fig10,
     paper: "alpha = 1e-6 diverges (losses and Q grow as without regularisation), 1e-2 is stable but scores lower, 1e-4 in between (Fig. 10, App. H)"}
  - {id: entropy_optimizer, rule: compare_settings, task: hopper-medium, group: entropy_optimizer, key: alpha_optimizer,
     paper: "Table 3 says the entropy coefficient is trained with SGD; App. G says it was changed to Adam"}
