# D4RL reproduction, long profile: a run campaign at 10% of the paper's updates that decides Table 1's
# hopper-medium row (all six algorithms), the collapse claim on hopper-medium and hopper-medium-replay,
# and Fig. 10 on halfcheetah-medium, on forged data, on a 2-core AVX2-only machine (issue 34).
#
#   nox -s reproduce -- d4rl --profile long --workers 2 --pin-cores   (resumable: rerun it to go on)
#   python -m impls.experiments.campaign park   long                  (before a machine stop: the running
#   python -m impls.experiments.campaign unpark long                  runs' checkpoints, tracked; see README)
#
# Why (ours): the quick profile judges claims about 1M-update runs after 15k updates, where neither
# CVP-SAC nor naive SAC has learned to hop; the sensitivity study already pointed the paper's way at 45k
# (naive SAC diverged at 22-27k, CVP-SAC bounded at 29.1 +- 11.2 on 2 seeds). This profile gives every
# run 100k updates: a tenth of the paper's 1M.
#
# Width (ours): the SAC family (CVP-SAC, SAC, CQL) at 3 x 128, the quick profile's width, not the
# paper's 3 x 256 (Table 3): on this CPU a float32 update is already within 15-25% of one core's
# matrix-product rate, so only the width buys time (3 x 256 costs ~3-4x per update: ~75 h of one core
# for this profile, against ~20 h at 3 x 128). TD3+BC, IQL and BC keep CORL's 2 x 256 (their own,
# and what the paper's Table 1 numbers ran with): they are 4-20x cheaper than CVP-SAC already. The
# width_check group runs CVP-SAC and CQL at 3 x 256 over the first 20k updates, so the report shows
# whether the width changes their order early.
#
# Cost: see the report's "Projected wall time" (measured by `python -m impls.experiments.campaign
# calibrate long` on the machine at hand, pinned, one worker and two). Runs go seed-major and longest
# first (seed_major), so each stop of the machine leaves complete rows of seeds behind it; a run
# still going at a stop is parked (its checkpoint committed under reports/d4rl_long/checkpoints/) and
# resumes bit-identically on the next machine.
profile: long
campaign: true            # ours: the report adds the trends, the last-five statistic, the width check, App. H's
                          # rule at this budget and the calibrated projection (impls/experiments/d4rl_decisions.py)
seed_major: true          # ours: all seed-0 runs first, then seed 1, then seed 2
framework: torch          # paper: CORL's PyTorch backbone
steps: 100000             # ours (paper: 1M): 10% of the paper's budget
eval_every: 5000          # paper: every 5k updates (CORL eval_freq)
eval_episodes: 10         # paper: 10 evaluation episodes
log_every: 1000           # ours: Appendix H diagnostics every 1k updates
checkpoint_every: 2500    # ours: a stop loses at most 2,500 updates (~2 min of CVP-SAC at 3 x 128)
seeds: [0, 1, 2]          # ours (paper: 5)
overrides:
  sac:                    # ours: 3 x 128 for CVP-SAC, SAC and CQL (paper: 3 x 256; see "Width" above)
    actor_hidden: [128, 128, 128]
    critic_hidden: [128, 128, 128]
  cvp_sac:
    update_path: fused    # ours: the fused float32 update (tests/test_fast_sac.py: the faithful one in float64);
                          # the bf16 paths are 5-6x slower than float32 without bfloat16 matrix units
  cql:
    update_path: fused    # ours: the fused CQL update (tests/test_fast_cql.py: the faithful one in float64)
datasets:
  hopper-medium: {id: forged/hopper-medium-v0, size: 1000000}             # D4RL's size; the shipped medium policy
  hopper-medium-replay: {id: forged/hopper-medium-replay-v0}              # the medium policy's SAC replay buffer
  halfcheetah-medium: {id: forged/halfcheetah-medium-v0, size: 1000000}   # Fig. 10's task (App. H)
groups:
  table1:                 # Table 1's hopper-m row: the six algorithms on the same backbone and data
    tasks: [hopper-medium]
    algorithms: [bc, sac, cql, td3_bc, iql, cvp_sac]
  table1_replay:          # Table 1's hopper-m-r cells the collapse claim names (paper: SAC 7.4, CVP-SAC 100.5)
    tasks: [hopper-medium-replay]
    algorithms: [sac, cvp_sac]
  fig10:                  # Fig. 10's three alphas on its task; App. H: "We take as reference the halfcheetah-medium task"
    tasks: [halfcheetah-medium]
    algorithms: [cvp_sac]
    sweep: {alpha: [1.0e-6, 1.0e-4, 1.0e-2]}
    seeds: [0, 1]         # ours (the paper shows one exemplar run of each)
  width_check:            # ours: does the paper's width (3 x 256) change CVP-SAC's and CQL's order early?
    tasks: [hopper-medium]
    algorithms: [cvp_sac, cql]
    label: width256
    seeds: [0]
    steps: 20000          # ours: the first 20k updates, overlaid on the 3 x 128 runs' curves
    overrides:
      sac: {actor_hidden: [256, 256, 256], critic_hidden: [256, 256, 256]}   # paper: Table 3
claims:
  - {id: sac_collapses, rule: collapse, tasks: [hopper-medium, hopper-medium-replay], naive: sac, ours: cvp_sac,
     naive_below: 10, ours_above: 20,
     paper: "naive SAC collapses on medium and medium-replay data (Table 1: 0.8 and 7.4 on hopper) while CVP-SAC does not (72.2 and 100.5)"}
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
