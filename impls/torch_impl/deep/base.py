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

import numpy as np
import torch

from impls.common.preprocess import Prepared, online_data

F32 = torch.float32


class TorchAgent:
    """Base class; subclasses set up networks/optimisers in ``build`` and implement ``update``."""

    algorithm = "?"

    def __init__(self, cfg, data: Prepared, seed: int):
        self.cfg = cfg
        self.seed = int(seed)
        self.data = data                  # Prepared: μ_Q (after reward preprocessing) is data.mu_q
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


def soft_update(target: torch.nn.Module, source: torch.nn.Module, tau: float) -> None:
    """Polyak averaging θ' <- (1 - τ) θ' + τ θ (CORL soft_update), as one fused lerp."""
    with torch.no_grad():
        torch._foreach_lerp_(list(target.parameters()), [p.detach() for p in source.parameters()], tau)
