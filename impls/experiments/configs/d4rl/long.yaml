# D4RL reproduction, long profile: Table 1's hopper-medium row (all six algorithms) and Fig. 10 on halfcheetah-medium at 100k / 50k updates, on forged data.
#
#   nox -s reproduce -- d4rl --profile long --workers 2     (resumable: rerun it to go on)
#
# Why (ours): the quick profile judges claims about 1M-update runs after 15k updates, where
# neither CVP-SAC nor naive SAC has learned to hop; this profile gives every Table 1 algorithm a
# tenth of the paper's updates at the paper's widths (3 x 256, Table 3) and Fig. 10 half that, the
# length App. H's diagnostics are plotted over. Its report and run files go to reports/d4rl_long/
# (its runs have the quick profile's ids, not their settings).
#
# Cost on one core, at the paper's widths: the interleaved bench (nox -s bench) on a 2-core AVX2-only
# EPYC at load 3.3 measured the fused CVP-SAC update at 2.3 updates/s and the fused CQL update at 1.6
# (float32; the bf16 paths are slower still without bfloat16 matrix units); on a quiet core about
# twice that, so one 100k CVP-SAC run takes ~7 h and one CQL run ~9 h there, and the profile ~75 h of
# one core (with AMX, where the committed bench measured 11.4 and ~6, about a third of that). No run
# fits one 150-minute block on such a machine: every run checkpoints every 2,500 updates and resumes
# where a killed session left it, and seed_major runs every algorithm's seed 0 before any seed 1, so
# the sessions' runs leave complete rows behind them.
profile: long
seed_major: true          # ours: all seed-0 runs first, then seed 1, then seed 2
framework: torch          # paper: CORL's PyTorch backbone
steps: 100000             # ours (paper: 1M)
eval_every: 5000          # paper: every 5k updates (CORL eval_freq)
eval_episodes: 10         # paper: 10 evaluation episodes
log_every: 1000           # ours: Appendix H diagnostics every 1k updates
checkpoint_every: 2500    # ours: a killed session loses at most 2,500 updates (~10 min of CVP-SAC here)
seeds: [0, 1, 2]          # ours (paper: 5)
overrides:
  cvp_sac:
    update_path: fused    # ours: the fused float32 update (tests/test_fast_sac.py: the faithful one in float64);
                          # the bf16 paths are 5-6x slower than float32 without bfloat16 matrix units
  cql:
    update_path: fused    # ours: the fused CQL update (tests/test_fast_cql.py: the faithful one in float64)
datasets:
  hopper-medium: {id: forged/hopper-medium-v0, size: 1000000}             # D4RL's size; the shipped medium policy
  halfcheetah-medium: {id: forged/halfcheetah-medium-v0, size: 1000000}   # Fig. 10's task (App. H)
groups:
  table1:                 # Table 1's hopper-m row: the six algorithms on the same backbone and data
    tasks: [hopper-medium]
    algorithms: [bc, sac, cql, td3_bc, iql, cvp_sac]
  fig10:                  # Fig. 10's three alphas on its task; App. H: "We take as reference the halfcheetah-medium task"
    tasks: [halfcheetah-medium]
    algorithms: [cvp_sac]
    sweep: {alpha: [1.0e-6, 1.0e-4, 1.0e-2]}
    seeds: [0, 1]
    steps: 50000          # ours (paper: 1M; Fig. 10's curves are 1M long)
claims:
  - {id: sac_collapses, rule: collapse, tasks: [hopper-medium], naive: sac, ours: cvp_sac,
     naive_below: 10, ours_above: 20,
     paper: "naive SAC collapses on medium data (Table 1, hopper-m: 0.8) while CVP-SAC does not (72.2)"}
  - {id: cvp_ge_cql, rule: at_least, tasks: [hopper-medium], ours: cvp_sac, baseline: cql,
     paper: "CVP-SAC scores at least as well as CQL on the same data (Table 1, hopper-m: 72.2 vs 53.0)"}
  - {id: cvp_ge_td3_bc, rule: at_least, tasks: [hopper-medium], ours: cvp_sac, baseline: td3_bc,
     paper: "CVP-SAC scores at least as well as TD3+BC on the same data (Table 1, hopper-m: 72.2 vs 59.3)"}
  - {id: cvp_ge_iql, rule: at_least, tasks: [hopper-medium], ours: cvp_sac, baseline: iql,
     paper: "CVP-SAC scores at least as well as IQL on the same data (Table 1, hopper-m: 72.2 vs 66.2)"}
  - {id: cvp_ge_bc, rule: at_least, tasks: [hopper-medium], ours: cvp_sac, baseline: bc,
     paper: "CVP-SAC scores at least as well as BC on the same data (Table 1, hopper-m: 72.2 vs 54.1)"}
  - {id: fig10, rule: alpha_diagnostics, task: halfcheetah-medium, group: fig10,
     paper: "alpha = 1e-6 diverges (losses and Q grow as without regularisation), 1e-2 is stable but scores lower, 1e-4 in between (Fig. 10, App. H)"}
