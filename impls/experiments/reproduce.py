"""Run the paper's experiments and write their reports.

    python -m impls.experiments.reproduce [all | gp | d4rl ...] [--smoke] [--profile NAME]
                                          [--executor local|ray] [--address ADDR] [--workers N]
                                          [--max-runs N] [--plan-only] [--report-only] [--framework torch|jax]
                                          [--vmap-seeds] [--only PATTERN ...]
                                          [--out reports]

``all`` runs every experiment that exists; ``--smoke`` runs a minutes-long version of each
(few steps, few seeds) that exercises the whole pipeline, as CI does. ``--profile`` picks an
experiment's profile: gp ``default`` (<= 15 min here) or ``full`` (adds the sensitivity
studies); d4rl ``quick`` (the default, <= 90 min here), ``sensitivity`` (quick plus the seeded
sensitivity study of the claims quick does not reproduce, same directory), ``long`` (Table 1's
hopper-medium row at 100k updates and Fig. 10 at 50k, in reports/d4rl_long), ``full`` (the paper's
protocol: a GPU or a cluster) or ``smoke``. Runs are planned and executed by :mod:`impls.experiments.runs`
(local worker processes, or Ray with ``--executor ray``) and resume where they stopped.
The spec suite's conformance report is written by ``nox -s spec`` / ``nox -s reproduce``.
``--plan-only`` prints the plan (gp: each run done, stale or missing, and the estimated cost of
the rest; d4rl: its groups and status, also written to plan_<profile>.json) and trains nothing.
After each experiment every file it wrote in its report directory is listed, marked changed or
unchanged (byte for byte), with a one-line count.
"""

from __future__ import annotations

import argparse
import hashlib
import importlib
import sys
import time
from pathlib import Path

from impls.common.cli_text import plain
from impls.experiments.runs import NothingSelected

#: experiment name -> (module with run(out_dir, smoke, profile, executor, workers, address, ...), its profiles)
EXPERIMENTS = {
    "gp": ("impls.experiments.gp", ("default", "full")),
    "d4rl": ("impls.experiments.d4rl", ("default", "smoke", "quick", "sensitivity", "long", "full")),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m impls.experiments.reproduce",
                                     description=plain(__doc__.splitlines()[0]))
    parser.add_argument("what", nargs="*", default=["all"],
                        help=f"experiments to run: all, spec (handled by nox), or any of {sorted(EXPERIMENTS)} "
                             "(default: all)")
    parser.add_argument("--smoke", action="store_true", help="a short version of each experiment (CI; default: off)")
    d4rl_profiles = [p for p in EXPERIMENTS["d4rl"][1] if p != "default"]
    parser.add_argument("--profile", default="default",
                        help=f"gp: {' | '.join(EXPERIMENTS['gp'][1])}; d4rl: quick (default) | "
                             f"{' | '.join(p for p in d4rl_profiles if p != 'quick')} (smoke: minutes, CI's; quick: "
                             "<= 90 min here; sensitivity: quick plus its seeded sensitivity study; long: 100k-update "
                             "runs in reports/d4rl_long; full: the paper's protocol; see the profiles in "
                             "impls/experiments/configs/d4rl/)")
    parser.add_argument("--executor", choices=["local", "ray", "inline"], default="local",
                        help="local worker processes (default), a Ray instance/cluster, or this process")
    parser.add_argument("--address", help="Ray cluster address (with --executor ray; default: start a local Ray)")
    parser.add_argument("--workers", type=int, default=2, help="local worker processes (default 2: this machine's cores)")
    parser.add_argument("--pin-cores", action="store_true",
                        help="d4rl, local executor: worker k runs on core k alone (taskset-like; Linux), so that "
                             "the workers' rates are one core's each and compare (default: off)")
    parser.add_argument("--max-runs", type=int, help="d4rl: stop after this many new runs (the rest stay to do; default: no limit)")
    parser.add_argument("--plan-only", action="store_true",
                        help="print the plan and train nothing: gp lists each planned run (done, stale or missing) "
                             "and the estimated cost of the rest from the wall times of similar committed runs; "
                             "d4rl prints its groups and status and writes plan_<profile>.json (default: off)")
    parser.add_argument("--report-only", action="store_true",
                        help="write the reports from the run files present, train nothing (a run still to do "
                             "shows as not run; default: off)")
    parser.add_argument("--only", action="append", metavar="PATTERN",
                        help="gp, d4rl: run only the planned runs whose id matches this shell pattern (repeatable; "
                             "e.g. 'maze_deep_*ent_fixed_0.03*', '*reward_normalization=none*'); the others stay to "
                             "do, and the report is still written from every run file (default: every planned run)")
    parser.add_argument("--framework", choices=("torch", "jax"),
                        help="d4rl: train CVP-SAC and naive SAC with this framework (jax: the algorithms it "
                             "implements; the rest stay torch; reports go to <dir>_jax; default: torch)")
    parser.add_argument("--vmap-seeds", action="store_true",
                        help="d4rl, with --framework jax: train each run's seeds together in one process (vmap; "
                             "pays off on a GPU; default: off)")
    parser.add_argument("--logger", choices=("none", "tensorboard", "wandb"), default="none",
                        help="d4rl: live learning curves of every run, named by run id (impls/common/live_log.py): "
                             "<out dir>/tensorboard/ (tensorboard --logdir it) or <out dir>/wandb/ (offline); default: none")
    parser.add_argument("--out", type=Path, default=Path("reports"), help="report root (default: reports)")
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    names = [n for n in args.what if n != "spec"]
    if "all" in names:
        names = list(EXPERIMENTS)
    unknown = [n for n in names if n not in EXPERIMENTS]
    if unknown:
        parser.error(f"unknown experiment(s) {unknown}; choose from all, spec, {', '.join(EXPERIMENTS)}")
    for name in names:
        if args.profile not in EXPERIMENTS[name][1]:
            parser.error(f"experiment {name!r} has no profile {args.profile!r}; choose from "
                         f"{', '.join(EXPERIMENTS[name][1])}")
    if args.only and len(names) != 1:
        parser.error(f"--only selects run ids of one experiment; name one of {', '.join(EXPERIMENTS)} "
                     f"(got {names or 'none'})")
    if args.address and args.executor != "ray":
        parser.error("--address needs --executor ray")
    if args.pin_cores and (args.executor != "local" or names != ["d4rl"]):
        parser.error("--pin-cores pins the local executor's d4rl workers: use it with d4rl and --executor local")
    if args.vmap_seeds and args.framework != "jax":
        parser.error("--vmap-seeds needs --framework jax (vmap over seeds is the jax trainer's)")
    for name in names:
        start = time.perf_counter()
        # one directory per profile, so that profiles never mix run files or overwrite each
        # other's report: reports/gp, reports/d4rl (quick), reports/d4rl_full, reports/*_smoke; a
        # profile that extends another (gp full, d4rl sensitivity) shares its directory and run files
        profile = "smoke" if args.smoke else args.profile
        shared = ("default", "quick") + (("full",) if name == "gp" else ("sensitivity",))
        out_dir = args.out / (name if profile in shared else f"{name}_{profile}")
        if name == "d4rl" and args.framework == "jax":    # other runs (other fingerprints): their own files
            out_dir = out_dir.with_name(out_dir.name + "_jax")
        print(f"[reproduce] {name}{' (smoke)' if args.smoke else ''} -> {out_dir}", flush=True)
        extra = ({"max_runs": args.max_runs, "framework": args.framework,
                  "vmap_seeds": args.vmap_seeds, "logger": args.logger, "pin_cores": args.pin_cores}
                 if name == "d4rl" else {})
        extra.update(only=args.only, report_only=args.report_only, plan_only=args.plan_only)
        before = snapshot(out_dir)
        try:
            module = "impls.experiments.gp_plan" if name == "gp" and args.plan_only else EXPERIMENTS[name][0]
            importlib.import_module(module).run(out_dir, smoke=args.smoke, profile=args.profile,
                                                executor=args.executor, workers=args.workers,
                                                address=args.address, **extra)
        except KeyboardInterrupt:
            print(f"[reproduce] {name} interrupted after {time.perf_counter() - start:.0f} s: finished runs are in "
                  f"{out_dir / 'runs'}, interrupted ones keep their last checkpoint; rerun the same command to "
                  "resume", file=sys.stderr, flush=True)
            return 130
        except NothingSelected as err:              # a usage error: say it, no traceback, nothing was run
            print(f"[reproduce] {name}: {err}", file=sys.stderr, flush=True)
            return 2
        print_written(name, out_dir, written_files(before, snapshot(out_dir)))
        print(f"[reproduce] {name} done in {time.perf_counter() - start:.0f} s", flush=True)
    return 0


def snapshot(directory: Path) -> dict[str, tuple[int, str]]:
    """The files directly in ``directory`` (a report directory: its reports, figures and plans; not the
    run files under ``runs/``): name -> (modification time in ns, sha256 of the bytes)."""
    out = {}
    if Path(directory).is_dir():
        for path in sorted(Path(directory).iterdir()):
            if path.is_file() and not path.name.startswith("."):
                out[path.name] = (path.stat().st_mtime_ns, hashlib.sha256(path.read_bytes()).hexdigest())
    return out


def written_files(before: dict, after: dict) -> list[tuple[str, str]]:
    """(name, "changed" | "unchanged" | "new") of each file written between two :func:`snapshot` s: a
    file is written when it is new or its modification time moved; it changed when its bytes differ (a
    figure re-rendered byte-identical is unchanged). A file rewritten within the file system's
    timestamp granularity of its previous write, with the same bytes, cannot be told from one left
    alone: it is not listed."""
    out = []
    for name, (mtime, digest) in after.items():
        old = before.get(name)
        if old is None:
            out.append((name, "new"))
        elif old[0] != mtime or old[1] != digest:
            out.append((name, "changed" if old[1] != digest else "unchanged"))
    return out


def print_written(label: str, out_dir: Path, written: list[tuple[str, str]]) -> None:
    """Each file an experiment wrote in ``out_dir``, marked, and a one-line summary."""
    for name, state in written:
        print(f"[reproduce] {label} wrote {Path(out_dir) / name} ({state})", flush=True)
    changed = sum(state != "unchanged" for _, state in written)
    print(f"[reproduce] {label}: {len(written)} file{'s' if len(written) != 1 else ''} written in {out_dir}, "
          f"{changed} changed" + (f" ({sum(state == 'new' for _, state in written)} new)"
                                  if any(state == "new" for _, state in written) else ""), flush=True)


if __name__ == "__main__":
    sys.exit(main())
