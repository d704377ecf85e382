"""Deep CVP variants under the contract: a critic loss written for networks, audited on a table.

    cvp-audit --critic-loss package.module:FUNCTION [options]

FUNCTION has the signature of the trainers' loss, :func:`impls.torch_impl.deep.regularisers.cvp_critic_loss`
(torch) or :func:`impls.jax_impl.deep.regularisers.cvp_critic_loss` (jax)::

    fn(q_pred, td_target, q_pseudo, *, alpha, mu_q, n_samples, bellman_reduction) -> (bellman, prior)

network outputs in (Q at the batch's (s, a), the TD target, Q at the 2|B|n pseudo pairs), loss
terms out. :func:`critic_loss_variant` wraps it into two contract methods through a tabular
critic Q (a table over S x A; gradients by the function's own framework):

* ``alg2_critic_loss``: Alg. 2 / Eq. 4 on the given batch and pseudo pairs -- ``fn(Q[s, a],
  r + γ_i Q[s', a'], Q[s_p, a_p], bellman_reduction="sum")``, the target keeping its gradient
  (Eq. 4 as a function of Q, as the contract states it); ``(bellman + prior, ∂/∂Q)``.
* ``fit_tabular_q``: the minimiser, nearest μ_Q, of the function's *expected* loss on the whole
  dataset when the pseudo pairs are drawn i.i.d. from ``p_pseudo``, at α/2 (erratum
  ``alg2-normaliser``: Alg. 2 with α is Eq. 4 / Eq. 8 with 2α). For a prior term that sums over
  the pseudo pairs, E[prior] = Σ_j p_j · prior(every pair = j), which is how it is computed, so
  the project's loss gives Eq. 8 exactly and a loss with another normaliser gives Eq. 8 at another
  α (the audit's ``eq:8`` and ``claim:5`` then fail). Minimised by pseudo-inverse Newton steps
  from Q ≡ μ_Q (Hessian by autograd), which for a quadratic loss is the minimiser nearest μ_Q.

Both methods first check their inputs with the contract's validation (``reference.validation``),
as the built-in implementations do. A counter-example of such an audit starts with
:func:`import_lines` (``impl = critic_loss_variant("package.module:FUNCTION")``).
"""

from __future__ import annotations

import importlib
import inspect
import os
import sys

import numpy as np

from reference import validation

#: the audit target of a critic loss: this prefix and the function's import path
PREFIX = "critic-loss="


def is_critic_loss_target(target: str) -> bool:
    return target.startswith(PREFIX)


def import_lines(target: str) -> str:
    """The counter-example's lines that make ``impl`` for a critic-loss target."""
    return (f"from spec_tests.deep_variants import critic_loss_variant\n"
            f"impl = critic_loss_variant({target[len(PREFIX):]!r})")


def load_function(path: str, option: str):
    """The function at ``package.module:FUNCTION`` (the current directory importable); ValueError
    naming ``option`` for a malformed path, a missing attribute or one that is not callable."""
    if ":" not in path:
        raise ValueError(f"{option} {path!r}: use package.module:FUNCTION")
    module_name, attr = path.split(":", 1)
    cwd = os.getcwd()
    if cwd not in sys.path and "" not in sys.path:
        sys.path.insert(0, cwd)
    module = importlib.import_module(module_name)
    fn = getattr(module, attr, None)
    if fn is None:
        raise ValueError(f"{option} {path!r}: module {module_name!r} has no function {attr!r}")
    if not callable(fn):
        raise ValueError(f"{option} {path!r}: {attr!r} is not a function")
    return fn


def _load_function(path: str):
    fn = load_function(path, "--critic-loss")
    params = inspect.signature(fn).parameters
    missing = [k for k in ("alpha", "mu_q", "n_samples") if k not in params]
    if len(params) < 3 or missing:
        raise ValueError(f"--critic-loss {path!r}: expected fn(q_pred, td_target, q_pseudo, *, alpha, mu_q, "
                         f"n_samples, bellman_reduction), the signature of regularisers.cvp_critic_loss; "
                         f"{'missing ' + ', '.join(missing) if missing else 'fewer than 3 positional arguments'}")
    return fn


def _framework_of(fn) -> str:
    """"torch" or "jax": the framework whose arrays ``fn`` computes with -- the one its module imports;
    for an array-agnostic module (operators only, as the jax trainer's loss) the one its package
    path names ("jax" in it: jax), else torch."""
    module = inspect.getmodule(fn)
    names = {getattr(v, "__name__", "").split(".")[0] for v in vars(module).values() if inspect.ismodule(v)}
    names |= {getattr(v, "__module__", "").split(".")[0] for v in vars(module).values() if callable(v)}
    if "jax" in names and "torch" not in names:
        return "jax"
    if "torch" in names:
        return "torch"
    return "jax" if "jax" in fn.__module__ else "torch"


def critic_loss_variant(path: str):
    """The contract object (``alg2_critic_loss``, ``fit_tabular_q``) of the critic loss at ``path``."""
    fn = _load_function(path)
    framework = _framework_of(fn)
    return (_TorchCriticLoss if framework == "torch" else _JaxCriticLoss)(fn, path)


def _gammas(terminals, gamma: float) -> np.ndarray:
    return np.where(np.asarray(terminals, dtype=bool).reshape(-1), 0.0, float(gamma))   # Eq. 1's γ_i


def _int(x) -> np.ndarray:
    return np.asarray(x, dtype=np.int64).reshape(-1)


def _newton_nearest(value_grad_hess, q0: np.ndarray, *, max_iter: int = 20, rtol: float = 1e-13) -> np.ndarray:
    """Pseudo-inverse Newton steps from q0: for a convex quadratic the minimiser nearest q0 (the
    steps have no component along the directions the loss does not see)."""
    q = q0.copy()
    _, _, hess = value_grad_hess(q)
    w, v = np.linalg.eigh(0.5 * (hess + hess.T))
    keep = w > q.size * np.finfo(float).eps * max(float(w.max(initial=0.0)), 0.0)
    for _ in range(max_iter):
        _, grad, _ = value_grad_hess(q, hessian=False)
        step = v[:, keep] @ ((v[:, keep].T @ grad) / w[keep])
        q = q - step
        if not np.all(np.isfinite(q)) or np.max(np.abs(step), initial=0.0) <= rtol * (1.0 + np.max(np.abs(q))):
            break
    return q


class _CriticLossVariant:
    """The shared wrapping; the framework subclasses say how to evaluate and differentiate."""

    def __init__(self, fn, path: str):
        self.fn, self.path = fn, path
        self.name = f"critic-loss {path}"

    # Alg. 2 / Eq. 4
    def alg2_critic_loss(self, q, states, actions, rewards, next_states, terminals, next_actions,
                         pseudo_states, pseudo_actions, *, n_samples, gamma, alpha, mu_q):
        validation.check_alg2_critic_loss(q, states, actions, rewards, next_states, terminals, next_actions,
                                          pseudo_states, pseudo_actions, n_samples=n_samples, gamma=gamma,
                                          alpha=alpha, mu_q=mu_q)
        q = np.asarray(q, dtype=np.float64)
        idx = (_int(states), _int(actions), _int(next_states), _int(next_actions), _int(pseudo_states),
               _int(pseudo_actions))
        rew, gam = np.asarray(rewards, dtype=np.float64).reshape(-1), _gammas(terminals, gamma)

        def loss(table, xp):
            s, a, s2, a2, sp, ap = idx
            bellman, prior = self.fn(table[s, a], xp.asarray(rew) + xp.asarray(gam) * table[s2, a2], table[sp, ap],
                                     alpha=float(alpha), mu_q=float(mu_q), n_samples=int(n_samples),
                                     bellman_reduction="sum")
            return bellman + prior

        value, grad, _ = self._value_grad_hess(loss, q, hessian=False)
        result = float(value), grad.reshape(q.shape)
        validation.check_finite_result("alg2_critic_loss", result, q=q, rewards=rewards, mu_q=mu_q, alpha=alpha)
        return result

    # Eq. 8 (App. E, Claim 5): the expected Alg. 2 loss over pseudo pairs drawn from p_pseudo, at α/2
    def fit_tabular_q(self, states, actions, rewards, next_states, terminals, policy, p_pseudo, *,
                      gamma, alpha, mu_q):
        validation.check_fit_tabular_q(states, actions, rewards, next_states, terminals, policy, p_pseudo,
                                       gamma=gamma, alpha=alpha, mu_q=mu_q)
        p = np.asarray(p_pseudo, dtype=np.float64)
        shape = p.shape
        s, a, s2 = _int(states), _int(actions), _int(next_states)
        a2 = np.asarray(policy, dtype=np.int64)[s2]
        rew, gam = np.asarray(rewards, dtype=np.float64).reshape(-1), _gammas(terminals, gamma)
        n_pairs = 2 * max(len(s), 1)                # 2|B|n pseudo pairs with n = 1 (S_B = {s, s'})
        flat_p = p.reshape(-1)

        def loss(flat, xp):
            table = flat.reshape(shape)
            if len(s):
                q_pred, target = table[s, a], xp.asarray(rew) + xp.asarray(gam) * table[s2, a2]
            else:                                   # no data: one pair at μ_Q with zero TD error, prior only
                q_pred = target = xp.zeros(1) + float(mu_q)
            bellman, prior = self._expected_terms(flat, q_pred, target, xp, flat_p, n_pairs, alpha=float(alpha) / 2,
                                                  mu_q=float(mu_q))
            return bellman + prior

        q0 = np.full(p.size, float(mu_q))
        flat = _newton_nearest(lambda q, hessian=True: self._value_grad_hess(loss, q, hessian=hessian), q0)
        return flat.reshape(shape)


    def _expected_terms(self, flat, q_pred, target, xp, weights, n_pairs: int, *, alpha: float, mu_q: float):
        """(Bellman term, E[prior]) with E[prior] = Σ_j p_j prior(every pseudo pair = j): one call with a
        leading axis over j (the trainers' losses broadcast leading axes), else one call per j."""
        js = np.flatnonzero(weights)
        kw = dict(alpha=alpha, mu_q=mu_q, n_samples=1, bellman_reduction="sum")
        try:
            bellman, prior = self.fn(xp.zeros((len(js), 1)) + q_pred[None, :],
                                     xp.zeros((len(js), 1)) + target[None, :],
                                     flat[js][:, None] + xp.zeros((1, n_pairs)), **kw)
            if tuple(prior.shape) == (len(js),) and tuple(bellman.shape) == (len(js),):
                return bellman[0], (xp.asarray(weights[js]) * prior).sum()
        except (TypeError, ValueError, IndexError, RuntimeError):
            pass
        total = 0.0
        for j in js:
            bellman, prior = self.fn(q_pred, target, xp.zeros(n_pairs) + flat[j], **kw)
            total = total + float(weights[j]) * prior
        return bellman, total


class _TorchCriticLoss(_CriticLossVariant):
    def _value_grad_hess(self, loss, q, hessian=True):
        import torch

        t = torch.as_tensor(q, dtype=torch.float64).clone().requires_grad_(True)
        value = loss(t, _TorchNamespace)
        (grad,) = torch.autograd.grad(value, t, create_graph=hessian)
        if not hessian:
            return float(value.detach()), grad.detach().numpy(), None
        rows = [torch.autograd.grad(grad.reshape(-1)[i], t, retain_graph=True, allow_unused=True)[0]
                for i in range(t.numel())]
        hess = np.stack([np.zeros(t.numel()) if r is None else r.detach().numpy().reshape(-1) for r in rows])
        return float(value.detach()), grad.detach().numpy(), hess


class _TorchNamespace:
    """The few array constructors the wrapping needs, for torch."""

    @staticmethod
    def asarray(x):
        import torch

        return torch.as_tensor(x, dtype=torch.float64)

    @staticmethod
    def zeros(shape, dtype=None):
        import torch

        return torch.zeros(shape, dtype=torch.float64)


class _JaxCriticLoss(_CriticLossVariant):
    def _value_grad_hess(self, loss, q, hessian=True):
        import jax
        import jax.numpy as jnp

        import impls.jax_impl  # noqa: F401  (turns on float64 before any array is made)

        f = lambda t: loss(t, jnp)  # noqa: E731
        x = jnp.asarray(q, dtype=jnp.float64)
        cached = getattr(self, "_jitted", None)
        if (cached is None or cached[0] is not loss) and not hessian:    # one gradient: not worth compiling
            value, grad = jax.value_and_grad(f)(x)
            return float(value), np.asarray(grad), None
        if cached is None or cached[0] is not loss:    # Newton's loop: compiled once per fit
            cached = self._jitted = (loss, jax.jit(jax.value_and_grad(f)), jax.jit(jax.hessian(f)))
        value, grad = cached[1](x)
        hess = np.asarray(cached[2](x)).reshape(q.size, q.size) if hessian else None
        return float(value), np.asarray(grad), hess
