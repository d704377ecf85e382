"""cvp-train: train one deep offline agent on one dataset.

    cvp-train ALGORITHM --dataset ID [--config YAML] [--set key=value ...] [--out DIR]
    python -m impls.train cvp_sac --dataset maze/goal_directed --set steps=20000 alpha=1e-3

ALGORITHM: cvp_sac, sac, cql, cvp_td3, td3, td3_bc, iql, bc (impls/common/deep_configs.py).
--config: a YAML file of settings (algorithm and run keys together), e.g. a task file under
impls/experiments/configs/deep/. --set overrides apply after it; an unknown key is an error that
lists the valid ones. Run keys: steps, seed, log_every, eval_every, eval_episodes,
checkpoint_every, num_threads, divergence_stop, divergence_q_factor, progress, framework.

Every setting is checked before anything is built (impls.common.deep_configs.validate: the range of
every numeric setting, e.g. finite alpha >= 0, finite mu_Q, 0 < tau <= 1, log_std_min < log_std_max,
divergence_q_factor > 0), and the dataset against its environment (dimensions, every action inside
the action space); a bad one is named in a one-line error.

Writes config.json, metrics.jsonl, checkpoint.pt (and checkpoint.prev.pt, the one before), result.json
to --out (default runs/<algorithm>/<dataset>/seed<seed>); rerunning the same command resumes from the
checkpoint, or from the previous one, with a warning, when checkpoint.pt is damaged.
Exit status: 0 done, 2 bad arguments or data (or both checkpoints damaged: the message says how to
start over), 3 the run diverged (see divergence.json).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

# Sleeping OpenMP waiters: spinning ones make a run several times slower on a shared 2-core
# machine. Only effective before torch loads.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

# build_configs lives with the configs; the experiments that import it from here still find it
from impls.common.deep_configs import build_configs


def parse_sets(items: list[str]) -> dict:
    out = {}
    for item in items:
        if "=" not in item:
            raise ValueError(f"--set expects key=value, got {item!r}")
        key, value = item.split("=", 1)
        out[key.strip()] = value.strip()
    return out


def main(argv=None) -> int:
    from impls.common import deep_configs as dc

    parser = argparse.ArgumentParser(prog="cvp-train", description=__doc__.splitlines()[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    parser.add_argument("algorithm", choices=sorted(dc.ALGORITHMS))
    parser.add_argument("--dataset", required=True, help="dataset id or .npz path (e.g. maze/goal_directed)")
    parser.add_argument("--config", type=Path, help="YAML file of settings, or a shipped one: "
                        "impls/experiments/configs/deep/cvp_sac/hopper-medium.yaml, cvp_sac/hopper-medium")
    parser.add_argument("--set", dest="sets", nargs="+", default=[], metavar="KEY=VALUE", help="override settings")
    parser.add_argument("--out", type=Path, help="run directory")
    parser.add_argument("--framework", choices=["torch", "jax"], help="shorthand for --set framework=...")
    parser.add_argument("--logger", choices=["none", "tensorboard", "wandb"], default="none",
                        help="live learning curves (impls/common/live_log.py): the metrics.jsonl records also go to "
                             "TensorBoard (<out>/tensorboard/<run name>/) or Weights & Biases (offline by default)")
    parser.add_argument("--run-name", help="the live logger's run name (default: the --out directory's name, else "
                                           "ALGORITHM-DATASET-seedN)")
    parser.add_argument("--logdir", type=Path, help="the TensorBoard root or W&B directory (default: inside --out)")
    args = parser.parse_args(argv)

    try:
        import yaml

        from impls.common import live_log

        live_log.check_available(args.logger)   # a missing backend fails before anything is loaded
        settings = {}
        if args.config is not None:
            from impls.resources import resolve_config

            args.config = resolve_config(args.config)   # a file, else the shipped config it names
            settings = yaml.safe_load(args.config.read_text()) or {}
            if not isinstance(settings, dict):
                raise ValueError(f"{args.config} must hold a mapping of settings")
            settings.pop("algorithm", None)
        sets = parse_sets(args.sets)
        if args.framework:
            sets["framework"] = args.framework
        algo_cfg, run_cfg = build_configs(args.algorithm, settings, sets)
        from impls.data.loaders import load_dataset

        dataset = load_dataset(args.dataset)
    except (ValueError, FileNotFoundError, ImportError) as err:
        print(f"cvp-train: error: {err}", file=sys.stderr)
        return 2

    from impls.common.training import CheckpointDamaged, RunDirectoryMismatch, TrainingDiverged, train

    out = args.out or Path("runs") / args.algorithm / args.dataset.replace("/", "_") / f"seed{run_cfg.seed}"
    try:
        run_name = args.run_name or (out.name if args.out else out.relative_to("runs").as_posix().replace("/", "-"))
        result = train(args.algorithm, algo_cfg, run_cfg, dataset, out,
                       echo=lambda m: print(m, file=sys.stderr),
                       logger=live_log.LoggerSpec(args.logger, str(args.logdir) if args.logdir else None, run_name))
    except TrainingDiverged as err:
        print(f"cvp-train: {err}", file=sys.stderr)
        return 3
    except (CheckpointDamaged, RunDirectoryMismatch, ValueError) as err:
        print(f"cvp-train: error: {err}", file=sys.stderr)
        return 2
    ev = result.final.get("last_eval") or {}
    score = ev.get("normalized_score", ev.get("return_mean"))
    print(f"cvp-train: {args.algorithm} on {dataset.name}: {result.steps} updates "
          f"({result.updates_per_s:.1f} upd/s this call)"
          + (f", final evaluation {score:.2f}" if score is not None else "") + f"; results in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
