"""Behaviour cloning as CORL writes it (any_percent_bc.py with frac = 1): a deterministic tanh actor
regressed onto the dataset's actions, L = mean (π(s) - a)². Settings: ``deep_configs.BCConfig``."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from impls.torch_impl.deep.base import TorchAgent
from impls.torch_impl.deep.networks import DeterministicActor, build_with_seed


class BCAgent(TorchAgent):
    algorithm = "bc"

    def build(self) -> None:
        cfg = self.cfg
        self.actor = build_with_seed(self.seed, lambda: DeterministicActor(
            self.obs_dim, self.action_dim, cfg.hidden, max_action=cfg.max_action))
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.actor_lr)

    def modules(self) -> dict:
        return {"actor": self.actor, "actor_opt": self.actor_opt}

    def policy_action(self, obs: torch.Tensor) -> torch.Tensor:
        return self.actor(obs)

    def update(self, batch: dict, noise: dict | None = None) -> dict:
        loss = F.mse_loss(self.actor(batch["observations"]), batch["actions"])
        self.actor_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.actor_opt.step()
        return {"actor_loss": loss.detach()}
