"""A run campaign that outlasts the machine: park the running runs' checkpoints where git tracks
them, resume from them on the next machine, and see where the campaign stands.

    python -m impls.experiments.campaign status    [--profile long]   runs done / running / parked / to do
    python -m impls.experiments.campaign park      [--profile long]   the unfinished runs' checkpoints -> tracked
    python -m impls.experiments.campaign unpark    [--profile long]   tracked checkpoints -> the runs' work dirs
    python -m impls.experiments.campaign calibrate [--profile long]   in-loop rates, pinned, 1 and 2 workers

Why: a d4rl run trains in ``<report dir>/runs/_work/<run_id>-<work_key>/`` (ignored by git), and
resumes bit-identically from the ``checkpoint.pt`` there (:mod:`impls.common.training`). A machine
that is replaced keeps only tracked files, so a run still going when work stops is *parked*: its
latest checkpoint, with the metrics and config it resumes with, is copied to

    <report dir>/checkpoints/<run_id>-<work_key>/    checkpoint.pt  metrics.jsonl  config.json  parked.json

which ``.gitignore`` lets git track; commit it. On the next machine the run's worker *unparks* it
before training (:func:`unpark_run`, called by :func:`impls.experiments.d4rl.execute_run`: the parked
checkpoint replaces a work dir that is missing or behind it), so ``nox -s reproduce -- d4rl --profile
long`` goes on where the last machine stopped, and the driver deletes the parked copy as soon as the
run's file is written (:func:`prune`), so the commit that adds a finished run file removes its
checkpoint. ``parked.json`` records the step, the checkpoint's SHA-256 (checked before it is used:
a damaged copy is refused, never trained from), the run's fingerprint and the machine.

A session's last minutes, in order (see docs/d4rl.md, "The long campaign"):

    python -m impls.experiments.campaign park --profile long       # while the runs go on, or after
    kill the reproduce driver (its workers end with it)             # they lose at most checkpoint_every
    python -m impls.experiments.campaign park --profile long       # again: the very last checkpoints
    git add reports/d4rl_long && git commit
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import sys
import time
from pathlib import Path

from impls.common.checkpoints import read_checkpoint
from impls.common.frameworks import framework as load_framework
from impls.common.provenance import machine
from impls.experiments import calibration, runs
from impls.experiments.d4rl_plan import execution_order, plan
from impls.experiments.d4rl_profiles import load_profile

#: what a parked run holds: what :func:`impls.common.training.train` resumes from
PARKED_FILES = ("checkpoint.pt", "metrics.jsonl", "config.json")
PARKED_META = "parked.json"
STORE = "checkpoints"


def report_dir(profile: str, root: Path = Path("reports")) -> Path:
    """Where ``reproduce d4rl --profile <profile>`` writes (reproduce's rule: quick and sensitivity share reports/d4rl)."""
    return Path(root) / ("d4rl" if profile in ("default", "quick", "sensitivity") else f"d4rl_{profile}")


def store_dir(out_dir: Path) -> Path:
    return Path(out_dir) / STORE


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _checkpoint_step(path: Path, framework: str) -> int | None:
    """The step of the readable, digest-checked checkpoint at ``path``; None when there is none
    (a damaged one falls back to checkpoint.prev.pt exactly as a resume would)."""
    if not path.exists() and not path.with_name("checkpoint.prev.pt").exists():
        return None
    ck = read_checkpoint(path, required=("step",), echo=lambda m: print(m, file=sys.stderr),
                         container=load_framework(framework))
    return None if ck is None else int(ck["step"])


def _copy_atomic(src: Path, dst: Path) -> None:
    tmp = dst.with_name(f".{dst.name}.tmp")
    shutil.copyfile(src, tmp)
    with open(tmp, "rb") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, dst)


def parked(out_dir: Path) -> dict[str, dict]:
    """{work dir name: parked.json} of every run parked under ``out_dir``."""
    out = {}
    store = store_dir(out_dir)
    for meta in sorted(store.glob(f"*/{PARKED_META}")) if store.is_dir() else []:
        try:
            out[meta.parent.name] = json.loads(meta.read_text())
        except (OSError, json.JSONDecodeError) as err:
            out[meta.parent.name] = {"error": f"{meta} unreadable: {err}"}
    return out


def _done(run, runs_dir: Path) -> bool:
    return runs.is_done(runs.Run(run.run_id, run.fingerprint, "", arrays=False), runs_dir)


def park_run(run, out_dir: Path) -> dict | None:
    """Copy run ``run``'s latest checkpoint (with the metrics and config it resumes with) from its work
    dir to the tracked store; the parked.json written, or None when there is nothing newer to park."""
    name = f"{run.run_id}-{run.work_key}"
    work = Path(out_dir) / "runs" / "_work" / name
    step = _checkpoint_step(work / "checkpoint.pt", run.settings.get("framework", "torch"))
    if step is None:
        return None
    dest = store_dir(out_dir) / name
    old = parked(out_dir).get(name, {})
    if old.get("step", -1) >= step:
        return None
    dest.mkdir(parents=True, exist_ok=True)
    (dest / PARKED_META).unlink(missing_ok=True)        # a half-copied store has no parked.json: never used
    ck = work / "checkpoint.pt"
    if _checkpoint_step(ck, run.settings.get("framework", "torch")) != step:  # fell back to prev: park that one
        ck = work / "checkpoint.prev.pt"
    _copy_atomic(ck, dest / "checkpoint.pt")
    for f in PARKED_FILES[1:]:
        if (work / f).exists():
            _copy_atomic(work / f, dest / f)
    _truncate_metrics(dest / "metrics.jsonl", step)
    meta = {"run_id": run.run_id, "work_key": run.work_key, "fingerprint": run.fingerprint, "step": step,
            "steps": int(run.settings["steps"]), "checkpoint_sha256": _sha256(dest / "checkpoint.pt"),
            "checkpoint_bytes": (dest / "checkpoint.pt").stat().st_size,
            "parked": time.strftime("%Y-%m-%d %H:%M:%S"), "machine": machine()}
    tmp = dest / f".{PARKED_META}.tmp"
    tmp.write_text(json.dumps(meta, indent=1) + "\n")
    os.replace(tmp, dest / PARKED_META)                 # last: its presence says the copy is whole
    return meta


def _truncate_metrics(path: Path, step: int) -> None:
    """Drop metric lines past the checkpoint's step (what a resume drops anyway): the parked files stay
    exactly what the next machine resumes with."""
    if not path.exists():
        return
    keep = [ln for ln in path.read_text().splitlines() if ln.strip() and json.loads(ln).get("step", 0) <= step]
    path.write_text("".join(ln + "\n" for ln in keep))


class ParkedCheckpointDamaged(RuntimeError):
    """A parked checkpoint does not match the digest its parked.json recorded."""


def unpark_run(run, work_root: Path, echo=print) -> int | None:
    """Worker side, before training: when a parked checkpoint of ``run`` is ahead of its work dir
    (under ``work_root``, i.e. ``<report dir>/runs/_work``), copy it in; returns the step unparked, or
    None (nothing parked, or the work dir is as far or further). A parked copy whose digest does not
    match is refused with :class:`ParkedCheckpointDamaged` (nothing is changed)."""
    name = f"{run.run_id}-{run.work_key}"
    out_dir = Path(work_root).parent.parent
    src = store_dir(out_dir) / name
    meta_path = src / PARKED_META
    if not meta_path.exists():
        return None
    meta = json.loads(meta_path.read_text())
    if meta.get("fingerprint") != run.fingerprint and meta.get("work_key") != run.work_key:
        echo(f"[campaign] {src} was parked by other settings; left alone")
        return None
    work = Path(work_root) / name
    here = _checkpoint_step(work / "checkpoint.pt", run.settings.get("framework", "torch")) if work.exists() else None
    if here is not None and here >= int(meta["step"]):
        return None
    digest = _sha256(src / "checkpoint.pt")
    if digest != meta["checkpoint_sha256"]:
        raise ParkedCheckpointDamaged(
            f"{src / 'checkpoint.pt'} has SHA-256 {digest[:12]}..., not the {meta['checkpoint_sha256'][:12]}... "
            f"parked.json recorded: the parked copy is damaged. Restore it from git (git checkout -- {src}) or "
            f"delete {src} to train {run.run_id} from {here or 0}")
    work.mkdir(parents=True, exist_ok=True)
    for f in PARKED_FILES:
        if (src / f).exists():
            _copy_atomic(src / f, work / f)
    (work / "checkpoint.prev.pt").unlink(missing_ok=True)   # an older state of this machine's: not a fallback
    (work / "result.json").unlink(missing_ok=True)
    echo(f"[campaign] {run.run_id}: resuming from the parked checkpoint at step {meta['step']:,} "
         f"(parked {meta.get('parked', '?')}; this machine's work dir was at {here if here is not None else 'nothing'})")
    return int(meta["step"])


def prune(out_dir: Path, planned: list, echo=print) -> list[str]:
    """Delete the parked copies of runs whose run file is written (done); the names deleted."""
    by_name = {f"{r.run_id}-{r.work_key}": r for r in planned}
    gone = []
    for name in parked(out_dir):
        run = by_name.get(name)
        if run is not None and _done(run, Path(out_dir) / "runs"):
            shutil.rmtree(store_dir(out_dir) / name)
            gone.append(name)
            echo(f"[campaign] {run.run_id} is done: its parked checkpoint is deleted")
    store = store_dir(out_dir)
    # an empty store goes (a clean `git status`), unless it is a link: a campaign run from a worktree
    # links it to the main checkout's, and rmdir on a link raises NotADirectoryError
    if store.is_dir() and not store.is_symlink() and not any(store.iterdir()):
        store.rmdir()
    return gone


def park(out_dir: Path, planned: list, echo=print) -> list[dict]:
    """Park every unfinished planned run that has a checkpoint (and prune the finished ones)."""
    prune(out_dir, planned, echo)
    metas = []
    runs_dir = Path(out_dir) / "runs"
    for run in planned:
        if run.blocked or _done(run, runs_dir):
            continue
        meta = park_run(run, out_dir)
        if meta:
            metas.append(meta)
            echo(f"[campaign] parked {run.run_id} at step {meta['step']:,} of {meta['steps']:,} "
                 f"({meta['checkpoint_bytes'] / 1e6:.1f} MB) -> {store_dir(out_dir) / (run.run_id + '-' + run.work_key)}")
    if not metas:
        echo("[campaign] nothing new to park")
    return metas


def unpark(out_dir: Path, planned: list, echo=print) -> list[tuple[str, int]]:
    """Unpark every planned run whose parked checkpoint is ahead of its work dir (what the workers do
    by themselves; this is for a look before starting)."""
    work_root = Path(out_dir) / "runs" / "_work"
    out = []
    for run in planned:
        if not run.blocked and not _done(run, Path(out_dir) / "runs"):
            step = unpark_run(run, work_root, echo)
            if step is not None:
                out.append((run.run_id, step))
    if not out:
        echo("[campaign] nothing to unpark")
    return out


def _metric_step(path: Path) -> int | None:
    """The last step a work dir's metrics reached (a running run is there or a bit past its checkpoint)."""
    if not path.exists():
        return None
    last = None
    for ln in path.read_text().splitlines():
        if ln.strip():
            last = json.loads(ln).get("step", last)
    return last


def status_rows(out_dir: Path, planned: list, work_dirs: bool = True) -> list[dict]:
    """One row per planned run: done (its run file), parked (step), in progress (its work dir's step), to do.
    ``work_dirs=False``: from tracked files only (run files and parked checkpoints: what a report may read,
    so that a fresh clone regenerates it byte for byte)."""
    runs_dir = Path(out_dir) / "runs"
    store = parked(out_dir)
    rows = []
    for run in planned:
        name = f"{run.run_id}-{run.work_key}"
        steps = int(run.settings["steps"])
        row = {"run_id": run.run_id, "algorithm": run.algorithm, "task": run.task, "seed": run.seed,
               "steps": steps, "state": "to do", "at": 0}
        if _done(run, runs_dir):
            rec = json.loads((runs_dir / f"{run.run_id}.json").read_text())
            row.update(state="diverged" if rec.get("diverged") else "done", at=int(rec.get("updates") or steps),
                       score=rec.get("final_score"), rate=rec.get("updates_per_s"))
        else:
            here = _metric_step(runs_dir / "_work" / name / "metrics.jsonl") if work_dirs else None
            there = store.get(name, {}).get("step")
            if there is not None and (here is None or there >= here):
                row.update(state="parked", at=int(there))
            elif here is not None:
                row.update(state="in progress", at=int(here))
        rows.append(row)
    order = {r.run_id: i for i, r in enumerate(execution_order(planned, {"seed_major": True}))}
    return sorted(rows, key=lambda r: order.get(r["run_id"], 0))


def _load(profile: str):
    prof = load_profile(profile)
    return prof, plan(prof, resolve_data=False)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m impls.experiments.campaign", description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("command", choices=("status", "park", "unpark", "calibrate"))
    parser.add_argument("--profile", default="long", help="d4rl profile (default: long)")
    parser.add_argument("--out", type=Path, default=Path("reports"), help="report root (default: reports)")
    parser.add_argument("--updates", type=int, default=None,
                        help="calibrate: timed updates per algorithm (default: the profile's calibration_updates or 600)")
    args = parser.parse_args(argv)
    try:
        prof, planned = _load(args.profile)
    except ValueError as err:
        print(f"[campaign] {err}", file=sys.stderr)
        return 2
    out_dir = report_dir(args.profile, args.out)
    if args.command == "park":
        park(out_dir, planned)
    elif args.command == "unpark":
        unpark(out_dir, planned)
    elif args.command == "status":
        rows = status_rows(out_dir, planned)
        for r in rows:
            extra = f" score {r['score']:.1f}" if r.get("score") is not None else ""
            print(f"{r['state']:>11}  {r['at']:>7,}/{r['steps']:,}  {r['run_id']}{extra}")
        left = sum(r["steps"] - r["at"] for r in rows if r["state"] not in ("done", "diverged"))
        done = sum(1 for r in rows if r["state"] in ("done", "diverged"))
        print(f"[campaign] {done}/{len(rows)} runs done; {left:,} updates left")
        print(calibration.projection_text(out_dir, prof, planned, rows))
    elif args.command == "calibrate":
        calibration.calibrate(out_dir, prof, planned, updates=args.updates)
    return 0


if __name__ == "__main__":
    sys.exit(main())
