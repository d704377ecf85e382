"""Run the paper's experiments and write their reports.

    python -m impls.experiments.reproduce [all | gp ...] [--smoke] [--profile default|full] [--out reports]

``all`` runs every experiment that exists; ``--smoke`` runs a minutes-long version of each
(few steps, few seeds) that exercises the whole pipeline, as CI does. The spec suite's
conformance report is written by ``nox -s spec`` / ``nox -s reproduce``, not here.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
from pathlib import Path

#: experiment name -> module with run(out_dir: Path, smoke: bool) -> None
EXPERIMENTS = {
    "gp": "impls.experiments.gp",
}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("what", nargs="*", default=["all"],
                        help=f"experiments to run: all, spec (handled by nox), or any of {sorted(EXPERIMENTS)}")
    parser.add_argument("--smoke", action="store_true", help="a short version of each experiment (CI)")
    parser.add_argument("--profile", choices=["default", "full"], default="default",
                        help="full: add each experiment's extended sensitivity studies (longer)")
    parser.add_argument("--out", type=Path, default=Path("reports"), help="report root (default: reports)")
    args = parser.parse_args(argv)
    names = [n for n in args.what if n != "spec"]
    if "all" in names:
        names = list(EXPERIMENTS)
    unknown = [n for n in names if n not in EXPERIMENTS]
    if unknown:
        parser.error(f"unknown experiment(s) {unknown}; choose from all, spec, {', '.join(EXPERIMENTS)}")
    for name in names:
        start = time.perf_counter()
        out_dir = args.out / (f"{name}_smoke" if args.smoke else name)
        print(f"[reproduce] {name}{' (smoke)' if args.smoke else ''} -> {out_dir}", flush=True)
        importlib.import_module(EXPERIMENTS[name]).run(out_dir, smoke=args.smoke, profile=args.profile)
        print(f"[reproduce] {name} done in {time.perf_counter() - start:.0f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
