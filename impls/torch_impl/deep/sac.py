"""SAC backbone of CORL's CQL implementation (App. G) with a critic regulariser: CVP-SAC (Alg. 2),
naive SAC (α = 0) and CQL. Every setting: ``impls.common.deep_configs.SACConfig``.

One update, as CORL's ``ContinuousCQL.train`` does it. Every loss is computed from the
parameters at the start of the step, then the optimisers step in CORL's order:

    ã, log π(ã|s) = π(s)                                   (reparametrised, ε ~ N(0, I))
    entropy coefficient:  L_α = -mean(log α · (log π(ã|s) + H̄)),  c = exp(log α)·multiplier
    actor:                L_π = mean(c · log π(ã|s) - min_i Q_i(s, ã))
    target:               y = r + (1 - d) γ min_i Q'_i(s', a'),  a' ~ π(·|s')   (no entropy backup)
    critic i:             L_i = L_B,i + regulariser_i
        cvp:  L_B,i + α/(|B| n) Σ_{s_p ∈ {s, s'}} Σ_{a_p ~ π(·|s_p)} (Q_i(s_p, a_p) - μ_Q)²    (Alg. 2)
        cql:  L_B,i + cql_alpha · (logsumexp-over-sampled-actions - Q_i(s, a))                (CORL)
        none: L_B,i                                                                         (naive SAC)
    step α, then π, then both critics; then Q'_i <- (1 - τ) Q'_i + τ Q_i.

In CORL the actor loss sees c with its graph and Q through the critics' parameters, but those
gradients are discarded (the α and critic optimisers zero them before their own backward), so we
detach both: the same update with less work. Pseudo actions carry no gradient into the actor
(Alg. 2; CORL detaches CQL's sampled actions the same way).

Noise per step, drawn in this order from the agent's generator after the batch indices:
``pi`` (B, d_a) for ã; ``next`` (B, d_a) for a'; cvp: ``pseudo`` (2B, n, d_a) for s then s';
cql: ``cql_random`` (B, n, d_a) uniform in [-1, 1], ``cql_current`` and ``cql_next`` (B, n, d_a).
``update(batch, noise)`` takes them as given, so other frameworks can be checked on the same draws.
"""

from __future__ import annotations

import copy
from typing import ClassVar

import torch

from impls.common.deep_configs import SACConfig  # noqa: F401  (re-exported: the config of this agent)
from impls.torch_impl.deep import regularisers
from impls.torch_impl.deep.base import TorchAgent, soft_update
from impls.torch_impl.deep.networks import StackedCritics, TanhGaussianActor, build_with_seed


class SACAgent(TorchAgent):
    algorithm = "sac_family"
    #: extra options of the actor's and critics' Adam (CORL's defaults here; fast_sac fuses them)
    adam_options: ClassVar[dict] = {}

    def build(self) -> None:
        cfg = self.cfg
        if cfg.regulariser == "cql" and (cfg.cql_lagrange or cfg.cql_max_target_backup):
            raise ValueError("cql_lagrange and cql_max_target_backup are not implemented (CORL's locomotion "
                             "configs set both to false)")

        def networks():
            # CORL builds critic 1, critic 2, then the actor (train() in cql.py)
            critics = StackedCritics(self.obs_dim, self.action_dim, cfg.critic_hidden,
                                     init="corl_orthogonal" if cfg.orthogonal_init else "corl_default")
            actor = TanhGaussianActor(self.obs_dim, self.action_dim, cfg.actor_hidden,
                                      max_action=cfg.max_action, log_std_multiplier=cfg.log_std_multiplier,
                                      log_std_offset=cfg.log_std_offset, log_std_min=cfg.log_std_min,
                                      log_std_max=cfg.log_std_max)
            return critics, actor

        self.critics, self.actor = build_with_seed(self.seed, networks)
        self.target_critics = copy.deepcopy(self.critics)
        for p in self.target_critics.parameters():
            p.requires_grad_(False)
        self.log_alpha = torch.nn.Parameter(torch.zeros(()))           # CORL Scalar(0.0)
        self.target_entropy = (-float(self.action_dim) if cfg.target_entropy is None
                               else float(cfg.target_entropy))
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.actor_lr, **self.adam_options)
        self.critic_opt = torch.optim.Adam(self.critics.parameters(), lr=cfg.critic_lr, **self.adam_options)
        if cfg.alpha_optimizer == "adam":
            self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=cfg.alpha_lr)
        else:
            self.alpha_opt = torch.optim.SGD([self.log_alpha], lr=cfg.alpha_lr)

    def modules(self) -> dict:
        return {"actor": self.actor, "critics": self.critics, "target_critics": self.target_critics,
                "actor_opt": self.actor_opt, "critic_opt": self.critic_opt, "alpha_opt": self.alpha_opt,
                "log_alpha": _ParamHolder(self.log_alpha)}

    def policy_action(self, obs: torch.Tensor) -> torch.Tensor:
        return self.actor.deterministic(obs)

    def explore_action(self, obs: torch.Tensor) -> torch.Tensor:
        return self.actor.sample(obs, self.randn(obs.shape[0], self.action_dim))[0]

    def sample_noise(self, batch_size: int) -> dict:
        cfg, d_a = self.cfg, self.action_dim
        noise = {"pi": self.randn(batch_size, d_a), "next": self.randn(batch_size, d_a)}
        if cfg.regulariser == "cvp":
            noise["pseudo"] = self.randn(2 * batch_size, cfg.n_samples, d_a)
        elif cfg.regulariser == "cql":
            n = cfg.cql_n_actions
            noise["cql_random"] = torch.rand((batch_size, n, d_a), generator=self.gen) * 2.0 - 1.0
            noise["cql_current"] = self.randn(batch_size, n, d_a)
            noise["cql_next"] = self.randn(batch_size, n, d_a)
        return noise

    def update(self, batch: dict, noise: dict | None = None) -> dict:
        cfg = self.cfg
        obs, act, rew = batch["observations"], batch["actions"], batch["rewards"]
        nxt, done = batch["next_observations"], batch["terminals"]
        B = obs.shape[0]
        if noise is None:
            noise = self.sample_noise(B)

        # ---- entropy coefficient and actor losses (at the step's starting parameters)
        new_actions, log_pi = self.actor.sample(obs, noise["pi"])
        if cfg.use_automatic_entropy_tuning:
            alpha_loss = -(self.log_alpha * (log_pi + self.target_entropy).detach()).mean()
            ent_coef = self.log_alpha.exp().detach() * cfg.alpha_multiplier
        else:
            alpha_loss = torch.zeros(())
            ent_coef = torch.tensor(cfg.alpha_multiplier)
        q_new = self.critics(obs, new_actions, detached=True)          # critic grads would be discarded
        policy_loss = (ent_coef * log_pi - torch.min(q_new[0], q_new[1])).mean()

        # ---- critic losses
        q_pred = self.critics(obs, act)                                  # (2, B)
        with torch.no_grad():
            next_actions, next_log_pi = self.actor.sample(nxt, noise["next"])
            q_next = self.target_critics(nxt, next_actions)
            target_q = torch.min(q_next[0], q_next[1])
            if cfg.backup_entropy:
                target_q = target_q - ent_coef * next_log_pi
            y = rew + (1.0 - done) * cfg.gamma * target_q

        diag = {}
        if cfg.regulariser == "cvp":
            with torch.no_grad():                                        # Alg. 2: no gradient into π
                states_p = torch.cat([obs, nxt], 0)                      # S_B = {s, s'}
                a_p, _ = self.actor.sample(states_p, noise["pseudo"])    # (2B, n, d_a)
                if cfg.pseudo_next_eval == "state":                      # CORL-CQL-style: Q(s, a ~ π(·|s'))
                    states_p = torch.cat([obs, obs], 0)
            q_pseudo = self.critics(states_p, a_p).reshape(2, -1)        # (2, 2Bn)
            bellman, reg = regularisers.cvp_critic_loss(
                q_pred, y, q_pseudo, alpha=cfg.alpha, mu_q=self.mu_q, n_samples=cfg.n_samples,
                bellman_reduction=cfg.bellman_reduction)
            diag["q_pseudo_mean"] = q_pseudo.detach().mean()
        elif cfg.regulariser == "cql":
            with torch.no_grad():
                a_cur, logp_cur = self.actor.sample(obs, noise["cql_current"])
                a_nxt, logp_nxt = self.actor.sample(nxt, noise["cql_next"])
            q_rand = self.critics(obs, noise["cql_random"] * cfg.max_action)
            q_cur = self.critics(obs, a_cur)
            q_nxt = self.critics(obs, a_nxt)                             # CORL: Q(s, a ~ π(·|s'))
            td = q_pred - y
            bellman = (td * td).mean(-1) if cfg.bellman_reduction == "mean" else (td * td).sum(-1)
            diff, std = regularisers.cql_penalty(
                q_pred, q_rand, q_cur, q_nxt, logp_cur, logp_nxt, action_dim=self.action_dim,
                importance_sample=cfg.cql_importance_sample, temp=cfg.cql_temp,
                clip_min=cfg.cql_clip_diff_min, clip_max=cfg.cql_clip_diff_max)
            reg = cfg.cql_alpha * diff
            diag["cql_std_q1"] = std[0].detach()
            diag["q_rand_mean"] = q_rand.detach().mean()
        else:
            td = q_pred - y
            bellman = (td * td).mean(-1) if cfg.bellman_reduction == "mean" else (td * td).sum(-1)
            reg = torch.zeros(2)
        critic_loss = (bellman + reg).sum()
        self.apply_steps(alpha_loss, policy_loss, critic_loss.backward)
        diag.update(self.diagnostics(q_pred, bellman, reg, target_q, ent_coef, alpha_loss, log_pi, policy_loss))
        return diag

    def apply_steps(self, alpha_loss, policy_loss, critic_backward) -> None:
        """The optimiser steps in CORL's order: α, actor, critics (``critic_backward()`` fills the
        critics' gradients), then the targets."""
        cfg = self.cfg
        self.alpha_opt.zero_grad(set_to_none=True)
        self.actor_opt.zero_grad(set_to_none=True)
        self.critic_opt.zero_grad(set_to_none=True)
        if cfg.use_automatic_entropy_tuning:
            alpha_loss.backward()
            self.alpha_opt.step()
        policy_loss.backward()
        self.actor_opt.step()
        critic_backward()
        self.critic_opt.step()
        if self.step % cfg.target_update_period == 0:
            soft_update(self.target_critics, self.critics, cfg.tau)

    @staticmethod
    def diagnostics(q_pred, bellman, reg, target_q, ent_coef, alpha_loss, log_pi, policy_loss) -> dict:
        """The Appendix H diagnostics of one update (0-d tensors)."""
        qd = q_pred.detach()
        return {
            "qf1_loss": bellman[0].detach(), "qf2_loss": bellman[1].detach(),
            "reg1_loss": reg[0].detach(), "reg2_loss": reg[1].detach(),
            "q1_mean": qd[0].mean(), "q1_max": qd[0].max(), "q2_mean": qd[1].mean(), "q2_max": qd[1].max(),
            "q_abs_max": qd.abs().max(),
            "target_q_mean": target_q.mean(), "target_q_max": target_q.max(),
            "entropy_coef": ent_coef.detach(), "alpha_loss": alpha_loss.detach(),
            "log_pi": log_pi.detach().mean(), "policy_loss": policy_loss.detach(),
        }


class _ParamHolder:
    """state_dict / load_state_dict for a lone parameter (the entropy coefficient's log α)."""

    def __init__(self, p: torch.nn.Parameter):
        self.p = p

    def state_dict(self):
        return {"value": self.p.detach().clone()}

    def load_state_dict(self, sd):
        with torch.no_grad():
            self.p.copy_(sd["value"])
