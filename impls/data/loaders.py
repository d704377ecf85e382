"""``load_dataset(dataset_id)``: one entry point for every offline dataset the suite can read.

=================================  ======================================================  ==================
id                                 what it is                                              where it is looked up
=================================  ======================================================  ==================
``hopper-medium-v2``               an original D4RL v2 hdf5 file (``hopper_medium-v2.hdf5``)  ``$D4RL_DATASET_DIR``, else ``~/.d4rl/datasets``
``/path/to/file.hdf5``             a D4RL-layout hdf5 file at that path                    the path
``mujoco/hopper/medium-v0``        a Minari dataset (any namespace), via ``minari``          ``$MINARI_DATASETS_PATH``, else ``~/.minari/datasets``
``forged/hopper-medium-v0``        a dataset made by this project's forge                  ``$CVP_DATASETS_DIR``, else ``~/.cvp/datasets``
``maze/goal_directed``             an App. F maze dataset (``gp_datasets.MAZE_DATASETS``)   built in (impls.data.builtin)
``path/to/file.npz``               arrays named as OfflineDataset's fields                 the path
=================================  ======================================================  ==================

:func:`load_or_forge` loads a candidate chosen by :func:`impls.data.sources.resolve` (a D4RL
profile's data source), forging a forged one on first use under a lock (one process makes a
given dataset; the others wait, then load it).

A missing dataset raises FileNotFoundError saying how to get it (download command, where to
put the file, or the forge command), without touching the network. Malformed data raises
ValueError naming the field and the index; nothing is partly loaded.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os

from impls.data import d4rl, forge, minari_io, sources
from impls.data.offline import OfflineDataset


def load_dataset(dataset_id: str | os.PathLike, **options) -> OfflineDataset:
    """Load ``dataset_id`` (see the module docstring) as an :class:`OfflineDataset`.

    Options: ``env_id`` (D4RL and Minari: the evaluation environment to check against);
    ``refs`` (Minari and forged: ``"dataset"`` for the dataset's own reference returns, ``"d4rl"``
    for D4RL's); for forged ids the settings that made the data: ``size``, ``seed``,
    ``policy_path``, ``ref_episodes`` (defaults: D4RL's 1M transitions, seed 0, the shipped policy).
    """
    from impls.data import builtin  # here, not at the top: its maze ids load gymnasium (the `envs` extra)

    s = os.fspath(dataset_id)
    kind = sources.dataset_kind(s)                 # the one dispatch on ids (ValueError for none of the kinds)
    if kind in ("maze", "npz") and options:
        raise ValueError(f"{s}: maze and .npz datasets take no options, got {sorted(options)}")
    if kind == "npz":
        return builtin.npz_offline(s)
    if kind == "maze":
        if s not in builtin.MAZE_IDS:
            raise ValueError(f"unknown maze dataset {s!r}: use one of {list(builtin.MAZE_IDS)}."
                             + sources.suggest(s, builtin.MAZE_IDS))
        return builtin.maze_offline(s.split("/", 1)[1])
    if kind == "forged":
        return forge.load_forged(s, **options)
    if kind == "d4rl":
        return d4rl.load_d4rl(s, **options)
    try:
        return minari_io.load_minari(s, **options)
    except FileNotFoundError as err:
        near = sources.suggest(s, cutoff=0.8)      # a misspelt id of another kind reads as a Minari id ('forge/...')
        if not near:
            raise
        raise FileNotFoundError(f"{err}\n{s!r} is no Minari dataset on this machine.{near}") from None


@contextlib.contextmanager
def _dataset_lock(key: str):
    """One process at a time makes a given dataset (the others wait, then load it)."""
    import fcntl  # here, not at the top: fcntl is POSIX-only, and loading a dataset needs no lock

    lock_dir = forge.forge_root() / ".locks"
    lock_dir.mkdir(parents=True, exist_ok=True)
    with open(lock_dir / f"{hashlib.sha256(key.encode()).hexdigest()[:16]}.lock", "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


#: the forge's own settings among a forged candidate's options
FORGE_OPTIONS = ("size", "seed", "policy_path", "ref_episodes")


def load_or_forge(candidate: dict):
    """Load a resolved candidate as an OfflineDataset; a forged one not made yet is forged first."""
    opts = sources.options(candidate)
    if sources.dataset_kind(candidate["id"]) != "forged":
        return load_dataset(candidate["id"], **opts)
    with _dataset_lock(json.dumps(candidate, sort_keys=True)):
        try:
            return load_dataset(candidate["id"], **opts)
        except FileNotFoundError:
            task, kind = forge.parse_forged_id(candidate["id"])
            forge.forge(task, kind, **{k: v for k, v in opts.items() if k in FORGE_OPTIONS}, progress=True)
            return load_dataset(candidate["id"], **opts)
