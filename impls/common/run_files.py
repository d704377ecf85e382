"""The files of a run directory (what :mod:`impls.common.training` writes and resumes from):

    config.json      the run's settings, dataset and fingerprint (:func:`write_config`)
    metrics.jsonl    one JSON object per line; lines past a checkpoint dropped on resume (:func:`truncate_metrics`)
    checkpoint.pt    the training state at a step (:func:`save_run_checkpoint`, :func:`read_run_checkpoint`;
                     crash-safe files: :mod:`impls.common.checkpoints`), with checkpoint.prev.pt before it
    result.json      final scores, rates and seconds per phase (:func:`write_result`)
    divergence.json  the last diagnostics, when the divergence stop fired (written by the loop)

and :func:`run_fingerprint`, what a run's results depend on: a directory holding a run of another
fingerprint is refused (:class:`RunDirectoryMismatch`), never silently reused.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from impls.common import deep_configs
from impls.common.checkpoints import read_checkpoint, write_checkpoint

#: the version of the loop's checkpoint record (a checkpoint of another format is refused)
CHECKPOINT_FORMAT = 1
CHECKPOINT = "checkpoint.pt"
_CHECKPOINT_KEYS = ("format", "fingerprint", "step", "agent", "evals")


class RunDirectoryMismatch(ValueError):
    """The run directory holds a run with other settings."""


def run_fingerprint(algorithm: str, algo_cfg, run_cfg, dataset) -> str:
    """What a run's results depend on (not how often it logs, prints or checkpoints)."""
    # The step count does not change what happens up to any step (except for IQL, whose cosine actor
    # schedule spans the whole run), so a finished run can be extended by rerunning it with more steps.
    ignored = ("progress", "checkpoint_every", "log_every") + (("steps",) if deep_configs.family_of(algorithm) != "iql"
                                                              else ())
    run = {k: v for k, v in deep_configs.to_dict(run_cfg).items() if k not in ignored}
    blob = json.dumps({"algorithm": algorithm, "cfg": deep_configs.fingerprint_dict(deep_configs.to_dict(algo_cfg)),
                       "run": run,
                       "data": dataset.fingerprint()}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file renamed over it (never half a file)."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def write_config(out: Path, record: dict) -> None:
    """config.json of the run ``record["fingerprint"]``; RunDirectoryMismatch when ``out`` holds another."""
    config_path = out / "config.json"
    fingerprint = record["fingerprint"]
    if config_path.exists():
        old = json.loads(config_path.read_text())
        if old.get("fingerprint") != fingerprint:
            raise RunDirectoryMismatch(
                f"{out} holds a run with other settings (fingerprint {old.get('fingerprint')} vs {fingerprint}: "
                "a different algorithm, config, seed, step count or dataset); use another --out or delete it")
    atomic_write_text(config_path, json.dumps(record, indent=1, default=str))


def truncate_metrics(path: Path, step: int) -> None:
    """Keep only metric lines with step <= ``step`` (a crash may have left later ones)."""
    if not path.exists():
        return
    keep = []
    for line in path.read_text().splitlines():
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            break                                   # a torn last line: drop it and what follows
        if rec.get("step", 0) <= step:
            keep.append(line)
    atomic_write_text(path, "".join(f"{line}\n" for line in keep))


def read_run_checkpoint(out: Path, fingerprint: str, steps: int, echo=print, container=None) -> dict | None:
    """The run's checkpoint (None: none, and stale metrics are removed), checked against the run;
    a damaged checkpoint.pt falls back to checkpoint.prev.pt (:func:`~impls.common.checkpoints.read_checkpoint`)."""
    metrics_path = out / "metrics.jsonl"

    def accept(ck: dict, used: Path) -> None:
        if ck.get("format") != CHECKPOINT_FORMAT or ck.get("fingerprint") != fingerprint:
            raise RunDirectoryMismatch(f"{used} was written by another run or format; delete it")
        if int(ck["step"]) > steps:
            raise RunDirectoryMismatch(f"{used} is at step {ck['step']}, beyond steps={steps}; "
                                       "use another --out or more steps")

    ck = read_checkpoint(out / CHECKPOINT, required=_CHECKPOINT_KEYS, accept=accept, echo=echo, container=container)
    if ck is None:
        if metrics_path.exists():
            metrics_path.unlink()                    # no checkpoint: start over
        return None
    truncate_metrics(metrics_path, int(ck["step"]))
    return ck


def save_run_checkpoint(out: Path, fingerprint: str, step: int, agent_state: dict, evals: list,
                        container=None, train_wall_s: float | None = None) -> None:
    """checkpoint.pt of the run at ``step``: the agent's state, the evaluations so far and
    ``train_wall_s``, the wall time that training calls spent reaching ``step``, summed over every
    call that resumed it (None: unknown, an earlier call's checkpoint did not record it)."""
    write_checkpoint(out / CHECKPOINT, {"format": CHECKPOINT_FORMAT, "fingerprint": fingerprint, "step": step,
                                        "agent": agent_state, "evals": evals, "train_wall_s": train_wall_s},
                     container)


def checkpoint_train_wall_s(ck: dict | None) -> float | None:
    """The training wall time a checkpoint says was spent before it (0 for no checkpoint; None where
    it was written before checkpoints recorded it)."""
    if ck is None:
        return 0.0
    wall = ck.get("train_wall_s")
    return None if wall is None else float(wall)


def write_result(out: Path, algorithm: str, fingerprint: str, run_cfg, start: int, end: int, wall: float,
                 last_diag: dict, evals: list, diverged: str | None = None,
                 time_s: dict | None = None,
                 wall_all_calls: float | None = None) -> tuple[float, float, dict, float | None]:
    """result.json of a run that trained from step ``start`` to ``end`` in ``wall`` seconds
    (``time_s``: :meth:`~impls.common.progress.PhaseClock.summary`); ``wall_all_calls``: the wall time
    of every call that trained it, this one included (earlier ones from :func:`checkpoint_train_wall_s`;
    None: unknown). Returns this call's updates/s and updates/s without the evaluation (NaN when this
    call made no update: a run resumed at its end), the final diagnostics and evaluation, and the
    updates/s over every call (None where unknown)."""
    done = end - start
    rate = done / wall if wall > 0 and done > 0 else float("nan")
    no_eval = wall - (time_s or {}).get("eval", 0.0)
    rate_no_eval = done / no_eval if no_eval > 0 and done > 0 else float("nan")
    final = {"last_diagnostics": last_diag, "last_eval": evals[-1] if evals else None}
    rate_all = end / wall_all_calls if wall_all_calls and end > 0 else None
    result = {"algorithm": algorithm, "fingerprint": fingerprint, "steps": run_cfg.steps,
              "resumed_from": start, "wall_s_this_call": wall, "updates_per_s": rate,
              "updates_per_s_excluding_eval": rate_no_eval,
              # over every call that trained this run (resumed runs: every segment), None if one is unknown
              "wall_s_all_calls": wall_all_calls, "updates_per_s_all_calls": rate_all,
              **({"time_s": time_s} if time_s else {}), **final,
              "evals": evals, **({"diverged": diverged} if diverged else {})}
    atomic_write_text(out / "result.json", json.dumps(result, indent=1, default=float))
    return rate, rate_no_eval, final, rate_all
