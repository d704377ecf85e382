"""TD3 backbone (CORL td3_bc.py = Fujimoto et al.'s TD3) with the CVP prior term (CVP-TD3, App. F),
none (naive offline TD3) or the BC term (TD3+BC). Settings: ``impls.common.deep_configs.TD3Config``.

One update (CORL's ``TD3_BC.train``):

    a' = clip(π'(s') + clip(N(0, σ²), -c, c), -max_action, max_action)      (target smoothing)
    y  = r + (1 - d) γ min_i Q'_i(s', a')
    critic i: L_B,i  [+ α/(|B| n) Σ_{s_p ∈ {s, s'}} Σ_{a_p = π(s_p) + σ_a z} (Q_i(s_p, a_p) - μ_Q)²   (cvp)]
    step the critics; every ``policy_freq`` steps:
        actor: -λ mean Q_1(s, π(s)) + bc_alpha>0 ? mean (π(s) - a)² : 0,  λ = bc_alpha / mean|Q_1| (TD3+BC)
               or -mean Q_1(s, π(s)) (TD3, CVP-TD3)
        soft-update the target actor and both target critics (τ).

Full batch (``full_batch`` in the config, App. D's naive TD3 on the GP experiments' small datasets:
``impls.experiments.td3_naive.NaiveTD3Config``): every update uses every transition once, no index
draw. Pseudo actions use the current actor, with no gradient; Alg. 2 does not clip them to the action
box and neither do we (σ_a: ours, TD3Config.sigma_a). Noise per step after the batch indices:
``target`` (B, d_a) standard normal; cvp: ``pseudo`` (2B, n, d_a).
"""

from __future__ import annotations

import copy

import torch
import torch.nn.functional as F

from impls.torch_impl.deep import regularisers
from impls.torch_impl.deep.base import TorchAgent, soft_update
from impls.torch_impl.deep.networks import DeterministicActor, StackedCritics, build_with_seed


class TD3Agent(TorchAgent):
    algorithm = "td3_family"

    def build(self) -> None:
        cfg = self.cfg

        def networks():
            # CORL td3_bc.py builds the actor first, then critic 1 and critic 2 (default init)
            actor = DeterministicActor(self.obs_dim, self.action_dim, cfg.actor_hidden, max_action=cfg.max_action)
            critics = StackedCritics(self.obs_dim, self.action_dim, cfg.critic_hidden, init="torch_default")
            return actor, critics

        self.actor, self.critics = build_with_seed(self.seed, networks)
        self.prior_weight = regularisers.PriorWeight(cfg, self.data)   # Alg. 2's α (the setting alpha; adaptive_alpha)
        self.target_actor = copy.deepcopy(self.actor)
        self.target_critics = copy.deepcopy(self.critics)
        for p in list(self.target_actor.parameters()) + list(self.target_critics.parameters()):
            p.requires_grad_(False)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.actor_lr)
        self.critic_opt = torch.optim.Adam(self.critics.parameters(), lr=cfg.critic_lr)
        self.last_actor_loss = torch.tensor(float("nan"))

    def modules(self) -> dict:
        out = {"actor": self.actor, "critics": self.critics, "target_actor": self.target_actor,
               "target_critics": self.target_critics, "actor_opt": self.actor_opt, "critic_opt": self.critic_opt}
        if self.prior_weight.adaptive:       # "cvp_alpha": the checkpoint's key (it predates the name)
            out["cvp_alpha"] = self.prior_weight
        return out

    def policy_action(self, obs: torch.Tensor) -> torch.Tensor:
        return self.actor(obs)

    def sample_noise(self, batch_size: int) -> dict:
        noise = {"target": self.randn(batch_size, self.action_dim)}
        if self.cfg.regulariser == "cvp":
            noise["pseudo"] = self.randn(2 * batch_size, self.cfg.n_samples, self.action_dim)
        return noise

    def update(self, batch: dict, noise: dict | None = None) -> dict:
        cfg = self.cfg
        obs, act, rew = batch["observations"], batch["actions"], batch["rewards"]
        nxt, done = batch["next_observations"], batch["terminals"]
        if noise is None:
            noise = self.sample_noise(obs.shape[0])
        m = cfg.max_action
        with torch.no_grad():
            smoothing = (noise["target"] * cfg.policy_noise * m).clamp(-cfg.noise_clip * m, cfg.noise_clip * m)
            next_actions = (self.target_actor(nxt) + smoothing).clamp(-m, m)
            q_next = self.target_critics(nxt, next_actions)
            target_q = torch.min(q_next[0], q_next[1])
            y = rew + (1.0 - done) * cfg.gamma * target_q
        q_pred = self.critics(obs, act)
        diag = {}
        if cfg.regulariser == "cvp":
            with torch.no_grad():
                states_p = torch.cat([obs, nxt], 0)                      # S_B = {s, s'}
                a_p = self.actor(states_p).unsqueeze(1) + cfg.sigma_a * noise["pseudo"]   # π(s_p) + σ_a z
            q_pseudo = self.critics(states_p, a_p).reshape(2, -1)
            bellman, reg = regularisers.cvp_critic_loss(
                q_pred, y, q_pseudo, alpha=self.prior_weight.value, mu_q=self.data.mu_q, n_samples=cfg.n_samples,
                bellman_reduction=cfg.bellman_reduction)
            diag["q_pseudo_mean"] = q_pseudo.detach().mean()
            if self.prior_weight.adaptive:                               # the α this update used
                diag["cvp_alpha"] = torch.tensor(self.prior_weight.value, dtype=torch.float64)
        else:
            td = q_pred - y
            bellman = (td * td).mean(-1) if cfg.bellman_reduction == "mean" else (td * td).sum(-1)
            reg = torch.zeros(2)
        critic_loss = (bellman + reg).sum()
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_opt.step()
        if cfg.regulariser == "cvp":
            self.prior_weight.step(diag["q_pseudo_mean"])                # no-op unless adaptive_alpha

        if self.step % cfg.policy_freq == 0:
            actor_loss = self._actor_loss(obs, act)
            self.actor_opt.zero_grad(set_to_none=True)
            actor_loss.backward()
            self.actor_opt.step()
            soft_update(self.target_critics, self.critics, cfg.tau)
            soft_update(self.target_actor, self.actor, cfg.tau)
            self.last_actor_loss = actor_loss.detach()
        elif not torch.isfinite(self.last_actor_loss):
            # before the first actor step (CORL's: at update policy_freq) the loss at the current
            # weights, so that no diagnostic reads NaN (the divergence check treats NaN as divergence)
            with torch.no_grad():
                self.last_actor_loss = self._actor_loss(obs, act)

        qd = q_pred.detach()
        diag.update({"qf1_loss": bellman[0].detach(), "qf2_loss": bellman[1].detach(),
                     "reg1_loss": reg[0].detach(), "reg2_loss": reg[1].detach(),
                     "q1_mean": qd[0].mean(), "q1_max": qd[0].max(), "q2_mean": qd[1].mean(),
                     "q2_max": qd[1].max(), "q_abs_max": qd.abs().max(),
                     "target_q_mean": target_q.mean(), "target_q_max": target_q.max(),
                     "actor_loss": self.last_actor_loss})
        return diag

    def _actor_loss(self, obs, act):
        """TD3's actor loss, -mean Q_1(s, π(s)) with the critics' current weights; TD3+BC's adds its
        behaviour-cloning term with λ = bc_alpha / mean|Q_1|."""
        pi = self.actor(obs)
        q1 = self.critics(obs, pi, detached=True)[0]
        if self.cfg.bc_alpha > 0:
            lmbda = self.cfg.bc_alpha / q1.abs().mean().detach()         # TD3+BC's λ
            return -lmbda * q1.mean() + F.mse_loss(pi, act)
        return -q1.mean()

    def state_dict(self) -> dict:
        return {**super().state_dict(), "last_actor_loss": self.last_actor_loss}

    def load_state_dict(self, sd: dict) -> None:
        super().load_state_dict(sd)
        self.last_actor_loss = sd["last_actor_loss"]
