"""What every torch deep agent shares: the dataset as tensors, batch sampling from the agent's own
generator, evaluation actions with state normalisation, diagnostics and checkpoint state.

The agent interface the framework-free training loop (``impls.common.training``) drives:

    agent.train_steps(n_steps, log_every) -> list of (step, {diagnostic: float})
    agent.act(observations: np.ndarray) -> np.ndarray      (deterministic, raw env observations)
    agent.state_dict() / agent.load_state_dict(sd)           (everything a resume needs)
    agent.step                                               (updates done so far)

Randomness: one ``torch.Generator`` per agent, seeded with the run's seed, draws the batch
indices and then the update's noise, in a fixed order per step, so a resumed run repeats the
uninterrupted one exactly (same thread count).
"""

from __future__ import annotations

import math

import numpy as np
import torch

from impls.common.preprocess import Prepared

F32 = torch.float32


class TorchAgent:
    """Base class; subclasses set up networks/optimisers in ``build`` and implement ``update``."""

    algorithm = "?"

    def __init__(self, cfg, data: Prepared, seed: int):
        self.cfg = cfg
        self.seed = int(seed)
        self.data = data
        self.obs_dim = data.observations.shape[1]
        self.action_dim = data.actions.shape[1]
        self.tensors = {
            "observations": torch.as_tensor(data.observations, dtype=F32),
            "actions": torch.as_tensor(data.actions, dtype=F32),
            "rewards": torch.as_tensor(data.rewards, dtype=F32),
            "next_observations": torch.as_tensor(data.next_observations, dtype=F32),
            "terminals": torch.as_tensor(data.terminals, dtype=F32),
        }
        self.n = len(data)
        self.state_mean = torch.as_tensor(data.state_mean, dtype=F32)
        self.state_std = torch.as_tensor(data.state_std, dtype=F32)
        self.mu_q = float(data.mu_q)
        self.gen = torch.Generator().manual_seed(self.seed)
        self.step = 0
        self.build()

    # ---- to implement
    def build(self) -> None:
        raise NotImplementedError

    def update(self, batch: dict, noise: dict | None = None) -> dict:
        raise NotImplementedError

    def policy_action(self, obs: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def modules(self) -> dict:
        """name -> nn.Module or optimiser (anything with state_dict / load_state_dict)."""
        raise NotImplementedError

    # ---- shared
    def sample_batch(self) -> dict:
        """A minibatch of ``batch_size`` indices drawn with replacement (CORL), or, for a config with
        ``full_batch`` set (App. D's naive TD3, the agent audit), the whole dataset."""
        if getattr(self.cfg, "full_batch", False):
            return dict(self.tensors)
        idx = torch.randint(self.n, (self.cfg.batch_size,), generator=self.gen)
        return {k: v[idx] for k, v in self.tensors.items()}

    def randn(self, *shape) -> torch.Tensor:
        return torch.randn(shape, generator=self.gen, dtype=F32)

    def train_steps(self, n_steps: int, log_every: int) -> list[tuple[int, dict]]:
        logs = []
        for _ in range(n_steps):
            self.step += 1
            diag = self.update(self.sample_batch())
            if self.step % log_every == 0:
                logs.append((self.step, {k: float(v) for k, v in diag.items()}))
        return logs

    @torch.no_grad()
    def act(self, observations: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """Actions for raw environment observations (normalised with the dataset's statistics).
        ``deterministic=False`` samples from a stochastic actor with the agent's generator
        (online data collection); deterministic agents ignore it."""
        obs = torch.as_tensor(np.atleast_2d(observations), dtype=F32)
        obs = (obs - self.state_mean) / self.state_std
        action = self.policy_action(obs) if deterministic else self.explore_action(obs)
        return action.numpy().astype(np.float64)

    @torch.no_grad()
    def q_values(self, observations: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """min_i Q_i(s, a) for raw observations (the value the actor maximises); (N,)."""
        obs = (torch.as_tensor(np.atleast_2d(observations), dtype=F32) - self.state_mean) / self.state_std
        q = self.critics(obs, torch.as_tensor(np.atleast_2d(actions), dtype=F32))
        return torch.min(q[0], q[1]).numpy().astype(np.float64)

    def explore_action(self, obs: torch.Tensor) -> torch.Tensor:
        return self.policy_action(obs)

    @classmethod
    def for_online(cls, obs_dim: int, action_dim: int, cfg, seed: int, **kw):
        """An agent with no dataset (identity state normalisation), to be trained with
        ``update(batch)`` on batches from an online replay buffer."""
        return cls(cfg, online_data(obs_dim, action_dim, cfg), seed, **kw)

    def state_dict(self) -> dict:
        return {"step": self.step, "gen": self.gen.get_state(),
                **{name: m.state_dict() for name, m in self.modules().items()}}

    def load_state_dict(self, sd: dict) -> None:
        self.step = int(sd["step"])
        self.gen.set_state(sd["gen"])
        for name, m in self.modules().items():
            m.load_state_dict(sd[name])

    def parameters_numpy(self) -> dict[str, np.ndarray]:
        """Every network parameter as NumPy (for exact-resume and cross-framework checks)."""
        out = {}
        for name, m in self.modules().items():
            if isinstance(m, torch.nn.Module):
                for k, v in m.state_dict().items():
                    out[f"{name}.{k}"] = v.detach().cpu().numpy().copy()
        return out


class AdaptiveAlpha:
    """α of Alg. 2 by dual ascent (ours; App. H leaves "an automated tuning of α" open).

    The constraint, from the data: the mean Q at the pseudo actions, above μ_Q, stays below the
    data's mean discounted return-to-go above μ_Q -- the actor's out-of-data actions are on average
    worth no more than the data's own behaviour -- g = mean(Q(s_p, a_p)) - μ_Q <= b = RTG - μ_Q.
    After each update, log α <- log α + η (g - b) / V with V = max|r| / (1 - γ) (the value scale, so
    that η = ``adaptive_alpha_lr`` does not depend on the reward units), clipped to
    [log 1e-8, log 1e2]: α grows while the critic overvalues the pseudo actions and decays while it
    does not. Off (``adaptive_alpha`` False): α stays the config's. ``value`` is the α the next
    update uses; ``state_dict`` keeps it across a resume.
    """

    LOG_MIN, LOG_MAX = math.log(1e-8), math.log(1e2)

    def __init__(self, cfg, data: Prepared):
        self.on = bool(getattr(cfg, "adaptive_alpha", False))
        self.lr = float(getattr(cfg, "adaptive_alpha_lr", 1e-3))
        if self.on and not cfg.alpha > 0:
            raise ValueError("adaptive_alpha starts from alpha and moves log(alpha): set alpha > 0 (e.g. 1e-4)")
        self.value = float(cfg.alpha)          # exactly the config's until a dual step moves it
        self.bound = float(data.mean_return_to_go) - float(data.mu_q)
        self.scale = max(float(data.value_scale), 1e-12)
        self.mu_q = float(data.mu_q)

    def step(self, q_pseudo_mean: float) -> None:
        """One dual step from this update's mean Q at the pseudo actions (no-op when off)."""
        if self.on:
            excess = (float(q_pseudo_mean) - self.mu_q) - self.bound
            log_alpha = min(max(math.log(self.value) + self.lr * excess / self.scale, self.LOG_MIN), self.LOG_MAX)
            self.value = math.exp(log_alpha)

    def state_dict(self) -> dict:
        return {"value": self.value}

    def load_state_dict(self, sd: dict) -> None:
        self.value = float(sd["value"])


def online_data(obs_dim: int, action_dim: int, cfg) -> Prepared:
    """The stand-in dataset of an agent trained online: one zero transition, identity state
    normalisation, no reward scaling, μ_Q the config's (0 for "rp"), no |Q| bound."""
    mu_q = getattr(cfg, "mu_q", 0.0)
    return Prepared(observations=np.zeros((1, obs_dim), np.float32),
                    actions=np.zeros((1, action_dim), np.float32), rewards=np.zeros(1, np.float32),
                    next_observations=np.zeros((1, obs_dim), np.float32),
                    terminals=np.zeros(1, np.float32), state_mean=np.zeros(obs_dim, np.float32),
                    state_std=np.ones(obs_dim, np.float32), reward_scale=1.0, reward_shift=0.0,
                    mu_q=0.0 if isinstance(mu_q, str) else float(mu_q), q_bound=float("inf"))


def soft_update(target: torch.nn.Module, source: torch.nn.Module, tau: float) -> None:
    """Polyak averaging θ' <- (1 - τ) θ' + τ θ (CORL soft_update), as one fused lerp."""
    with torch.no_grad():
        torch._foreach_lerp_(list(target.parameters()), [p.detach() for p in source.parameters()], tau)
