"""Datasets the suite builds in, as OfflineDatasets: the App. F maze datasets, and ``.npz`` files
(read through the one front door, :func:`impls.data.loaders.load_dataset`).

    maze/<name>                               App. F: the datasets named in impls.data.gp_datasets.MAZE_DATASETS
                                              (maze/goal_directed, maze/all_directions, ...), evaluated in
                                              cvp/ContinuousMaze-v0 (no reference returns)
    path/to/file.npz                          arrays named as OfflineDataset's fields (timeouts optional),
                                              optional scalars env_id, ref_min_score, ref_max_score
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from impls.data.gp_datasets import MAZE_DATASETS, maze_dataset
from impls.data.offline import FIELDS, OfflineDataset
from impls.envs import maze

#: the maze datasets' ids (importing this module loads impls.envs, and with it gymnasium where installed)
MAZE_IDS = tuple(f"maze/{name}" for name in MAZE_DATASETS)


def maze_offline(name: str) -> OfflineDataset:
    """The App. F maze dataset ``name`` (impls.data.gp_datasets.MAZE_DATASETS) as an OfflineDataset:
    the very arrays :func:`impls.data.gp_datasets.maze_dataset` gives the GP rows."""
    data = maze_dataset(name)
    n = len(data)
    return OfflineDataset(observations=data.states, actions=data.actions, rewards=data.rewards,
                          next_observations=data.next_states, terminals=data.terminals,
                          timeouts=np.zeros(n), env_id=maze.ENV_ID, name=f"maze/{name}",
                          provenance={"source": "impls.data.gp_datasets.maze_dataset", "name": name,
                                      **MAZE_DATASETS[name], "paper": "App. F"})


def npz_offline(path: str | Path) -> OfflineDataset:
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"dataset file {path} does not exist")
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    if "timeouts" not in arrays and "rewards" in arrays:
        arrays["timeouts"] = np.zeros(len(arrays["rewards"]))
    missing = [k for k in FIELDS if k not in arrays]
    if missing:
        raise ValueError(f"{path}: missing array(s) {missing}; an .npz dataset needs {list(FIELDS)}")
    meta = {}
    if "env_id" in arrays:
        meta["env_id"] = str(arrays["env_id"])
    if "ref_min_score" in arrays:
        meta.update(ref_min_score=float(arrays["ref_min_score"]), ref_max_score=float(arrays["ref_max_score"]),
                    ref_source=str(arrays.get("ref_source", f"file:{path.name}")))
    return OfflineDataset(**{k: arrays[k] for k in FIELDS}, name=str(path),
                          provenance={"source": "npz", "path": str(path)}, **meta)
