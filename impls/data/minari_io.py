"""Minari datasets (``mujoco/hopper/medium-v0`` and the rest of Minari's namespaces) as
:class:`OfflineDataset`, through Minari's own loading code.

The local store is Minari's: ``$MINARI_DATASETS_PATH`` if set, else ``~/.minari/datasets``.
Before calling Minari we check that the dataset is there: Minari's download path retries the
hub for about 25 s when offline, so a missing dataset is reported at once, with the command
that downloads it.

An episode of T steps in Minari holds T+1 observations; it becomes T flat transitions
(o_t, a_t, r_t, o_{t+1}) with ``terminals = terminations`` and ``timeouts = truncations and not
terminations`` (the last observation is kept, so nothing is dropped, unlike D4RL's files). An
episode that ends with neither flag set (a cut-off recording) gets ``timeouts = 1`` on its last
step.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from impls.data.offline import D4RL_REF_RETURNS, OfflineDataset, validate_arrays
from impls.data.tasks import D4RL_KINDS, env_spaces, task_of_env

#: metadata key under which the forge records how a dataset was made (impls/data/forge.py)
FORGE_METADATA_KEY = "cvp_forge"


def minari_root() -> Path:
    """Minari's local store: ``$MINARI_DATASETS_PATH``, else ``~/.minari/datasets``."""
    return Path(os.environ.get("MINARI_DATASETS_PATH") or Path.home() / ".minari" / "datasets")


def minari_data_dir(dataset_id: str) -> Path:
    return minari_root() / dataset_id / "data"


def list_local(prefix: str = "") -> list[str]:
    """Ids of the Minari datasets in the local store (those with a metadata file), optionally by prefix."""
    root = minari_root()
    if not root.is_dir():
        return []
    ids = sorted(str(p.parent.parent.relative_to(root)) for p in root.glob("**/data/metadata.json"))
    return [i for i in ids if i.startswith(prefix)]


def missing_message(dataset_id: str) -> str:
    root = minari_root()
    lines = [(f"Minari dataset {dataset_id!r} is not in the local Minari store {root} "
              "(set $MINARI_DATASETS_PATH to use another directory).")]
    if "-v" not in dataset_id.rsplit("/", 1)[-1]:
        lines.append("Minari ids end in a version, e.g. 'mujoco/hopper/medium-v0'.")
    lines += ["Download it (needs internet) with:", f"    minari download {dataset_id}",
              f"or copy the folder {dataset_id}/ from a machine that has it into {root}."]
    parts = dataset_id.split("/")
    if len(parts) == 3 and parts[0] == "mujoco" and parts[1] in ("halfcheetah", "hopper", "walker2d"):
        kind = parts[2].rsplit("-v", 1)[0]
        if kind in D4RL_KINDS:
            lines += ["or forge a local D4RL-style dataset (no internet needed):",
                      f"    cvp-datasets {parts[1]} {kind}      then load 'forged/{parts[1]}-{kind}-v0'"]
    near = list_local(parts[0] + "/") if len(parts) > 1 else []
    if near:
        lines.append(f"Local datasets in {parts[0]}/: {near}")
    return "\n".join(lines)


def read_metadata(dataset_id: str) -> dict:
    """The raw metadata.json of a local Minari dataset (FileNotFoundError says how to get it)."""
    path = minari_data_dir(dataset_id) / "metadata.json"
    if not path.is_file():
        raise FileNotFoundError(missing_message(dataset_id))
    with open(path) as fh:
        return json.load(fh)


def _env_id_from_metadata(meta: dict) -> str | None:
    for key in ("eval_env_spec", "env_spec"):
        spec = meta.get(key)
        if spec:
            try:
                return json.loads(spec)["id"]
            except (ValueError, KeyError, TypeError):
                continue
    return None


def episodes_to_transitions(episodes, *, where: str) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Flat transition arrays and episode lengths from Minari episodes (see the module docstring)."""
    parts = {k: [] for k in ("observations", "actions", "rewards", "next_observations", "terminals", "timeouts")}
    lengths = []
    for ep in episodes:
        obs, act = ep.observations, ep.actions
        if not isinstance(obs, np.ndarray) or not isinstance(act, np.ndarray):
            raise ValueError(f"{where}: episode {ep.id} has structured (dict/tuple) observations or actions; "
                             "only flat Box spaces can be loaded")
        obs = obs.reshape(len(obs), -1) if obs.ndim != 2 else obs
        act = act.reshape(len(act), -1) if act.ndim != 2 else act
        t = len(ep.rewards)
        for name, arr, want in (("observations", obs, t + 1), ("actions", act, t),
                                ("terminations", ep.terminations, t), ("truncations", ep.truncations, t)):
            if len(arr) != want:
                raise ValueError(f"{where}: episode {ep.id} has {len(arr)} {name} for {t} rewards "
                                 f"(expected {want})")
        if t == 0:
            raise ValueError(f"{where}: episode {ep.id} is empty")
        term = np.asarray(ep.terminations, dtype=np.float32)
        trunc = np.asarray(ep.truncations, dtype=np.float32)
        trunc = trunc * (1.0 - term)           # a terminal is a terminal, even when also cut by a time limit
        if term[-1] == 0 and trunc[-1] == 0:
            trunc[-1] = 1.0
        parts["observations"].append(obs[:-1])
        parts["next_observations"].append(obs[1:])
        parts["actions"].append(act)
        parts["rewards"].append(np.asarray(ep.rewards))
        parts["terminals"].append(term)
        parts["timeouts"].append(trunc)
        lengths.append(t)
    if not lengths:
        raise ValueError(f"{where}: the dataset has no episodes")
    return {k: np.concatenate(v) for k, v in parts.items()}, np.asarray(lengths, dtype=np.int64)


def _reference_returns(meta: dict, task: str | None, refs: str, dataset_id: str):
    if refs not in ("dataset", "d4rl"):
        raise ValueError(f"refs must be 'dataset' (the dataset's own reference returns, else D4RL's) or "
                         f"'d4rl', got {refs!r}")
    if refs == "dataset" and meta.get("ref_min_score") is not None and meta.get("ref_max_score") is not None:
        source = f"forged:{dataset_id}" if FORGE_METADATA_KEY in meta else f"minari:{dataset_id}"
        return float(meta["ref_min_score"]), float(meta["ref_max_score"]), source
    if task is not None:
        lo, hi = D4RL_REF_RETURNS[task]
        return lo, hi, "d4rl"
    return None, None, "none"


def load_minari(dataset_id: str, *, env_id: str | None = None, refs: str = "dataset") -> OfflineDataset:
    """A local Minari dataset as an :class:`OfflineDataset`.

    ``env_id``: the evaluation environment (default: the dataset's eval env, else its env).
    ``refs``: ``"dataset"`` uses the reference returns in the dataset's metadata when it has them
    (Minari computes its own for its mujoco datasets), else D4RL's for the task; ``"d4rl"``
    always uses D4RL's (to compare with D4RL-era numbers such as the paper's Table 1).
    """
    meta = read_metadata(dataset_id)  # fails fast, before minari is imported
    import minari  # here, not at the top: minari is the optional `envs` extra

    ds = minari.load_dataset(dataset_id, download=False)
    env_id = env_id or _env_id_from_metadata(meta)
    where = f"Minari dataset {dataset_id!r}"
    arrays, lengths = episodes_to_transitions(ds.iterate_episodes(), where=where)
    check = {}
    if env_id is not None:
        sp = env_spaces(env_id)
        check = dict(obs_dim=sp.obs_dim, action_dim=sp.action_dim, action_low=sp.action_low,
                     action_high=sp.action_high)
    try:
        arrays = validate_arrays(arrays, **check)
    except ValueError as exc:
        raise ValueError(f"{where} (transitions flattened episode by episode): {exc}") from None
    lo, hi, source = _reference_returns(meta, task_of_env(env_id), refs, dataset_id)
    provenance = {"source": "minari", "dataset_id": dataset_id, "path": str(minari_data_dir(dataset_id)),
                  "minari_version": meta.get("minari_version"), "total_episodes": len(lengths)}
    if FORGE_METADATA_KEY in meta:
        provenance["forge"] = meta[FORGE_METADATA_KEY]
    return OfflineDataset(**arrays, env_id=env_id, ref_min_score=lo, ref_max_score=hi, ref_source=source,
                          provenance=provenance, name=dataset_id)
