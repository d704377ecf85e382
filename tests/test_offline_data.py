"""Loaders, validation and the forge of impls/data (D4RL hdf5, Minari, forged datasets).

Every dataset here is tiny and made on the fly: rollouts of the real Gymnasium MuJoCo v5
environments, written in D4RL's hdf5 layout, in Minari's format, or by the forge.
"""

from __future__ import annotations

import gymnasium as gym
import h5py
import numpy as np
import pytest

from impls.data import d4rl, forge, minari_io
from impls.data.loaders import load_dataset
from impls.data.offline import D4RL_REF_RETURNS

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning:minari")


@pytest.fixture(autouse=True)
def _data_dirs(tmp_path, monkeypatch):
    """Every store in a temporary directory; Minari's hub must never be contacted."""
    monkeypatch.setenv("D4RL_DATASET_DIR", str(tmp_path / "d4rl"))
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    monkeypatch.setenv("CVP_DATASETS_DIR", str(tmp_path / "cvp"))
    import minari.storage.hosting as hosting

    def no_network(*a, **k):
        raise AssertionError("the loader tried to download from the Minari hub")

    monkeypatch.setattr(hosting, "download_dataset", no_network)


def hopper_rows(n_episodes=3, max_steps=25, seed=0):
    """Rows in D4RL's file layout from Hopper-v5 random rollouts, each episode cut at max_steps
    (a timeout on its last row, as D4RL marks time-limit ends)."""
    env = gym.make("Hopper-v5")
    rng = np.random.default_rng(seed)
    rows = {k: [] for k in d4rl.D4RL_KEYS}
    for ep in range(n_episodes):
        obs, _ = env.reset(seed=seed + ep)
        for t in range(max_steps):
            a = rng.uniform(-1, 1, 3).astype(np.float32)
            nxt, r, term, _trunc, _ = env.step(a)
            timeout = (t == max_steps - 1) and not term
            for k, v in zip(d4rl.D4RL_KEYS, (obs, a, r, term, timeout)):
                rows[k].append(v)
            obs = nxt
            if term or timeout:
                break
    return {k: np.asarray(v) for k, v in rows.items()}


def write_h5(path, rows, **extra):
    path.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(path, "w") as fh:
        for k, v in {**rows, **extra}.items():
            if v is not None:
                fh[k] = v
    return path


def qlearning_loop(rows):
    """D4RL's qlearning_dataset loop, written out as d4rl/__init__.py states it (terminate_on_end=False)."""
    out = {k: [] for k in ("observations", "actions", "rewards", "next_observations", "terminals")}
    for i in range(len(rows["rewards"]) - 1):
        if bool(rows["timeouts"][i]):
            continue
        out["observations"].append(rows["observations"][i])
        out["next_observations"].append(rows["observations"][i + 1])
        out["actions"].append(rows["actions"][i])
        out["rewards"].append(rows["rewards"][i])
        out["terminals"].append(bool(rows["terminals"][i]))
    return {k: np.asarray(v, dtype=np.float32) for k, v in out.items()}


# ------------------------------------------------------------------------------------------
# D4RL hdf5


def test_qlearning_semantics_on_a_handmade_file():
    obs = np.arange(8, dtype=np.float32)[:, None] * np.ones((1, 2), np.float32)
    rows = {"observations": obs, "actions": np.zeros((8, 1)), "rewards": np.arange(8.0),
            "terminals": np.array([0, 0, 0, 0, 1, 0, 0, 0]), "timeouts": np.array([0, 0, 1, 0, 0, 0, 0, 1])}
    got = d4rl.qlearning_transitions(d4rl.validate_d4rl_rows(rows))
    # rows 2 (timeout) and 7 (last row) dropped; next observation = the next row's observation
    np.testing.assert_array_equal(got["rewards"], [0, 1, 3, 4, 5, 6])
    np.testing.assert_array_equal(got["next_observations"][:, 0], [1, 2, 4, 5, 6, 7])
    np.testing.assert_array_equal(got["terminals"], [0, 0, 0, 1, 0, 0])
    # episode ends without a terminal: after row 1 (row 2 dropped) and after row 6 (end of the file)
    np.testing.assert_array_equal(got["timeouts"], [0, 1, 0, 0, 0, 1])


def test_d4rl_file_by_id_matches_the_qlearning_loop():
    rows = hopper_rows()
    write_h5(d4rl.d4rl_dataset_dir() / "hopper_medium_replay-v2.hdf5", rows)
    ds = load_dataset("hopper-medium-replay-v2")
    want = qlearning_loop(rows)
    for k, v in want.items():
        np.testing.assert_array_equal(getattr(ds, k), v, err_msg=k)
    assert ds.env_id == "Hopper-v5" and ds.ref_source == "d4rl"
    assert (ds.ref_min_score, ds.ref_max_score) == D4RL_REF_RETURNS["hopper"]
    assert ds.provenance["timeout_rows_dropped"] == int(rows["timeouts"][:-1].sum())
    # inside an episode consecutive transitions chain; a boundary is a terminal or a timeout
    chain = (ds.terminals[:-1] == 0) & (ds.timeouts[:-1] == 0)
    np.testing.assert_array_equal(ds.next_observations[:-1][chain], ds.observations[1:][chain])
    assert ds.timeouts[-1] == 1 or ds.terminals[-1] == 1


def test_d4rl_file_by_path_infers_the_task(tmp_path):
    path = write_h5(tmp_path / "elsewhere" / "hopper_random-v2.hdf5", hopper_rows(n_episodes=1))
    ds = load_dataset(str(path))
    assert ds.env_id == "Hopper-v5" and len(ds) > 0


def test_d4rl_file_names():
    assert d4rl.d4rl_file_name("halfcheetah-medium-v2") == "halfcheetah_medium-v2.hdf5"
    assert d4rl.d4rl_file_name("walker2d-medium-expert-v2") == "walker2d_medium_expert-v2.hdf5"
    with pytest.raises(ValueError, match="not a D4RL v2 locomotion id"):
        d4rl.d4rl_file_name("hopper-medium-v0")


def test_missing_d4rl_file_says_where_to_put_it():
    with pytest.raises(FileNotFoundError) as err:
        load_dataset("walker2d-medium-v2")
    msg = str(err.value)
    assert str(d4rl.d4rl_dataset_dir() / "walker2d_medium-v2.hdf5") in msg
    assert "wget" in msg and d4rl.D4RL_URL + "walker2d_medium-v2.hdf5" in msg
    assert "minari download mujoco/walker2d/medium-v0" in msg and "cvp-datasets walker2d medium" in msg


def _bad(rows, field, index, value):
    rows = {k: np.array(v, dtype=np.float64) for k, v in rows.items()}
    rows[field][index] = value
    return rows


MALFORMED = {
    "missing key": (lambda r: {k: v for k, v in r.items() if k != "timeouts"}, r"missing key\(s\) \['timeouts'\]"),
    "mismatched lengths": (lambda r: {**r, "rewards": r["rewards"][:-2]}, "different numbers of rows"),
    "nan reward": (lambda r: _bad(r, "rewards", 7, np.nan), "'rewards' has a NaN or inf value at row 7"),
    "inf observation": (lambda r: _bad(r, "observations", (4, 2), np.inf), "'observations' has a NaN or inf value at row 4"),
    "non-binary terminal": (lambda r: _bad(r, "terminals", 3, 0.5), "'terminals' must be 0/1, got 0.5 at row 3"),
    "action out of bounds": (lambda r: _bad(r, "actions", (5, 1), 1.5), "'actions' lies outside the action space .* at row 5"),
    "observation dimension": (lambda r: {**r, "observations": r["observations"][:, :10]},
                              "'observations' has dimension 10, but the environment's observations have dimension 11"),
    "action dimension": (lambda r: {**r, "actions": np.concatenate([r["actions"], r["actions"][:, :1]], 1)},
                         "'actions' has dimension 4, but the environment's actions have dimension 3"),
}


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_malformed_d4rl_file_is_rejected_fast_naming_field_and_row(case):
    corrupt, message = MALFORMED[case]
    write_h5(d4rl.d4rl_dataset_dir() / "hopper_medium-v2.hdf5", corrupt(hopper_rows()))
    with pytest.raises(ValueError, match=message):
        load_dataset("hopper-medium-v2")


def test_a_file_that_is_not_hdf5(tmp_path):
    path = tmp_path / "hopper_medium-v2.hdf5"
    path.write_text("not hdf5")
    with pytest.raises(ValueError, match="not a readable HDF5 file"):
        load_dataset(str(path))


# ------------------------------------------------------------------------------------------
# Minari


def test_missing_minari_id_gives_the_download_command():
    with pytest.raises(FileNotFoundError) as err:
        load_dataset("mujoco/hopper/medium-v0")
    msg = str(err.value)
    assert "minari download mujoco/hopper/medium-v0" in msg and str(minari_io.minari_root()) in msg
    assert "cvp-datasets hopper medium" in msg


def _minari_from_episodes(dataset_id, episodes, **kw):
    import minari
    from minari.data_collector import EpisodeBuffer

    buffers = [EpisodeBuffer(id=i, infos={}, **e) for i, e in enumerate(episodes)]
    return minari.create_dataset_from_buffers(dataset_id, buffers, **kw)


def hopper_episodes(n=2, steps=15, seed=0):
    env = gym.make("Hopper-v5")
    out = []
    for ep in range(n):
        env_seed, rng = forge.episode_rng(seed, ep)
        out.append(forge.rollout_episode(env, lambda o, rng=rng: rng.uniform(-1, 1, 3).astype(np.float32), env_seed,
                                         max_steps=steps))
    return out


def test_minari_dataset_flattens_episode_by_episode():
    eps = hopper_episodes()
    _minari_from_episodes("test/hopper/tiny-v0", eps, env="Hopper-v5", ref_min_score=-1.0, ref_max_score=9.0,
                          author="t", author_email="t")
    ds = load_dataset("test/hopper/tiny-v0")
    np.testing.assert_array_equal(ds.observations, np.concatenate([e["observations"][:-1] for e in eps]))
    np.testing.assert_array_equal(ds.next_observations, np.concatenate([e["observations"][1:] for e in eps]))
    np.testing.assert_array_equal(ds.rewards, np.concatenate([e["rewards"] for e in eps]))
    np.testing.assert_array_equal(ds.terminals, np.concatenate([e["terminations"] for e in eps]))
    np.testing.assert_array_equal(ds.timeouts, np.concatenate([e["truncations"] for e in eps]))
    assert ds.env_id == "Hopper-v5"
    assert (ds.ref_min_score, ds.ref_max_score, ds.ref_source) == (-1.0, 9.0, "minari:test/hopper/tiny-v0")
    d4 = load_dataset("test/hopper/tiny-v0", refs="d4rl")
    assert (d4.ref_min_score, d4.ref_max_score, d4.ref_source) == (*D4RL_REF_RETURNS["hopper"], "d4rl")


def test_minari_terminal_that_is_also_truncated_is_a_terminal_and_unflagged_ends_are_timeouts():
    a, b = hopper_episodes(n=2, steps=10)
    a = {**a, "terminations": np.eye(1, 10, 9, dtype=bool)[0], "truncations": np.eye(1, 10, 9, dtype=bool)[0]}
    b = {**b, "terminations": np.zeros(10, bool), "truncations": np.zeros(10, bool)}   # a cut-off recording
    _minari_from_episodes("test/hopper/flags-v0", [a, b], env="Hopper-v5", author="t", author_email="t")
    ds = load_dataset("test/hopper/flags-v0")
    np.testing.assert_array_equal(ds.terminals, np.r_[np.eye(1, 10, 9)[0], np.zeros(10)])
    np.testing.assert_array_equal(ds.timeouts, np.r_[np.zeros(10), np.eye(1, 10, 9)[0]])


def test_malformed_minari_datasets_are_rejected():
    eps = hopper_episodes()
    nan = [dict(e) for e in eps]
    nan[1]["rewards"] = nan[1]["rewards"].copy()
    nan[1]["rewards"][3] = np.nan
    _minari_from_episodes("test/hopper/nan-v0", nan, env="Hopper-v5", author="t", author_email="t")
    n0 = len(eps[0]["rewards"])
    with pytest.raises(ValueError, match=f"'rewards' has a NaN or inf value at index {n0 + 3}"):
        load_dataset("test/hopper/nan-v0")
    wide = [dict(e) for e in eps]
    wide[0]["actions"] = wide[0]["actions"].copy()
    wide[0]["actions"][2, 0] = -3.0
    space = gym.spaces.Box(-5, 5, (3,), np.float32)
    _minari_from_episodes("test/hopper/wide-v0", wide, env="Hopper-v5", action_space=space, author="t", author_email="t")
    with pytest.raises(ValueError, match=r"'actions' lies outside the action space .* at index 2"):
        load_dataset("test/hopper/wide-v0")
    small = [{**e, "observations": e["observations"][:, :5]} for e in eps]
    _minari_from_episodes("test/hopper/small-v0", small, eval_env="Hopper-v5",
                          observation_space=gym.spaces.Box(-np.inf, np.inf, (5,)), action_space=space,
                          author="t", author_email="t")
    with pytest.raises(ValueError, match="'observations' has dimension 5, but the environment's observations have dimension 11"):
        load_dataset("test/hopper/small-v0")


# ------------------------------------------------------------------------------------------
# the forge


def test_forged_random_dataset_is_real_hopper_data_and_loads_three_ways():
    work = forge.forge("hopper", "random", size=300, seed=3, ref_episodes=2, progress=False)
    ds = load_dataset("forged/hopper-random-v0", size=300, seed=3, ref_episodes=2)
    assert len(ds) == 300 and ds.env_id == "Hopper-v5"
    assert ds.timeouts[-1] == 1 or ds.terminals[-1] == 1
    meta = ds.provenance
    import mujoco

    assert meta["mujoco_version"] == mujoco.__version__ == meta["settings"]["mujoco"]
    assert meta["command"] == "cvp-datasets hopper random --size 300 --seed 3"
    assert len(meta["settings"]["policy_sha256"]) == 64
    # own references: measured random return, D4RL's expert return; the source says so
    assert ds.ref_max_score == D4RL_REF_RETURNS["hopper"][1] and ds.ref_source.startswith("forged:")
    assert ds.ref_min_score == meta["reference_returns"]["random"]["value"]
    # the data is what Hopper-v5 does: replay every episode's actions from its reset seed
    env = gym.make("Hopper-v5")
    ends = np.flatnonzero((ds.terminals == 1) | (ds.timeouts == 1)) + 1
    starts = np.concatenate([[0], ends[:-1]])
    returns = []
    for ep, (s, e) in enumerate(zip(starts, ends)):
        obs, _ = env.reset(seed=forge.episode_rng(3, ep)[0])
        np.testing.assert_allclose(ds.observations[s], obs, rtol=0, atol=1e-6)
        for i in range(s, e):
            obs, r, term, _trunc, _ = env.step(ds.actions[i])
            np.testing.assert_allclose(ds.next_observations[i], obs, rtol=0, atol=1e-5)
            assert np.isclose(ds.rewards[i], r, atol=1e-5) and ds.terminals[i] == term
        returns.append(ds.rewards[s:e].sum(dtype=np.float64))
    assert meta["statistics"]["episodes"] == len(returns)
    assert np.isclose(meta["statistics"]["return_mean"], np.mean(returns))
    lo, hi = D4RL_REF_RETURNS["hopper"]
    assert np.isclose(meta["statistics"]["normalized_return_mean_d4rl_refs"], 100 * (np.mean(returns) - lo) / (hi - lo))
    # the Minari copy holds the same transitions, and its metadata the forge's record
    via_minari = load_dataset(meta["minari_id"])
    for k, v in ds.arrays().items():
        np.testing.assert_array_equal(getattr(via_minari, k), v, err_msg=k)
    assert via_minari.provenance["forge"]["cache_key"] == work.name
    assert via_minari.ref_source == f"forged:{meta['minari_id']}"


def test_forge_cache_never_serves_other_settings():
    forge.forge("hopper", "random", size=120, seed=0, ref_episodes=1, progress=False)
    assert len(load_dataset("forged/hopper-random-v0", size=120, ref_episodes=1)) == 120
    for other in (dict(size=121, ref_episodes=1), dict(size=120, seed=1, ref_episodes=1), dict(size=120)):
        with pytest.raises(FileNotFoundError) as err:
            load_dataset("forged/hopper-random-v0", **other)
        assert "cvp-datasets hopper random --size" in str(err.value)
        assert "size=120 seed=0" in str(err.value)  # the one that exists is named, not served
    assert forge.forge("hopper", "random", size=120, seed=0, ref_episodes=1, progress=False) == \
        forge.cache_dir(forge.forge_settings("hopper", "random", size=120, seed=0, ref_episodes=1))


def test_forge_resumes_an_interrupted_run_to_the_same_data(tmp_path, monkeypatch):
    forge.forge("walker2d", "random", size=400, seed=5, ref_episodes=1, progress=False, write_minari_copy=False)
    whole = load_dataset("forged/walker2d-random-v0", size=400, seed=5, ref_episodes=1)
    monkeypatch.setenv("CVP_DATASETS_DIR", str(tmp_path / "second"))
    real = forge.rollout_episode
    calls = {"n": 0}

    def interrupted(*a, **k):
        calls["n"] += 1
        if calls["n"] == 9:
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(forge, "rollout_episode", interrupted)
    monkeypatch.setattr(forge, "collect_policy_episodes", _collect_small_chunks)  # a chunk per episode or so
    with pytest.raises(KeyboardInterrupt):
        forge.forge("walker2d", "random", size=400, seed=5, ref_episodes=1, progress=False, write_minari_copy=False)
    work = forge.cache_dir(forge.forge_settings("walker2d", "random", size=400, seed=5, ref_episodes=1))
    assert not (work / "metadata.json").exists() and list((work / "chunks").glob("chunk_*.npz"))
    monkeypatch.setattr(forge, "rollout_episode", real)
    forge.forge("walker2d", "random", size=400, seed=5, ref_episodes=1, progress=False, write_minari_copy=False)
    resumed = load_dataset("forged/walker2d-random-v0", size=400, seed=5, ref_episodes=1)
    for k, v in whole.arrays().items():
        np.testing.assert_array_equal(getattr(resumed, k), v, err_msg=k)


_real_collect = forge.collect_policy_episodes


def _collect_small_chunks(*a, **k):
    return _real_collect(*a, **{**k, "chunk_size": 20})


def test_forged_id_and_settings_errors():
    with pytest.raises(ValueError, match="not a forged dataset id"):
        load_dataset("forged/ant-medium-v0")
    with pytest.raises(ValueError, match="size must be a positive"):
        forge.forge_settings("hopper", "random", size=0)
    with pytest.raises(FileNotFoundError, match=r"no medium behaviour policy for hopper: .* cvp-train-behaviour hopper"):
        forge.forge_settings("hopper", "medium", policy_path="/nonexistent/policy.npz")
    with pytest.raises(ValueError, match="cannot tell what kind of dataset"):
        load_dataset("hopper")


def test_cli_forges_and_rejects_bad_kinds(capsys):
    from impls.data import cli

    assert cli.main(["hopper", "random", "--size", "60", "--ref-episodes", "1", "--quiet", "--no-minari"]) == 0
    assert len(load_dataset("forged/hopper-random-v0", size=60, ref_episodes=1)) == 60
    with pytest.raises(SystemExit):
        cli.main(["hopper", "mediocre"])
    assert "unknown kind" in capsys.readouterr().err
    assert cli.main(["--info", "mujoco/hopper/expert-v0"]) == 2
    assert "minari download mujoco/hopper/expert-v0" in capsys.readouterr().err


# ------------------------------------------------------------------------------------------
# policies


def test_policy_file_round_trip_and_checksum(tmp_path):
    from impls.data.policies import TanhGaussianPolicy, random_policy

    p = random_policy(11, 3, seed=0)
    q = TanhGaussianPolicy.load(p.save(tmp_path / "p.npz"))
    assert q.checksum() == p.checksum() != random_policy(11, 3, seed=1).checksum()
    obs = np.random.default_rng(0).normal(size=(5, 11)).astype(np.float32)
    np.testing.assert_array_equal(q.act(obs), p.act(obs))
    # tanh-Gaussian sampling by hand: a = tanh(mu + sigma * eps) with the same eps
    mean, log_std = p.mean_log_std(obs)
    eps = np.random.default_rng(7).standard_normal(mean.shape).astype(np.float32)
    np.testing.assert_allclose(p.act(obs, np.random.default_rng(7)), np.tanh(mean + np.exp(log_std) * eps), atol=1e-6)


def test_policy_export_matches_the_torch_actor():
    torch = pytest.importorskip("torch")
    networks = pytest.importorskip("impls.torch_impl.deep.networks")
    from impls.data.policies import from_torch_actor

    torch.manual_seed(0)
    actor = networks.TanhGaussianActor(11, 3)
    with torch.no_grad():
        actor.log_std_offset.fill_(-0.3)
        for m in actor.base:
            if isinstance(m, torch.nn.Linear):
                m.weight.normal_(0, 0.1)
    p = from_torch_actor(actor)
    obs = np.random.default_rng(1).normal(size=(6, 11)).astype(np.float32)
    with torch.no_grad():
        mean, log_std = actor.mean_log_std(torch.from_numpy(obs))
        det = actor.deterministic(torch.from_numpy(obs)).numpy()
    pm, pl = p.mean_log_std(obs)
    np.testing.assert_allclose(pm, mean.numpy(), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(pl, log_std.numpy(), atol=1e-5)
    np.testing.assert_allclose(p.act(obs), det, atol=1e-5)


def test_report_is_generated_from_the_forge_metadata(tmp_path):
    from impls.data import report

    forge.forge("hopper", "random", size=90, seed=2, ref_episodes=1, progress=False, write_minari_copy=False)
    ds = load_dataset("forged/hopper-random-v0", size=90, seed=2, ref_episodes=1)
    ends = np.flatnonzero((ds.terminals == 1) | (ds.timeouts == 1)) + 1
    returns = [r.sum(dtype=np.float64) for r in np.split(ds.rewards, ends[:-1])]
    out = report.write_report(tmp_path / "README.md")
    text = out.read_text()
    row = next(line for line in text.splitlines() if line.startswith("| hopper-random | 90 | 2 |"))
    assert f"| {np.mean(returns):.1f} ± {np.std(returns):.1f} |" in row and f"| {len(returns)} |" in row
    assert "cvp-datasets hopper random --size 90 --seed 2" in text
    # the report reads the committed records: a forge cache that is gone (a fresh clone) keeps its row,
    # and a record carries no path of the machine that forged it
    records = sorted((tmp_path / "forged").glob("hopper-random__*.json"))
    assert len(records) == 1
    assert set(__import__("json").loads(records[0].read_text())) <= set(report.RECORD_KEYS)   # no argv, no paths
    again = report.write_report(tmp_path / "README.md", root=tmp_path / "empty_cache").read_text()
    assert row in again.splitlines()
    (tmp_path / "forged" / "junk.json").write_text("{}")
    with pytest.raises(ValueError, match="not a forge record"):
        report.write_report(tmp_path / "README.md", root=tmp_path / "empty_cache")


def test_medium_expert_is_medium_then_expert(tmp_path, monkeypatch):
    from impls.data.policies import random_policy

    files = {k: random_policy(11, 3, seed=s).save(tmp_path / f"hopper-{k}.npz") for s, k in ((10, "medium"), (11, "expert"))}
    monkeypatch.setattr(forge, "shipped_policy_path", lambda task, kind: files[kind])
    forge.forge("hopper", "medium-expert", size=50, ref_episodes=1, progress=False, write_minari_copy=False)
    both = load_dataset("forged/hopper-medium-expert-v0", size=50, ref_episodes=1)
    medium = load_dataset("forged/hopper-medium-v0", size=50, ref_episodes=1)
    expert = load_dataset("forged/hopper-expert-v0", size=50, seed=1, ref_episodes=1)
    assert len(both) == 100
    for k in ("observations", "actions", "rewards", "terminals", "timeouts"):
        np.testing.assert_array_equal(getattr(both, k), np.concatenate([getattr(medium, k), getattr(expert, k)]))


def test_medium_expert_without_an_expert_policy_says_so(monkeypatch, tmp_path):
    from impls.data import policies

    monkeypatch.setattr(forge, "shipped_policy_path", lambda task, kind: policies.shipped_policy_path(task, kind)
                        if kind == "medium" else tmp_path / f"{task}-{kind}.npz")
    with pytest.raises(FileNotFoundError, match=r"no expert behaviour policy for hopper: .* cvp-train-behaviour hopper "
                                                r"--target-return"):
        forge.forge_settings("hopper", "medium-expert")
