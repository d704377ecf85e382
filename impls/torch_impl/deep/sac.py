"""SAC backbone of CORL's CQL implementation (App. G) with a critic regulariser: CVP-SAC (Alg. 2),
naive SAC (α = 0) and CQL. Every setting: ``impls.common.deep_configs.SACConfig``.

Two computations of one update, chosen by ``update_path``:

    SACAgent.update       "faithful": CORL's structure, autograd throughout, float32
    FastSACAgent.update   "fused" (float32), "fused_bf16", "bf16": the same update with fewer passes
                          and the regulariser's sampled-action pass (CVP's pseudo rows, CQL's
                          random / current / next-policy rows) forward and backward by hand; the
                          D4RL profiles run "fused" (impls/experiments/configs/d4rl/quick.yaml,
                          long.yaml), full.yaml "fused_bf16", and the sensitivity profile's
                          precision study "bf16"

The reported path reads in three files: this one (the update, the noise, the optimiser steps), the
networks it calls (``networks.py``: the tanh-Gaussian actor, the stacked critics, the pseudo pass
by hand) and Alg. 2's loss with its prior weight (``regularisers.py``: ``cvp_critic_loss``, the
function the contract's ``alg2_critic_loss`` calls too, and ``PriorWeight``). The settings are
``SACConfig``'s defaults (Table 3 / CORL) with a task's α and μ_Q (Table 4:
``impls/experiments/configs/deep/cvp_sac/<task>.yaml``).

Two α's, two names. Alg. 2's α, the prior weight, is the agent's ``prior_weight`` (a
``regularisers.PriorWeight``: the setting ``alpha``, or adapted with ``adaptive_alpha``), handed to
the loss as its keyword ``alpha`` (the signature ``cvp-audit --critic-loss`` checks); its μ_Q is
``data.mu_q`` (the setting ``mu_q`` after reward preprocessing, ``impls.common.preprocess``).
SAC's entropy coefficient is c = exp(``log_ent_coef``) · alpha_multiplier, stepped by ``ent_opt``:
its settings keep CORL's key names (``alpha_lr``, ``alpha_optimizer``, ``alpha_multiplier``), as
do the checkpoints (``log_alpha``, ``alpha_opt``) and the run files (``alpha_loss``): run
fingerprints hash the settings by name, and checkpoints written before the names changed resume.

One update, step by step. The numbers are those of the ``# step N:`` comments in
``SACAgent.update`` (CORL's order of computation, so steps 1 and 4-6 interleave), in
``FastSACAgent.update`` and in the jax trainer's ``update`` (``impls/jax_impl/deep/sac.py``).
Alg. 2's lines: 1 a batch B from D; 2-3 for every (s, a, r, s') in B and s_p ∈ {s, s'}, n actions
a_p ~ π(·|s_p); 4 S_B = {s, s'}; 5 L = L_B + α/(|B|n) Σ_{s_p ∈ S_B} Σ_{a_p} (Q(s_p, a_p) - μ_Q)².
Every loss is computed from the parameters at the start of the step:

    0. B: |B| = batch_size transitions drawn uniformly (base.py ``sample_batch``; Alg. 2 line 1),
       then the noise from the same generator (``sample_noise``)
    1. ã, log π(ã|s) = π(s) (reparametrised), a' ~ π(·|s'), and n pseudo actions a_p ~ π(·|s_p)
       for every s_p ∈ S_B = {s, s'}, the last two without gradient         (Alg. 2 lines 2-4)
    2. entropy coefficient:  L_c = -mean(ℓ · (log π(ã|s) + H̄)),  c = exp(ℓ)·multiplier, ℓ = log_ent_coef
    3. actor:                L_π = mean(c · log π(ã|s) - min_i Q_i(s, ã))   (critics stopped)
    4. target:               y = r + (1 - d) γ min_i Q'_i(s', a')           (no entropy backup)
    5. critic i, data:       L_B,i = mean_B (Q_i(s, a) - y)²   (Alg. 2's L_B at CORL's scale)
    6. critic i, prior:      α/(|B| n) Σ_{s_p ∈ S_B} Σ_{a_p} (Q_i(s_p, a_p) - μ_Q)²   (Alg. 2 line 5)
         cvp:  as above, α = prior_weight.value; cql: cql_alpha · (logsumexp over sampled actions
         - Q_i(s, a)) (CORL); none: 0 (naive SAC)
    7. step c, then π, then both critics (Adam); then Q'_i <- (1 - τ) Q'_i + τ Q_i  (``apply_steps``);
       then the prior weight's dual step (``prior_weight.step``; a no-op unless ``adaptive_alpha``)
    8. the Appendix H diagnostics (``diagnostics``)

In CORL the actor loss sees c with its graph and Q through the critics' parameters, but those
gradients are discarded (the c and critic optimisers zero them before their own backward), so we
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
from impls.torch_impl.deep import networks, regularisers
from impls.torch_impl.deep.base import TorchAgent, soft_update
from impls.torch_impl.deep.networks import build_with_seed, sac_networks

#: SACConfig.update_path: the faithful update (SACAgent.update) or a fused one (FastSACAgent.update)
UPDATE_PATHS = ("faithful", "fused", "fused_bf16", "bf16")


class SACAgent(TorchAgent):
    algorithm = "sac_family"
    #: extra options of the actor's and critics' Adam (CORL's defaults here; FastSACAgent fuses them)
    adam_options: ClassVar[dict] = {}

    def build(self) -> None:
        cfg = self.cfg
        if cfg.regulariser == "cql" and (cfg.cql_lagrange or cfg.cql_max_target_backup):
            raise ValueError("cql_lagrange and cql_max_target_backup are not implemented (CORL's locomotion "
                             "configs set both to false)")

        def networks():
            # CORL builds critic 1, critic 2, then the actor (train() in cql.py)
            return sac_networks(self.obs_dim, self.action_dim, cfg)   # orthogonal_init, init_scheme

        self.critics, self.actor = build_with_seed(self.seed, networks)
        self.target_critics = copy.deepcopy(self.critics)
        for p in self.target_critics.parameters():
            p.requires_grad_(False)
        # SAC's entropy coefficient c = exp(log_ent_coef) · alpha_multiplier (its settings keep CORL's
        # key names alpha_lr, alpha_optimizer, alpha_multiplier); CORL Scalar(0.0)
        self.log_ent_coef = torch.nn.Parameter(torch.zeros(()))
        self.target_entropy = (-float(self.action_dim) if cfg.target_entropy is None
                               else float(cfg.target_entropy))
        # Alg. 2's prior weight α (the setting alpha; adaptive with adaptive_alpha), beside its loss
        self.prior_weight = regularisers.PriorWeight(cfg, self.data)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.actor_lr, **self.adam_options)
        self.critic_opt = torch.optim.Adam(self.critics.parameters(), lr=cfg.critic_lr, **self.adam_options)
        if cfg.alpha_optimizer == "adam":
            self.ent_opt = torch.optim.Adam([self.log_ent_coef], lr=cfg.alpha_lr)
        else:
            self.ent_opt = torch.optim.SGD([self.log_ent_coef], lr=cfg.alpha_lr)

    def modules(self) -> dict:
        # the checkpoint's keys, which predate the Python names and stay so that every checkpoint
        # resumes: "alpha_opt" / "log_alpha" hold the entropy coefficient's, "cvp_alpha" the prior weight
        out = {"actor": self.actor, "critics": self.critics, "target_critics": self.target_critics,
               "actor_opt": self.actor_opt, "critic_opt": self.critic_opt, "alpha_opt": self.ent_opt,
               "log_alpha": _ParamHolder(self.log_ent_coef)}
        if self.prior_weight.adaptive:       # only then: checkpoints of the other runs keep their contents
            out["cvp_alpha"] = self.prior_weight
        return out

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
        """One update in CORL's order of computation; the steps of the module docstring are marked
        (steps 1 and 4-6 interleave here as in CORL's ``_q_loss``)."""
        cfg = self.cfg
        # step 0: the batch B (drawn by TorchAgent.sample_batch) and the step's noise
        obs, act, rew = batch["observations"], batch["actions"], batch["rewards"]
        nxt, done = batch["next_observations"], batch["terminals"]
        B = obs.shape[0]
        if noise is None:
            noise = self.sample_noise(B)

        # step 1: ã, log π(ã|s) = π(s), reparametrised (a' and the pseudo actions come below)
        new_actions, log_pi = self.actor.sample(obs, noise["pi"])
        # step 2: the entropy coefficient's loss L_c and c (at the step's starting parameters)
        if cfg.use_automatic_entropy_tuning:
            ent_loss = -(self.log_ent_coef * (log_pi + self.target_entropy).detach()).mean()
            ent_coef = self.log_ent_coef.exp().detach() * cfg.alpha_multiplier
        else:
            ent_loss = torch.zeros(())
            ent_coef = torch.tensor(cfg.alpha_multiplier)
        # step 3: the actor's loss, the critics' parameters stopped (their grads would be discarded)
        q_new = self.critics(obs, new_actions, detached=True)
        policy_loss = (ent_coef * log_pi - torch.min(q_new[0], q_new[1])).mean()

        # step 5: Q_i(s, a) for the Bellman term
        q_pred = self.critics(obs, act)                                  # (2, B)
        with torch.no_grad():
            # step 1: a' ~ π(·|s'); step 4: the TD target from the target critics
            next_actions, next_log_pi = self.actor.sample(nxt, noise["next"])
            q_next = self.target_critics(nxt, next_actions)
            target_q = torch.min(q_next[0], q_next[1])
            if cfg.backup_entropy:
                target_q = target_q - ent_coef * next_log_pi
            y = rew + (1.0 - done) * cfg.gamma * target_q

        diag = {}
        if cfg.regulariser == "cvp":
            with torch.no_grad():                                        # Alg. 2: no gradient into π
                # step 1: n pseudo actions a_p ~ π(·|s_p) for every s_p ∈ S_B = {s, s'} (Alg. 2 lines 2-4)
                states_p = torch.cat([obs, nxt], 0)
                a_p, _ = self.actor.sample(states_p, noise["pseudo"])    # (2B, n, d_a)
                if cfg.pseudo_next_eval == "state":                      # CORL-CQL-style: Q(s, a ~ π(·|s'))
                    states_p = torch.cat([obs, obs], 0)
            # steps 5 and 6: L_B and the prior term, Alg. 2 line 5 (regularisers.cvp_critic_loss)
            q_pseudo = self.critics(states_p, a_p).reshape(2, -1)        # (2, 2Bn)
            bellman, reg = regularisers.cvp_critic_loss(
                q_pred, y, q_pseudo, alpha=self.prior_weight.value, mu_q=self.data.mu_q, n_samples=cfg.n_samples,
                bellman_reduction=cfg.bellman_reduction)
            diag["q_pseudo_mean"] = q_pseudo.detach().mean()
            diag["q_pseudo_max"] = q_pseudo.detach()[0].max()
            if self.prior_weight.adaptive:                               # the α this update used
                diag["cvp_alpha"] = torch.tensor(self.prior_weight.value, dtype=torch.float64)
        elif cfg.regulariser == "cql":
            with torch.no_grad():                                        # step 1: CQL's sampled actions
                a_cur, logp_cur = self.actor.sample(obs, noise["cql_current"])
                a_nxt, logp_nxt = self.actor.sample(nxt, noise["cql_next"])
            # step 5: L_B; step 6: CQL's term (CORL), cql_alpha · (logsumexp over sampled actions - Q(s, a))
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
            # step 5: L_B; step 6: no critic term (naive SAC)
            td = q_pred - y
            bellman = (td * td).mean(-1) if cfg.bellman_reduction == "mean" else (td * td).sum(-1)
            reg = torch.zeros(2)
        critic_loss = (bellman + reg).sum()
        # step 7: the optimiser steps (c, π, critics), the targets' Polyak average; the prior weight's dual step
        self.apply_steps(ent_loss, policy_loss, critic_loss.backward)
        if cfg.regulariser == "cvp":
            self.prior_weight.step(diag["q_pseudo_mean"])                # no-op unless adaptive_alpha
        # step 8: the Appendix H diagnostics
        diag.update(self.diagnostics(q_pred, bellman, reg, target_q, ent_coef, ent_loss, log_pi, policy_loss,
                                     q_new))
        return diag

    def apply_steps(self, ent_loss, policy_loss, critic_backward) -> None:
        """The optimiser steps in CORL's order: the entropy coefficient, actor, critics
        (``critic_backward()`` fills the critics' gradients), then the targets."""
        cfg = self.cfg
        self.ent_opt.zero_grad(set_to_none=True)
        self.actor_opt.zero_grad(set_to_none=True)
        self.critic_opt.zero_grad(set_to_none=True)
        if cfg.use_automatic_entropy_tuning:
            ent_loss.backward()
            self.ent_opt.step()
        policy_loss.backward()
        self.actor_opt.step()
        critic_backward()
        self.critic_opt.step()
        if self.step % cfg.target_update_period == 0:
            soft_update(self.target_critics, self.critics, cfg.tau)

    @staticmethod
    def diagnostics(q_pred, bellman, reg, target_q, ent_coef, ent_loss, log_pi, policy_loss, q_new) -> dict:
        """The Appendix H diagnostics of one update (0-d tensors), with ``q_policy_max``: the largest
        min_i Q_i(s, ã) at the actor's sampled actions ã ~ π(·|s) over the batch (where a critic's
        overestimation shows: the data's actions are what the Bellman term fits). The keys are the
        run files' (``alpha_loss`` is the entropy coefficient's loss L_c)."""
        qd = q_pred.detach()
        return {
            "qf1_loss": bellman[0].detach(), "qf2_loss": bellman[1].detach(),
            "reg1_loss": reg[0].detach(), "reg2_loss": reg[1].detach(),
            "q1_mean": qd[0].mean(), "q1_max": qd[0].max(), "q2_mean": qd[1].mean(), "q2_max": qd[1].max(),
            "q_abs_max": qd.abs().max(),
            "target_q_mean": target_q.mean(), "target_q_max": target_q.max(),
            "entropy_coef": ent_coef.detach(), "alpha_loss": ent_loss.detach(),
            "log_pi": log_pi.detach().mean(), "policy_loss": policy_loss.detach(),
            "q_policy_max": torch.min(q_new[0], q_new[1]).detach().max(),
        }


class _ParamHolder:
    """state_dict / load_state_dict for a lone parameter (the entropy coefficient's ``log_ent_coef``)."""

    def __init__(self, p: torch.nn.Parameter):
        self.p = p

    def state_dict(self):
        return {"value": self.p.detach().clone()}

    def load_state_dict(self, sd):
        with torch.no_grad():
            self.p.copy_(sd["value"])


class FastSACAgent(SACAgent):
    """SACAgent with the fused update of the CVP and the CQL regularisers (``update_path`` "fused",
    "fused_bf16", "bf16"): the same function as :meth:`SACAgent.update`, computed with less work.
    What changes, and why it is the same function:

    * One actor pass on cat(s, s') serves ã ~ π(·|s) (with gradient), a' ~ π(·|s') and the sampled
      actions of the regulariser (without gradient, as in the faithful update): CVP's pseudo actions
      of S_B = {s, s'} (Alg. 2); CQL's a ~ π(·|s) and a ~ π(·|s') with their log π. The faithful
      update runs the actor on s, s' and cat(s, s') separately (4|B| rows instead of 2|B|); a row's
      μ(s), log σ(s) do not depend on which other rows share its pass.
    * The regulariser's sampled-action pass (most of an update's FLOPs) runs through both stacked
      critics by hand (:func:`~impls.torch_impl.deep.networks.pseudo_forward`) and is differentiated
      by hand (``pseudo_backward``), with no autograd graph over its rows; the gradient of the loss
      w.r.t. those Q values comes from the regulariser's one source of truth by autograd at the Q
      level, and the backward pass is three matrix products per layer with the ReLU masks applied
      in place. These gradients are added to the Bellman term's autograd gradients before the
      critic optimiser steps.

      - cvp: the 2|B|n pseudo rows (s_p, a_p); the prior α/(|B|n) Σ (Q - μ_Q)² of
        ``regularisers.cvp_critic_loss`` has dL/dQ = 2α/(|B|n) (Q - μ_Q).
      - cql: the 3|B|n rows (s, a) with a uniform in [-max_action, max_action], a ~ π(·|s) and
        a ~ π(·|s') (evaluated at s, as CORL does), in that order per state; the penalty
        cql_alpha · ``regularisers.cql_penalty`` (logsumexp over the sampled Q values, with or
        without importance sampling, minus Q(s, a) of the data, clipped, batch mean). Its gradient
        w.r.t. the sampled Q values (softmax weights · cql_alpha/|B| where the clip is inactive) is
        backpropagated by hand; its gradient through Q(s, a) of the data reaches the critics by
        autograd together with the Bellman term's.
    * Adam runs as torch's fused kernel (``fused=True``), the same rule as the faithful update's
      multi-tensor Adam up to the order of floating-point operations.
    * ``fused_bf16``: the sampled-action pass's hidden layers (forward and backward matrix
      products) run in bfloat16 with float32 accumulation; its output layer, the Bellman term, the
      actor, the targets and every optimiser stay float32. Rounding touches only the regulariser's
      value and gradient (relative 2^-8 per hidden activation); ``benchmarks/precision_check.py``
      compares learning curves and Appendix H diagnostics against the float32 path (for CVP-SAC;
      CQL's bfloat16 paths have only tests/test_fast_cql.py's one-update checks so far).
    * ``bf16``: also the actor's and the critics' hidden layers in the Bellman term, the actor loss
      and the target (``hidden_dtype`` of the networks, autograd through the casts). For cvp also
      the pseudo pass's output layer, with μ_Q folded into its float32 bias (Q - μ_Q rounded once,
      relative to itself). For cql the sampled pass's output layer stays float32: CQL's penalty
      uses differences of Q values (logsumexp - Q(s, a)), which rounding Q itself to bfloat16 would
      lose at large |Q|. Every other output layer stays float32, so Q(s, a), the TD target y and
      Q - y are never rounded to bfloat16 -- only the activations that feed them. Master weights,
      optimiser states, losses, log-probabilities and the targets' Polyak averages stay float32.

    In float64 the hand-written backward equals autograd's to rounding, and the fused update is the
    faithful one (tests/test_fast_sac.py for cvp, tests/test_fast_cql.py for cql). ``sac`` (α = 0,
    regulariser "none") runs :meth:`SACAgent.update`. Every CQL setting SACAgent supports is
    fused (cql_importance_sample true and false, cql_temp, the clip bounds, backup_entropy,
    bellman_reduction); cql_lagrange and cql_max_target_backup are refused by SACAgent.build for
    both paths.
    """

    # Adam as one fused kernel per optimiser (torch's fused=True, also on CPU): the same update rule
    # as the default multi-tensor Adam up to rounding, and much faster for the critics' parameters
    adam_options: ClassVar[dict] = {"fused": True}

    def build(self) -> None:
        super().build()
        path = getattr(self.cfg, "update_path", "fused")
        if path not in UPDATE_PATHS:
            raise ValueError(f"update_path must be one of {list(UPDATE_PATHS)}, got {path!r}")
        # the sampled-action pass's hidden layers in bfloat16 (fused_bf16, bf16); None: the weights' dtype
        self.hidden_dtype = torch.bfloat16 if path in ("fused_bf16", "bf16") else None
        # "bf16": the actor's and the critics' hidden layers everywhere else too (Bellman term,
        # actor loss, target); None keeps those float32
        self.net_dtype = torch.bfloat16 if path == "bf16" else None

    def update(self, batch: dict, noise: dict | None = None) -> dict:
        """One update; the steps are numbered as in the module docstring's walk-through (and as in
        :meth:`SACAgent.update` and the jax ``update``)."""
        cfg = self.cfg
        if cfg.regulariser not in ("cvp", "cql"):
            return super().update(batch, noise)
        cql = cfg.regulariser == "cql"
        # step 0: the batch B (drawn by TorchAgent.sample_batch) and the step's noise
        obs, act, rew = batch["observations"], batch["actions"], batch["rewards"]
        nxt, done = batch["next_observations"], batch["terminals"]
        B = obs.shape[0]
        if noise is None:
            noise = self.sample_noise(B)

        # step 1: one actor pass on cat(s, s'): ã ~ π(·|s) with gradient; a' ~ π(·|s') and the sampled
        #   actions without: cvp: a_p ~ π(·|s_p), s_p ∈ S_B = {s, s'} (Alg. 2 lines 2-4); cql: a ~ π(·|s)
        #   (rows :B) and a ~ π(·|s') (rows B:), n per state, with their log π
        hd = self.net_dtype
        mean, log_std = self.actor.mean_log_std(torch.cat([obs, nxt], 0), hidden_dtype=hd)
        new_actions, log_pi = networks.squashed_sample(mean[:B], log_std[:B], noise["pi"], self.actor.max_action)
        mean_d, log_std_d = mean.detach(), log_std.detach()
        with torch.no_grad():
            next_actions, next_log_pi = networks.squashed_sample(mean_d[B:], log_std_d[B:], noise["next"],
                                                                 self.actor.max_action)
            eps_p = torch.cat([noise["cql_current"], noise["cql_next"]], 0) if cql else noise["pseudo"]
            a_p, logp_p = networks.squashed_sample(mean_d, log_std_d, eps_p, self.actor.max_action)  # (2B, n, d_a)

        # step 2: the entropy coefficient's loss L_c and c
        if cfg.use_automatic_entropy_tuning:
            ent_loss = -(self.log_ent_coef * (log_pi + self.target_entropy).detach()).mean()
            ent_coef = self.log_ent_coef.exp().detach() * cfg.alpha_multiplier
        else:
            ent_loss = torch.zeros((), dtype=obs.dtype)
            ent_coef = torch.tensor(cfg.alpha_multiplier, dtype=obs.dtype)
        # step 3: the actor's loss, the critics' parameters stopped
        q_new = self.critics(obs, new_actions, detached=True, hidden_dtype=hd)
        policy_loss = (ent_coef * log_pi - torch.min(q_new[0], q_new[1])).mean()

        # step 5: Q_i(s, a) for the Bellman term (autograd)
        q_pred = self.critics(obs, act, hidden_dtype=hd)
        with torch.no_grad():
            # step 4: the TD target from the target critics
            q_next = self.target_critics(nxt, next_actions, hidden_dtype=hd)
            target_q = torch.min(q_next[0], q_next[1])
            if cfg.backup_entropy:
                target_q = target_q - ent_coef * next_log_pi
            y = rew + (1.0 - done) * cfg.gamma * target_q
            # step 6a: the sampled rows through both critics, forward by hand. cvp: the 2|B|n pseudo rows
            #   (s_p, a_p); cql: 3n rows per state s: (s, uniform), (s, a ~ π(·|s)), (s, a ~ π(·|s'))
            if cql:
                n = cfg.cql_n_actions
                states_p = obs
                a_rows = torch.cat([noise["cql_random"] * cfg.max_action, a_p[:B], a_p[B:]], 1)   # (B, 3n, d_a)
            else:
                n = cfg.n_samples
                states_p = torch.cat([obs, obs], 0) if cfg.pseudo_next_eval == "state" else torch.cat([obs, nxt], 0)
                a_rows = a_p
            k = a_rows.shape[1]
            rows = torch.cat([states_p.unsqueeze(1).expand(-1, k, -1), a_rows], -1).reshape(
                -1, states_p.shape[1] + a_rows.shape[-1])
            weights = [W.detach() for W in self.critics.weights]
            biases = [b.detach() for b in self.critics.biases]
            hidden_dtype = self.hidden_dtype or weights[0].dtype
            # cql's Q stays float32 (its penalty is a difference of Q values: class docstring)
            q_rows, acts, h_out = networks.pseudo_forward(
                weights, biases, rows, hidden_dtype, round_output=self.net_dtype is not None and not cql,
                mu_q=0.0 if cql else self.data.mu_q)
        q_rows.requires_grad_(True)
        if cql:
            # steps 5 and 6b: L_B and CORL's CQL term from the one source of truth, its gradient w.r.t.
            #   the sampled Q values by autograd at the Q level (its gradient through Q(s, a) of the
            #   data goes with the Bellman term's, by autograd), then step 6c: backpropagated by hand
            q_rand, q_cur, q_nxt = q_rows.reshape(q_rows.shape[0], B, 3, n).unbind(2)   # (C, B, n) each
            td = q_pred - y
            bellman = (td * td).mean(-1) if cfg.bellman_reduction == "mean" else (td * td).sum(-1)
            diff, std = regularisers.cql_penalty(
                q_pred, q_rand, q_cur, q_nxt, logp_p[:B], logp_p[B:], action_dim=self.action_dim,
                importance_sample=cfg.cql_importance_sample, temp=cfg.cql_temp,
                clip_min=cfg.cql_clip_diff_min, clip_max=cfg.cql_clip_diff_max)
            reg = cfg.cql_alpha * diff
            (grad_q_rows,) = torch.autograd.grad(reg.sum(), q_rows, retain_graph=True)
            autograd_loss = (bellman + reg).sum()          # reaches the critics through Q(s, a) only
            extra = {"cql_std_q1": std[0].detach(), "q_rand_mean": q_rand.detach().mean()}
        else:
            # steps 5 and 6b: Alg. 2 line 5 from the one source of truth (L_B and the prior term); the
            #   prior's gradient w.r.t. the pseudo Q values, dL/dQ = 2α/(|B|n)(Q - μ_Q), by autograd at
            #   the Q level, then step 6c: backpropagated through the critics by hand
            bellman, reg = regularisers.cvp_critic_loss(q_pred, y, q_rows, alpha=self.prior_weight.value,
                                                        mu_q=self.data.mu_q, n_samples=n,
                                                        bellman_reduction=cfg.bellman_reduction)
            (grad_q_rows,) = torch.autograd.grad(reg.sum(), q_rows)
            autograd_loss = bellman.sum()
            extra = {"q_pseudo_mean": q_rows.detach().mean(), "q_pseudo_max": q_rows.detach()[0].max()}
            if self.prior_weight.adaptive:                               # the α this update used
                extra["cvp_alpha"] = torch.tensor(self.prior_weight.value, dtype=torch.float64)
        dW, db = networks.pseudo_backward(weights, acts, h_out, grad_q_rows, hidden_dtype)
        critic_params = [*self.critics.weights, *self.critics.biases]

        def critic_backward():                   # Bellman (and Q(s, a)) grads by autograd, sampled rows' by hand
            torch.autograd.backward(autograd_loss, inputs=critic_params)
            with torch.no_grad():
                for p, g in zip(self.critics.weights, dW):
                    p.grad.add_(g)
                for p, g in zip(self.critics.biases, db):
                    p.grad.add_(g)

        # step 7: the optimiser steps (c, π, critics), the targets' Polyak average; the prior weight's dual step
        self.apply_steps(ent_loss, policy_loss, critic_backward)
        if cfg.regulariser == "cvp":
            self.prior_weight.step(extra["q_pseudo_mean"])               # no-op unless adaptive_alpha
        # step 8: the Appendix H diagnostics
        return {**extra, **self.diagnostics(q_pred, bellman, reg, target_q, ent_coef, ent_loss, log_pi,
                                            policy_loss, q_new)}
