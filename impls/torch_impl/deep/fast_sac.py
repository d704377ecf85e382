"""The fastest faithful PyTorch CVP-SAC update (issue 8): ``update_path = "fused"`` (float32),
``"fused_bf16"`` (the pseudo-data pass's hidden layers in bfloat16, for AMX units) or ``"bf16"``
(every hidden layer in bfloat16).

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
* Adam runs as torch's fused kernel (``fused=True``), the same rule as the faithful update's
  multi-tensor Adam up to the order of floating-point operations.
* ``fused_bf16``: the pseudo pass's hidden layers (forward and backward matrix products) run in
  bfloat16 with float32 accumulation (oneDNN on AMX); its output layer, the Bellman term, the
  actor, the targets and every optimiser stay float32. Rounding touches only the prior term's
  value and gradient (relative 2^-8 per hidden activation); the evidence that training is
  unchanged is ``benchmarks/precision_check.py`` (learning curves and Appendix H diagnostics
  of 3 seeds on a MuJoCo dataset made on the fly, against the float32 path).
* ``bf16``: also the actor's and the critics' hidden layers in the Bellman term, the actor loss
  and the target (``hidden_dtype`` of the networks, autograd through the casts), and the pseudo
  pass's output layer with μ_Q folded into its float32 bias (Q - μ_Q rounded once, relative to
  itself). Every output layer of the Bellman term, the actor and the target stays float32, so
  Q(s, a), the TD target y and Q - y are never rounded to bfloat16 -- only the activations that
  feed them (relative 2^-8 each). Master weights, optimiser states, losses, log-probabilities and
  the targets' Polyak averages stay float32. 99.8% of the update's FLOPs then run in bfloat16. Its
  evidence is the same check (``--path bf16``).

In float64 the hand-written backward equals autograd's to rounding (tests/test_fast_sac.py).
Only the CVP regulariser is fused; ``sac`` (α = 0) and ``cql`` fall back to the faithful update.
"""

from __future__ import annotations

import math
from typing import ClassVar

import torch
import torch.nn.functional as F

from impls.torch_impl.deep import regularisers
from impls.torch_impl.deep.sac import SACAgent

UPDATE_PATHS = ("faithful", "fused", "fused_bf16", "bf16")
HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)
LOG_2 = math.log(2.0)


def squashed_sample(mean: torch.Tensor, log_std: torch.Tensor, eps: torch.Tensor, max_action: float):
    """TanhGaussianActor.sample from precomputed μ, log σ (the same formula, networks.py)."""
    if eps.dim() == 3:
        mean, log_std = mean.unsqueeze(1), log_std.unsqueeze(1)
    u = mean + torch.exp(log_std) * eps
    log_prob = (-0.5 * eps * eps - log_std - HALF_LOG_2PI - 2.0 * (LOG_2 - u - F.softplus(-2.0 * u))).sum(-1)
    return max_action * torch.tanh(u), log_prob


def _linear_pointwise_runs() -> bool:
    """Whether oneDNN's fused bfloat16 linear (``mkldnn._linear_pointwise``) runs on this CPU, with
    a bfloat16 and with a float32 bias. It exists in every x86 build of torch but needs AVX512-BF16
    or AMX to create its kernel; elsewhere (e.g. AVX2-only CPUs) it raises at the first call, and
    the bf16 paths use addmm in bfloat16 instead (the same accumulation; the bias rounded first)."""
    if not (getattr(torch.backends, "mkldnn", None) and torch.backends.mkldnn.is_available()
            and hasattr(torch.ops.mkldnn, "_linear_pointwise")):
        return False
    h, w = torch.ones(2, 8, dtype=torch.bfloat16), torch.ones(4, 8, dtype=torch.bfloat16)
    try:
        torch.ops.mkldnn._linear_pointwise(h, w, torch.ones(4, dtype=torch.bfloat16), "relu", [], "")
        torch.ops.mkldnn._linear_pointwise(h, w[:1], torch.ones(1), "none", [], "")
    except RuntimeError:
        return False
    return True


_HAS_LINEAR_POINTWISE = _linear_pointwise_runs()


@torch.no_grad()
def pseudo_forward(weights, biases, x: torch.Tensor, hidden_dtype: torch.dtype, *, round_output: bool = False,
                   mu_q: float = 0.0):
    """Stacked critics on the pseudo rows x (P, d) -> (Q (C, P), acts, h_out).

    weights[l] (C, in, out), biases[l] (C, 1, out); critic by critic (2-d products, which oneDNN
    runs with fused epilogues). Hidden layers compute in ``hidden_dtype``. The output layer:

    * ``round_output=False`` (``fused_bf16``): in the weights' dtype, from the last activation
      converted back (Q is never rounded to bfloat16);
    * ``round_output=True`` (``bf16``): in ``hidden_dtype`` too, with μ_Q folded into its float32
      bias, so that the one rounding to bfloat16 is of Q - μ_Q (the only thing the prior's value and
      gradient use), relative to Q - μ_Q itself -- never of Q before μ_Q is subtracted (with a large
      μ_Q that would lose Q - μ_Q's leading digits). oneDNN adds a float32 bias in float32 before
      it rounds. Saves converting the (P, hidden) activation to float32 per critic.

    ``acts[c][l]`` is critic c's hidden layer l input in ``hidden_dtype`` (acts[c][0] = x, then the
    ReLU outputs); ``h_out[c]`` the output layer's input as the output layer used it."""
    C = weights[0].shape[0]
    rounded = hidden_dtype != weights[0].dtype
    x_h = x.to(hidden_dtype)
    # every critic's hidden weights converted once, (C, out, in) as oneDNN's linear takes them
    w_h = [W.transpose(1, 2).to(hidden_dtype).contiguous() if rounded else W for W in weights[:-1]]
    b_h = [b.to(hidden_dtype) for b in biases[:-1]]
    fold = round_output and rounded and _HAS_LINEAR_POINTWISE
    if fold:
        w_out = weights[-1].transpose(1, 2).to(hidden_dtype).contiguous()        # (C, 1, hidden)
        b_out = (biases[-1] - mu_q).reshape(C, -1)                               # float32: Q - μ_Q
    acts, h_out, q = [], [], []
    for c in range(C):
        h = x_h
        acts_c = [h]
        for W, b in zip(w_h, b_h):
            h = _linear_relu_t(h, W[c], b[c]) if rounded else torch.addmm(b[c], h, W[c]).relu_()
            acts_c.append(h)
        if fold:
            dev = torch.ops.mkldnn._linear_pointwise(h, w_out[c], b_out[c], "none", [], "")
            q.append(dev.squeeze(-1).to(weights[-1].dtype) + mu_q)
            h_out.append(h)
        else:
            h32 = h.to(weights[-1].dtype)
            q.append(torch.addmm(biases[-1][c], h32, weights[-1][c]).squeeze(-1))
            h_out.append(h32)
        acts.append(acts_c)
    return torch.stack(q), acts, h_out


def _linear_relu_t(h: torch.Tensor, W_t: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """relu(h W + b) for one critic's layer, h (P, in) and W given transposed, W_t (out, in).

    In bfloat16 this is oneDNN's matrix product with the bias and the ReLU fused into its epilogue
    (``mkldnn._linear_pointwise``, the kernel torch.compile emits for Linear+ReLU on CPU): the
    same float32 accumulation and single rounding as addmm followed by relu, without two extra
    passes over the (P, out) activation."""
    if _HAS_LINEAR_POINTWISE:
        return torch.ops.mkldnn._linear_pointwise(h, W_t, b.reshape(-1), "relu", [], "")
    return torch.addmm(b, h, W_t.t()).relu_()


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
    w_h = [W.to(hidden_dtype) for W in weights]           # converted once for both critics
    dW = [torch.empty_like(W) for W in weights]
    db = [torch.empty(W.shape[0], 1, W.shape[2], dtype=out_dtype) for W in weights]
    for c in range(C):
        g = grad_q[c].unsqueeze(-1)                                      # (P, 1)
        if h_out[c].dtype == out_dtype:
            torch.mm(h_out[c].t(), g, out=dW[-1][c])
        else:                                                            # the output layer ran rounded
            dW[-1][c] = h_out[c].t() @ g.to(h_out[c].dtype)
        db[-1][c] = g.sum(0, keepdim=True)
        # dL/d(last hidden activation): an outer product, formed in the hidden dtype
        gh = g.to(hidden_dtype) * w_h[-1][c].t()
        for l in range(L - 2, -1, -1):
            gh = torch.ops.aten.threshold_backward(gh, acts[c][l + 1], 0)     # ReLU'
            dW[l][c] = acts[c][l].t() @ gh
            db[l][c] = ones @ gh
            if l > 0:
                gh = gh @ w_h[l][c].t()
    return dW, db


class FastSACAgent(SACAgent):
    """SACAgent with the fused update for the CVP regulariser (see the module docstring)."""

    # Adam as one fused kernel per optimiser (torch's fused=True, also on CPU): the same update rule
    # as the default multi-tensor Adam, to the last bit or so (measured: 6e-8 apart after 20 steps
    # in float32), ~6x faster for the critics' 270k parameters at 3 x 256
    adam_options: ClassVar[dict] = {"fused": True}

    def build(self) -> None:
        super().build()
        path = getattr(self.cfg, "update_path", "fused")
        if path not in UPDATE_PATHS:
            raise ValueError(f"update_path must be one of {list(UPDATE_PATHS)}, got {path!r}")
        self.hidden_dtype = torch.bfloat16 if path in ("fused_bf16", "bf16") else None
        # "bf16": the actor's and the critics' hidden layers everywhere else too (Bellman term,
        # actor loss, target); None keeps those float32
        self.net_dtype = torch.bfloat16 if path == "bf16" else None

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
        hd = self.net_dtype
        mean, log_std = self.actor.mean_log_std(torch.cat([obs, nxt], 0), hidden_dtype=hd)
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
        q_new = self.critics(obs, new_actions, detached=True, hidden_dtype=hd)
        policy_loss = (ent_coef * log_pi - torch.min(q_new[0], q_new[1])).mean()

        # ---- Bellman term (autograd, float32) and the prior term (hand-written backward)
        q_pred = self.critics(obs, act, hidden_dtype=hd)
        with torch.no_grad():
            q_next = self.target_critics(nxt, next_actions, hidden_dtype=hd)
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
            q_pseudo, acts, h_out = pseudo_forward(weights, biases, rows, hidden_dtype,
                                                   round_output=self.net_dtype is not None, mu_q=self.mu_q)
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
