"""The original D4RL v2 locomotion hdf5 files, read with h5py into an :class:`OfflineDataset`.

Where the files live: ``$D4RL_DATASET_DIR`` if set, else ``~/.d4rl/datasets`` (D4RL's own
default), under D4RL's download names: dataset id ``hopper-medium-replay-v2`` is the file
``hopper_medium_replay-v2.hdf5`` (the task, an underscore, the kind with ``_`` for ``-``).

The flat transitions follow D4RL's ``qlearning_dataset`` (d4rl/__init__.py) exactly:

* transition i of the file is (observations[i], actions[i], rewards[i], observations[i+1],
  terminals[i]) for i = 0 … N-2 (the file's last row has no next observation and is dropped);
* a row with ``timeouts[i] = 1`` is dropped: the episode was cut by the time limit there and
  observations[i+1] starts the next episode, so it is not a transition;
* timeouts are not terminals: ``terminals`` is copied as is.

D4RL's ``qlearning_dataset`` returns no timeouts. Ours keep the episode boundaries that the
dropping leaves behind: ``timeouts[j] = 1`` on a kept, non-terminal transition j whose
successor row was dropped (or that is the last kept row), i.e. the flat data's episode ends
after j without a terminal state. Trainers bootstrap through it as through any non-terminal
transition; only episode-wise statistics (returns, reward normalisation) read it.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from impls.data.offline import D4RL_REF_RETURNS, OfflineDataset, validate_arrays
from impls.data.tasks import D4RL_KINDS, TASK_ENVS, env_spaces

D4RL_ID_RE = re.compile(r"^(?P<task>halfcheetah|hopper|walker2d)-(?P<kind>" + "|".join(D4RL_KINDS)
                        + r"|full-replay)-v2$")
D4RL_URL = "http://rail.eecs.berkeley.edu/datasets/offline_rl/gym_mujoco_v2/"
#: the keys every D4RL v2 locomotion file has and that qlearning_dataset reads
D4RL_KEYS = ("observations", "actions", "rewards", "terminals", "timeouts")


def d4rl_dataset_dir() -> Path:
    """``$D4RL_DATASET_DIR``, else ``~/.d4rl/datasets``."""
    return Path(os.environ.get("D4RL_DATASET_DIR") or Path.home() / ".d4rl" / "datasets")


def is_d4rl_id(dataset_id: str) -> bool:
    return D4RL_ID_RE.fullmatch(dataset_id) is not None


def d4rl_file_name(dataset_id: str) -> str:
    """``"hopper-medium-replay-v2"`` -> ``"hopper_medium_replay-v2.hdf5"`` (D4RL's download name)."""
    m = D4RL_ID_RE.fullmatch(dataset_id)
    if m is None:
        raise ValueError(f"{dataset_id!r} is not a D4RL v2 locomotion id; expected TASK-KIND-v2 with TASK in "
                         f"{sorted(TASK_ENVS)} and KIND in {list(D4RL_KINDS) + ['full-replay']}")
    return f"{m['task']}_{m['kind'].replace('-', '_')}-v2.hdf5"


def _task_from_file_name(path: Path) -> str | None:
    m = re.fullmatch(r"(halfcheetah|hopper|walker2d)_[a-z_]+-v2\.hdf5", path.name)
    return m.group(1) if m else None


def missing_file_message(dataset_id: str, path: Path) -> str:
    m = D4RL_ID_RE.fullmatch(dataset_id)
    task, kind = m["task"], m["kind"]
    lines = [f"D4RL dataset {dataset_id!r} not found: no file {path}.",
             f"Download it into {path.parent} (set $D4RL_DATASET_DIR to use another directory):",
             f"    wget -P {path.parent} {D4RL_URL}{path.name}"]
    if kind != "full-replay":
        lines += ["or use Minari's copy of it:",
                  f"    minari download mujoco/{task}/{kind}-v0      then load 'mujoco/{task}/{kind}-v0'",
                  "or forge a local D4RL-style dataset (no internet needed):",
                  f"    cvp-datasets {task} {kind}      then load 'forged/{task}-{kind}-v0'"]
    return "\n".join(lines)


def resolve_d4rl_path(dataset_id_or_path: str | os.PathLike) -> tuple[Path, str | None]:
    """(file path, task or None) for a D4RL id or an hdf5 path; FileNotFoundError says how to get it."""
    s = str(dataset_id_or_path)
    if is_d4rl_id(s):
        path = d4rl_dataset_dir() / d4rl_file_name(s)
        if not path.is_file():
            raise FileNotFoundError(missing_file_message(s, path))
        return path, D4RL_ID_RE.fullmatch(s)["task"]
    path = Path(s).expanduser()
    if not path.is_file():
        raise FileNotFoundError(f"D4RL hdf5 file {path} does not exist")
    return path, _task_from_file_name(path)


def read_d4rl_file(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """The raw arrays of D4RL_KEYS from a D4RL hdf5 file (nothing else is read)."""
    import h5py  # here, not at the top: h5py is the optional `mujoco` extra, needed for D4RL files only

    path = Path(path)
    try:
        fh = h5py.File(path, "r")
    except OSError as exc:
        raise ValueError(f"{path} is not a readable HDF5 file ({exc})") from None
    with fh:
        missing = [k for k in D4RL_KEYS if k not in fh]
        if missing:
            raise ValueError(f"{path} is missing key(s) {missing}; a D4RL v2 file has {list(D4RL_KEYS)} "
                             f"(it has {sorted(fh.keys())})")
        out = {}
        for k in D4RL_KEYS:
            if not isinstance(fh[k], h5py.Dataset):
                raise ValueError(f"{path}: key {k!r} is a group, expected an array")
            out[k] = fh[k][()]
    return out


def validate_d4rl_rows(raw: dict, *, obs_dim: int | None = None, action_dim: int | None = None,
                       action_low=None, action_high=None, where: str = "file") -> dict[str, np.ndarray]:
    """Check the raw per-row arrays of a D4RL file (``offline.validate_arrays`` on D4RL's keys);
    errors name the field and the file's row index. One transition needs two rows."""
    out = validate_arrays(raw, obs_dim=obs_dim, action_dim=action_dim, action_low=action_low,
                          action_high=action_high, fields=D4RL_KEYS, where=where, unit="row")
    if len(out["rewards"]) < 2:
        raise ValueError(f"{where}: needs at least 2 rows to make one transition, has {len(out['rewards'])}")
    return out


def qlearning_transitions(rows: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """D4RL's ``qlearning_dataset`` on validated rows (see the module docstring), vectorised."""
    n = len(rows["rewards"])
    i = np.arange(n - 1)
    keep = rows["timeouts"][:-1] == 0.0                   # a timeout row is not a transition
    kept = i[keep]
    terminals = rows["terminals"][kept]
    # the flat data's episode ends after a kept row whose successor was dropped (or is the file's end)
    successor_dropped = np.append(~keep[1:], True)[keep]
    boundary = successor_dropped & (terminals == 0.0)
    return {
        "observations": rows["observations"][kept],
        "actions": rows["actions"][kept],
        "rewards": rows["rewards"][kept],
        "next_observations": rows["observations"][kept + 1],
        "terminals": terminals,
        "timeouts": boundary.astype(np.float32),
    }


def load_d4rl(dataset_id_or_path: str | os.PathLike, *, env_id: str | None = None) -> OfflineDataset:
    """A D4RL v2 file by id (``"hopper-medium-v2"``, looked up in :func:`d4rl_dataset_dir`) or path.

    ``env_id`` (default: the task's Gymnasium v5 environment, from the id or file name) is the
    evaluation environment whose spaces the data is checked against.
    """
    path, task = resolve_d4rl_path(dataset_id_or_path)
    if env_id is None and task is not None:
        env_id = TASK_ENVS[task]
    spaces = env_spaces(env_id) if env_id is not None else None
    raw = read_d4rl_file(path)
    rows = validate_d4rl_rows(raw, where=str(path), **({} if spaces is None else dict(
        obs_dim=spaces.obs_dim, action_dim=spaces.action_dim, action_low=spaces.action_low,
        action_high=spaces.action_high)))
    arrays = qlearning_transitions(rows)
    ref = D4RL_REF_RETURNS.get(task) if task is not None else None
    return OfflineDataset(
        **arrays, env_id=env_id,
        ref_min_score=None if ref is None else ref[0], ref_max_score=None if ref is None else ref[1],
        ref_source="d4rl" if ref is not None else "none",
        provenance={"source": "d4rl", "path": str(path), "rows_in_file": len(rows["rewards"]),
                    "timeout_rows_dropped": int(rows["timeouts"][:-1].sum()),
                    "semantics": "d4rl.qlearning_dataset (timeout rows and the last row dropped)"},
        name=str(dataset_id_or_path) if is_d4rl_id(str(dataset_id_or_path)) else path.stem)
