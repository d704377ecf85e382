"""``cvp-datasets``: forge D4RL-style datasets (``nox -s datasets -- TASK KIND ...``) or describe them.

    cvp-datasets hopper random                     1M transitions, seed 0 (D4RL's size)
    cvp-datasets hopper random medium --size 100000
    cvp-datasets all random                        every task
    cvp-datasets --info forged/hopper-random-v0 --size 100000
    cvp-datasets --report                          reports/data/README.md from the forge's metadata
"""

from __future__ import annotations

import argparse
import json
import sys

from impls.common.cli_text import plain
from impls.data import forge, loaders
from impls.data.report import write_report
from impls.data.tasks import D4RL_KINDS, TASK_ENVS


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="cvp-datasets", description=plain(__doc__),
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("task", nargs="?", choices=[*TASK_ENVS, "all"],
                   help="locomotion task, or all (every task); default: none (with --info or --report)")
    p.add_argument("kinds", nargs="*", metavar="KIND", help=f"dataset kinds: {', '.join(D4RL_KINDS)}; default: none")
    p.add_argument("--size", type=int, default=None,
                   help=f"transitions per dataset (default {forge.DEFAULT_SIZE}, D4RL's); each is one environment step "
                        "and one policy evaluation, so the time grows with it (medium-replay: the whole replay "
                        "buffer, no size)")
    p.add_argument("--seed", type=int, default=0, help="seed of the episodes (and of the random policy); "
                                                       "default: %(default)s")
    p.add_argument("--policy", default=None, help="behaviour policy .npz (medium/expert; default: the shipped one)")
    p.add_argument("--ref-episodes", type=int, default=None,
                   help=f"episodes of uniformly random actions for the random reference return (default "
                        f"{forge.DEFAULT_REF_EPISODES}, D4RL's)")
    p.add_argument("--no-minari", action="store_true",
                   help="write only the flat cache, not the Minari copy (default: both)")
    p.add_argument("--quiet", action="store_true", help="no progress output (default: a progress line)")
    p.add_argument("--info", metavar="DATASET_ID",
                   help="load a dataset and print its summary as JSON (forged ids: with --size, --seed, --policy, "
                        "--ref-episodes); default: none")
    p.add_argument("--report", nargs="?", const="reports/data/README.md", metavar="PATH",
                   help="write the report of every forged dataset and shipped policy (PATH default "
                        "reports/data/README.md)")
    return p


def main(argv: list[str] | None = None) -> int:
    p = build_parser()
    args = p.parse_args(argv)
    size = args.size or forge.DEFAULT_SIZE
    ref_episodes = args.ref_episodes or forge.DEFAULT_REF_EPISODES
    try:
        if args.report:
            print(f"wrote {write_report(args.report)}")
            return 0
        if args.info:
            opts = {}
            if args.info.startswith("forged/"):
                opts = dict(size=size, seed=args.seed, policy_path=args.policy, ref_episodes=ref_episodes)
            ds = loaders.load_dataset(args.info, **opts)
            print(json.dumps({"name": ds.name, "transitions": len(ds), "env_id": ds.env_id,
                              "ref_min_score": ds.ref_min_score, "ref_max_score": ds.ref_max_score,
                              "ref_source": ds.ref_source,
                              "statistics": ds.provenance.get("statistics")}, indent=1))
            return 0
        if args.task is None or not args.kinds:
            p.error("give a TASK and at least one KIND (or --info DATASET_ID)")
        bad = [k for k in args.kinds if k not in D4RL_KINDS]
        if bad:
            p.error(f"unknown kind(s) {bad}; expected {list(D4RL_KINDS)}")
        tasks = list(TASK_ENVS) if args.task == "all" else [args.task]
        for task in tasks:
            for kind in args.kinds:
                forge.forge(task, kind, size=size, seed=args.seed, policy_path=args.policy,
                            ref_episodes=ref_episodes, progress=not args.quiet,
                            write_minari_copy=not args.no_minari,
                            command=forge.forge_command(task, kind, size, args.seed, args.policy))
    except (FileNotFoundError, ValueError) as exc:
        print(f"cvp-datasets: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
