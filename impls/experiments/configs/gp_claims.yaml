# The GP experiments' claims table (reports/gp/README.md), one check per entry, in table order.
# Each check decides one paper claim (paper: its id in impls/paper/gp_claims.json, which holds
# the paper's number and quote) with a named rule of the claims engine (impls/experiments/claims.py;
# the GP rules are in impls/experiments/gp_report_claims.py). Everything here is ours: which runs a
# check reads, and the thresholds. "{expert}" / "{actor_input}" stand for the mountain-car
# config's values (gp_mountain_car.yaml).
checks:
  - {id: mc_cvp_paper_settings, paper: mc_cvp_success, rule: reach_all, paper_suffix: "/15",
     select: {kind: mc_cvp, kappa: 1.0, expert: "{expert}", actor_input: raw},
     claim: "Mountain car, paper's stated settings (raw actor inputs; {expert} expert): CVP reaches the goal from the 15 uniform starts"}
  - {id: mc_cvp_our_configuration, paper: mc_cvp_success, rule: reach_all, paper_suffix: "/15",
     select: {kind: mc_cvp, kappa: 1.0, expert: "{expert}", actor_input: "{actor_input}"},
     claim: "Mountain car, our configuration ({actor_input} actor inputs; {expert} expert): CVP reaches the goal from the 15 uniform starts"}
  - {id: mc_td3_fails, paper: mc_td3_success, rule: fail_to_reach,
     select: {kind: mc_td3, expert: "{expert}", actor_input: "{actor_input}"},
     claim: "Mountain car: naive TD3 reaches the goal (same data and inputs as our configuration)"}
  - {id: mc_td3_diverges, paper: mc_td3_diverges, rule: td3_diverges,
     select: {kind: mc_td3, expert: "{expert}", actor_input: "{actor_input}"},
     claim: "Mountain car: naive TD3 critic loss diverges"}
  - {id: mc_sweep, paper: mc_sweep, rule: sweep_counts,
     claim: "Lengthscale sweep (our configuration): starts reaching the goal at κ = {kappa}"}
  - {id: maze_goal_directed_goal, paper: maze_goal, rule: reach_all, select: {kind: maze_cvp, dataset: goal_directed},
     claim: "Maze (100-transition goal-directed): policy reaches the goal from the 75 data states above the goal square"}
  - {id: maze_goal_directed_support, paper: maze_support, rule: in_support, select: {kind: maze_cvp, dataset: goal_directed},
     claim: "Maze (100-transition goal-directed): fraction of policy steps in the data's support"}
  - {id: maze_all_directions_goal, paper: maze_goal, rule: reach_all, select: {kind: maze_cvp, dataset: all_directions},
     claim: "Maze (400-transition all-directions): policy reaches the goal from the 75 data states above the goal square"}
  - {id: maze_all_directions_support, paper: maze_support, rule: in_support, select: {kind: maze_cvp, dataset: all_directions},
     claim: "Maze (400-transition all-directions): fraction of policy steps in the data's support"}
  - {id: maze_hanging_ratio, paper: maze_hanging_ratio, rule: hanging_std_ratio, tolerance: 0.05,
     select: {kind: maze_cvp, dataset: all_directions},
     claim: "Maze (400): posterior std at hanging states / prior std"}
  - {id: maze_action_value, paper: maze_action_value, rule: probe_action, tolerance: 0.3,
     select: {kind: maze_cvp, dataset: goal_directed},
     claim: "Maze: learned action at (2.5, 1.1) (Fig. 8a)"}
  # App. F deep rows: one row with the paper's stated settings, and for the SAC rows one with our
  # configuration (gp_maze.yaml deep.entropy_study.our_configuration) where it was run
  - {id: maze_deep_7e, paper: maze_deep_agents, rule: deep_reach, algorithm: cvp_sac, figure: 7e}
  - {id: maze_deep_7f, paper: maze_deep_agents, rule: deep_reach, algorithm: sac, figure: 7f}
  - {id: maze_deep_7g, paper: maze_deep_agents, rule: deep_reach, algorithm: cvp_td3, figure: 7g}
  - {id: maze_deep_7h, paper: maze_deep_agents, rule: deep_reach, algorithm: td3, figure: 7h}
  # the learned action counts as the dataset's (0, -0.6) within `tolerance` (as for Fig. 8a)
  - {id: maze_deep_8b, paper: maze_action_value, rule: deep_probe, algorithm: cvp_sac, figure: 8b, tolerance: 0.3}
  - {id: maze_deep_8c, paper: maze_action_value, rule: deep_probe, algorithm: cvp_td3, figure: 8c, tolerance: 0.3}
  - {id: maze_deep_8d, paper: maze_action_value, rule: deep_probe, algorithm: td3, figure: 8d, tolerance: 0.3}
