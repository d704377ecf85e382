"""The CVP-SAC / CQL update bench: every path in its own process pinned to one core, timed in
interleaved rounds beside the core's own matrix-product limit; the results JSON that
benchmarks/sac_report.py turns into reports/bench/README.md.

    python -m benchmarks.bench [--out reports/bench/results.json] [--smoke] [--core C] [--rounds N]
                               [--paths NAME ...] [--bf16 auto|always|never] [--libraries torch numpy jax]
                               [--parallel-paths NAME ...]

What one run does (issue 35):

1. **One core per path**: each path (``PATHS``) is built and timed in a worker process pinned to
   core ``--core`` (benchmarks/pinned.py); every round records its wall time, its CPU time (all its
   threads) and its threads' cores. benchmarks/sac_report.py refuses a row whose CPU time exceeds
   1.1 x its wall time, or that ran off its core.
2. **The core's limit**: one worker per library present (torch's BLAS, numpy's BLAS, XLA) times every
   matrix product the paths' updates run (their shapes and layouts, counted in each path's process:
   benchmarks/paths.py), float32, and bfloat16 where the CPU has bfloat16 matrix units; these workers
   run in the same interleaved rounds as the paths, so that a change of load hits both sides.
3. **The machine and its load**: CPU model, flags, cores; load average before and after; per-core
   busy ticks of /proc/stat around every entry of every round.
4. **Parallel efficiency**: for ``--parallel-paths`` (CVP-SAC's and CQL's fused paths), rounds of one
   pinned run, two pinned runs on two cores at once, and one run with two threads on both cores.

``--smoke``: the whole pipeline on tiny networks (benchmarks/paths.py SMOKE), 2 rounds, short
rounds, the jax vmap path left out (its compilation dominates): for checking the machinery, never
for numbers. The rounds, the FLOP counts and every figure the report shows are in the JSON.
"""

from __future__ import annotations

import argparse
import datetime as dt
import importlib.util
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

from benchmarks import pinned

UPDATE = "benchmarks.paths:update_path"
LOOP = "benchmarks.paths:loop_path"
GEMM = "benchmarks.paths:gemm_path"

#: name -> (label, algorithm, role, factory, kwargs). Roles: yardstick (CORL-style, eager), float32
#: (a faithful float32 path of the suite), bf16 (a reduced-precision path), loop (train() itself)
PATHS = {
    "corl_cql": ("CORL-style CQL (eager, yardstick)", "cql", "yardstick", UPDATE, {"kind": "corl", "algorithm": "cql"}),
    "corl_cvp": ("CORL-style with the CVP term", "cvp_sac", "yardstick", UPDATE, {"kind": "corl", "algorithm": "cvp_sac"}),
    "faithful": ("faithful PyTorch CVP-SAC (`update_path=faithful`)", "cvp_sac", "float32", UPDATE,
                 {"kind": "suite", "algorithm": "cvp_sac", "path": "faithful"}),
    "fused": ("fused PyTorch, float32 (`update_path=fused`)", "cvp_sac", "float32", UPDATE,
              {"kind": "suite", "algorithm": "cvp_sac", "path": "fused"}),
    "fused_bf16": ("fused PyTorch, bf16 pseudo pass (`update_path=fused_bf16`)", "cvp_sac", "bf16", UPDATE,
                   {"kind": "suite", "algorithm": "cvp_sac", "path": "fused_bf16"}),
    "bf16": ("fused PyTorch, every hidden layer in bf16 (`update_path=bf16`)", "cvp_sac", "bf16", UPDATE,
             {"kind": "suite", "algorithm": "cvp_sac", "path": "bf16"}),
    "jax_scan": ("JAX jit + compiled loop, 1 seed (`--framework jax`)", "cvp_sac", "float32", UPDATE,
                 {"kind": "jax_scan"}),
    "jax_vmap5": ("JAX vmap over 5 seeds (`SeedBatch`), per seed-step", "cvp_sac", "float32", UPDATE,
                  {"kind": "jax_vmap", "seeds": 5}),
    "cql_faithful": ("faithful PyTorch CQL (`regulariser=cql`, `update_path=faithful`)", "cql", "float32", UPDATE,
                     {"kind": "suite", "algorithm": "cql", "path": "faithful"}),
    "cql_fused": ("fused PyTorch CQL, float32 (`update_path=fused`)", "cql", "float32", UPDATE,
                  {"kind": "suite", "algorithm": "cql", "path": "fused"}),
    "cql_fused_bf16": ("fused PyTorch CQL, bf16 sampled-action pass (`update_path=fused_bf16`)", "cql", "bf16", UPDATE,
                       {"kind": "suite", "algorithm": "cql", "path": "fused_bf16"}),
    "cql_bf16": ("fused PyTorch CQL, every hidden layer in bf16 (`update_path=bf16`)", "cql", "bf16", UPDATE,
                 {"kind": "suite", "algorithm": "cql", "path": "bf16"}),
    "loop_fused": ("train() on the fused CVP-SAC path", "cvp_sac", "loop", LOOP, {"algorithm": "cvp_sac", "path": "fused"}),
    "loop_cql_fused": ("train() on the fused CQL path", "cql", "loop", LOOP, {"algorithm": "cql", "path": "fused"}),
}
#: the bare update each train() row is compared with
LOOP_BARE = {"loop_fused": "fused", "loop_cql_fused": "cql_fused"}
SMOKE_LEAVES_OUT = ("jax_vmap5",)
#: imported once in the workers' fork server (what every worker would import again: torch's import,
#: and torch._dynamo's, which the first torch.optim.Adam pulls in, take seconds each); jax is
#: imported there but its backend starts in each worker, after the worker's pinning
PRELOAD = ("numpy", "torch", "torch._dynamo", "torch.profiler", "torch.utils.flop_counter", "jax", "optax",
           "impls.common.training", "impls.common.preprocess", "impls.torch_impl.deep.agents",
           "impls.torch_impl.deep.sac", "impls.jax_impl.deep.sac", "benchmarks.corl_style", "benchmarks.paths")
PARALLEL_PATHS = ("fused", "cql_fused")
GEMM_LIBRARIES = {"float32": ("torch", "numpy", "jax"), "bfloat16": ("torch", "jax")}
FULL_SETTINGS = {"rounds": 7, "warmup": 1, "round_seconds": 1.5, "product_seconds": 0.02}
SMOKE_SETTINGS = {"rounds": 2, "warmup": 1, "round_seconds": 0.05, "product_seconds": 0.0005}


def log(msg: str) -> None:
    print(f"[bench {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def _has(module: str) -> bool:
    return importlib.util.find_spec(module) is not None


def needs(name: str) -> list[str]:
    """The frameworks a path needs."""
    if name.startswith("jax"):
        return ["jax", "optax"]
    return ["torch"]


def choose_paths(requested: list[str] | None, smoke: bool, bf16: str, has_bf16_units: bool) -> tuple[list, dict]:
    """The paths to time, and {path: why not} for those left out."""
    names = list(requested or PATHS)
    unknown = [n for n in names if n not in PATHS]
    if unknown:
        raise SystemExit(f"unknown paths {unknown}; known: {list(PATHS)}")
    chosen, left = [], {}
    for name in names:
        role = PATHS[name][2]
        missing = [m for m in needs(name) if not _has(m)]
        if missing:
            left[name] = f"{', '.join(missing)} not installed"
        elif role == "bf16" and (bf16 == "never" or (bf16 == "auto" and not has_bf16_units)):
            left[name] = ("this CPU has no bfloat16 matrix units (no amx_bf16 or avx512_bf16 flag): its bfloat16 "
                          "products are emulated, so the path is no target here (--bf16 always times it)"
                          if bf16 == "auto" else "--bf16 never")
        elif smoke and requested is None and name in SMOKE_LEAVES_OUT:
            left[name] = "left out of the smoke run (its compilation dominates it)"
        else:
            chosen.append(name)
    return chosen, left


def _worker_kwargs(name: str, shapes: dict, settings: dict, tmp: str) -> dict:
    kwargs = {**PATHS[name][4], "shapes": shapes, "round_seconds": settings["round_seconds"]}
    if PATHS[name][3] == LOOP:
        kwargs["out_dir"] = tmp
    return kwargs


def _spec(w: pinned.Worker) -> dict:
    return {"name": w.name, "cores": w.cores, "threads": w.threads, "ready": w.ready}


def measure(args) -> dict:
    smoke = args.smoke
    from benchmarks import paths as bench_paths

    shapes = dict(bench_paths.SMOKE if smoke else bench_paths.FULL)
    settings = dict(SMOKE_SETTINGS if smoke else FULL_SETTINGS)
    for key in ("rounds", "warmup", "round_seconds", "product_seconds"):
        if getattr(args, key) is not None:
            settings[key] = getattr(args, key)
    machine = pinned.machine_info()
    mask = sorted(os.sched_getaffinity(0))
    core = args.core if args.core is not None else mask[0]
    if core not in mask:
        raise SystemExit(f"--core {core} is not in this process's affinity mask {mask}")
    second = next((c for c in mask if c != core), None)
    load_before, stat_start, t_start = list(os.getloadavg()), pinned.read_proc_stat(), time.perf_counter()
    chosen, left_out = choose_paths(args.paths, smoke, args.bf16, machine["bf16_units"])
    log(f"{machine['cpu']}, {machine['logical_cores']} logical cores, mask {mask}: measuring on core {core}; "
        f"paths {chosen}; load average {load_before[0]:.2f}")
    ctx = pinned.worker_context(preload=tuple(m for m in PRELOAD if _has(m.split(".")[0])))
    tmp = tempfile.mkdtemp(prefix="cvp-bench-")
    workers: dict[str, pinned.Worker] = {}
    entries: dict[str, dict] = {}
    try:
        for name in chosen:
            label, algorithm, role, factory, _ = PATHS[name]
            t0 = time.perf_counter()
            w = pinned.Worker(name, factory, _worker_kwargs(name, shapes, settings, tmp), cores=[core], ctx=ctx)
            workers[name] = w
            w.wait_ready()
            log(f"built {name}: {w.ready['info']['steps_per_round']} updates per round "
                f"({time.perf_counter() - t0:.1f} s, {w.ready['build_cpu_s']:.1f} s of CPU)")
            entries[name] = {"label": label, "algorithm": algorithm, "role": role, "factory": factory,
                             "kwargs": PATHS[name][4], "workers": [_spec(w)]}
        # the core's limit: every product the chosen paths run, in every library present
        products: dict[str, set] = {}
        for name in chosen:
            for p in workers[name].ready["info"].get("products", []):
                products.setdefault(p[0], set()).add(tuple(p[:7]))
        for dtype, libs in GEMM_LIBRARIES.items():
            if dtype not in products:
                continue
            if dtype == "bfloat16" and not (machine["bf16_units"] or args.bf16 == "always"):
                continue
            for lib in libs:
                if args.libraries is not None and lib not in args.libraries:
                    left_out[f"gemm_{lib}_{dtype}"] = "--libraries"
                    continue
                if not _has(lib):
                    left_out[f"gemm_{lib}_{dtype}"] = f"{lib} not installed"
                    continue
                name = f"gemm_{lib}_{dtype}"
                t0 = time.perf_counter()
                w = pinned.Worker(name, GEMM, {"library": lib, "dtype": dtype, "products": sorted(products[dtype]),
                                               "product_seconds": settings["product_seconds"]}, cores=[core], ctx=ctx)
                workers[name] = w
                w.wait_ready()
                log(f"built {name}: {len(products[dtype])} products ({time.perf_counter() - t0:.1f} s, "
                    f"{w.ready['build_cpu_s']:.1f} s of CPU)")
                entries[name] = {"label": f"{w.ready['info']['blas']}, {dtype}", "algorithm": None, "role": "gemm",
                                 "factory": GEMM, "kwargs": {"library": lib, "dtype": dtype}, "workers": [_spec(w)]}
        log(f"{settings['rounds']} interleaved rounds of {len(entries)} entries")
        rounds = pinned.interleaved_rounds({n: [workers[n]] for n in entries}, settings["rounds"],
                                           settings["warmup"], progress=log)
        parallel = _parallel(args, workers, shapes, settings, core, second, ctx, tmp)
    finally:
        for w in workers.values():
            w.close()
        shutil.rmtree(tmp, ignore_errors=True)          # train()'s runs (checkpoints) of the loop rows
    return {"schema": "cvp-bench/2", "created": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
            "mode": "smoke" if smoke else "full", "command": ["python", "-m", "benchmarks.bench", *sys.argv[1:]],
            "shapes": shapes, "settings": {**settings, "cpu_over_wall_limit": pinned.CPU_OVER_WALL_LIMIT,
                                            "quiet_others": pinned.QUIET_OTHERS},
            "machine": machine, "cores": {"mask": mask, "measure": core, "second": second},
            "load": {"loadavg_before": load_before, "loadavg_after": list(os.getloadavg()),
                     "whole_run_ticks": pinned.stat_delta(stat_start, pinned.read_proc_stat()),
                     "whole_run_s": time.perf_counter() - t_start, "clock_ticks_per_s": os.sysconf("SC_CLK_TCK"),
                     "coordinator_cpu_s": time.process_time()},
            "entries": entries, "left_out": left_out, "rounds": rounds, "parallel": parallel}


def _parallel(args, workers, shapes, settings, core, second, ctx, tmp) -> dict:
    """Rounds of one pinned run, two pinned runs at once on two cores and one run with two threads on
    both, per path of ``--parallel-paths``; the copies do the same updates per round as the original."""
    asked = args.parallel_paths if args.parallel_paths is not None else PARALLEL_PATHS
    names = [p for p in asked if p in workers and PATHS[p][3] == UPDATE]
    if not names:
        return {"skipped": "no parallel paths among the timed ones"}
    if second is None:
        return {"skipped": f"one core in the affinity mask ({core}): no second core to run beside it"}
    entries, groups = {}, {}
    for name in names:
        k = workers[name].ready["info"]["steps_per_round"]
        kwargs = {**_worker_kwargs(name, shapes, settings, tmp), "k": k}
        factory = PATHS[name][3]
        other = pinned.Worker(f"{name}@core{second}", factory, kwargs, cores=[second], ctx=ctx)
        both = pinned.Worker(f"{name}@2threads", factory, kwargs, cores=[core, second], threads=2, ctx=ctx)
        workers[other.name], workers[both.name] = other, both
        other.wait_ready(), both.wait_ready()
        log(f"built the parallel copies of {name}")
        groups[f"{name}:one"] = [workers[name]]
        groups[f"{name}:two_pinned"] = [workers[name], other]
        groups[f"{name}:two_threads"] = [both]
        for mode in ("one", "two_pinned", "two_threads"):
            entries[f"{name}:{mode}"] = {"path": name, "mode": mode, "workers": [_spec(w) for w in groups[f"{name}:{mode}"]]}
    log(f"{settings['rounds']} parallel rounds of {len(groups)} entries on cores {core} and {second}")
    rounds = pinned.interleaved_rounds(groups, settings["rounds"], settings["warmup"], progress=log)
    return {"cores": [core, second], "paths": names, "entries": entries, "rounds": rounds}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("reports/bench/results.json"))
    parser.add_argument("--smoke", action="store_true", help="tiny shapes, 2 short rounds: the machinery, not numbers")
    parser.add_argument("--core", type=int, help="the core every path is pinned to (default: the mask's first)")
    parser.add_argument("--rounds", type=int)
    parser.add_argument("--warmup", type=int)
    parser.add_argument("--round-seconds", type=float, help="about how long one path's round takes")
    parser.add_argument("--product-seconds", type=float, help="about how long one product's repetitions take")
    parser.add_argument("--paths", nargs="+", help=f"the paths to time (default: all of {list(PATHS)})")
    parser.add_argument("--bf16", choices=("auto", "always", "never"), default="auto",
                        help="time the bf16 paths: auto = where the CPU has bfloat16 matrix units")
    parser.add_argument("--libraries", nargs="+", choices=("torch", "numpy", "jax"),
                        help="the libraries whose matrix-product rates make the core's limit (default: all present)")
    parser.add_argument("--parallel-paths", nargs="*", help=f"default: {list(PARALLEL_PATHS)}; none: no parallel rounds")
    args = parser.parse_args(argv)
    results = measure(args)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=1) + "\n")
    log(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
