"""IQL as CORL writes it (iql.py; Kostrikov et al. 2022). Settings: ``deep_configs.IQLConfig``.

One update (CORL ``ImplicitQLearning.train``), in this order:

    Q̄ = min_i Q'_i(s, a) (target twin Q),  V(s') from the value net before its update
    value:  L_V = mean |τ - 1(u < 0)| u²,  u = Q̄ - V(s)               (expectile τ = 0.7)
    Q:      L_Q = ½ Σ_i mean (Q_i(s, a) - r - (1 - d) γ V(s'))²; then Q'_i <- Polyak(τ_target)
    actor:  L_π = mean(min(exp(β u), 100) · -log π(a|s))              (β = 3.0), cosine LR decay
"""

from __future__ import annotations

import copy

import torch

from impls.torch_impl.deep.base import TorchAgent, soft_update
from impls.torch_impl.deep.networks import (
    DeterministicActor,
    GaussianActor,
    StackedCritics,
    ValueNetwork,
    build_with_seed,
)


class IQLAgent(TorchAgent):
    algorithm = "iql"

    def __init__(self, cfg, data, seed: int, total_steps: int = 1_000_000):
        self.total_steps = int(total_steps)
        super().__init__(cfg, data, seed)

    def build(self) -> None:
        cfg = self.cfg

        def networks():
            # CORL iql.py: q_network (TwinQ), v_network, actor, in this order (default init)
            q = StackedCritics(self.obs_dim, self.action_dim, cfg.hidden, init="torch_default")
            v = ValueNetwork(self.obs_dim, cfg.hidden)
            if cfg.deterministic_actor:
                actor = DeterministicActor(self.obs_dim, self.action_dim, cfg.hidden, max_action=cfg.max_action)
            else:
                actor = GaussianActor(self.obs_dim, self.action_dim, cfg.hidden, max_action=cfg.max_action,
                                      log_std_min=cfg.log_std_min, log_std_max=cfg.log_std_max)
            return q, v, actor

        self.critics, self.value, self.actor = build_with_seed(self.seed, networks)
        self.target_critics = copy.deepcopy(self.critics)
        for p in self.target_critics.parameters():
            p.requires_grad_(False)
        self.critic_opt = torch.optim.Adam(self.critics.parameters(), lr=cfg.critic_lr)
        self.value_opt = torch.optim.Adam(self.value.parameters(), lr=cfg.value_lr)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.actor_lr)
        self.actor_sched = (torch.optim.lr_scheduler.CosineAnnealingLR(self.actor_opt, self.total_steps)
                            if cfg.actor_cosine_schedule else None)

    def modules(self) -> dict:
        m = {"actor": self.actor, "critics": self.critics, "value": self.value,
             "target_critics": self.target_critics, "actor_opt": self.actor_opt,
             "critic_opt": self.critic_opt, "value_opt": self.value_opt}
        if self.actor_sched is not None:
            m["actor_sched"] = self.actor_sched
        return m

    def policy_action(self, obs: torch.Tensor) -> torch.Tensor:
        return self.actor(obs) if self.cfg.deterministic_actor else self.actor.deterministic(obs)

    def update(self, batch: dict, noise: dict | None = None) -> dict:
        cfg = self.cfg
        obs, act, rew = batch["observations"], batch["actions"], batch["rewards"]
        nxt, done = batch["next_observations"], batch["terminals"]
        with torch.no_grad():
            q_t = self.target_critics(obs, act)
            target_q = torch.min(q_t[0], q_t[1])
            next_v = self.value(nxt)
        # value (expectile regression)
        v = self.value(obs)
        adv = target_q - v
        weight = torch.abs(cfg.expectile - (adv < 0).float())
        value_loss = (weight * adv * adv).mean()
        self.value_opt.zero_grad(set_to_none=True)
        value_loss.backward()
        self.value_opt.step()
        # Q
        y = rew + (1.0 - done) * cfg.gamma * next_v
        q = self.critics(obs, act)
        q_losses = ((q - y) ** 2).mean(-1)
        q_loss = q_losses.sum() / 2.0
        self.critic_opt.zero_grad(set_to_none=True)
        q_loss.backward()
        self.critic_opt.step()
        soft_update(self.target_critics, self.critics, cfg.tau)
        # actor (advantage-weighted regression)
        exp_adv = torch.exp(cfg.temperature * adv.detach()).clamp(max=cfg.exp_adv_max)
        if cfg.deterministic_actor:
            bc_losses = ((self.actor(obs) - act) ** 2).sum(-1)
        else:
            bc_losses = -self.actor.log_prob(obs, act)
        actor_loss = (exp_adv * bc_losses).mean()
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.actor_opt.step()
        if self.actor_sched is not None:
            self.actor_sched.step()
        qd = q.detach()
        return {"value_loss": value_loss.detach(), "qf1_loss": q_losses[0].detach(),
                "qf2_loss": q_losses[1].detach(), "actor_loss": actor_loss.detach(),
                "q1_mean": qd[0].mean(), "q1_max": qd[0].max(), "q_abs_max": qd.abs().max(),
                "v_mean": v.detach().mean(), "adv_mean": adv.detach().mean()}
