"""Training-unchanged evidence for the bfloat16 paths of CVP-SAC and CQL.

    python -m benchmarks.precision_check [--algorithm cvp_sac|cql] [--path fused_bf16|bf16] [--steps 1000]
                                         [--seeds 3] [--alpha A] [--core C] [--out reports/bench/precision_check.json]

On a HalfCheetah-v5 dataset made on the fly (random-policy episodes in MuJoCo; halfcheetah
shapes, observation 17, action 6), the paper's CVP-SAC config (3 x 256 networks, batch 256,
n = 10) trains with ``update_path = "fused"`` (float32) and the reduced-precision ``--path``
(``fused_bf16``: the pseudo pass in bfloat16; ``bf16``: every hidden layer) for the same seeds;
the Appendix H diagnostics are logged every ``--log-every`` updates, and each run's
deterministic policy is evaluated for one episode at the end.

The test (:func:`compare`), per diagnostic and logged step after the first:
  * unpaired: |mean_fp32 - mean_bf16| over seeds <= 4 standard errors of the difference + 2% of
    the diagnostic's scale (the criterion of the torch/jax learning-curve test);
  * paired (same seed = same batches and noise, so the gap is rounding alone): the largest
    |fp32 - bf16| across seeds, reported next to the seed-to-seed standard deviation.
The verdict is "unchanged" when the unpaired test passes for every diagnostic.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

REFERENCE = "fused"                       # float32
REDUCED = ("fused_bf16", "bf16")
COMMON_KEYS = ("q1_mean", "q2_mean", "q1_max", "target_q_mean", "qf1_loss", "qf2_loss", "reg1_loss",
               "entropy_coef", "log_pi", "policy_loss")
#: the diagnostics compared, per algorithm: the common ones and the regulariser's own sampled-Q mean
KEYS_BY_ALGORITHM = {"cvp_sac": (*COMMON_KEYS, "q_pseudo_mean"), "cql": (*COMMON_KEYS, "q_rand_mean", "cql_std_q1")}


def halfcheetah_dataset(n_transitions: int, seed: int = 0):
    """Random-policy HalfCheetah-v5 episodes (1000 steps each) as an OfflineDataset."""
    import gymnasium as gym

    from impls.data.offline import OfflineDataset

    env = gym.make("HalfCheetah-v5")
    rng = np.random.default_rng(seed)
    obs_l, act_l, rew_l, nxt_l, term_l, tout_l = [], [], [], [], [], []
    ep = 0
    while len(rew_l) < n_transitions:
        obs, _ = env.reset(seed=seed * 10_000 + ep)
        ep += 1
        done = False
        while not done and len(rew_l) < n_transitions:
            a = rng.uniform(-1.0, 1.0, 6)
            nxt, r, terminated, truncated, _ = env.step(a)
            obs_l.append(obs), act_l.append(a), rew_l.append(r), nxt_l.append(nxt)
            term_l.append(float(terminated)), tout_l.append(float(truncated))
            obs, done = nxt, terminated or truncated
    env.close()
    tout = np.array(tout_l)
    tout[-1] = 1.0
    return OfflineDataset(np.array(obs_l), np.array(act_l), np.array(rew_l), np.array(nxt_l), np.array(term_l),
                          tout, env_id="HalfCheetah-v5", name="halfcheetah-random-onthefly",
                          provenance={"made_by": "benchmarks.precision_check", "policy": "uniform random",
                                      "seed": seed})


def evaluate_once(agent, seed: int) -> float:
    import gymnasium as gym

    env = gym.make("HalfCheetah-v5")
    obs, _ = env.reset(seed=10_000 + seed)
    total, done = 0.0, False
    while not done:
        obs, r, terminated, truncated, _ = env.step(agent.act(np.asarray(obs, np.float32))[0])
        total += float(r)
        done = terminated or truncated
    env.close()
    return total


def compare(runs: dict) -> dict:
    """runs[path][seed] = {"steps": [...], "diagnostics": {key: [...]}} for the float32 path and one
    reduced-precision path -> the test's outcome."""
    paths = [REFERENCE] + [p for p in runs if p != REFERENCE]
    if len(paths) != 2:
        raise ValueError(f"compare needs {REFERENCE!r} and one other path, got {sorted(runs)}")
    out = {}
    seeds = sorted(runs[paths[0]])
    first = runs[paths[0]][seeds[0]]["diagnostics"]
    every_key = dict.fromkeys(k for keys in KEYS_BY_ALGORITHM.values() for k in keys)   # ordered, once each
    for k in [k for k in every_key if k in first]:
        a = np.array([runs[paths[0]][s]["diagnostics"][k] for s in seeds])      # (seeds, points)
        b = np.array([runs[paths[1]][s]["diagnostics"][k] for s in seeds])
        se = np.sqrt(a.var(0, ddof=1) / len(seeds) + b.var(0, ddof=1) / len(seeds))
        scale = float(np.abs(np.concatenate([a, b])).mean())
        gap = np.abs(a.mean(0) - b.mean(0))
        bound = 4 * se + 0.02 * scale
        out[k] = {"max_gap_over_bound": float((gap[1:] / bound[1:]).max()),
                  "passes": bool(np.all(gap[1:] <= bound[1:])),
                  "paired_max_abs_diff": float(np.abs(a - b)[:, 1:].max()),
                  "seed_std_mean": float(a.std(0, ddof=1)[1:].mean()), "scale": scale}
    returns = {p: [runs[p][s]["final_return"] for s in seeds] for p in paths}
    return {"per_diagnostic": out, "final_returns": returns,
            "verdict": "unchanged" if all(v["passes"] for v in out.values()) else "changed"}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algorithm", choices=sorted(KEYS_BY_ALGORITHM), default="cvp_sac",
                        help="whose update paths to compare (cql: CQL through the fused CQL path)")
    parser.add_argument("--path", choices=REDUCED, default="fused_bf16", help="the reduced-precision path to check")
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--log-every", type=int, default=100)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--transitions", type=int, default=20_000)
    parser.add_argument("--alpha", type=float, help="cvp_sac: the prior weight α (default: the config's)")
    parser.add_argument("--out", type=Path, default=Path("reports/bench/precision_check.json"))
    parser.add_argument("--core", type=int, help="the core to pin to (default: the affinity mask's first), so "
                        "that the seconds per update are one core's")
    args = parser.parse_args(argv)
    if args.steps % args.log_every or args.steps < 2 * args.log_every:
        parser.error("--steps must be a multiple of --log-every and at least two logs long")
    if args.seeds < 2:
        parser.error("--seeds must be >= 2 (the test needs a seed-to-seed spread)")
    if args.alpha is not None and args.algorithm != "cvp_sac":
        parser.error("--alpha is CVP-SAC's prior weight; CQL's weight is its config's cql_alpha")
    keys = KEYS_BY_ALGORITHM[args.algorithm]
    core = args.core if args.core is not None else min(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {core})              # before torch starts any thread
    import torch

    from impls.common import deep_configs as dc
    from impls.common.preprocess import prepare
    from impls.torch_impl.deep.agents import make_agent

    torch.set_num_threads(1)
    dataset = halfcheetah_dataset(args.transitions)
    paths = (REFERENCE, args.path)
    runs: dict = {p: {} for p in paths}
    timing = {}
    for path in paths:
        overrides = {"update_path": path, **({"alpha": args.alpha} if args.alpha is not None else {})}
        cfg = dc.apply_overrides(dc.algorithm_config(args.algorithm), overrides)
        data = prepare(dataset, cfg)
        t0 = time.perf_counter()
        for seed in range(args.seeds):
            agent = make_agent(args.algorithm, cfg, data, seed, args.steps)
            logs = []
            for done in range(0, args.steps, args.log_every):
                logs += agent.train_steps(args.log_every, args.log_every)
                print(f"\r[precision] {args.algorithm} {path} seed {seed}: {done + args.log_every}/{args.steps}", end="",
                      file=sys.stderr, flush=True)
            runs[path][seed] = {"steps": [s for s, _ in logs],
                                "diagnostics": {k: [d[k] for _, d in logs] for k in keys},
                                "final_return": evaluate_once(agent, seed)}
        timing[path] = (time.perf_counter() - t0) / (args.seeds * args.steps)
    print(file=sys.stderr)
    result = {"dataset": {"name": dataset.name, "n_transitions": len(dataset), "env_id": dataset.env_id,
                          "provenance": dataset.provenance},
              "algorithm": args.algorithm, "paths": list(paths),
              "config": (f"cvp_sac defaults (3x256, batch 256, n = 10) with α = {cfg.alpha:g}" if args.algorithm == "cvp_sac"
                         else f"cql defaults (3x256, batch 256, cql_n_actions = {cfg.cql_n_actions}) with cql_alpha = "
                              f"{cfg.cql_alpha:g}"),
              "alpha": cfg.alpha if args.algorithm == "cvp_sac" else cfg.cql_alpha,
              "steps": args.steps,
              "log_every": args.log_every, "seeds": args.seeds, "seconds_per_update": timing,
              "load_average": os.getloadavg(), "core": core, "runs": {p: {str(s): r for s, r in v.items()} for p, v in runs.items()},
              "comparison": compare(runs)}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1))
    print(f"wrote {args.out}: verdict {result['comparison']['verdict']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
