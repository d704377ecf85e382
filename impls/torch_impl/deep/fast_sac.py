"""The fastest faithful PyTorch CVP-SAC update (issue 8): ``update_path = "fused"`` (float32) or
``"fused_bf16"`` (the pseudo-data pass's hidden layers in bfloat16, for AMX units).

The same update as :class:`impls.torch_impl.deep.sac.SACAgent` (Alg. 2 on CORL's SAC backbone,
every loss at the step's starting parameters, optimisers in CORL's order), computed with less
work. What changes, and why it is the same function:

* One actor pass on cat(s, s') serves ã ~ π(·|s) (with gradient), a' ~ π(·|s') and the pseudo
  actions of S_B = {s, s'} (both without gradient, Alg. 2): the faithful update runs the actor on
  s, s' and cat(s, s') separately (4|B| rows instead of 2|B|).
* The pseudo-data pass (2|B|n state-action pairs through both stacked critics: 88% of an update's
  FLOPs) is differentiated by hand instead of by autograd. Its loss α/(|B|n) Σ (Q - μ_Q)² has
  dL/dQ = 2 α/(|B|n) (Q - μ_Q), so the backward pass is three batched matrix products per layer
  with the ReLU masks applied in place: no autograd graph, no saved fp32 copies. These gradients
  are added to the Bellman term's autograd gradients before the critic optimiser steps.
* ``fused_bf16``: the pseudo pass's hidden layers (forward and backward matrix products) run in
  bfloat16 with float32 accumulation (oneDNN on AMX); its output layer, the Bellman term, the
  actor, the targets and every optimiser stay float32. Rounding touches only the prior term's
  value and gradient (relative 2^-8 per hidden activation); the evidence that training is
  unchanged is ``benchmarks/precision_check.py`` (learning curves and Appendix H diagnostics
  of 3 seeds on a MuJoCo dataset made on the fly, against the float32 path).

In float64 the hand-written backward equals autograd's to rounding (tests/test_fast_sac.py).
Only the CVP regulariser is fused; ``sac`` (α = 0) and ``cql`` fall back to the faithful update.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from impls.torch_impl.deep import regularisers
from impls.torch_impl.deep.sac import SACAgent

UPDATE_PATHS = ("faithful", "fused", "fused_bf16")
HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)
LOG_2 = math.log(2.0)


def squashed_sample(mean: torch.Tensor, log_std: torch.Tensor, eps: torch.Tensor, max_action: float):
    """TanhGaussianActor.sample from precomputed μ, log σ (the same formula, networks.py)."""
    if eps.dim() == 3:
        mean, log_std = mean.unsqueeze(1), log_std.unsqueeze(1)
    u = mean + torch.exp(log_std) * eps
    log_prob = (-0.5 * eps * eps - log_std - HALF_LOG_2PI - 2.0 * (LOG_2 - u - F.softplus(-2.0 * u))).sum(-1)
    return max_action * torch.tanh(u), log_prob


def _linear_relu(h: torch.Tensor, W: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """relu(h W + b) for one critic's layer (h (P, in), W (in, out), b (1, out)).

    In bfloat16 this is oneDNN's matrix product with the bias and the ReLU fused into its epilogue
    (``mkldnn._linear_pointwise``, the kernel torch.compile emits for Linear+ReLU on CPU): the
    same float32 accumulation and single rounding as addmm followed by relu, without two extra
    passes over the (P, out) activation."""
    if h.dtype == torch.bfloat16 and _HAS_LINEAR_POINTWISE:
        return torch.ops.mkldnn._linear_pointwise(h, W.t().contiguous(), b.reshape(-1), "relu", [], "")
    return torch.addmm(b, h, W).relu_()


_HAS_LINEAR_POINTWISE = bool(getattr(torch.backends, "mkldnn", None) and torch.backends.mkldnn.is_available()
                             and hasattr(torch.ops.mkldnn, "_linear_pointwise"))


@torch.no_grad()
def pseudo_forward(weights, biases, x: torch.Tensor, hidden_dtype: torch.dtype):
    """Stacked critics on the pseudo rows x (P, d) -> (Q (C, P), acts, h_out).

    weights[l] (C, in, out), biases[l] (C, 1, out); critic by critic (2-d products, which oneDNN
    runs with fused epilogues). Hidden layers compute in ``hidden_dtype``; the output layer in
    the weights' dtype (Q - μ_Q must not be rounded to bfloat16: with a large μ_Q the difference
    would lose its leading digits). ``acts[c][l]`` is critic c's hidden layer l input in
    ``hidden_dtype`` (acts[c][0] = x, then the ReLU outputs); ``h_out[c]`` its last hidden
    activation in the weights' dtype (the output layer's input)."""
    C = weights[0].shape[0]
    x_h = x.to(hidden_dtype)
    acts, h_out, q = [], [], []
    for c in range(C):
        h = x_h
        acts_c = [h]
        for W, b in zip(weights[:-1], biases[:-1]):
            h = _linear_relu(h, W[c].to(hidden_dtype), b[c].to(hidden_dtype))
            acts_c.append(h)
        h32 = h.to(weights[-1].dtype)
        q.append(torch.addmm(biases[-1][c], h32, weights[-1][c]).squeeze(-1))
        acts.append(acts_c)
        h_out.append(h32)
    return torch.stack(q), acts, h_out


@torch.no_grad()
def pseudo_backward(weights, acts, h_out, grad_q: torch.Tensor, hidden_dtype: torch.dtype):
    """Gradients of Σ_c Σ_p grad_q[c, p] Q_c(x_p) w.r.t. every weight and bias (backprop by hand).

    ``acts``, ``h_out``: from :func:`pseudo_forward`. ReLU'(z) = [relu(z) > 0] is applied by aten's
    own ReLU backward (``threshold_backward``). Bias gradients Σ_p (dL/dz_p) are products with a
    ones row (a matrix-vector product, no reduction with a dtype conversion). Returns
    ([dW_l (C, in, out)], [db_l (C, 1, out)]) in the weights' dtype."""
    out_dtype = weights[-1].dtype
    L = len(weights)
    C, P = grad_q.shape
    ones = torch.ones(1, P, dtype=hidden_dtype)
    dW = [[None] * C for _ in range(L)]
    db = [[None] * C for _ in range(L)]
    for c in range(C):
        g = grad_q[c].unsqueeze(-1)                                      # (P, 1)
        dW[-1][c] = h_out[c].t() @ g
        db[-1][c] = g.sum(0, keepdim=True)
        # dL/d(last hidden activation): an outer product, made directly in the hidden dtype
        gh = g.to(hidden_dtype) @ weights[-1][c].to(hidden_dtype).t()
        for l in range(L - 2, -1, -1):
            gh = torch.ops.aten.threshold_backward(gh, acts[c][l + 1], 0)     # ReLU'
            dW[l][c] = (acts[c][l].t() @ gh).to(out_dtype)
            db[l][c] = (ones @ gh).to(out_dtype)
            if l > 0:
                gh = gh @ weights[l][c].to(hidden_dtype).t()
    return [torch.stack(d) for d in dW], [torch.stack(d) for d in db]


class FastSACAgent(SACAgent):
    """SACAgent with the fused update for the CVP regulariser (see the module docstring)."""

    def build(self) -> None:
        super().build()
        path = getattr(self.cfg, "update_path", "fused")
        if path not in UPDATE_PATHS:
            raise ValueError(f"update_path must be one of {list(UPDATE_PATHS)}, got {path!r}")
        self.hidden_dtype = torch.bfloat16 if path == "fused_bf16" else None

    def update(self, batch: dict, noise: dict | None = None) -> dict:
        cfg = self.cfg
        if cfg.regulariser != "cvp":
            return super().update(batch, noise)
        obs, act, rew = batch["observations"], batch["actions"], batch["rewards"]
        nxt, done = batch["next_observations"], batch["terminals"]
        B = obs.shape[0]
        if noise is None:
            noise = self.sample_noise(B)

        # ---- one actor pass on cat(s, s'): ã for the actor and α (with gradient), a' and pseudo actions
        mean, log_std = self.actor.mean_log_std(torch.cat([obs, nxt], 0))
        new_actions, log_pi = squashed_sample(mean[:B], log_std[:B], noise["pi"], self.actor.max_action)
        mean_d, log_std_d = mean.detach(), log_std.detach()
        with torch.no_grad():
            next_actions, next_log_pi = squashed_sample(mean_d[B:], log_std_d[B:], noise["next"],
                                                        self.actor.max_action)
            a_p, _ = squashed_sample(mean_d, log_std_d, noise["pseudo"], self.actor.max_action)  # (2B, n, d_a)

        if cfg.use_automatic_entropy_tuning:
            alpha_loss = -(self.log_alpha * (log_pi + self.target_entropy).detach()).mean()
            ent_coef = self.log_alpha.exp().detach() * cfg.alpha_multiplier
        else:
            alpha_loss = torch.zeros((), dtype=obs.dtype)
            ent_coef = torch.tensor(cfg.alpha_multiplier, dtype=obs.dtype)
        q_new = self.critics(obs, new_actions, detached=True)
        policy_loss = (ent_coef * log_pi - torch.min(q_new[0], q_new[1])).mean()

        # ---- Bellman term (autograd, float32) and the prior term (hand-written backward)
        q_pred = self.critics(obs, act)
        with torch.no_grad():
            q_next = self.target_critics(nxt, next_actions)
            target_q = torch.min(q_next[0], q_next[1])
            if cfg.backup_entropy:
                target_q = target_q - ent_coef * next_log_pi
            y = rew + (1.0 - done) * cfg.gamma * target_q
            states_p = torch.cat([obs, obs], 0) if cfg.pseudo_next_eval == "state" else torch.cat([obs, nxt], 0)
            n = cfg.n_samples
            rows = torch.cat([states_p.unsqueeze(1).expand(-1, n, -1), a_p], -1).reshape(-1, states_p.shape[1] + a_p.shape[-1])
            weights = [W.detach() for W in self.critics.weights]
            biases = [b.detach() for b in self.critics.biases]
            hidden_dtype = self.hidden_dtype or weights[0].dtype
            q_pseudo, acts, h_out = pseudo_forward(weights, biases, rows, hidden_dtype)
        # Alg. 2's loss from the one source of truth; its gradient w.r.t. the pseudo Q values (the
        # prior's dL/dQ = 2α/(|B|n)(Q - μ_Q)) by autograd at the Q level, then backpropagated by hand
        q_pseudo.requires_grad_(True)
        bellman, reg = regularisers.cvp_critic_loss(q_pred, y, q_pseudo, alpha=cfg.alpha, mu_q=self.mu_q,
                                                    n_samples=n, bellman_reduction=cfg.bellman_reduction)
        (grad_q_pseudo,) = torch.autograd.grad(reg.sum(), q_pseudo)
        dW, db = pseudo_backward(weights, acts, h_out, grad_q_pseudo, hidden_dtype)

        def critic_backward():                   # Bellman grads by autograd, prior grads by hand
            bellman.sum().backward()
            with torch.no_grad():
                for p, g in zip(self.critics.weights, dW):
                    p.grad.add_(g)
                for p, g in zip(self.critics.biases, db):
                    p.grad.add_(g)

        self.apply_steps(alpha_loss, policy_loss, critic_backward)
        return {"q_pseudo_mean": q_pseudo.detach().mean(),
                **self.diagnostics(q_pred, bellman, reg, target_q, ent_coef, alpha_loss, log_pi, policy_loss)}
