"""Peak memory of each CVP-SAC path with a 2M-transition dataset (halfcheetah shapes).

    python -m benchmarks.memory [--transitions 2000000] [--out .benchmarks/memory.json]

Each path runs in its own subprocess (peak RSS is per process): import the framework, note the
resident set (the baseline), build a halfcheetah-shaped float32 dataset of ``--transitions``
transitions, build the agent, run 3 updates, and report the peak resident set
(``ru_maxrss``) and the peak minus the baseline.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
from pathlib import Path

import numpy as np

PATHS = ("corl_cvp", "faithful", "fused_bf16", "bf16", "jax_scan")
OBS, ACT = 17, 6


def _rss_mb() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def _dataset(n: int):
    from impls.data.offline import OfflineDataset

    rng = np.random.default_rng(0)
    s = rng.standard_normal((n, OBS), dtype=np.float32)
    s2 = s + np.float32(0.1) * rng.standard_normal((n, OBS), dtype=np.float32)
    a = rng.uniform(-1, 1, (n, ACT)).astype(np.float32)
    return OfflineDataset(s, a, rng.standard_normal(n, dtype=np.float32), s2, np.zeros(n, np.float32),
                          np.zeros(n, np.float32), name="halfcheetah-shaped")


def child(path: str, n: int) -> dict:
    import torch

    torch.set_num_threads(1)
    if path == "jax_scan":
        import jax  # noqa: F401

        from impls.jax_impl.deep.sac import JaxSACAgent
    baseline = _rss_mb()
    from impls.common import deep_configs as dc
    from impls.common.preprocess import prepare

    dataset = _dataset(n)
    cfg = dc.algorithm_config("cvp_sac")
    if path == "corl_cvp":
        from benchmarks.corl_style import CorlStyleSAC

        # CORL keeps the D4RL arrays and copies them into torch tensors in its ReplayBuffer
        tensors = [torch.tensor(getattr(dataset, k)) for k in
                   ("observations", "actions", "rewards", "next_observations", "terminals")]
        agent = CorlStyleSAC(OBS, ACT, regulariser="cvp")
        gen = torch.Generator().manual_seed(0)
        for _ in range(3):
            idx = torch.randint(n, (256,), generator=gen)
            agent.train(tuple(t[idx] for t in tensors))
    elif path == "jax_scan":
        agent = JaxSACAgent(cfg, prepare(dataset, cfg), 0)
        agent.train_steps(3, 3)
    else:
        from impls.torch_impl.deep.agents import make_agent

        cfg = dc.apply_overrides(cfg, {"update_path": path})
        agent = make_agent("cvp_sac", cfg, prepare(dataset, cfg), 0, 10)
        agent.train_steps(3, 3)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    dataset_mb = sum(getattr(dataset, k).nbytes for k in
                     ("observations", "actions", "rewards", "next_observations", "terminals", "timeouts")) / 2**20
    return {"path": path, "transitions": n, "baseline_mb": baseline, "peak_mb": peak,
            "peak_minus_baseline_mb": peak - baseline, "dataset_arrays_mb": dataset_mb}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--transitions", type=int, default=2_000_000)
    parser.add_argument("--out", type=Path, default=Path(".benchmarks/memory.json"))
    parser.add_argument("--child", choices=PATHS, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        print(json.dumps(child(args.child, args.transitions)))
        return 0
    results = []
    for path in PATHS:
        print(f"[memory] {path} with {args.transitions} transitions", file=sys.stderr, flush=True)
        proc = subprocess.run([sys.executable, "-m", "benchmarks.memory", "--child", path,
                               "--transitions", str(args.transitions)], capture_output=True, text=True,
                              env={**os.environ, "OMP_NUM_THREADS": "1"}, check=False)
        if proc.returncode != 0:
            raise SystemExit(f"memory child {path} failed:\n{proc.stderr[-2000:]}")
        results.append(json.loads(proc.stdout.strip().splitlines()[-1]))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"results": results}, indent=1))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
