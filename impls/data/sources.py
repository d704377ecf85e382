"""Where a dataset comes from: the one dispatch on dataset ids, and source resolution.

* :func:`dataset_kind` names the kind of a dataset id (``"maze"``, ``"npz"``, ``"forged"``,
  ``"d4rl"``, ``"minari"``); :func:`impls.data.loaders.load_dataset` and everything below
  dispatch on it, so an id means the same thing everywhere.
* A task's ``datasets`` entry (a D4RL profile's YAML) lists candidate sources in order of
  preference: ids, or ``{id: ..., <load options>}``. :func:`resolve` picks the first that is on
  this machine, else the first that the forge can make, else says why the task is blocked and
  how to get its data. It never downloads and never reads the data itself (a file's path or a
  Minari dataset's metadata is enough).

:func:`impls.data.loaders.load_or_forge` loads the chosen candidate (forging it on first use).
"""

from __future__ import annotations

import os

from impls.common.cli_text import did_you_mean
from impls.data import d4rl, forge, minari_io
from impls.data.tasks import D4RL_KINDS, TASK_ENVS

#: the dataset kinds :func:`dataset_kind` returns, and what each is
KINDS = {
    "maze": "an App. F maze dataset (maze/<name>, impls.data.gp_datasets.MAZE_DATASETS)",
    "npz": "an .npz file of OfflineDataset's fields",
    "forged": "a dataset made by this project's forge (forged/<task>-<kind>-v0)",
    "d4rl": "a D4RL v2 hdf5 file (hopper-medium-v2, or a path to an .hdf5/.h5 file)",
    "minari": "a Minari dataset (namespace/name-vN)",
}


def known_ids() -> list[str]:
    """The dataset ids the suite names itself: the maze datasets (built in), the forge's
    (``forged/TASK-KIND-v0``) and D4RL's (``TASK-KIND-v2``): what a misspelt id is matched against."""
    from impls.data.builtin import MAZE_IDS  # here, not at the top: the maze ids load gymnasium (`envs` extra)

    return [*MAZE_IDS, *(f"forged/{t}-{k}-v0" for t in TASK_ENVS for k in D4RL_KINDS),
            *(f"{t}-{k}-v2" for t in TASK_ENVS for k in D4RL_KINDS)]


def suggest(dataset_id: str | os.PathLike, ids=None, cutoff: float = 0.6) -> str:
    """``" Did you mean X?"`` for the known id (:func:`known_ids`, or ``ids``) nearest to
    ``dataset_id``; ``""`` when none is near, or when the id is itself one of them."""
    s = os.fspath(dataset_id)
    ids = known_ids() if ids is None else list(ids)
    return "" if s in ids else did_you_mean(s, ids, cutoff=cutoff)


def dataset_kind(dataset_id: str | os.PathLike) -> str:
    """The kind of ``dataset_id`` (a key of :data:`KINDS`); ValueError if it is none of them."""
    s = os.fspath(dataset_id)
    if s.startswith("maze/"):
        return "maze"
    if s.endswith(".npz"):
        return "npz"
    if s.startswith("forged/"):
        return "forged"
    if d4rl.is_d4rl_id(s) or s.endswith((".hdf5", ".h5")):
        return "d4rl"
    if "/" in s and not os.path.exists(s):
        return "minari"
    from impls.data.builtin import MAZE_IDS  # here, not at the top: the maze ids load gymnasium (`envs` extra)

    raise ValueError(f"cannot tell what kind of dataset {s!r} is: expected a D4RL id ('hopper-medium-v2'), an "
                     "hdf5 path, a Minari id ('mujoco/hopper/medium-v0'), a forged id ('forged/hopper-medium-v0'), "
                     f"a maze id ({', '.join(MAZE_IDS)}) or an .npz path.{suggest(s)}")


def candidates(entry) -> list[dict]:
    """A ``datasets`` entry (an id, a dict with ``id``, or a list of them) as a list of dicts."""
    entry = entry if isinstance(entry, list) else [entry]
    out = []
    for c in entry:
        c = {"id": c} if isinstance(c, str) else dict(c)
        if "id" not in c:
            raise ValueError(f"dataset entry {c!r} has no 'id'")
        out.append(c)
    return out


def options(candidate: dict) -> dict:
    """A candidate's load options (everything but its id)."""
    return {k: v for k, v in candidate.items() if k != "id"}


def is_present(candidate: dict) -> bool:
    """Is this candidate's data on this machine? (Never downloads, never reads the data.)"""
    kind = dataset_kind(candidate["id"])
    if kind == "forged":
        task, forged_kind = forge.parse_forged_id(candidate["id"])
        try:
            settings = forge.forge_settings(task, forged_kind, **options(candidate))
        except FileNotFoundError:
            return False
        return (forge.cache_dir(settings) / "metadata.json").is_file()
    if kind == "maze":
        return True
    if kind == "npz":
        return os.path.isfile(candidate["id"])
    try:
        if kind == "d4rl":
            d4rl.resolve_d4rl_path(candidate["id"])
        else:
            minari_io.read_metadata(candidate["id"])
    except FileNotFoundError:
        return False
    return True


def forge_blocker(candidate: dict) -> str | None:
    """Why the forge cannot make this forged candidate (None: it can)."""
    task, kind = forge.parse_forged_id(candidate["id"])
    try:
        forge.forge_settings(task, kind, **options(candidate))
    except FileNotFoundError as err:
        return str(err)
    return None


def resolve(task: str, entry) -> tuple[dict | None, str]:
    """(the candidate to use, or None; how it was chosen, or why the task is blocked)."""
    cands = candidates(entry)
    for c in cands:
        if is_present(c):
            return c, "present on this machine"
    reasons = []
    for c in cands:
        if dataset_kind(c["id"]) == "forged":
            why = forge_blocker(c)
            if why is None:
                return c, "forged on first use (no D4RL/Minari copy of it on this machine)"
            reasons.append(why)
        else:
            reasons.append(f"{c['id']}: not on this machine (see `python -c \"from impls.data.loaders import "
                           f"load_dataset; load_dataset('{c['id']}')\"` for how to get it)")
    return None, f"no data for {task}: " + " | ".join(reasons)
