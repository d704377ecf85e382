"""The online SAC behaviour trainer (impls/data/behaviour.py) and the medium / medium-replay forge,
on runs of a few hundred steps with tiny networks."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("impls.torch_impl.deep.sac")
pytestmark = pytest.mark.filterwarnings("ignore::UserWarning:minari")

from impls.data import behaviour, forge  # noqa: E402
from impls.data.loaders import load_dataset  # noqa: E402
from impls.data.policies import TanhGaussianPolicy  # noqa: E402


@pytest.fixture(autouse=True)
def _data_dirs(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    monkeypatch.setenv("CVP_DATASETS_DIR", str(tmp_path / "cvp"))


def tiny(**kw):
    base = dict(max_steps=300, start_steps=150, batch_size=32, hidden=(16, 16), eval_every=150, eval_episodes=1,
                checkpoint_every=100)
    return behaviour.OnlineSACSettings("hopper", **{**base, **kw})


def test_training_stops_at_the_target_and_ships_a_policy_and_its_replay(tmp_path):
    out = tmp_path / "hopper-medium.npz"
    summary = behaviour.train(tiny(target_return=-1e9), out=out, progress=False)   # reached at the first eval
    assert summary["reached_target"] and summary["steps"] == 150
    policy = TanhGaussianPolicy.load(out)
    assert (policy.obs_dim, policy.action_dim) == (11, 3)
    side = json.loads(out.with_suffix(".json").read_text())
    assert side["policy_sha256"] == policy.checksum() and side["command"].startswith("cvp-train-behaviour hopper")
    assert side["final_eval"]["step"] == 150
    # the medium forge rolls out exactly that policy (its checksum is part of the settings)
    forge.forge("hopper", "medium", size=80, policy_path=out, ref_episodes=1, progress=False, write_minari_copy=False)
    medium = load_dataset("forged/hopper-medium-v0", size=80, policy_path=out, ref_episodes=1)
    assert len(medium) == 80 and medium.provenance["settings"]["policy_sha256"] == policy.checksum()
    # medium-replay is the run's replay buffer, transition for transition
    forge.forge("hopper", "medium-replay", policy_path=out, ref_episodes=1, progress=False, write_minari_copy=False)
    replay = load_dataset("forged/hopper-medium-replay-v0", policy_path=out, ref_episodes=1)
    with np.load(summary["replay_file"]) as z:
        assert len(replay) == len(z["rewards"]) == 150
        for k in ("observations", "actions", "rewards", "next_observations", "terminals"):
            np.testing.assert_array_equal(getattr(replay, k), z[k], err_msg=k)
    # the first start_steps actions are uniform random, within the action space
    assert np.abs(replay.actions).max() <= 1.0


def test_a_finished_run_resumes_from_its_checkpoint_and_refuses_other_settings(tmp_path):
    s = tiny(target_return=1e9)
    first = behaviour.train(s, out=tmp_path / "p.npz", progress=False)
    assert not first["reached_target"] and first["steps"] == 300 and not (tmp_path / "p.npz").exists()
    assert [e["step"] for e in first["evals"]] == [150, 300]
    again = behaviour.train(s, out=tmp_path / "p.npz", progress=False)   # resumes at 300: nothing left to do
    assert again["steps"] == 300 and again["evals"] == first["evals"]
    with pytest.raises(ValueError, match="other settings"):
        behaviour.train(tiny(target_return=1e9, lr=1e-3), out=tmp_path / "p.npz", progress=False)


def test_a_damaged_checkpoint_falls_back_to_the_previous_one(tmp_path, capsys):
    """The behaviour run writes its checkpoints with the training loop's helper (issue 22): a
    damaged checkpoint.pt is named and the previous one used; both damaged is a clear error."""
    s = tiny(target_return=1e9)
    first = behaviour.train(s, out=tmp_path / "p.npz", progress=False)
    work = behaviour.run_dir("hopper")
    assert (work / "checkpoint.prev.pt").exists()
    ck = work / "checkpoint.pt"
    ck.write_bytes(ck.read_bytes()[:1000])
    again = behaviour.train(s, out=tmp_path / "p.npz", progress=False)
    assert f"{ck} is damaged" in capsys.readouterr().err
    assert again["steps"] == 300 and again["evals"] == first["evals"]
    ck.write_bytes(b"")
    (work / "checkpoint.prev.pt").write_bytes(b"")
    with pytest.raises(ValueError, match="delete the directory"):
        behaviour.train(s, out=tmp_path / "p.npz", progress=False)


def test_medium_replay_without_a_run_says_how_to_make_it(tmp_path, monkeypatch):
    # every task ships its replay buffer now: pretend walker2d's (and its policy's sidecar) are not there
    monkeypatch.setattr(forge, "shipped_replay_path", lambda task: tmp_path / f"{task}-medium.replay.npz")
    monkeypatch.setattr(forge, "shipped_policy_path", lambda task, kind: tmp_path / f"{task}-{kind}.npz")
    with pytest.raises(FileNotFoundError, match="cvp-train-behaviour walker2d"):
        forge.forge_settings("walker2d", "medium-replay")


def test_shipped_replay_buffer_is_the_medium_runs_and_continuous():
    """The shipped hopper replay buffer (behind forged medium-replay) has the length the medium
    policy's sidecar records, and within an episode each next observation is the next row's."""
    import json

    import numpy as np

    from impls.data import behaviour
    from impls.data.policies import shipped_policy_path

    path = behaviour.shipped_replay_path("hopper")
    assert behaviour.replay_path("hopper") == path
    side = json.loads(shipped_policy_path("hopper", "medium").with_suffix(".json").read_text())
    with np.load(path) as z:
        obs, nxt, term, tout = z["observations"], z["next_observations"], z["terminals"], z["timeouts"]
    assert len(obs) == side["replay_transitions"] == side["steps"]
    cont = ~((term > 0) | (tout > 0))[:-1]
    np.testing.assert_array_equal(nxt[:-1][cont], obs[1:][cont])
    assert tout[-1] == 1.0 or term[-1] == 1.0                       # the last episode is closed


def test_default_targets_are_d4rls_medium_levels():
    """halfcheetah / walker2d stop at D4RL's medium level (normalised ≈ 40 / 62 with D4RL's reference
    returns, to within the rounding to a whole return); hopper keeps expert / 3 (its shipped policy)."""
    from impls.data.offline import D4RL_REF_RETURNS

    for task, level in (("halfcheetah", 40.0), ("walker2d", 62.0)):
        lo, hi = D4RL_REF_RETURNS[task]
        assert abs(100 * (behaviour.default_target(task) - lo) / (hi - lo) - level) < 100 * 0.5 / (hi - lo)
    assert behaviour.default_target("hopper") == D4RL_REF_RETURNS["hopper"][1] / 3
    assert behaviour.OnlineSACSettings("halfcheetah").as_dict()["target_return"] == 4686.0


def test_the_jax_trainer_trains_resumes_and_exports_the_policy_it_acts_with(tmp_path):
    """--framework jax: the same loop on JaxSACAgent; the exported NumPy policy's mean action is the
    agent's own deterministic action (the forge rolls out what was trained); a rerun resumes from the
    checkpoint."""
    pytest.importorskip("jax")
    s = tiny(target_return=1e9, framework="jax", max_steps=250, checkpoint_every=200)
    out = tmp_path / "p.npz"
    first = behaviour.train(s, out=out, progress=False)
    assert first["steps"] == 250 and first["framework"] == "jax" and [e["step"] for e in first["evals"]] == [150]
    agent = behaviour.make_sac_agent(11, 3, s)
    import torch

    ck = torch.load(forge.run_dir("hopper") / "checkpoint.pt", weights_only=False)
    agent.load_state_dict(ck["agent"])
    assert agent.step == 250 - s.start_steps + 1        # one update per step from start_steps on
    obs = np.random.default_rng(0).standard_normal((5, 11))
    policy = behaviour.export_policy(agent, s)
    mean, _ = policy.mean_log_std(obs.astype(np.float32))
    np.testing.assert_allclose(np.tanh(mean), agent.act(obs, deterministic=True), rtol=1e-5, atol=1e-6)
    again = behaviour.train(s, out=out, progress=False)       # resumes at 250: nothing left to do
    assert again["steps"] == 250 and again["evals"] == first["evals"]


def test_from_parameters_is_from_torch_actor_for_a_torch_agent():
    s = tiny()
    agent = behaviour.make_sac_agent(11, 3, s)
    from impls.data.policies import from_parameters, from_torch_actor

    a, b = from_torch_actor(agent.actor), from_parameters(agent.parameters_numpy(), log_std_min=-20.0,
                                                          log_std_max=2.0, max_action=1.0)
    assert a.checksum() == b.checksum()


def test_an_unknown_framework_is_refused():
    with pytest.raises(ValueError, match="framework must be one of"):
        behaviour.make_sac_agent(11, 3, tiny(framework="flax"))
