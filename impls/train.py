"""cvp-train: train one deep offline agent on one dataset.

    cvp-train ALGORITHM --dataset ID [--data-size N] [--config YAML] [--set key=value ...] [--out DIR]
    python -m impls.train cvp_sac --dataset maze/goal_directed --set steps=20000 alpha=1e-3
    cvp-datasets hopper medium --size 5000      # then train on it by id and size:
    cvp-train cvp_sac --dataset forged/hopper-medium-v0 --data-size 5000 --set steps=500 log_every=100

Cost: a run is `steps` updates (default 1,000,000, the paper's: a day or more on one CPU core, where
CVP-SAC runs about 5-10 updates/s; --set steps=N for a short run), plus eval_episodes episodes in the
environment every eval_every updates and at the end.

ALGORITHM: cvp_sac, sac, cql, cvp_td3, td3, td3_bc, iql, bc (impls/common/deep_configs.py).
--config: a YAML file of settings (algorithm and run keys together), e.g. a task file under
impls/experiments/configs/deep/. --set overrides apply after it; an unknown key is an error that
lists the valid ones. Run keys: steps, seed, log_every, eval_every, eval_episodes,
checkpoint_every, num_threads, divergence_stop, divergence_q_factor, progress, framework.

Every setting is checked before anything is built (impls.common.deep_configs.validate: the range of
every numeric setting, e.g. finite alpha >= 0, finite mu_Q, 0 < tau <= 1, log_std_min < log_std_max,
divergence_q_factor > 0), and the dataset against its environment (dimensions, every action inside
the action space); a bad one is named in a one-line error.

Writes config.json, metrics.jsonl (the diagnostics every log_every updates and after the last one,
the evaluations), checkpoint.pt (and checkpoint.prev.pt, the one before), result.json to --out (default
runs/<algorithm>/<dataset>/seed<seed>); rerunning the same command resumes from the checkpoint, or from
the previous one, with a warning, when checkpoint.pt is damaged. The last line printed says where the
metrics are and the last evaluation's score. A dataset without an environment (an .npz file with no
env_id array) trains without evaluation, as the run says before it starts: name one with --env, or use
the dataset's id.
Exit status: 0 done, 2 bad arguments or data (or both checkpoints damaged: the message says how to
start over), 3 the run diverged (see divergence.json).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from pathlib import Path

# Sleeping OpenMP waiters: spinning ones make a run several times slower on a shared 2-core
# machine. Only effective before torch loads.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from impls.common import deep_configs as dc
from impls.common import live_log
from impls.common.checkpoints import CheckpointDamaged
from impls.common.cli_text import did_you_mean

# build_configs lives with the configs; the experiments that import it from here still find it
from impls.common.deep_configs import build_configs
from impls.common.run_files import RunDirectoryMismatch
from impls.common.training import TrainingDiverged, train
from impls.data import forge, loaders, sources
from impls.resources import resolve_config


def parse_sets(items: list[str]) -> dict:
    out = {}
    for item in items:
        if "=" not in item:
            raise ValueError(f"--set expects key=value, got {item!r}")
        key, value = item.split("=", 1)
        out[key.strip()] = value.strip()
    return out


def _algorithm(name: str) -> str:
    """argparse type of ALGORITHM: an unknown name gets the nearest one and the list."""
    if name in dc.ALGORITHMS:
        return name
    raise argparse.ArgumentTypeError(f"unknown algorithm {name!r}; the algorithms are "
                                     f"{', '.join(sorted(dc.ALGORITHMS))}.{did_you_mean(name, dc.ALGORITHMS)}")


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number of transitions, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cvp-train", description=__doc__.splitlines()[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    parser.add_argument("algorithm", type=_algorithm, choices=sorted(dc.ALGORITHMS),
                        help="the agent to train (impls/common/deep_configs.py)")
    parser.add_argument("--dataset", required=True,
                        help="dataset id or .npz path (e.g. maze/goal_directed, forged/hopper-medium-v0, "
                             "hopper-medium-v2, mujoco/hopper/medium-v0); required")
    parser.add_argument("--data-size", type=_positive_int, metavar="N",
                        help="forged datasets: the one of N transitions (made by cvp-datasets TASK KIND --size N; "
                             f"the option of cvp-tune-alpha; default: the forge's {_forge_default_size()}, D4RL's size)")
    parser.add_argument("--env", metavar="ENV_ID",
                        help="the Gymnasium environment to evaluate in, for an .npz dataset without an env_id "
                             "array (e.g. Hopper-v5, cvp/ContinuousMaze-v0) or a D4RL/Minari dataset (default: "
                             "the dataset's own; an .npz file without one is not evaluated)")
    parser.add_argument("--config", type=Path,
                        help="YAML file of settings, or a shipped one: "
                             "impls/experiments/configs/deep/cvp_sac/hopper-medium.yaml, cvp_sac/hopper-medium "
                             "(default: none, the algorithm's defaults)")
    parser.add_argument("--set", dest="sets", nargs="+", default=[], metavar="KEY=VALUE",
                        help="override settings, applied after --config (default: none; e.g. steps=500 "
                             "log_every=100 alpha=1e-3)")
    parser.add_argument("--out", type=Path,
                        help="run directory (default: runs/ALGORITHM/DATASET[_sizeN]/seedSEED)")
    parser.add_argument("--framework", choices=["torch", "jax"],
                        help="shorthand for --set framework=... (default: the run setting's, torch)")
    parser.add_argument("--logger", choices=["none", "tensorboard", "wandb"], default="none",
                        help="live learning curves (impls/common/live_log.py): the metrics.jsonl records also go to "
                             "TensorBoard (<out>/tensorboard/<run name>/) or Weights & Biases (offline by default); "
                             "default: %(default)s")
    parser.add_argument("--run-name", help="the live logger's run name (default: the --out directory's name, else "
                                           "ALGORITHM-DATASET-seedN)")
    parser.add_argument("--logdir", type=Path, help="the TensorBoard root or W&B directory (default: inside --out)")
    return parser


def _forge_default_size() -> int:
    return forge.DEFAULT_SIZE


def _load(dataset_id: str, data_size: int | None, env: str | None):
    """The dataset of ``--dataset`` / ``--data-size`` / ``--env`` (ValueError for a combination that
    does not apply; FileNotFoundError, from the loaders, saying how to get missing data)."""
    kind = sources.dataset_kind(dataset_id)
    options = {}
    if data_size is not None:
        if kind != "forged":
            raise ValueError(f"--data-size picks a forged dataset by its size (forged/TASK-KIND-v0); {dataset_id!r} "
                             "is not one: drop --data-size")
        options["size"] = data_size
    if env is not None and kind in ("d4rl", "minari"):
        options["env_id"] = env
    try:
        dataset = loaders.load_dataset(dataset_id, **options)
    except FileNotFoundError as err:
        if kind == "forged" and data_size is None and "Forged with other settings" in str(err):
            raise FileNotFoundError(f"{err}\n(cvp-train --data-size N trains on the one of N transitions)") from None
        raise
    if env is not None and kind in ("npz", "maze", "forged") and env != dataset.env_id:
        if kind != "npz" or dataset.env_id is not None:
            raise ValueError(f"--env {env}: {dataset_id} is evaluated in {dataset.env_id} (its own environment); "
                             "drop --env")
        dataset = dataclasses.replace(dataset, env_id=env)
    return dataset


def no_evaluation_reason(dataset_id: str, dataset, run_cfg) -> str | None:
    """Why a run on ``dataset`` is not evaluated, and how to make it so (None: it is evaluated, or
    ``eval_episodes=0`` asked for no evaluation)."""
    if dataset.env_id is not None or run_cfg.eval_episodes == 0:
        return None
    if str(dataset_id).endswith(".npz"):
        how = ("name it with --env ENV_ID (e.g. --env Hopper-v5 for hopper data, --env cvp/ContinuousMaze-v0 for "
               "the maze), store an env_id array in the file, or use the dataset's id instead of its file (e.g. "
               "--dataset forged/hopper-medium-v0 --data-size 5000), which carries its environment")
        return (f"this run is not evaluated: {dataset_id} names no environment (the .npz file has no env_id array), "
                f"so there is nothing to score the policy in; to evaluate it, {how}")
    return (f"this run is not evaluated: the dataset {dataset_id} names no environment, so there is nothing to "
            "score the policy in; name one with --env ENV_ID")


def final_line(algorithm: str, dataset, result, out: Path, reason: str | None, run_cfg) -> str:
    """cvp-train's last line: what trained, where the metrics are, and the last score."""
    ev = result.final.get("last_eval") or {}
    if ev:
        key = "normalized score" if "normalized_score" in ev else "return"
        value = ev.get("normalized_score", ev.get("return_mean"))
        score = f"last evaluation (step {ev.get('step', result.steps)}): {key} {value:.2f}"
    elif reason is not None:
        score = "no evaluation (no environment: see the note above)"
    elif run_cfg.eval_episodes == 0:
        score = "no evaluation (eval_episodes=0)"
    else:
        score = "no evaluation"
    if result.resumed_from >= result.steps:
        rate = "none this call: it resumed at its end"
    else:
        rate = f"{result.updates_per_s:.1f} upd/s this call"
    if result.updates_per_s_all_calls is not None and result.resumed_from > 0:
        rate += f", {result.updates_per_s_all_calls:.1f} over all {result.wall_s_all_calls:.0f} s of its training"
    return (f"cvp-train: {algorithm} on {dataset.name}: {result.steps} updates ({rate}); {score}; "
            f"metrics in {out / 'metrics.jsonl'}, results in {out}")


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)

    try:
        import yaml  # here, not at the top: pyyaml is the optional `reports` extra (a missing one is exit 2)

        live_log.check_available(args.logger)   # a missing backend fails before anything is loaded
        settings = {}
        if args.config is not None:
            args.config = resolve_config(args.config)   # a file, else the shipped config it names
            settings = yaml.safe_load(args.config.read_text()) or {}
            if not isinstance(settings, dict):
                raise ValueError(f"{args.config} must hold a mapping of settings")
            settings.pop("algorithm", None)
        sets = parse_sets(args.sets)
        if args.framework:
            sets["framework"] = args.framework
        algo_cfg, run_cfg = build_configs(args.algorithm, settings, sets)
        dataset = _load(args.dataset, args.data_size, args.env)
    except (ValueError, FileNotFoundError, ImportError) as err:
        print(f"cvp-train: error: {err}", file=sys.stderr)
        return 2

    reason = no_evaluation_reason(args.dataset, dataset, run_cfg)
    if reason is not None:
        print(f"cvp-train: note: {reason}", file=sys.stderr)
    where = args.dataset.replace("/", "_") + (f"_size{args.data_size}" if args.data_size else "")
    out = args.out or Path("runs") / args.algorithm / where / f"seed{run_cfg.seed}"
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
    print(final_line(args.algorithm, dataset, result, out, reason, run_cfg))
    return 0


if __name__ == "__main__":
    sys.exit(main())
