# D4RL reproduction, sensitivity profile: the quick profile plus a small seeded sensitivity study of
# the claims the quick profile does not reproduce (issue 10: "report it as measured, then find out
# what it depends on"). Every quick run is shared (same settings, same run files in reports/d4rl/);
# this profile only adds runs, one setting changed at a time, on hopper-medium:
#
#   nox -s reproduce -- d4rl --profile sensitivity     (about 100 min of one core beyond quick)
#
# What the quick runs showed (reports/d4rl/quick.md): after 15k updates (1.5% of the paper's 1M)
# CVP-SAC and naive SAC both score < 16 on hopper (no separation, though naive SAC's Q is 17-38x
# what the data supports and CVP-SAC's is below it); CQL scores 37; on halfcheetah-medium Fig. 10's
# alpha 1e-2 scored highest. Candidate causes and the base settings' choices, each tested alone:
extends: quick
groups:
  sens_actor_lr:          # ours: is the actor's learning rate (paper: 3e-5) what keeps both policies poor at 15k?
    tasks: [hopper-medium]
    algorithms: [cvp_sac, sac]
    sweep: {actor_lr: [3.0e-4]}
    seeds: [0, 1]
  sens_updates:           # ours: do the scores separate with 3x the updates (45k of the paper's 1M)?
    tasks: [hopper-medium]
    algorithms: [cvp_sac, sac]
    sweep: {steps: [45000]}
    seeds: [0, 1]          # ours: seed 1 added 2026-12-24 (seed 0: sac diverged at 27k, cvp_sac 37.1)
  fig10_seed1:            # ours: is Fig. 10's score order on its task (App. H: halfcheetah-medium) a one-seed
    tasks: [halfcheetah-medium] # accident? (1e-6's divergence is a mechanism outcome: one seed decides it)
    algorithms: [cvp_sac]
    sweep: {alpha: [1.0e-4, 1.0e-2]}
    seeds: [1]
  precision_bf16:         # ours: issue 8's bf16 path (every hidden layer in bfloat16) over a whole quick run, where
    tasks: [hopper-medium] #  Q grows to hundreds (benchmarks/precision_check's runs stop at Q ~ 1)
    algorithms: [cvp_sac]
    sweep: {update_path: [bf16]}
    seeds: [0, 1]
  sens_reward_norm:       # CORL's hopper/medium_v2.yaml sets normalize_reward true, which CVP-SAC now takes (erratum
    tasks: [hopper-medium] #  deep-base-per-task); runs before it had none. corl = the table1 runs, none = the old setting
    algorithms: [cvp_sac]
    sweep: {reward_normalization: [none, corl]}
    seeds: [0, 1]
  sens_init_scheme:       # CORL's initialisation: since 52aa3cf (2023; corl_2023, the table1 runs) or before
    tasks: [hopper-medium] #  (corl_2022: every Linear of actor and critics orthogonal √2); the paper's version is unknown.
                          #  Torch honours it once sac.py builds with networks.sac_networks (tests/test_corl_settings.py)
    algorithms: [cvp_sac]
    sweep: {init_scheme: [corl_2023, corl_2022]}
    seeds: [0, 1]
sensitivity:
  - {id: actor_lr, claims: [sac_collapses, cvp_ge_cql], task: hopper-medium, group: sens_actor_lr, baseline: table1,
     key: actor_lr, question: "do CVP-SAC and naive SAC separate at 15k updates when the actor learns 10x faster?"}
  - {id: updates, claims: [sac_collapses, cvp_ge_cql], task: hopper-medium, group: sens_updates, baseline: table1,
     key: steps, question: "do CVP-SAC and naive SAC separate with 45k updates instead of 15k?"}
  - {id: fig10_seeds, claims: [fig10], task: halfcheetah-medium, group: fig10_seed1, baseline: fig10,
     key: alpha, question: "does a second seed keep Fig. 10's order of scores on halfcheetah-medium?"}
  - {id: precision_bf16, claims: [], task: hopper-medium, group: precision_bf16, baseline: table1,
     key: update_path, question: "does training with every hidden layer in bfloat16 (update_path bf16) change a 15k-update run?"}
  - {id: reward_norm, claims: [sac_collapses, cvp_ge_cql], task: hopper-medium, group: sens_reward_norm, baseline: table1,
     key: reward_normalization, question: "does CVP-SAC's hopper-medium score depend on CORL's per-task reward normalisation (normalize_reward true)?"}
  - {id: init_scheme, claims: [sac_collapses, cvp_ge_cql], task: hopper-medium, group: sens_init_scheme, baseline: table1,
     key: init_scheme, question: "does CVP-SAC's hopper-medium score depend on which CORL version's initialisation it starts from?"}
