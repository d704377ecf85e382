"""The dataset forge: D4RL-style datasets made locally from Gymnasium's MuJoCo v5 environments.

    cvp-datasets hopper random [--size 1000000] [--seed 0]       (or: nox -s datasets -- hopper random)
    load_dataset("forged/hopper-random-v0", size=1_000_000, seed=0)

The D4RL recipe (Fu et al. 2020, Sec. 5), per task (hopper, halfcheetah, walker2d):

* ``random``: a randomly initialised policy (policies.random_policy);
* ``medium``: an online SAC policy stopped at about a third of expert return (shipped in
  impls/data/behaviour_policies/, trained by impls/data/behaviour.py);
* ``medium-replay``: that SAC run's replay buffer up to the stopping point;
* ``expert``: a fully trained SAC policy; ``medium-expert``: medium + expert, concatenated.

Actions are sampled from the tanh-Gaussian policy (not its mean), each episode from its own
seed (``SeedSequence([seed, episode])``) so a resumed forge reproduces the same data. An
episode ends at a terminal state, at the environment's time limit (1000 steps; a timeout,
not a terminal) or when the dataset reaches its size (also a timeout).

Where it goes: ``$CVP_DATASETS_DIR`` (default ``~/.cvp/datasets``)
``/forged/<task>-<kind>-v0/<key>/``, ``key`` a hash of every setting that made the data
(task, kind, environment, size, seed, policy checksum, MuJoCo and Gymnasium versions, the
forge's format and its reference-return episodes), so data made with other settings is
never served in its place. It holds ``transitions.npz`` (the flat cache that
``load_dataset`` reads), ``metadata.json`` (written last: a dataset without it is unfinished
and the forge resumes it from ``chunks/``) and a Minari dataset ``cvp/<task>/<kind>-<key>-v0``
written with ``minari.create_dataset_from_buffers`` into Minari's store.

Reference returns (normalised scores): a forged dataset records its own random reference,
the mean return of uniformly random actions over ``ref_episodes`` episodes of the v5
environment, and, as its expert reference, D4RL's (no expert policy is forged here), with
where each came from; ``load_dataset(..., refs="d4rl")`` uses D4RL's two numbers instead.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from impls.common import provenance
from impls.common.cli_text import did_you_mean
from impls.data.minari_io import FORGE_METADATA_KEY, minari_root
from impls.data.offline import D4RL_REF_RETURNS, OfflineDataset, validate_arrays
from impls.data.policies import TanhGaussianPolicy, random_policy, shipped_policy_path
from impls.data.tasks import D4RL_KINDS, TASK_ENVS, check_task, env_spaces

FORGE_FORMAT = 1
FORGED_ID_RE = re.compile(r"^forged/(?P<task>" + "|".join(TASK_ENVS) + r")-(?P<kind>"
                          + "|".join(D4RL_KINDS) + r")-v0$")
DEFAULT_SIZE = 1_000_000     # D4RL's
DEFAULT_REF_EPISODES = 100   # D4RL/Minari average reference returns over 100 episodes
MINARI_NAMESPACE = "cvp"


def forge_root() -> Path:
    """``$CVP_DATASETS_DIR``, else ``~/.cvp/datasets``."""
    return Path(os.environ.get("CVP_DATASETS_DIR") or Path.home() / ".cvp" / "datasets")


def parse_forged_id(dataset_id: str) -> tuple[str, str]:
    m = FORGED_ID_RE.fullmatch(dataset_id)
    if m is None:
        near = did_you_mean(dataset_id, [f"forged/{t}-{k}-v0" for t in TASK_ENVS for k in D4RL_KINDS])
        raise ValueError(f"{dataset_id!r} is not a forged dataset id; expected forged/TASK-KIND-v0 with TASK in "
                         f"{sorted(TASK_ENVS)} and KIND in {list(D4RL_KINDS)}, e.g. 'forged/hopper-medium-v0'.{near}")
    return m["task"], m["kind"]


def forge_command(task: str, kind: str, size: int, seed: int, policy: str | None = None) -> str:
    # medium-replay is the whole replay buffer of the medium run: no size setting
    cmd = f"cvp-datasets {task} {kind}" + ("" if kind == "medium-replay" else f" --size {size}") + f" --seed {seed}"
    return cmd + (f" --policy {policy}" if policy else "")


# --------------------------------------------------------------------------------------------
# settings and the cache key


def _versions() -> dict:
    # here, not at the top: gymnasium and mujoco are the optional `mujoco` extra (forging needs them)
    import gymnasium
    import mujoco

    return {"mujoco": mujoco.__version__, "gymnasium": gymnasium.__version__}


def behaviour_policy(task: str, kind: str, seed: int, policy_path: str | Path | None) -> TanhGaussianPolicy:
    """The policy that generates ``kind`` data (a FileNotFoundError says how to make a missing one)."""
    sp = env_spaces(TASK_ENVS[task])
    if kind == "random":
        if policy_path is not None:
            raise ValueError("random data comes from a randomly initialised policy; do not pass a policy file")
        return random_policy(sp.obs_dim, sp.action_dim, seed)
    if kind not in ("medium", "expert"):
        raise ValueError(f"kind {kind!r} is not made by rolling out one policy")
    path = Path(policy_path) if policy_path is not None else shipped_policy_path(task, kind)
    if not path.is_file():
        how = (f"train one with: cvp-train-behaviour {task}" if kind == "medium" else
               f"train one with: cvp-train-behaviour {task} --target-return <expert return> "
               f"--out {shipped_policy_path(task, kind)}")
        raise FileNotFoundError(f"no {kind} behaviour policy for {task}: {path} does not exist; {how}")
    policy = TanhGaussianPolicy.load(path)
    if (policy.obs_dim, policy.action_dim) != (sp.obs_dim, sp.action_dim):
        raise ValueError(f"policy {path} maps {policy.obs_dim} -> {policy.action_dim} dims, but {sp.env_id} "
                         f"has observations of {sp.obs_dim} and actions of {sp.action_dim}")
    return policy


def forge_settings(task: str, kind: str, *, size: int = DEFAULT_SIZE, seed: int = 0,
                   policy_path: str | Path | None = None, ref_episodes: int = DEFAULT_REF_EPISODES) -> dict:
    """Every setting that determines a forged dataset (its cache key is their hash)."""
    check_task(task)
    if kind not in D4RL_KINDS:
        raise ValueError(f"unknown dataset kind {kind!r}; expected one of {list(D4RL_KINDS)}")
    if int(size) != size or size < 1:
        raise ValueError(f"size must be a positive number of transitions, got {size!r}")
    if int(ref_episodes) != ref_episodes or ref_episodes < 1:
        raise ValueError(f"ref_episodes must be a positive integer, got {ref_episodes!r}")
    s = {"format": FORGE_FORMAT, "task": task, "kind": kind, "env_id": TASK_ENVS[task], "size": int(size),
         "seed": int(seed), "ref_episodes": int(ref_episodes), "actions": "sampled", **_versions()}
    if kind in ("random", "medium", "expert"):
        s["policy_sha256"] = behaviour_policy(task, kind, seed, policy_path).checksum()
    elif kind == "medium-replay":  # the whole replay buffer of the medium run: its size is the run's
        s["size"] = "replay buffer"
        s["replay_sha256"] = replay_checksum(task, policy_path)
    else:  # medium-expert: the two halves' settings
        s["parts"] = [forge_settings(task, k, size=size, seed=seed + i, ref_episodes=ref_episodes)
                      for i, k in enumerate(("medium", "expert"))]
    return s


def cache_key(settings: dict) -> str:
    return hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:12]


def cache_dir(settings: dict) -> Path:
    return forge_root() / "forged" / f"{settings['task']}-{settings['kind']}-v0" / cache_key(settings)


def minari_id(settings: dict) -> str:
    return f"{MINARI_NAMESPACE}/{settings['task']}/{settings['kind']}-{cache_key(settings)}-v0"


# --------------------------------------------------------------------------------------------
# progress


class Progress:
    """A one-line progress report on stderr every ``every`` seconds: count, rate, ETA."""

    def __init__(self, total: int, label: str, *, enabled: bool = True, every: float = 2.0, start: int = 0):
        self.total, self.label, self.enabled, self.every = total, label, enabled, every
        self.t0 = self.last = time.perf_counter()
        self.start = self.done = start

    def update(self, done: int, extra: str = "") -> None:
        self.done = done
        now = time.perf_counter()
        if self.enabled and (now - self.last >= self.every or done >= self.total):
            self.last = now
            rate = (done - self.start) / max(now - self.t0, 1e-9)
            eta = (self.total - done) / rate if rate > 0 else float("inf")
            print(f"\r{self.label}: {done}/{self.total} ({100 * done / self.total:5.1f}%) {rate:,.0f}/s "
                  f"ETA {eta:5.0f}s {extra}", end="\n" if done >= self.total else "", file=sys.stderr, flush=True)


# --------------------------------------------------------------------------------------------
# rollouts


def episode_rng(seed: int, episode: int) -> tuple[int, np.random.Generator]:
    """(environment reset seed, action-noise generator) of one episode."""
    ss = np.random.SeedSequence([seed, episode])
    return int(ss.generate_state(1)[0]), np.random.default_rng(ss)


def rollout_episode(env, act, env_seed: int, max_steps: int | None = None) -> dict[str, np.ndarray]:
    """One episode; ``act(obs) -> action``. Cut after ``max_steps`` (a truncation)."""
    obs, _ = env.reset(seed=env_seed)
    observations, actions, rewards, terms, truncs = [obs], [], [], [], []
    while True:
        a = act(obs)
        obs, r, term, trunc, _ = env.step(a)
        observations.append(obs)
        actions.append(a)
        rewards.append(r)
        if max_steps is not None and len(rewards) >= max_steps and not term:
            trunc = True
        terms.append(term)
        truncs.append(trunc)
        if term or trunc:
            break
    return {"observations": np.asarray(observations, np.float32), "actions": np.asarray(actions, np.float32),
            "rewards": np.asarray(rewards, np.float32), "terminations": np.asarray(terms, bool),
            "truncations": np.asarray(truncs, bool)}


def uniform_random_return(env_id: str, episodes: int, seed: int) -> float:
    """Mean return of uniformly random actions (the random reference of normalised scores)."""
    import gymnasium as gym  # here, not at the top: gymnasium is the optional `envs` extra

    env = gym.make(env_id)
    low, high = env.action_space.low, env.action_space.high
    total = 0.0
    for ep in range(episodes):
        env_seed, rng = episode_rng(seed + 10_007, ep)
        total += float(rollout_episode(env, lambda o, rng=rng: rng.uniform(low, high).astype(np.float32), env_seed)
                       ["rewards"].sum(dtype=np.float64))
    env.close()
    return total / episodes


def _save_chunk(path: Path, episodes: list[dict]) -> None:
    arrays = {k: np.concatenate([e[k] for e in episodes]) for k in episodes[0]}
    arrays["lengths"] = np.array([len(e["rewards"]) for e in episodes], np.int64)
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, **arrays)
    tmp.replace(path)


def _load_chunk(path: Path) -> list[dict]:
    with np.load(path) as z:
        lengths = z["lengths"]
        out, s, so = [], 0, 0
        for t in lengths:
            out.append({"observations": z["observations"][so:so + t + 1], "actions": z["actions"][s:s + t],
                        "rewards": z["rewards"][s:s + t], "terminations": z["terminations"][s:s + t],
                        "truncations": z["truncations"][s:s + t]})
            s += t
            so += t + 1
    return out


def collect_policy_episodes(settings: dict, policy: TanhGaussianPolicy, work: Path, *, progress: bool,
                            chunk_size: int = 100_000) -> list[dict]:
    """Roll out ``policy`` until ``settings['size']`` transitions, resuming from saved chunks."""
    import gymnasium as gym  # here, not at the top: gymnasium is the optional `envs` extra

    chunks = work / "chunks"
    chunks.mkdir(parents=True, exist_ok=True)
    episodes = [e for p in sorted(chunks.glob("chunk_*.npz")) for e in _load_chunk(p)]
    done = sum(len(e["rewards"]) for e in episodes)
    n_chunks = len(list(chunks.glob("chunk_*.npz")))
    if episodes and progress:
        print(f"resuming from {done} transitions ({len(episodes)} episodes) in {chunks}", file=sys.stderr)
    env = gym.make(settings["env_id"])
    bar = Progress(settings["size"], f"forge {settings['task']}-{settings['kind']}", enabled=progress, start=done)
    pending, pending_steps = [], 0
    while done < settings["size"]:
        env_seed, rng = episode_rng(settings["seed"], len(episodes) + len(pending))
        ep = rollout_episode(env, lambda o, rng=rng: policy.act(o, rng), env_seed, max_steps=settings["size"] - done)
        pending.append(ep)
        done += len(ep["rewards"])
        pending_steps += len(ep["rewards"])
        if pending_steps >= chunk_size or done >= settings["size"]:
            _save_chunk(chunks / f"chunk_{n_chunks:05d}.npz", pending)
            n_chunks += 1
            episodes += pending
            pending, pending_steps = [], 0
        bar.update(done, f"{len(episodes) + len(pending)} episodes")
    env.close()
    return episodes


def flatten_episodes(episodes: list[dict]) -> dict[str, np.ndarray]:
    """Episodes of T steps (T+1 observations) -> flat transitions (terminals, timeouts)."""
    return {"observations": np.concatenate([e["observations"][:-1] for e in episodes]),
            "actions": np.concatenate([e["actions"] for e in episodes]),
            "rewards": np.concatenate([e["rewards"] for e in episodes]),
            "next_observations": np.concatenate([e["observations"][1:] for e in episodes]),
            "terminals": np.concatenate([e["terminations"] for e in episodes]).astype(np.float32),
            "timeouts": np.concatenate([e["truncations"] & ~e["terminations"] for e in episodes]).astype(np.float32)}


def episodes_from_transitions(arrays: dict[str, np.ndarray]) -> list[dict]:
    """The inverse of :func:`flatten_episodes` (every forged episode ends in a terminal or a timeout)."""
    ends = np.flatnonzero((arrays["terminals"] == 1) | (arrays["timeouts"] == 1)) + 1
    if len(ends) == 0 or ends[-1] != len(arrays["rewards"]):
        raise ValueError("the transitions do not end with a terminal or a timeout; cannot split into episodes")
    out, start = [], 0
    for end in ends:
        out.append({"observations": np.concatenate([arrays["observations"][start:end],
                                                    arrays["next_observations"][end - 1:end]]),
                    "actions": arrays["actions"][start:end], "rewards": arrays["rewards"][start:end],
                    "terminations": arrays["terminals"][start:end] == 1,
                    "truncations": arrays["timeouts"][start:end] == 1})
        start = end
    return out


def write_minari(settings: dict, episodes: list[dict], metadata: dict) -> str:
    """The episodes as a Minari dataset (create_dataset_from_buffers); returns its id."""
    # here, not at the top: minari is the optional `envs` extra (the flat cache is written without it)
    import minari
    from minari.data_collector import EpisodeBuffer
    from minari.dataset.minari_storage import MinariStorage

    dataset_id = minari_id(settings)
    if (minari_root() / dataset_id).exists():
        shutil.rmtree(minari_root() / dataset_id)  # an unfinished earlier write of these same settings
    buffers = [EpisodeBuffer(id=i, observations=e["observations"], actions=e["actions"], rewards=e["rewards"],
                             terminations=e["terminations"], truncations=e["truncations"], infos={})
               for i, e in enumerate(episodes)]
    refs = metadata["reference_returns"]
    minari.create_dataset_from_buffers(
        dataset_id, buffers, env=settings["env_id"], eval_env=settings["env_id"],
        algorithm_name=f"cvp-forge:{settings['kind']}", code_permalink="impls/data/forge.py",
        author="CVP suite (impls/data/forge.py)", author_email="none (forged locally)",
        ref_min_score=refs["random"]["value"], ref_max_score=refs["expert"]["value"],
        description=f"D4RL-style {settings['task']}-{settings['kind']} forged by the CVP suite "
                    f"({settings['size']} transitions, seed {settings['seed']}, MuJoCo {settings['mujoco']})",
        requirements=[f"mujoco=={settings['mujoco']}", f"gymnasium=={settings['gymnasium']}"])
    MinariStorage.read(minari_root() / dataset_id / "data").update_metadata({FORGE_METADATA_KEY: metadata})
    return dataset_id


def episode_statistics(episodes: list[dict], settings: dict, refs: dict) -> dict:
    returns = np.array([e["rewards"].sum(dtype=np.float64) for e in episodes])
    lengths = np.array([len(e["rewards"]) for e in episodes])
    # the last episode may be cut by the dataset size; D4RL's statistics include it too
    d4rl_lo, d4rl_hi = D4RL_REF_RETURNS[settings["task"]]
    lo, hi = refs["random"]["value"], refs["expert"]["value"]
    return {"transitions": int(lengths.sum()), "episodes": len(episodes),
            "terminal_episodes": int(sum(bool(e["terminations"][-1]) for e in episodes)),
            "episode_length_mean": float(lengths.mean()),
            "return_mean": float(returns.mean()), "return_std": float(returns.std()),
            "return_min": float(returns.min()), "return_max": float(returns.max()),
            "normalized_return_mean_d4rl_refs": float(100 * (returns.mean() - d4rl_lo) / (d4rl_hi - d4rl_lo)),
            "normalized_return_mean_own_refs": float(100 * (returns.mean() - lo) / (hi - lo))}


# --------------------------------------------------------------------------------------------
# the forge


# ------------------------------------------------ the medium run's replay buffer (medium-replay)

def run_dir(task: str, kind: str = "medium") -> Path:
    """The run directory of ``cvp-train-behaviour TASK`` (checkpoints, the replay buffer)."""
    return forge_root() / "behaviour" / f"{task}-{kind}"


def shipped_replay_path(task: str) -> Path:
    """Where a shipped medium policy's replay buffer lies, next to the policy (hopper has one)."""
    return shipped_policy_path(task, "medium").with_suffix(".replay.npz")


def replay_path(task: str, policy_path: str | Path | None = None) -> Path:
    """The replay buffer of the run that made ``task``'s medium policy: the one shipped with the
    policy, else where ``policy_path``'s sidecar says the run wrote it, else the run directory."""
    if policy_path is None and shipped_replay_path(task).is_file():
        return shipped_replay_path(task)
    side = Path(policy_path if policy_path is not None else shipped_policy_path(task, "medium")).with_suffix(".json")
    if side.is_file():
        recorded = Path(json.loads(side.read_text())["replay_file"])
        if recorded.is_file():
            return recorded
    return run_dir(task) / "replay.npz"


def replay_checksum(task: str, policy_path: str | Path | None = None) -> str:
    path = replay_path(task, policy_path)
    if not path.is_file():
        raise FileNotFoundError(
            f"no replay buffer for {task}'s medium run at {path}: medium-replay data is the replay buffer of the "
            f"online SAC run that trained the medium policy (none is shipped for {task}). Make it with: "
            f"cvp-train-behaviour {task}  (it retrains the medium policy and writes the buffer)")
    return hashlib.sha256(path.read_bytes()).hexdigest()


def replay_episodes(task: str, policy_path: str | Path | None = None) -> list[dict]:
    with np.load(replay_path(task, policy_path)) as z:
        return episodes_from_transitions({k: z[k] for k in z.files})


def forge(task: str, kind: str, *, size: int = DEFAULT_SIZE, seed: int = 0, policy_path: str | Path | None = None,
          ref_episodes: int = DEFAULT_REF_EPISODES, progress: bool = True, write_minari_copy: bool = True,
          command: str | None = None) -> Path:
    """Make (or find in the cache) one forged dataset; returns its cache directory."""
    settings = forge_settings(task, kind, size=size, seed=seed, policy_path=policy_path, ref_episodes=ref_episodes)
    work = cache_dir(settings)
    if (work / "metadata.json").is_file():
        if progress:
            print(f"forged/{task}-{kind}-v0 with these settings is already in {work}", file=sys.stderr)
        return work
    t0 = time.perf_counter()
    work.mkdir(parents=True, exist_ok=True)
    with open(work / "settings.json", "w") as fh:
        json.dump(settings, fh, indent=1, sort_keys=True)
    if kind in ("random", "medium", "expert"):
        policy = behaviour_policy(task, kind, seed, policy_path)
        episodes = collect_policy_episodes(settings, policy, work, progress=progress)
        source = {"policy_sha256": settings["policy_sha256"], "policy_info": policy.info,
                  "policy_file": None if kind == "random" else str(policy_path or shipped_policy_path(task, kind))}
    elif kind == "medium-replay":
        episodes = replay_episodes(task, policy_path)
        source = {"replay_sha256": settings["replay_sha256"]}
    else:
        parts = [forge(task, k, size=size, seed=seed + i, ref_episodes=ref_episodes, progress=progress,
                       write_minari_copy=False) for i, k in enumerate(("medium", "expert"))]
        episodes = []
        for p in parts:
            with np.load(p / "transitions.npz") as z:
                episodes += episodes_from_transitions({k: z[k] for k in z.files})
        source = {"parts": [str(p) for p in parts]}
    ref_path = work / "random_reference.json"
    if ref_path.is_file():
        random_ref = json.loads(ref_path.read_text())["value"]
    else:
        if progress:
            print(f"measuring the random reference return ({ref_episodes} episodes of {settings['env_id']})",
                  file=sys.stderr)
        random_ref = uniform_random_return(settings["env_id"], ref_episodes, seed)
        ref_path.write_text(json.dumps({"value": random_ref}))
    refs = {"random": {"value": random_ref,
                       "source": f"measured: mean return of uniform random actions, {ref_episodes} episodes of "
                                 f"{settings['env_id']} (MuJoCo {settings['mujoco']})"},
            "expert": {"value": D4RL_REF_RETURNS[task][1],
                       "source": "d4rl REF_MAX_SCORE (no expert policy forged here)"},
            "d4rl": list(D4RL_REF_RETURNS[task])}
    arrays = validate_arrays(flatten_episodes(episodes))
    np.savez(work / "transitions.npz", **arrays)
    metadata = {"settings": settings, "cache_key": cache_key(settings), "mujoco_version": settings["mujoco"],
                "seed": seed, "command": command or forge_command(task, kind, size, seed,
                                                                   None if policy_path is None else str(policy_path)),
                "argv": sys.argv, "git_commit": provenance.git_commit(), "reference_returns": refs, "source": source,
                "statistics": episode_statistics(episodes, settings, refs)}
    metadata["collect_s"] = time.perf_counter() - t0
    if write_minari_copy:
        if progress:
            print(f"writing the Minari copy ({len(episodes)} episodes; Minari stores each episode as its own "
                  "HDF5 group, so short-episode data takes a while)", file=sys.stderr)
        t1 = time.perf_counter()
        metadata["minari_id"] = write_minari(settings, episodes, metadata)
        metadata["minari_write_s"] = time.perf_counter() - t1
    metadata["wall_time_s"] = time.perf_counter() - t0
    shutil.rmtree(work / "chunks", ignore_errors=True)
    tmp = work / "metadata.json.tmp"
    tmp.write_text(json.dumps(metadata, indent=1, sort_keys=True))
    tmp.replace(work / "metadata.json")  # written last: its presence marks a finished dataset
    if progress:
        st = metadata["statistics"]
        print(f"forged/{task}-{kind}-v0: {st['transitions']} transitions, {st['episodes']} episodes, return "
              f"{st['return_mean']:.1f} ± {st['return_std']:.1f} (normalised {st['normalized_return_mean_d4rl_refs']:.1f} "
              f"with D4RL refs) in {metadata['wall_time_s']:.1f} s -> {work}"
              + (f", Minari id {metadata['minari_id']}" if write_minari_copy else ""), file=sys.stderr)
    return work


def _describe_caches(task: str, kind: str) -> list[str]:
    root = forge_root() / "forged" / f"{task}-{kind}-v0"
    out = []
    for meta in sorted(root.glob("*/metadata.json")) if root.is_dir() else []:
        s = json.loads(meta.read_text())["settings"]
        out.append(f"{meta.parent.name}: size={s['size']} seed={s['seed']} mujoco={s['mujoco']} "
                   f"ref_episodes={s['ref_episodes']}" + (f" policy={s['policy_sha256'][:12]}" if "policy_sha256" in s else ""))
    return out


def load_forged(dataset_id: str, *, size: int = DEFAULT_SIZE, seed: int = 0, policy_path: str | Path | None = None,
                ref_episodes: int = DEFAULT_REF_EPISODES, refs: str = "dataset") -> OfflineDataset:
    """A forged dataset from the flat cache, for exactly these settings (else FileNotFoundError saying how)."""
    task, kind = parse_forged_id(dataset_id)
    if refs not in ("dataset", "d4rl"):
        raise ValueError(f"refs must be 'dataset' (the forged dataset's own) or 'd4rl', got {refs!r}")
    settings = forge_settings(task, kind, size=size, seed=seed, policy_path=policy_path, ref_episodes=ref_episodes)
    work = cache_dir(settings)
    if not (work / "metadata.json").is_file():
        lines = [(f"forged dataset {dataset_id!r} with size={size}, seed={seed}, MuJoCo {settings['mujoco']} "
                  f"is not in {forge_root()} (set $CVP_DATASETS_DIR to use another directory). Make it with:"),
                 f"    {forge_command(task, kind, size, seed, None if policy_path is None else str(policy_path))}"]
        others = _describe_caches(task, kind)
        if others:
            lines.append("Forged with other settings (not used in its place): " + "; ".join(others))
        raise FileNotFoundError("\n".join(lines))
    meta = json.loads((work / "metadata.json").read_text())
    sp = env_spaces(settings["env_id"])
    with np.load(work / "transitions.npz") as z:
        raw = {k: z[k] for k in z.files}
    try:
        arrays = validate_arrays(raw, obs_dim=sp.obs_dim, action_dim=sp.action_dim, action_low=sp.action_low,
                                 action_high=sp.action_high)
    except ValueError as exc:
        raise ValueError(f"forged dataset cache {work / 'transitions.npz'}: {exc}") from None
    if refs == "d4rl":
        (lo, hi), source = D4RL_REF_RETURNS[task], "d4rl"
    else:
        lo, hi = meta["reference_returns"]["random"]["value"], meta["reference_returns"]["expert"]["value"]
        source = f"forged:{dataset_id}@{meta['cache_key']} (random: measured, expert: d4rl)"
    return OfflineDataset(**arrays, env_id=settings["env_id"], ref_min_score=lo, ref_max_score=hi, ref_source=source,
                          provenance={"source": "forged", "path": str(work), **{k: meta[k] for k in (
                              "settings", "cache_key", "mujoco_version", "seed", "command", "git_commit",
                              "reference_returns", "statistics")}, "minari_id": meta.get("minari_id")},
                          name=dataset_id)
