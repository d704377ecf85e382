"""Naive offline TD3 of App. D: a configuration of the one deep TD3 agent
(:class:`impls.torch_impl.deep.td3.TD3Agent`, trained by :func:`impls.common.training.train`).

Paper, App. D: 50,000 training steps of full-batch gradient descent, the CVP agent's actor
(MLP 2 x 256), an equivalent critic, default TD3 hyperparameters -- target soft-update
coefficient τ = 0.005, target policy noise 0.2 clipped at 0.5, policy (and target) updates
every 2 critic updates -- and Adam with learning rate 3e-4 for actor and critic. The paper
reports that, with no regularisation towards the data, actor and critic losses diverge; the
loss histories are recorded (every ``log_every`` steps) so that a run shows whether they do.

:class:`NaiveTD3Config` is ``TD3Config`` (CORL's / Fujimoto's TD3, whose defaults are App. D's
values above) with ``regulariser="none"``, ``alpha=0`` (the ``td3`` algorithm) and two settings
of App. D's: ``full_batch=True`` (every update on all N transitions, no index draw) and
``normalize_states=False`` (the caller gives the states the actor sees: the mountain car's
inputs are the ones the CVP actor sees, impls.experiments.gp.actor_input_transform). The update
itself -- twin critics, target smoothing, delayed actor and target updates, CORL's network
initialisation and Adam -- is TD3Agent's, the same update CVP-TD3 and TD3+BC use.

Besides the trainer's diagnostics (critic losses MSE(Q_i, y), actor loss -mean Q_1(s, π(s)), Q
statistics), every ``log_every`` updates the evaluator records, at the dataset's states, mean Q_1
on the data's (s, a) (``q_mean``, ``q_abs_data`` = mean |Q_1|) and at the current actor's actions
(``q_policy_mean``, ``q_abs_policy``): whether values diverge where the data has no support.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from impls.common.deep_configs import RunConfig, TD3Config, to_dict
from impls.common.training import train
from impls.data.offline import OfflineDataset


@dataclass
class NaiveTD3Config(TD3Config):
    """App. D's naive TD3 (defaults of TD3Config = App. D's "default TD3 hyperparameters")."""

    regulariser: str = "none"          # naive: no CVP or BC term (the td3 algorithm)
    alpha: float = 0.0                 # naive
    full_batch: bool = True            # paper (App. D): full-batch gradient descent
    normalize_states: bool = False     # ours: the caller passes the actor's inputs


@dataclass
class TD3Result:
    """Outcome of :func:`train_td3_naive`: the trained agent (``policy`` maps the states given to
    training, (M, d_s) -> (M, d_a)), the loss and value histories (arrays keyed ``step``,
    ``critic_loss`` (MSE(Q1, y) + MSE(Q2, y)), ``actor_loss``, ``q_mean``, ``q_abs_data``,
    ``q_abs_policy``, ``q_policy_mean``), the settings and the training wall time."""

    agent: object
    history: dict
    steps: int
    wall_time_s: float
    resumed_from_step: int
    config: dict = field(default_factory=dict)

    def policy(self, states: np.ndarray) -> np.ndarray:
        return self.agent.act(np.array(states, dtype=np.float64))


def app_d_config(gamma: float, **overrides) -> NaiveTD3Config:
    """App. D's TD3 at discount ``gamma``; ``overrides`` change TD3Config fields (a sensitivity variant:
    ``actor_lr``, ``critic_lr``, ``policy_noise``, ``actor_hidden``/``critic_hidden``, ...). The older
    names ``lr_actor``, ``lr_critic`` and ``hidden`` (both networks) are accepted."""
    renamed = {"lr_actor": "actor_lr", "lr_critic": "critic_lr", "policy_delay": "policy_freq"}
    changes = {}
    for key, value in overrides.items():
        if key == "hidden":
            changes["actor_hidden"] = changes["critic_hidden"] = tuple(value)
        else:
            changes[renamed.get(key, key)] = value
    fields = {f.name for f in dataclasses.fields(NaiveTD3Config)}
    unknown = sorted(set(changes) - fields)
    if unknown:
        raise ValueError(f"unknown TD3 setting(s) {unknown}; valid: {sorted(fields)}")
    return dataclasses.replace(NaiveTD3Config(gamma=float(gamma)), **changes)


def _q1_statistics(agent) -> dict:
    """Q_1 at the dataset's (s, a) and at (s, π(s)) (no update; the agent's own tensors)."""
    import torch  # here, not at the top: torch is an optional extra, loaded once an agent exists

    with torch.no_grad():
        obs = (agent.tensors["observations"] - agent.state_mean) / agent.state_std
        q_data = agent.critics(obs, agent.tensors["actions"])[0]
        q_pi = agent.critics(obs, agent.actor(obs))[0]
    return {"q_mean": float(q_data.mean()), "q_abs_data": float(q_data.abs().mean()),
            "q_abs_policy": float(q_pi.abs().mean()), "q_policy_mean": float(q_pi.mean())}


def train_td3_naive(states, actions, rewards, next_states, terminals, gamma: float, steps: int, seed: int,
                    out_dir: str | Path, *, log_every: int = 100, checkpoint_every: int = 5_000,
                    num_threads: int = 1, **overrides) -> TD3Result:
    """Train App. D's naive TD3 on the given transitions (every step uses all N of them) with the deep
    trainer, into ``out_dir`` (config, metrics, checkpoints: rerunning resumes). Returns a TD3Result."""
    s = np.asarray(states, dtype=np.float64)
    a = np.asarray(actions, dtype=np.float64)
    if a.size and np.max(np.abs(a)) > 1.0:
        raise ValueError("actions must lie in [-1, 1] (the actor's tanh output range)")
    n = len(s)
    data = OfflineDataset(observations=s, actions=a, rewards=np.asarray(rewards, dtype=np.float64),
                          next_observations=np.asarray(next_states, dtype=np.float64),
                          terminals=np.asarray(terminals, dtype=np.float64), timeouts=np.zeros(n),
                          name="gp/naive_td3_inputs", provenance={"source": "impls.experiments.td3_naive"})
    cfg = app_d_config(gamma, **overrides)
    run_cfg = RunConfig(steps=int(steps), seed=int(seed), log_every=int(log_every), eval_every=int(log_every),
                        eval_episodes=0, checkpoint_every=int(checkpoint_every), num_threads=int(num_threads),
                        progress=False, divergence_stop=False)
    result = train("td3", cfg, run_cfg, data, Path(out_dir), echo=lambda m: None, evaluator=_q1_statistics)
    out = Path(out_dir)
    train_recs = {}
    for line in (out / "metrics.jsonl").read_text().splitlines():
        m = json.loads(line)
        if m["kind"] == "train":
            train_recs[m["step"]] = m
    evals = {ev["step"]: ev for ev in result.evals}
    steps_logged = sorted(set(train_recs) & set(evals))
    history = {"step": np.array(steps_logged, dtype=np.int64),
               "critic_loss": np.array([train_recs[k]["train/qf1_loss"] + train_recs[k]["train/qf2_loss"]
                                        for k in steps_logged]),
               "actor_loss": np.array([train_recs[k]["train/actor_loss"] for k in steps_logged])}
    for key in ("q_mean", "q_abs_data", "q_abs_policy", "q_policy_mean"):
        history[key] = np.array([evals[k][key] for k in steps_logged])
    config = {"algorithm": "td3 (App. D: NaiveTD3Config)", **to_dict(cfg), "steps": int(steps), "seed": int(seed),
              "log_every": int(log_every), "n_transitions": n}
    return TD3Result(agent=result.agent, history=history, steps=int(steps), wall_time_s=float(result.wall_s),
                     resumed_from_step=int(result.resumed_from), config=config)
