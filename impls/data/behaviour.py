"""Online SAC for the forge's behaviour policies (D4RL's ``medium``: stopped at about a third of
expert return) and the replay buffer behind ``medium-replay``.

    cvp-train-behaviour hopper                      # -> impls/data/behaviour_policies/hopper-medium.npz
    cvp-train-behaviour walker2d --max-steps 600000 --framework jax

The agent is the project's SAC backbone (impls/torch_impl/deep/sac.py, CORL's CQL backbone; with
``--framework jax`` the same update in impls/jax_impl/deep/sac.py, compiled by XLA) with
no critic regulariser; this module is only the online part D4RL's recipe needs: environment
interaction, a replay buffer, periodic evaluation, stopping at the target return, saving the
policy weights. Settings are standard online SAC (Haarnoja et al. 2018), not the paper's
offline ones: learning rates 3e-4, the entropy term in the target, 2 x 256 networks, 5000
uniform-random steps before the first update, one update per environment step.

Stopping: every ``eval_every`` steps the policy runs ``eval_episodes`` episodes with *sampled*
actions (how the forge will roll it out) and with its mean action; training stops when the
sampled-action mean return reaches ``target_return``, so the medium dataset's return is about the
target. Default (:func:`default_target`): D4RL's medium level for halfcheetah and walker2d (the
normalised score of D4RL's medium datasets, ≈ 40 and ≈ 62, as a return: 4686 and 2848); for hopper
D4RL's expert reference / 3 (1078, the shipped policy's setting; its dataset came out at 44).

Resume: a checkpoint (agent, optimisers, replay buffer, generators, evaluation log) is written
every ``checkpoint_every`` steps to ``$CVP_DATASETS_DIR/behaviour/<task>-medium/`` (safely: the
``impls.common.checkpoints.write_checkpoint``, the previous one kept; a damaged one falls back to it); rerunning
the same command continues from it (a resumed run restarts the episode it was in, so it is not
bit-identical to an uninterrupted one). Changing a setting refuses to resume.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from impls.common import frameworks, provenance
from impls.common.checkpoints import read_checkpoint, write_checkpoint  # digest, temp file, previous kept
from impls.common.cli_text import plain
from impls.common.deep_configs import SACConfig
from impls.data.forge import (  # noqa: F401 -- where the behaviour run writes; the replay buffer's helpers
    replay_checksum,
    replay_episodes,
    replay_path,
    run_dir,
    shipped_replay_path,
)
from impls.data.offline import D4RL_REF_RETURNS
from impls.data.policies import from_parameters, shipped_policy_path
from impls.data.tasks import TASK_ENVS, check_task, env_spaces

#: D4RL's medium datasets' level, normalised (100 (R - random) / (expert - random)), where the target
#: is that level: halfcheetah-medium-v2 ≈ 40, walker2d-medium-v2 ≈ 62 (Fu et al. 2020's tables)
MEDIUM_LEVEL_NORMALISED = {"halfcheetah": 40.0, "walker2d": 62.0}


def default_target(task: str) -> float:
    """The default stopping return: D4RL's medium level as a return (rounded to a whole return), or
    for hopper the expert reference / 3 (the setting its shipped policy was trained with)."""
    random_ret, expert_ret = D4RL_REF_RETURNS[task]
    if task in MEDIUM_LEVEL_NORMALISED:
        return float(round(random_ret + MEDIUM_LEVEL_NORMALISED[task] / 100.0 * (expert_ret - random_ret)))
    return expert_ret / 3.0


@dataclass(frozen=True)
class OnlineSACSettings:
    task: str
    seed: int = 0
    target_return: float | None = None  # None: default_target(task)
    max_steps: int = 1_000_000
    start_steps: int = 5_000            # uniform random actions first (SAC, Haarnoja et al.)
    batch_size: int = 256
    lr: float = 3e-4                    # actor, critics and entropy coefficient
    gamma: float = 0.99
    tau: float = 5e-3
    hidden: tuple = (256, 256)
    eval_every: int = 5_000
    eval_episodes: int = 10
    checkpoint_every: int = 10_000
    framework: str = "torch"            # torch (how the shipped policies were trained) or jax: the same
                                        # update compiled by XLA, ~1.4x the steps/s on one AVX2 core

    def resolved_target(self) -> float:
        return self.target_return if self.target_return is not None else default_target(self.task)

    def as_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["hidden"] = list(self.hidden)
        d["target_return"] = self.resolved_target()
        return d


# --------------------------------------------------------------------------------------------


FRAMEWORKS = ("torch", "jax")


def sac_config(s: OnlineSACSettings):
    """The backbone's config with online-SAC settings: no regulariser, α = 0, no state normalisation,
    entropy in the target."""
    return SACConfig(regulariser="none", alpha=0.0, batch_size=s.batch_size, gamma=s.gamma, tau=s.tau,
                    actor_lr=s.lr, critic_lr=s.lr, alpha_lr=s.lr, backup_entropy=True, actor_hidden=tuple(s.hidden),
                    critic_hidden=tuple(s.hidden), normalize_states=False, reward_normalization="none",
                    use_automatic_entropy_tuning=True, alpha_optimizer="adam", mu_q=0.0)


def make_sac_agent(obs_dim: int, action_dim: int, s: OnlineSACSettings):
    """The project's SAC agent of ``s.framework`` with :func:`sac_config`'s settings: the torch trainer's
    (the training loop's framework entry, ``impls.common.frameworks``) or the jax trainer's
    ``JaxSACAgent`` (one thread: XLA_FLAGS is set here when jax has not started yet)."""
    if s.framework not in FRAMEWORKS:
        raise ValueError(f"framework must be one of {FRAMEWORKS}, got {s.framework!r}")
    cfg = sac_config(s)
    if s.framework == "jax":
        if "jax" not in sys.modules:            # XLA's thread pool is fixed when jax starts
            os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")
        # here, not at the top: jax and torch are optional extras, and jax must start after XLA_FLAGS is set
        from impls.jax_impl.deep.sac import JaxSACAgent
        from impls.torch_impl.deep.base import online_data

        return JaxSACAgent(cfg, online_data(obs_dim, action_dim, cfg), s.seed)
    import torch  # here, not at the top: torch is an optional extra (the jax agent does without it)

    agent = frameworks.framework("torch").make_online_agent("sac", cfg, obs_dim, action_dim, s.seed, s.max_steps)
    torch.set_num_threads(1)
    return agent


def _update(agent, framework: str, batch: dict, rng: np.random.Generator) -> None:
    """One SAC update on a batch of NumPy arrays by ``framework``'s agent (:func:`make_agent`). The torch
    agent draws its own noise (torch's generator, as the shipped policies were trained); the jax agent's
    comes from ``rng``."""
    if framework == "jax":                     # JaxSACAgent
        B, d_a = len(batch["rewards"]), agent.action_dim
        agent.update(batch, {"pi": rng.standard_normal((B, d_a), np.float32),
                             "next": rng.standard_normal((B, d_a), np.float32)})
        return
    import torch  # here, not at the top: torch is an optional extra (the jax agent does without it)

    agent.step += 1
    agent.update({k: torch.from_numpy(v) for k, v in batch.items()})


def export_policy(agent, s: OnlineSACSettings, info: dict | None = None):
    """The agent's actor as a NumPy :class:`~impls.data.policies.TanhGaussianPolicy` (what the forge rolls
    out), from its parameters in torch's naming, which both frameworks' agents give."""
    cfg = sac_config(s)
    return from_parameters(agent.parameters_numpy(), log_std_min=cfg.log_std_min, log_std_max=cfg.log_std_max,
                           max_action=cfg.max_action, info=info)


class ReplayBuffer:
    def __init__(self, capacity: int, obs_dim: int, action_dim: int):
        self.obs = np.zeros((capacity, obs_dim), np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), np.float32)
        self.actions = np.zeros((capacity, action_dim), np.float32)
        self.rewards = np.zeros(capacity, np.float32)
        self.terminals = np.zeros(capacity, np.float32)
        self.timeouts = np.zeros(capacity, np.float32)
        self.n = 0

    def add(self, o, a, r, o2, term, trunc) -> None:
        i = self.n
        self.obs[i], self.actions[i], self.rewards[i], self.next_obs[i] = o, a, r, o2
        self.terminals[i], self.timeouts[i] = float(term), float(trunc and not term)
        self.n += 1

    def arrays(self) -> dict[str, np.ndarray]:
        n = self.n
        return {"observations": self.obs[:n], "actions": self.actions[:n], "rewards": self.rewards[:n],
                "next_observations": self.next_obs[:n], "terminals": self.terminals[:n], "timeouts": self.timeouts[:n]}

    def load(self, arrays: dict) -> None:
        n = len(arrays["rewards"])
        self.obs[:n], self.actions[:n], self.rewards[:n] = arrays["observations"], arrays["actions"], arrays["rewards"]
        self.next_obs[:n], self.terminals[:n], self.timeouts[:n] = (arrays["next_observations"], arrays["terminals"],
                                                                    arrays["timeouts"])
        self.n = n


def _sample_action(agent, framework: str, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    if framework == "jax":                     # JaxSACAgent: its compiled sampler, on the same draws
        # here, not at the top: jax is an optional extra, started only for a jax run (after XLA_FLAGS)
        import jax.numpy as jnp

        from impls.jax_impl.deep.sac import _act_sample

        eps = rng.standard_normal((1, agent.action_dim)).astype(np.float32)
        a = _act_sample(agent.state["actor"], jnp.asarray(obs[None], jnp.float32), jnp.asarray(eps), agent.hp,
                        agent.networks)
        return np.asarray(a[0], np.float32)
    import torch  # here, not at the top: torch is an optional extra (the jax agent does without it)

    with torch.no_grad():
        eps = torch.from_numpy(rng.standard_normal((1, agent.action_dim)).astype(np.float32))
        a, _ = agent.actor.sample(torch.from_numpy(obs[None].astype(np.float32)), eps)
    return a[0].numpy()


def evaluate(policy, env_id: str, episodes: int, seed: int, sampled: bool) -> list[float]:
    """Returns of ``policy`` (a policies.TanhGaussianPolicy) over fresh episodes, own seeds."""
    import gymnasium as gym  # here, not at the top: gymnasium is the optional `envs` extra

    env = gym.make(env_id)
    out = []
    for ep in range(episodes):
        ss = np.random.SeedSequence([seed, 0xE7A1, ep])
        rng = np.random.default_rng(ss)
        obs, _ = env.reset(seed=int(ss.generate_state(1)[0]))
        total, done = 0.0, False
        while not done:
            obs, r, term, trunc, _ = env.step(policy.act(obs, rng if sampled else None))
            total += float(r)
            done = term or trunc
        out.append(total)
    env.close()
    return out


def train(s: OnlineSACSettings, *, out: str | Path | None = None, progress: bool = True,
          command: str | None = None) -> dict:
    """Train until the sampled-action evaluation return reaches the target; returns the run summary."""
    # here, not at the top: gymnasium and torch are optional extras, needed only to train
    import gymnasium as gym
    import torch

    check_task(s.task)
    env_id = TASK_ENVS[s.task]
    sp = env_spaces(env_id)
    work = run_dir(s.task)
    work.mkdir(parents=True, exist_ok=True)
    out = Path(out) if out is not None else shipped_policy_path(s.task, "medium")
    ckpt_path = work / "checkpoint.pt"
    agent = make_sac_agent(sp.obs_dim, sp.action_dim, s)
    buf = ReplayBuffer(s.max_steps, sp.obs_dim, sp.action_dim)
    rng = np.random.default_rng(np.random.SeedSequence([s.seed, 0x0411]))
    state = {"t": 0, "episodes": 0, "evals": [], "wall_s": 0.0, "reached": False}

    def accept(ck, path):
        if ck["settings"] != s.as_dict():
            raise ValueError(f"{path} was made with other settings {ck['settings']}; delete it (or the directory "
                             f"{work}) to start over with {s.as_dict()}")

    ck = read_checkpoint(ckpt_path, required=("settings", "agent", "buffer", "rng", "state"), accept=accept,
                         echo=lambda m: print(m, file=sys.stderr))
    if ck is not None:
        agent.load_state_dict(ck["agent"])
        buf.load(ck["buffer"])
        rng.bit_generator.state = ck["rng"]
        state = ck["state"]
        if progress:
            print(f"resuming {s.task} medium run at step {state['t']} from {ckpt_path}", file=sys.stderr)

    def save_checkpoint():
        write_checkpoint(ckpt_path, {"settings": s.as_dict(), "agent": agent.state_dict(), "buffer": buf.arrays(),
                                     "rng": rng.bit_generator.state, "state": state})

    env = gym.make(env_id)
    obs, _ = env.reset(seed=int(np.random.SeedSequence([s.seed, state["episodes"]]).generate_state(1)[0]))
    ep_return, ep_returns = 0.0, []
    t0 = time.perf_counter() - state["wall_s"]
    last_print = 0.0
    target = s.resolved_target()
    while state["t"] < s.max_steps and not state["reached"]:
        if state["t"] < s.start_steps:
            a = rng.uniform(sp.action_low, sp.action_high).astype(np.float32)
        else:
            a = _sample_action(agent, s.framework, obs, rng)
        nxt, r, term, trunc, _ = env.step(a)
        state["t"] += 1
        if state["t"] == s.max_steps:
            trunc = True
        buf.add(obs, a, r, nxt, term, trunc)
        ep_return += float(r)
        obs = nxt
        if term or trunc:
            ep_returns.append(ep_return)
            ep_return = 0.0
            state["episodes"] += 1
            obs, _ = env.reset(seed=int(np.random.SeedSequence([s.seed, state["episodes"]]).generate_state(1)[0]))
        if state["t"] >= s.start_steps:
            idx = rng.integers(0, buf.n, s.batch_size)
            _update(agent, s.framework, {k: v[idx] for k, v in buf.arrays().items() if k != "timeouts"}, rng)
        if state["t"] % s.eval_every == 0 and state["t"] >= s.start_steps:
            policy = export_policy(agent, s)
            sampled = evaluate(policy, env_id, s.eval_episodes, s.seed, sampled=True)
            mean_act = evaluate(policy, env_id, s.eval_episodes, s.seed, sampled=False)
            state["wall_s"] = time.perf_counter() - t0
            state["evals"].append({"step": state["t"], "wall_s": state["wall_s"],
                                   "return_sampled": float(np.mean(sampled)), "return_sampled_std": float(np.std(sampled)),
                                   "return_mean_action": float(np.mean(mean_act))})
            if progress:
                e = state["evals"][-1]
                print(f"\n{s.task} SAC step {state['t']}: return {e['return_sampled']:.1f} (sampled), "
                      f"{e['return_mean_action']:.1f} (mean action), target {target:.1f}, {state['wall_s']:.0f} s",
                      file=sys.stderr, flush=True)
            if np.mean(sampled) >= target:
                state["reached"] = True
        if state["t"] % s.checkpoint_every == 0 or state["reached"]:
            state["wall_s"] = time.perf_counter() - t0
            save_checkpoint()
        now = time.perf_counter()
        if progress and now - last_print > 5:
            last_print = now
            rate = state["t"] / max(now - t0, 1e-9)
            recent = np.mean(ep_returns[-10:]) if ep_returns else float("nan")
            print(f"\r{s.task} SAC: step {state['t']}/{s.max_steps}, {rate:.0f} steps/s, "
                  f"recent training return {recent:.1f}", end="", file=sys.stderr, flush=True)
    env.close()
    state["wall_s"] = time.perf_counter() - t0
    if buf.n and buf.terminals[buf.n - 1] == 0:
        buf.timeouts[buf.n - 1] = 1.0       # the run's last, unfinished episode ends the replay data
    save_checkpoint()
    np.savez(work / "replay.npz", **buf.arrays())
    summary = {"task": s.task, "env_id": env_id, "settings": s.as_dict(), "reached_target": state["reached"],
               "steps": state["t"], "episodes": state["episodes"], "wall_time_s": state["wall_s"],
               "final_eval": state["evals"][-1] if state["evals"] else None, "evals": state["evals"],
               "command": command or f"cvp-train-behaviour {s.task} --seed {s.seed}",
               "replay_file": str(work / "replay.npz"), "replay_transitions": int(buf.n)}
    import mujoco  # here, not at the top: mujoco is the optional `mujoco` extra

    summary.update({"mujoco": mujoco.__version__, "torch": torch.__version__, "git_commit": provenance.git_commit(),
                    "torch_threads": torch.get_num_threads(), "framework": s.framework})
    if s.framework == "jax":
        import jax  # here, not at the top: jax is an optional extra, loaded by a jax run only

        summary.update({"jax": jax.__version__, "xla_flags": os.environ.get("XLA_FLAGS", "")})
    policy = export_policy(agent, s, info={"kind": "medium", "trained_by": "impls/data/behaviour.py",
                                                 **{k: summary[k] for k in ("task", "steps", "command", "final_eval")}})
    if state["reached"]:
        policy.save(out)
        summary["policy_file"] = str(out)
        summary["policy_sha256"] = policy.checksum()
        out.with_suffix(".json").write_text(json.dumps(summary, indent=1))
    (work / "summary.json").write_text(json.dumps(summary, indent=1))
    if progress:
        print(f"\n{s.task}: {'reached' if state['reached'] else 'did NOT reach'} the target {target:.1f} after "
              f"{state['t']} steps, {state['wall_s']:.0f} s" + (f"; policy -> {out}" if state["reached"] else ""),
              file=sys.stderr)
    return summary


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="cvp-train-behaviour", description=plain(__doc__),
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("task", choices=sorted(TASK_ENVS), help="the locomotion task whose behaviour policy to train")
    p.add_argument("--seed", type=int, default=0, help="the run's seed (default: 0)")
    p.add_argument("--target-return", type=float, default=None, help="stop at this sampled-action return "
                   "(default: D4RL's medium level; hopper: expert reference / 3)")
    p.add_argument("--max-steps", type=int, default=OnlineSACSettings.max_steps,
                   help="environment steps at most, if the target return is not reached first "
                        f"(default: {OnlineSACSettings.max_steps})")
    p.add_argument("--eval-every", type=int, default=OnlineSACSettings.eval_every,
                   help="environment steps between the evaluations that test the target return "
                        f"(default: {OnlineSACSettings.eval_every})")
    p.add_argument("--framework", choices=FRAMEWORKS, default=OnlineSACSettings.framework,
                   help="torch (default: torch, how the shipped policies were trained) or jax (the same update "
                        "compiled by XLA: ~1.4x the steps/s on one core)")
    p.add_argument("--out", default=None, help="policy file (default: the shipped location)")
    p.add_argument("--quiet", action="store_true", help="no progress lines (default: off)")
    return p


def main(argv: list[str] | None = None) -> int:
    p = build_parser()
    args = p.parse_args(argv)
    s = OnlineSACSettings(args.task, seed=args.seed, target_return=args.target_return, max_steps=args.max_steps,
                          eval_every=args.eval_every, framework=args.framework)
    cmd = "cvp-train-behaviour " + " ".join(sys.argv[1:] if argv is None else argv)
    try:
        summary = train(s, out=args.out, progress=not args.quiet, command=cmd)
    except (FileNotFoundError, ValueError) as exc:
        print(f"cvp-train-behaviour: error: {exc}", file=sys.stderr)
        return 2
    return 0 if summary["reached_target"] else 1


if __name__ == "__main__":
    sys.exit(main())
