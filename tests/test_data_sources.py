"""impls.data.sources: the one dispatch on dataset ids and the resolution of a task's data source."""

from __future__ import annotations

import numpy as np
import pytest

from impls.data import sources
from impls.data.loaders import load_dataset, load_or_forge


@pytest.mark.parametrize(("dataset_id", "kind"), [
    ("maze/goal_directed", "maze"), ("runs/some.npz", "npz"), ("forged/hopper-medium-v0", "forged"),
    ("hopper-medium-v2", "d4rl"), ("/data/file.hdf5", "d4rl"), ("mujoco/hopper/medium-v0", "minari"),
])
def test_each_id_has_one_kind(dataset_id, kind):
    assert sources.dataset_kind(dataset_id) == kind


def test_an_id_of_no_kind_is_refused_with_the_kinds_named():
    with pytest.raises(ValueError, match=r"cannot tell what kind of dataset 'hopper'.*maze/goal_directed"):
        sources.dataset_kind("hopper")
    with pytest.raises(ValueError, match="cannot tell what kind"):   # the loader refuses it the same way
        load_dataset("hopper")


def test_resolution_prefers_present_data_and_says_why_a_task_is_blocked(tmp_path, monkeypatch):
    monkeypatch.setenv("D4RL_DATASET_DIR", str(tmp_path / "d4rl"))
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    npz = tmp_path / "d.npz"
    chosen, why = sources.resolve("t", ["walker2d-medium-v2", {"id": str(npz)}])
    assert chosen is None and "no data for t" in why and "walker2d-medium-v2: not on this machine" in why
    maze = load_dataset("maze/goal_directed")
    np.savez(npz, observations=maze.observations, actions=maze.actions, rewards=maze.rewards,
             next_observations=maze.next_observations, terminals=maze.terminals)
    chosen, why = sources.resolve("t", ["walker2d-medium-v2", {"id": str(npz)}])
    assert chosen == {"id": str(npz)} and why == "present on this machine"
    loaded = load_or_forge(chosen)
    np.testing.assert_array_equal(loaded.observations, maze.observations)


def test_entries_without_an_id_are_refused():
    with pytest.raises(ValueError, match="has no 'id'"):
        sources.candidates([{"size": 10}])
