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

A missing dataset raises FileNotFoundError saying how to get it (download command, where to
put the file, or the forge command), without touching the network. Malformed data raises
ValueError naming the field and the index; nothing is partly loaded.
"""

from __future__ import annotations

import os

from impls.data.offline import OfflineDataset


def load_dataset(dataset_id: str | os.PathLike, **options) -> OfflineDataset:
    """Load ``dataset_id`` (see the module docstring) as an :class:`OfflineDataset`.

    Options: ``env_id`` (D4RL and Minari: the evaluation environment to check against);
    ``refs`` (Minari and forged: ``"dataset"`` for the dataset's own reference returns, ``"d4rl"``
    for D4RL's); for forged ids the settings that made the data: ``size``, ``seed``,
    ``policy_path``, ``ref_episodes`` (defaults: D4RL's 1M transitions, seed 0, the shipped policy).
    """
    from impls.data import builtin, d4rl, forge, minari_io

    s = os.fspath(dataset_id)
    if s.startswith("maze/") or s.endswith(".npz"):
        if options:
            raise ValueError(f"{s}: maze and .npz datasets take no options, got {sorted(options)}")
        if s.endswith(".npz"):
            return builtin.npz_offline(s)
        if s not in builtin.MAZE_IDS:
            raise ValueError(f"unknown maze dataset {s!r}: use one of {list(builtin.MAZE_IDS)}")
        return builtin.maze_offline(s.split("/", 1)[1])
    if s.startswith("forged/"):
        return forge.load_forged(s, **options)
    if d4rl.is_d4rl_id(s) or s.endswith((".hdf5", ".h5")):
        return d4rl.load_d4rl(s, **options)
    if "/" in s and not os.path.exists(s):
        return minari_io.load_minari(s, **options)
    raise ValueError(f"cannot tell what kind of dataset {s!r} is: expected a D4RL id ('hopper-medium-v2'), an "
                     "hdf5 path, a Minari id ('mujoco/hopper/medium-v0'), a forged id ('forged/hopper-medium-v0'), "
                     f"a maze id ({', '.join(builtin.MAZE_IDS)}) or an .npz path")
