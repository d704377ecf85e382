"""Live learning curves: the records the training loop writes to ``metrics.jsonl``, also sent to
TensorBoard or Weights & Biases while the run goes (off by default).

    cvp-train cvp_sac --dataset ... --logger tensorboard     # events in <out>/tensorboard/<run name>/
    tensorboard --logdir <out>/tensorboard
    python -m impls.experiments.reproduce d4rl --logger tensorboard   # reports/d4rl/tensorboard/<run id>/
    cvp-train cvp_sac --dataset ... --logger wandb           # offline unless $WANDB_MODE says otherwise

Every numeric field of a record goes out under its ``metrics.jsonl`` key (``train/qf1_loss``,
``eval/normalized_score``, ...) at the record's ``step``; strings, lists and ``None`` stay in the
JSONL file only. The run name is the planner's run id for the D4RL runs (``--run-name`` or the run
directory's name for cvp-train). The logger never changes the training: it reads the records
after they are written, and choosing one does not change a run's fingerprint.

TensorBoard events are written with tensorboard's own event writer (``pip install tensorboard``
or the ``logging`` extra; no TensorFlow, no torch). A resumed run starts its events with a
``SessionLog.START`` just past its checkpoint's step, so TensorBoard drops the events the interrupted
process wrote past that checkpoint (those steps are trained again), as ``metrics.jsonl`` is
truncated there. Weights & Biases (``pip install wandb``): one run per training run, its id derived
from the run directory so that a resumed run continues the same W&B run; ``WANDB_MODE`` defaults
to ``offline`` (no network; ``wandb sync`` uploads later) and ``WANDB_PROJECT`` to ``cvp-suite``.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import re
import time
from dataclasses import dataclass
from pathlib import Path

KINDS = ("none", "tensorboard", "wandb")


@dataclass(frozen=True)
class LoggerSpec:
    """What to open in the training process (picklable: it travels to worker processes and Ray).
    ``logdir``: the TensorBoard root (events in ``<logdir>/<run_name>/``; default ``<run dir>/tensorboard``)
    or the W&B directory (default: the run directory); ``run_name``: default, the trainer's."""

    kind: str
    logdir: str | None = None
    run_name: str | None = None

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"unknown logger {self.kind!r}: choose from {', '.join(KINDS)}")


def scalars(rec: dict) -> dict[str, float]:
    """The numeric fields of a metrics record (booleans as 0/1), without its ``step``."""
    out = {}
    for k, v in rec.items():
        if k == "step" or isinstance(v, (str, bytes)) or v is None:
            continue
        if isinstance(v, (bool, int, float)) or (hasattr(v, "item") and getattr(v, "ndim", 1) == 0):
            out[k] = float(v)
    return out


class NullLogger:
    """No live logging (the default)."""

    def log(self, rec: dict) -> None:
        pass

    def close(self) -> None:
        pass


class TensorBoardLogger:
    """Scalars as TensorBoard events, written with tensorboard's ``EventFileWriter``."""

    def __init__(self, logdir: Path, run_name: str, start_step: int = 0):
        # here, not at the top: tensorboard is the optional `logging` extra, loaded by --logger tensorboard
        try:
            from tensorboard.compat.proto.event_pb2 import Event, SessionLog
            from tensorboard.compat.proto.summary_pb2 import Summary
            from tensorboard.summary.writer.event_file_writer import EventFileWriter
        except ImportError as err:
            raise ImportError("--logger tensorboard needs the tensorboard package: pip install tensorboard "
                              "(or pip install 'cvp-suite[logging]')") from err
        self._Event, self._Summary = Event, Summary
        self.dir = Path(logdir) / _safe(run_name)
        self.dir.mkdir(parents=True, exist_ok=True)
        self._writer = EventFileWriter(str(self.dir), flush_secs=10)
        if start_step > 0:   # resumed: TensorBoard purges the earlier process's events past the checkpoint
            self._writer.add_event(Event(wall_time=time.time(), step=int(start_step) + 1,
                                         session_log=SessionLog(status=SessionLog.START)))

    def log(self, rec: dict) -> None:
        values = [self._Summary.Value(tag=k, simple_value=v) for k, v in scalars(rec).items()]
        if values and "step" in rec:
            self._writer.add_event(self._Event(wall_time=time.time(), step=int(rec["step"]),
                                               summary=self._Summary(value=values)))
            if rec.get("kind") != "train":
                self._writer.flush()   # evaluations show at once; train records at the writer's pace

    def close(self) -> None:
        self._writer.close()


class WandbLogger:
    """One Weights & Biases run per training run (offline by default)."""

    def __init__(self, directory: Path, run_name: str, run_dir: Path, config: dict | None):
        try:
            import wandb  # here, not at the top: wandb is the optional `wandb` extra, loaded by --logger wandb
        except ImportError as err:
            raise ImportError("--logger wandb needs the wandb package: pip install wandb "
                              "(or pip install 'cvp-suite[wandb]')") from err
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        run_id = hashlib.sha256(str(Path(run_dir).resolve()).encode()).hexdigest()[:16]
        # several runs at once in one process (a seed batch): "create_new" since wandb 0.19, True before
        version = tuple(int(p) for p in re.findall(r"\d+", wandb.__version__)[:2])
        self._run = wandb.init(project=os.environ.get("WANDB_PROJECT", "cvp-suite"), name=run_name, id=run_id,
                               resume="allow", dir=str(directory), config=config or {},
                               mode=os.environ.get("WANDB_MODE", "offline"),
                               reinit="create_new" if version >= (0, 19) else True)

    def log(self, rec: dict) -> None:
        values = scalars(rec)
        if values and "step" in rec:
            self._run.log(values, step=int(rec["step"]))

    def close(self) -> None:
        self._run.finish()


def _safe(name: str) -> str:
    """A run name as one directory name."""
    return re.sub(r"[^A-Za-z0-9._=+-]+", "_", name).strip("_") or "run"


def open_logger(spec: str | LoggerSpec | None, run_dir: str | Path, run_name: str, *, config: dict | None = None,
                start_step: int = 0):
    """The live logger a training run writes its records to (``.log(rec)``, ``.close()``):
    ``spec`` None or ``"none"``: a no-op; ``"tensorboard"`` / ``"wandb"`` or a :class:`LoggerSpec`.
    Raises ImportError (saying what to pip install) when the backend is missing."""
    if spec is None or spec == "none":
        return NullLogger()
    if isinstance(spec, str):
        spec = LoggerSpec(spec)
    if spec.kind == "none":
        return NullLogger()
    name = spec.run_name or run_name
    if spec.kind == "tensorboard":
        return TensorBoardLogger(Path(spec.logdir) if spec.logdir else Path(run_dir) / "tensorboard", name, start_step)
    return WandbLogger(Path(spec.logdir) if spec.logdir else Path(run_dir), name, Path(run_dir), config)


def check_available(kind: str | None) -> None:
    """Fail early (before any data is loaded) when the chosen backend is not installed."""
    module = {"tensorboard": "tensorboard", "wandb": "wandb"}.get(kind or "none")
    if module and importlib.util.find_spec(module) is None:
        extra = "logging" if kind == "tensorboard" else "wandb"
        raise ImportError(f"--logger {kind} needs the {module} package: pip install {module} "
                          f"(or pip install 'cvp-suite[{extra}]')")
