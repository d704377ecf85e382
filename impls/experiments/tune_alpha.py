"""``cvp-tune-alpha``: App. H's rule as a tool -- the smallest α whose training is stable, chosen from
the training diagnostics alone (no simulator), by successive halving over a log ladder of α.

    cvp-tune-alpha hopper-medium                         # forged data if no D4RL/Minari copy is here
    cvp-tune-alpha halfcheetah-medium --alphas 1e-6 1e-5 1e-4 1e-3 1e-2 --first-steps 5000 --rounds 3
    cvp-tune-alpha hopper-medium --eval-episodes 10      # also score each run (validation only)

App. H: "the optimal regularisation strength should be as small as possible while still ensuring
stable training"; "the pattern of choosing the lowest α before training instability arises [was]
generally leading to good ground-truth evaluation performance". Stability is
:func:`impls.common.stability.verdict` on each run's metric stream, with thresholds derived from
the data (reward range, γ, μ_Q, return-to-go).

Successive halving (:func:`successive_halving`): round r trains every surviving α for
``first_steps · eta^r`` updates with ``seeds[r]`` seeds. An α is *stable* in a round iff every
seed's verdict is. The unstable ones drop out, and of the stable ones the smallest ⌈k / eta⌉ go on
(the rule wants the smallest stable α; a larger one only regularises more). If no α of a round is
stable, the next round tries the ladder's values above the largest one tried (if there are none,
the tool says that the ladder is too low). The answer is the smallest α stable in every seed of
the last round it reached, with every verdict as evidence.

The runs are the D4RL reproduction's (:mod:`impls.experiments.d4rl`: CVP-SAC with the task's
per-task settings, the planner, the executors, resumable run files): a profile is made for each
round in code, under ``<out>/<task>/runs``; a rerun reads finished runs instead of training them.
``--eval-episodes 0`` (the default) never touches the simulator; validation (the regret against the
best α in hindsight) passes a positive number and reads the scores the tool did not use.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from impls.common import stability

#: the default ladder: Table 4's α span (1e-5 ... 1e-1) and one decade below
DEFAULT_ALPHAS = (1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1)


@dataclass
class Round:
    steps: int
    alphas: list[float]
    seeds: list[int]
    verdicts: dict = field(default_factory=dict)     # alpha -> [(seed, Verdict, score or None)]

    def stable(self, alpha: float) -> bool:
        return all(v.stable for _, v, _ in self.verdicts[alpha])


@dataclass
class Result:
    chosen: float | None
    rounds: list[Round]
    note: str


def successive_halving(alphas, evaluate: Callable[[list[float], list[int], int], dict], *, rounds: int = 3,
                       eta: int = 2, first_steps: int = 5000, seeds=(1, 2, 2)) -> Result:
    """The smallest stable α of the ladder ``alphas``. ``evaluate(alphas, seeds, steps)`` trains
    each α with each seed for ``steps`` updates and returns {alpha: [(seed, Verdict, score), ...]}
    (the score, ground truth, is only reported: None when not evaluated)."""
    ladder = sorted(float(a) for a in alphas)
    if not ladder or any(a <= 0 for a in ladder):
        raise ValueError(f"the α ladder must be positive numbers, got {list(alphas)}")
    if rounds < 1 or eta < 2 or first_steps < 1:
        raise ValueError("need rounds >= 1, eta >= 2 and first_steps >= 1")
    seeds = list(seeds) + [list(seeds)[-1]] * max(0, rounds - len(seeds))
    alive, done, chosen, note = list(ladder), [], None, ""
    for r in range(rounds):
        rnd = Round(steps=int(first_steps * eta ** r), alphas=alive, seeds=list(range(int(seeds[r]))))
        rnd.verdicts = evaluate(rnd.alphas, rnd.seeds, rnd.steps)
        done.append(rnd)
        stable = [a for a in rnd.alphas if rnd.stable(a)]
        if stable:
            chosen = stable[0]
            alive = stable[:max(1, math.ceil(len(stable) / eta))]
            note = f"the smallest α stable in every seed of round {r + 1} ({rnd.steps} updates)"
        else:
            higher = [a for a in ladder if a > max(rnd.alphas)]
            if not higher:
                chosen = None
                note = (f"no α of the ladder was stable in round {r + 1} ({rnd.steps} updates): the ladder is too "
                        f"low; extend it above {max(ladder):g}")
                break
            alive = higher[:max(1, math.ceil(len(higher) / eta))]
            chosen, note = None, f"no α was stable in round {r + 1}; the last round tried {alive}"
    return Result(chosen, done, note)


# ----------------------------------------------------------------------------- the D4RL runner

def d4rl_evaluator(task: str, out_dir: Path, *, algorithm: str = "cvp_sac", data: str | None = None,
                   data_size: int | None = None, eval_episodes: int = 0, overrides: dict | None = None, executor: str = "local",
                   workers: int = 2, address: str | None = None, echo=print):
    """``evaluate`` for :func:`successive_halving` on a D4RL task: the reproduction's planner and
    executors; run files in ``out_dir/runs``."""
    from impls.experiments import d4rl, runs

    full = d4rl.load_profile("full")
    if task not in full["datasets"]:
        raise ValueError(f"unknown D4RL task {task!r}; choose from {', '.join(sorted(full['datasets']))}")
    dataset = ({"id": data, **({"size": int(data_size)} if data_size else {})} if data is not None
               else full["datasets"][task])
    runs_dir = Path(out_dir) / "runs"

    def evaluate(alphas, seeds, steps):
        group = f"steps{steps}"
        # the budget is set by the group, so that it is in every run's id (label "alpha=...,steps=...")
        profile = {"profile": f"tune_alpha_{task}", "framework": "torch", "steps": 1,
                   "eval_every": steps, "eval_episodes": eval_episodes, "log_every": max(1, steps // 40),
                   "checkpoint_every": max(1, steps // 4), "seeds": seeds, "datasets": {task: dataset},
                   "overrides": {algorithm: dict(overrides or {})},
                   "groups": {group: {"tasks": [task], "algorithms": [algorithm], "steps": steps,
                                      "sweep": {"alpha": list(alphas)}}}}
        planned = d4rl.plan(profile)
        blocked = [r for r in planned if r.blocked]
        if blocked:
            raise RuntimeError(f"no data for {task}: {blocked[0].data_note}")
        failures = runs.execute_plan(d4rl.as_runs(planned), runs_dir,
                                     runs.make_executor(executor, workers=workers, address=address),
                                     label="tune-alpha", echo=echo)
        if failures:
            raise RuntimeError(f"{len(failures)} run(s) failed (rerun to resume): {failures}")
        out = {}
        for r in planned:
            record = json.loads((runs_dir / f"{r.run_id}.json").read_text())
            out.setdefault(float(r.settings["alpha"]), []).append((r.seed, record_verdict(record),
                                                                   record.get("final_score")))
        return out

    return evaluate


def maze_evaluator(dataset: str, out_dir: Path, *, algorithm: str = "cvp_sac", overrides: dict | None = None,
                   executor: str = "local", workers: int = 2, address: str | None = None, echo=print):
    """``evaluate`` for :func:`successive_halving` on App. F's deep maze (``dataset``: goal_directed or
    all_directions): the GP experiment's deep runs (impls.experiments.gp, its maze config's deep
    settings) with α and the budget as a variant; the score (ground truth, reported only) is the
    share of the 75 starts that reach the goal times the share of steps in the data's support."""
    from impls.data.gp_datasets import MAZE_DATASETS
    from impls.experiments import gp, runs

    if dataset not in MAZE_DATASETS:
        raise ValueError(f"unknown maze dataset {dataset!r}; choose from {sorted(MAZE_DATASETS)}")
    maze = gp.load_config("maze", False)
    runs_dir = Path(out_dir) / "runs"

    def evaluate(alphas, seeds, steps):
        variants = {f"tune_alpha_{a:g}_steps{steps}": {"algorithm": algorithm,
                                                       "overrides": {**(overrides or {}), "alpha": a, "steps": steps,
                                                                     "log_every": max(1, steps // 40),
                                                                     "eval_every": steps, "checkpoint_every": steps}}
                    for a in alphas}
        cfg = {**maze, "deep": {**maze["deep"], "variants": {**maze["deep"].get("variants", {}), **variants}}}
        specs = [(a, gp.RunSpec("maze_deep", "torch", seed, {"algorithm": algorithm, "dataset": dataset,
                                                             "variant": name}))
                 for a, name in zip(alphas, variants) for seed in seeds]
        failures = runs.execute_plan([gp.as_run(spec, cfg) for _, spec in specs], runs_dir,
                                     runs.make_executor(executor, workers=workers, address=address),
                                     label="tune-alpha", echo=echo)
        if failures:
            raise RuntimeError(f"{len(failures)} run(s) failed (rerun to resume): {failures}")
        out = {}
        for a, spec in specs:
            record = json.loads((runs_dir / f"{spec.run_id}.json").read_text())
            score = 100.0 * record["reached_goal"] / record["n_starts"] * record["support_fraction_mean"]
            out.setdefault(float(a), []).append((spec.seed, record_verdict(record), score))
        return out

    return evaluate


def record_verdict(record: dict) -> stability.Verdict:
    """The stability verdict of one run file (D4RL or deep maze): its ``diagnostics`` stream and
    its ``stability_scale``."""
    if "stability_scale" not in record or "diagnostics" not in record:
        raise ValueError(f"run {record.get('run_id')}: no 'stability_scale' or 'diagnostics' (made before the "
                         "stability verdict existed); delete the run file to redo it")
    v = stability.verdict(record["diagnostics"], stability.DataScale(**record["stability_scale"]))
    if record.get("diverged"):                 # the trainer stopped it: unstable whatever the stream shows
        v = stability.Verdict(False, [*v.checks, ("not stopped as diverged", False,
                                                  f"stopped at {record['diverged'].get('step')}")], v.over_regularised)
    return v


# ----------------------------------------------------------------------------- report and CLI

def markdown(task: str, result: Result, command: str) -> str:
    lines = [f"# cvp-tune-alpha: {task}", "",
             f"**Chosen α: {result.chosen:g}** -- {result.note}." if result.chosen is not None
             else f"**No α chosen** -- {result.note}.", "",
             (f"Generated by `{command}` (impls/experiments/tune_alpha.py) from the run files in `runs/`. Rule: "
              "App. H's smallest α whose training is stable, by successive halving; stability from the diagnostics "
              "alone (impls/common/stability.py: finite; every Q statistic within q_max = max|r|/(1-γ) + |μ_Q|; not "
              "heading out of it at twice the run; the Bellman loss below q_max²)."), ""]
    for i, rnd in enumerate(result.rounds):
        lines += [f"## Round {i + 1}: {rnd.steps} updates, seeds {rnd.seeds}", "",
                  "| α | stable in every seed | per seed | score (validation only) |", "|---|---|---|---|"]
        for a in rnd.alphas:
            per = "; ".join(f"seed {s}: {v.summary()}" for s, v, _ in rnd.verdicts[a])
            scores = ", ".join("—" if sc is None else f"{sc:.1f}" for _, _, sc in rnd.verdicts[a])
            lines.append(f"| {a:g} | {'yes' if rnd.stable(a) else 'no'} | {per} | {scores} |")
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="cvp-tune-alpha", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("task", help="a D4RL task, e.g. hopper-medium (its data: the full profile's sources), or "
                   "maze/goal_directed, maze/all_directions (App. F's deep maze)")
    p.add_argument("--algorithm", default="cvp_sac", choices=["cvp_sac", "cvp_td3"],
                   help="the CVP agent (cvp_td3: the maze only)")
    p.add_argument("--alphas", type=float, nargs="+", default=list(DEFAULT_ALPHAS))
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--eta", type=int, default=2)
    p.add_argument("--first-steps", type=int, default=5000, help="updates in round 1 (x eta each round)")
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 2], help="seeds per round")
    p.add_argument("--data", help="a data source id (e.g. forged/hopper-medium-v0; default: the full profile's)")
    p.add_argument("--data-size", type=int, help="transitions of a forged --data source (default: the forge's)")
    p.add_argument("--eval-episodes", type=int, default=0, help="score each run too (validation; 0: no simulator)")
    p.add_argument("--width", type=int, help="hidden width of actor and critics (default: the paper's 256; "
                   "on the maze the deep rows' default)")
    p.add_argument("--executor", choices=["local", "ray", "inline"], default="local")
    p.add_argument("--address")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", type=Path, default=Path("reports/tune_alpha"))
    args = p.parse_args(argv)
    overrides = ({"actor_hidden": [args.width] * 3, "critic_hidden": [args.width] * 3} if args.width else {})
    out_dir = args.out / args.task.replace("/", "_")
    command = "cvp-tune-alpha " + " ".join(sys.argv[1:] if argv is None else argv)
    try:
        if args.task.startswith("maze/"):
            evaluate = maze_evaluator(args.task.split("/", 1)[1], out_dir, algorithm=args.algorithm,
                                      overrides=overrides, executor=args.executor, workers=args.workers,
                                      address=args.address)
        elif args.algorithm != "cvp_sac":
            raise ValueError("on D4RL tasks the tuner trains cvp_sac (the paper's D4RL agent)")
        else:
            evaluate = d4rl_evaluator(args.task, out_dir, data=args.data, data_size=args.data_size,
                                      eval_episodes=args.eval_episodes, overrides=overrides,
                                      executor=args.executor, workers=args.workers, address=args.address)
        result = successive_halving(args.alphas, evaluate, rounds=args.rounds, eta=args.eta,
                                    first_steps=args.first_steps, seeds=args.seeds)
    except (ValueError, RuntimeError) as err:
        print(f"cvp-tune-alpha: error: {err}", file=sys.stderr)
        return 2
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "README.md").write_text(markdown(args.task, result, command) + "\n")
    (out_dir / "result.json").write_text(json.dumps(
        {"task": args.task, "chosen": result.chosen, "note": result.note, "command": command,
         "rounds": [{"steps": r.steps, "seeds": r.seeds, "alphas": r.alphas,
                     "verdicts": {f"{a:g}": [{"seed": s, "stable": v.stable, "summary": v.summary(), "score": sc}
                                            for s, v, sc in r.verdicts[a]]
                                  for a in r.alphas}} for r in result.rounds]}, indent=1))
    print(f"cvp-tune-alpha: {args.task}: chosen α {result.chosen} ({result.note}); report {out_dir / 'README.md'}")
    return 0 if result.chosen is not None else 1


if __name__ == "__main__":
    raise SystemExit(main())
