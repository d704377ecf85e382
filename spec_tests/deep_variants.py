"""Deep CVP variants under the contract: a critic loss written for networks, audited on a table.

    cvp-audit --critic-loss package.module:FUNCTION [options]

FUNCTION has the signature of the trainers' loss, :func:`impls.torch_impl.deep.regularisers.cvp_critic_loss`
(torch) or :func:`impls.jax_impl.deep.regularisers.cvp_critic_loss` (jax)::

    fn(q_pred, td_target, q_pseudo, *, alpha, mu_q, n_samples, bellman_reduction) -> (bellman, prior)

network outputs in (Q at the batch's (s, a), the TD target, Q at the 2|B|n pseudo pairs), loss
terms out. :func:`critic_loss_variant` wraps it into two contract methods through a tabular
critic Q (a table over S x A; gradients by the function's own framework):

* ``alg2_critic_loss``: Alg. 2 / Eq. 4 on the given batch and pseudo pairs -- ``fn(Q[s, a],
  r + γ_i Q[s', a'], Q[s_p, a_p])``, the target keeping its gradient (Eq. 4 as a function of Q,
  as the contract states it); ``(bellman + prior, ∂/∂Q)``.
* ``fit_tabular_q``: the minimiser, nearest μ_Q, of the function's *expected* loss on the whole
  dataset when the pseudo pairs are drawn i.i.d. from ``p_pseudo``, at α/2 (erratum
  ``alg2-normaliser``: Alg. 2 with α is Eq. 4 / Eq. 8 with 2α). For a prior term that sums over
  the pseudo pairs, E[prior] = Σ_j p_j · prior(every pair = j), which is how it is computed, so
  the project's loss gives Eq. 8 exactly and a loss with another normaliser gives Eq. 8 at another
  α (the audit's ``eq:8`` and ``claim:5`` then fail). Minimised by pseudo-inverse Newton steps
  from Q ≡ μ_Q; the curvature comes from differences of the loss's gradient (the loss is quadratic
  in Q, so they are exact up to rounding, wherever they are taken), never from second derivatives,
  which training does not take either (‖x‖² written as ``vector_norm(x) ** 2`` has a NaN second
  derivative at x = 0, where Q ≡ μ_Q puts every prior deviation).

**Both Bellman reductions.** The trainers call the loss with ``bellman_reduction="mean"`` by
default. ``critic_loss_variant(path, bellman_reduction="mean")`` wraps the same function called
with "mean", at the α that makes it the contract's loss: the "mean" loss at α is (1/|B|) times the
"sum" loss at |B|α, so it is Eq. 8 at 2|B|α where "sum" is Eq. 8 at 2α (:func:`eq8_alpha`, the
relation the agent audit's α_ref states, ``agent_audit.alg2_prior``); the wrapping calls it at
α/|B| and multiplies by |B|. ``cvp-audit --critic-loss`` runs ``eq:4``, ``alg:2``, ``eq:8`` and
``claim:5`` on both (:func:`audit_targets`).

**The twin stack and the target-network reading** (spec_tests/test_deep_critic_loss.py, only for
critic losses): ``loss_terms`` calls the function on arrays as they come, for the (2, |B|) stack
of both critics the trainers pass, against the two rows' 1-D calls (``alg:2``);
``target_network_loss`` and ``fit_target_network`` read the loss with its TD target held fixed, as
target-network training uses it: its gradient is the semi-gradient and its fixed point
``reference.losses.semi_gradient_fixed_point`` (``alg:2-target``). A loss that detaches its TD
target (:meth:`_CriticLossVariant.target_is_detached`) has the semi-gradient as its gradient in
both readings: it fails ``alg:2``'s gradient and Eq. 8's fit under the full-gradient reading and
conforms under the target-network one, which is what the trainers, whose targets come from target
networks under no_grad, compute.

All methods first check their inputs with the contract's validation (``reference.validation``),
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
#: appended to a target: the same loss called with bellman_reduction="mean"
MEAN_SUFFIX = "#mean"
REDUCTIONS = ("sum", "mean")


def is_critic_loss_target(target: str) -> bool:
    return target.startswith(PREFIX)


def parse_target(target: str) -> tuple[str, str]:
    """(import path, Bellman reduction) of a critic-loss target."""
    body = target[len(PREFIX):]
    if body.endswith(MEAN_SUFFIX):
        return body[:-len(MEAN_SUFFIX)], "mean"
    return body, "sum"


def audit_targets(path: str) -> list[str]:
    """The targets ``cvp-audit --critic-loss PATH`` runs the suite on: the loss with each reduction."""
    return [PREFIX + path, PREFIX + path + MEAN_SUFFIX]


def import_lines(target: str) -> str:
    """The counter-example's lines that make ``impl`` for a critic-loss target."""
    path, reduction = parse_target(target)
    extra = "" if reduction == "sum" else f", bellman_reduction={reduction!r}"
    return (f"from spec_tests.deep_variants import critic_loss_variant\n"
            f"impl = critic_loss_variant({path!r}{extra})")


def eq8_alpha(alpha: float, bellman_reduction: str, batch_size: int) -> float:
    """The α of Eq. 4 / Eq. 8 that Alg. 2's loss at ``alpha`` is on a batch of |B| = ``batch_size``
    transitions: 2α with the "sum" Bellman reduction (erratum alg2-normaliser), 2|B|α with "mean"
    (the "mean" loss at α is the "sum" loss at |B|α divided by |B|). ``agent_audit.alg2_prior``'s
    α_ref is this, with the whole dataset as the batch."""
    return (2.0 * batch_size if bellman_reduction == "mean" else 2.0) * float(alpha)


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


def critic_loss_variant(path: str, bellman_reduction: str = "sum"):
    """The contract object (``alg2_critic_loss``, ``fit_tabular_q``) of the critic loss at ``path``,
    called with ``bellman_reduction`` ("sum" or "mean", at the α that makes it the contract's loss)."""
    if bellman_reduction not in REDUCTIONS:
        raise ValueError(f"bellman_reduction {bellman_reduction!r}: use one of {', '.join(REDUCTIONS)}")
    fn = _load_function(path)
    framework = _framework_of(fn)
    return (_TorchCriticLoss if framework == "torch" else _JaxCriticLoss)(fn, path, bellman_reduction)


def variant_for_target(target: str):
    """The contract object of a critic-loss target (``critic-loss=PATH``, ``critic-loss=PATH#mean``)."""
    return critic_loss_variant(*parse_target(target))


def _gammas(terminals, gamma: float) -> np.ndarray:
    return np.where(np.asarray(terminals, dtype=bool).reshape(-1), 0.0, float(gamma))   # Eq. 1's γ_i


def _int(x) -> np.ndarray:
    return np.asarray(x, dtype=np.int64).reshape(-1)


def _curvature(grads_at, q: np.ndarray) -> np.ndarray:
    """The Jacobian ∂g/∂Q (row i: ∂g_i/∂Q) of a gradient g that is affine in Q -- the loss is quadratic in
    Q -- from central differences of g at Q ± h e_j. Exact up to rounding at any Q and any step, so it
    does not depend on where it is taken, and it needs first derivatives only. The step h = 1 + max|Q|
    keeps the rounding of g small against the difference h ∂g/∂Q_j."""
    n = q.size
    step = 1.0 + float(np.max(np.abs(q), initial=0.0))
    shifts = step * np.eye(n)
    g = np.asarray(grads_at(np.concatenate([q[None, :] + shifts, q[None, :] - shifts])), dtype=np.float64)
    return ((g[:n] - g[n:]) / (2.0 * step)).T


def _newton_nearest(grad_at, hess: np.ndarray, q0: np.ndarray, *, max_iter: int = 20,
                    rtol: float = 1e-13) -> np.ndarray:
    """Pseudo-inverse Newton steps from q0: for a convex quadratic the minimiser nearest q0 (the
    steps have no component along the directions the loss does not see)."""
    q = q0.copy()
    w, v = np.linalg.eigh(0.5 * (hess + hess.T))
    keep = w > q.size * np.finfo(float).eps * max(float(w.max(initial=0.0)), 0.0)
    for _ in range(max_iter):
        step = v[:, keep] @ ((v[:, keep].T @ grad_at(q)) / w[keep])
        q = q - step
        if not np.all(np.isfinite(q)) or np.max(np.abs(step), initial=0.0) <= rtol * (1.0 + np.max(np.abs(q))):
            break
    return q


def _fixed_point(grad_at, jac: np.ndarray, q0: np.ndarray, *, max_iter: int = 20, rtol: float = 1e-13) -> np.ndarray:
    """A zero of the affine map g (Jacobian ``jac``, not symmetric: a semi-gradient) from q0, moving only
    the entries g has a component for (the others get no update and keep q0), by least-squares Newton
    steps."""
    q = q0.copy()
    moved = np.any(jac != 0, axis=1) | (grad_at(q) != 0)
    if not moved.any():
        return q
    block = jac[np.ix_(moved, moved)]
    for _ in range(max_iter):
        step = np.linalg.lstsq(block, grad_at(q)[moved], rcond=None)[0]
        q[moved] -= step
        if not np.all(np.isfinite(q)) or np.max(np.abs(step), initial=0.0) <= rtol * (1.0 + np.max(np.abs(q))):
            break
    return q


class _CriticLossVariant:
    """The shared wrapping; the framework subclasses say how to evaluate and differentiate."""

    def __init__(self, fn, path: str, bellman_reduction: str = "sum"):
        self.fn, self.path, self.bellman_reduction = fn, path, bellman_reduction
        self.name = f"critic-loss {path}" + ("" if bellman_reduction == "sum" else
                                             f' (bellman_reduction "{bellman_reduction}")')

    def with_reduction(self, bellman_reduction: str) -> _CriticLossVariant:
        """The same loss called with the other Bellman reduction."""
        return type(self)(self.fn, self.path, bellman_reduction)

    def _terms(self, q_pred, target, q_pseudo, *, alpha: float, batch: int, mu_q: float, n_samples: int):
        """fn's loss at the α that makes it Eq. 8 at ``alpha`` (:func:`eq8_alpha`) for this reduction,
        on the scale of the "sum" loss (×|B| for "mean")."""
        bellman, prior = self.fn(q_pred, target, q_pseudo, alpha=alpha / eq8_alpha(1.0, self.bellman_reduction, batch),
                                 mu_q=float(mu_q), n_samples=int(n_samples), bellman_reduction=self.bellman_reduction)
        return bellman + prior if self.bellman_reduction == "sum" else float(batch) * (bellman + prior)

    # Alg. 2 / Eq. 4
    def _batch_loss(self, q, states, actions, rewards, next_states, terminals, next_actions, pseudo_states,
                    pseudo_actions, *, n_samples, gamma, alpha, mu_q, q_target=None):
        s, a, s2, a2, sp, ap = (_int(states), _int(actions), _int(next_states), _int(next_actions),
                                _int(pseudo_states), _int(pseudo_actions))
        rew, gam = np.asarray(rewards, dtype=np.float64).reshape(-1), _gammas(terminals, gamma)
        fixed = None if q_target is None else np.asarray(q_target, dtype=np.float64)

        def loss(table, xp):
            bootstrap = table[s2, a2] if fixed is None else xp.asarray(fixed[s2, a2])
            return self._terms(table[s, a], xp.asarray(rew) + xp.asarray(gam) * bootstrap, table[sp, ap],
                               alpha=eq8_alpha(alpha, "sum", len(s)), batch=len(s), mu_q=mu_q, n_samples=n_samples)

        return loss

    def alg2_critic_loss(self, q, states, actions, rewards, next_states, terminals, next_actions,
                         pseudo_states, pseudo_actions, *, n_samples, gamma, alpha, mu_q):
        validation.check_alg2_critic_loss(q, states, actions, rewards, next_states, terminals, next_actions,
                                          pseudo_states, pseudo_actions, n_samples=n_samples, gamma=gamma,
                                          alpha=alpha, mu_q=mu_q)
        q = np.asarray(q, dtype=np.float64)
        loss = self._batch_loss(q, states, actions, rewards, next_states, terminals, next_actions, pseudo_states,
                                pseudo_actions, n_samples=n_samples, gamma=gamma, alpha=alpha, mu_q=mu_q)
        value, grad = self._value_grad(loss, q)
        result = float(value), grad.reshape(q.shape)
        validation.check_finite_result("alg2_critic_loss", result, q=q, rewards=rewards, mu_q=mu_q, alpha=alpha)
        return result

    def target_network_loss(self, q, q_target, states, actions, rewards, next_states, terminals, next_actions,
                            pseudo_states, pseudo_actions, *, n_samples, gamma, alpha, mu_q):
        """Alg. 2's loss as target-network training uses it: the TD target r + γ_i Q̄(s', a') from the
        table ``q_target``, held fixed; ``(value, ∂/∂Q)`` -- the gradient is the semi-gradient."""
        validation.check_alg2_critic_loss(q, states, actions, rewards, next_states, terminals, next_actions,
                                          pseudo_states, pseudo_actions, n_samples=n_samples, gamma=gamma,
                                          alpha=alpha, mu_q=mu_q)
        q = np.asarray(q, dtype=np.float64)
        q_target = np.asarray(q_target, dtype=np.float64)
        if q_target.shape != q.shape or not np.all(np.isfinite(q_target)):
            raise ValueError(f"target_network_loss: argument 'q_target' must be a finite table of q's shape {q.shape}; "
                             f"got shape {q_target.shape}")
        loss = self._batch_loss(q, states, actions, rewards, next_states, terminals, next_actions, pseudo_states,
                                pseudo_actions, n_samples=n_samples, gamma=gamma, alpha=alpha, mu_q=mu_q,
                                q_target=q_target)
        value, grad = self._value_grad(loss, q)
        return float(value), grad.reshape(q.shape)

    # Eq. 8 (App. E, Claim 5): the expected Alg. 2 loss over pseudo pairs drawn from p_pseudo, at α/2
    def _dataset_loss(self, states, actions, rewards, next_states, terminals, policy, p_pseudo, *, gamma, alpha,
                      mu_q, target_held_fixed: bool):
        p = np.asarray(p_pseudo, dtype=np.float64)
        shape = p.shape
        s, a, s2 = _int(states), _int(actions), _int(next_states)
        a2 = np.asarray(policy, dtype=np.int64)[s2]
        rew, gam = np.asarray(rewards, dtype=np.float64).reshape(-1), _gammas(terminals, gamma)
        batch = max(len(s), 1)
        n_pairs = 2 * batch                         # 2|B|n pseudo pairs with n = 1 (S_B = {s, s'})
        flat_p = p.reshape(-1)
        stacked = self._stacks_row_by_row(int(np.count_nonzero(flat_p)), batch, n_pairs)

        def loss(flat, xp):
            table = flat.reshape(shape)
            bootstrap = xp.stop(table) if target_held_fixed else table
            if len(s):
                q_pred, target = table[s, a], xp.asarray(rew) + xp.asarray(gam) * bootstrap[s2, a2]
            else:                                   # no data: one pair at μ_Q with zero TD error, prior only
                q_pred = target = xp.zeros(1) + float(mu_q)
            return self._expected_loss(flat, q_pred, target, xp, flat_p, n_pairs, alpha=float(alpha), batch=batch,
                                       mu_q=float(mu_q), stacked=stacked)

        return loss

    def fit_tabular_q(self, states, actions, rewards, next_states, terminals, policy, p_pseudo, *,
                      gamma, alpha, mu_q):
        validation.check_fit_tabular_q(states, actions, rewards, next_states, terminals, policy, p_pseudo,
                                       gamma=gamma, alpha=alpha, mu_q=mu_q)
        shape = np.shape(p_pseudo)
        loss = self._dataset_loss(states, actions, rewards, next_states, terminals, policy, p_pseudo, gamma=gamma,
                                  alpha=alpha, mu_q=mu_q, target_held_fixed=False)
        q0 = np.full(int(np.prod(shape)), float(mu_q))
        hess = _curvature(lambda points: self._grads(loss, points), q0)
        flat = _newton_nearest(lambda q: self._value_grad(loss, q, compiled=True)[1], hess, q0,
                               rtol=self._newton_rtol())
        return flat.reshape(shape)

    def fit_target_network(self, states, actions, rewards, next_states, terminals, policy, p_pseudo, *,
                           gamma, alpha, mu_q):
        """Where target-network training with this loss stops: the table Q at which the expected loss's
        gradient with the target held fixed at Q̄ = Q vanishes (pseudo pairs from p_pseudo, α/2 as in
        fit_tabular_q), entries that get no gradient kept at μ_Q (training starts them there)."""
        validation.check_fit_tabular_q(states, actions, rewards, next_states, terminals, policy, p_pseudo,
                                       gamma=gamma, alpha=alpha, mu_q=mu_q)
        shape = np.shape(p_pseudo)
        loss = self._dataset_loss(states, actions, rewards, next_states, terminals, policy, p_pseudo, gamma=gamma,
                                  alpha=alpha, mu_q=mu_q, target_held_fixed=True)
        q0 = np.full(int(np.prod(shape)), float(mu_q))
        jac = _curvature(lambda points: self._grads(loss, points), q0)
        flat = _fixed_point(lambda q: self._value_grad(loss, q, compiled=True)[1], jac, q0, rtol=self._newton_rtol())
        return flat.reshape(shape)

    def _expected_loss(self, flat, q_pred, target, xp, weights, n_pairs: int, *, alpha: float, batch: int,
                       mu_q: float, stacked: bool):
        """Bellman term + E[prior] with E[prior] = Σ_j p_j prior(every pseudo pair = j) at Eq. 8's α: one
        call with a leading axis over j where the loss computes a stack row by row (the trainers' losses
        broadcast leading axes), else one call per j."""
        js = np.flatnonzero(weights)
        fn_alpha = alpha / eq8_alpha(1.0, self.bellman_reduction, batch)
        kw = dict(alpha=fn_alpha, mu_q=mu_q, n_samples=1, bellman_reduction=self.bellman_reduction)
        if stacked:
            bellman, prior = self.fn(xp.zeros((len(js), 1)) + q_pred[None, :],
                                     xp.zeros((len(js), 1)) + target[None, :],
                                     flat[js][:, None] + xp.zeros((1, n_pairs)), **kw)
            total = bellman[0] + (xp.asarray(weights[js]) * prior).sum()
        else:
            total = 0.0
            for j in js:
                bellman, prior = self.fn(q_pred, target, xp.zeros(n_pairs) + flat[j], **kw)
                total = total + float(weights[j]) * prior
            total = bellman + total
        return total if self.bellman_reduction == "sum" else float(batch) * total

    def _stacks_row_by_row(self, rows: int, batch: int, n_pairs: int) -> bool:
        """Whether the loss on a (rows, |B|) stack gives each row's own 1-D result (tried once on random
        inputs): only then does the fit evaluate its expectation in one stacked call. A loss that gets
        stacks wrong is fitted by 1-D calls, so that Eq. 8's clauses judge the loss, and the twin-stack
        clause (``alg:2``) the stacking."""
        if rows < 2:
            return False
        rng = np.random.default_rng(0)
        args = rng.normal(size=(rows, batch)), rng.normal(size=(rows, batch)), rng.normal(size=(rows, n_pairs))
        kw = dict(alpha=1.0, mu_q=0.0, n_samples=1, bellman_reduction=self.bellman_reduction)
        try:
            whole = self.loss_terms(*args, **kw)
            if any(np.shape(term) != (rows,) for term in whole):
                return False
            for i in range(rows):
                row = self.loss_terms(*(x[i] for x in args), **kw)
                if not all(np.allclose(whole[k][i], row[k], rtol=1e-12, atol=1e-12) for k in range(2)):
                    return False
        except (TypeError, ValueError, IndexError, RuntimeError):
            return False
        return True

    # the raw call: the twin stack (spec_tests/test_deep_critic_loss.py)
    def loss_terms(self, q_pred, td_target, q_pseudo, *, alpha, mu_q, n_samples, bellman_reduction):
        """fn on these arrays as they are (any leading axes; float64), its (bellman, prior) as NumPy arrays."""
        xp = self._namespace()
        bellman, prior = self.fn(xp.asarray(q_pred), xp.asarray(td_target), xp.asarray(q_pseudo), alpha=float(alpha),
                                 mu_q=float(mu_q), n_samples=int(n_samples), bellman_reduction=bellman_reduction)
        return self._numpy(bellman), self._numpy(prior)

    def precision(self) -> str:
        """"float32" where the loss computes in float32 -- its result is float32, or it gives exactly the
        same result on its float64 inputs as on those inputs rounded to float32 (it rounds them first) --,
        else "float64". Probed once, on random inputs that float32 cannot represent."""
        cached = getattr(self, "_precision", None)
        if cached is None:
            rng = np.random.default_rng(1)
            args = rng.normal(size=4), rng.normal(size=4), rng.normal(size=8)
            kw = dict(alpha=0.7, mu_q=0.3, n_samples=1, bellman_reduction=self.bellman_reduction)
            try:
                xp = self._namespace()
                raw = self.fn(*(xp.asarray(x) for x in args), **kw)
                low = any("float32" in str(getattr(term, "dtype", "")) for term in raw)
                exact = self.loss_terms(*args, **kw)
                rounded = self.loss_terms(*(x.astype(np.float32).astype(np.float64) for x in args), **kw)
                low = low or all(np.array_equal(a, b) for a, b in zip(exact, rounded))
            except Exception:  # noqa: BLE001 -- a loss that cannot run here fails its clauses instead
                low = False
            cached = self._precision = "float32" if low else "float64"
        return cached

    def float32_calibration(self) -> _CriticLossVariant:
        """The project's own loss of this framework, computed in float32 (its inputs rounded to float32,
        its results taken back to float64), under this reduction: what float32 rounding alone does to a
        correct loss, on the inputs of each check -- the yardstick of a float32 loss's tolerances.
        ``spec_tests/checks.py`` (``Float32Judge``) runs each check on it once more where ``precision()``
        is "float32" and judges the loss within ``tolerances.FLOAT32_FACTOR`` times its error."""
        cached = getattr(self, "_calibration", None)
        if cached is None:
            own = {"torch": "impls.torch_impl.deep.regularisers:cvp_critic_loss",
                   "jax": "impls.jax_impl.deep.regularisers:cvp_critic_loss"}[_framework_of(self.fn)]
            fn = _in_float32(_load_function(own), self._namespace())
            cached = self._calibration = type(self)(fn, own + " (float32)", self.bellman_reduction)
        return cached

    def _newton_rtol(self) -> float:
        """When the fits' Newton steps stop (relative to 1 + max|Q|): at 1e-13 for a float64 loss; a float32
        loss's gradient carries float32 rounding, so its steps stop shrinking near 1e-7 and would run to the
        iteration limit at 1e-13 (the same answer, to rounding, at ten times the cost)."""
        return 1e-13 if self.precision() == "float64" else _FLOAT32_NEWTON_RTOL

    def target_is_detached(self) -> bool:
        """Whether the loss's value depends on its TD target while no gradient flows into the target (a
        ``.detach()`` or ``stop_gradient`` on it), probed on one small random batch."""
        rng = np.random.default_rng(0)
        q_pred, target, q_pseudo = rng.normal(size=3), rng.normal(size=3), rng.normal(size=6)

        def loss(y, xp):
            bellman, prior = self.fn(xp.asarray(q_pred), y, xp.asarray(q_pseudo), alpha=1.0, mu_q=0.0, n_samples=1,
                                     bellman_reduction=self.bellman_reduction)
            return bellman + prior

        try:
            value, grad = self._value_grad(loss, target)
            moved, _ = self._value_grad(loss, target + 1.0)
        except Exception:  # noqa: BLE001 -- a loss that cannot run here fails its clauses instead
            return False
        return bool(np.isfinite(value) and moved != value and not np.any(grad))


#: a float32 loss's fits stop when a Newton step is below this, relative to 1 + max|Q| (float32's rounding
#: is ~6e-8 relative; the curvature's rank cut stays float64's: gradient differences of a float32 loss
#: leave the directions it does not see at ~1e-17 of the largest eigenvalue, measured on the suite's problems)
_FLOAT32_NEWTON_RTOL = 1e-6


def _in_float32(fn, xp):
    """``fn`` computed in float32: its array arguments rounded to float32 (gradients flow through the
    casts), its two terms returned as float64."""
    def lowered(q_pred, td_target, q_pseudo, **kw):
        terms = fn(*(xp.to_float32(x) for x in (q_pred, td_target, q_pseudo)), **kw)
        return tuple(xp.to_float64(term) for term in terms)

    return lowered


class _TorchCriticLoss(_CriticLossVariant):
    @staticmethod
    def _namespace():
        return _TorchNamespace

    @staticmethod
    def _numpy(x) -> np.ndarray:
        import torch

        return torch.as_tensor(x).detach().to(torch.float64).numpy()

    def _value_grad(self, loss, q, compiled=False):
        import torch

        t = torch.as_tensor(q, dtype=torch.float64).clone().requires_grad_(True)
        value = loss(t, _TorchNamespace)
        grad = None
        if torch.is_tensor(value) and value.requires_grad:
            (grad,) = torch.autograd.grad(value, t, allow_unused=True)
        grad = np.zeros(t.shape) if grad is None else grad.detach().numpy()
        return float(torch.as_tensor(value).detach()), grad

    def _grads(self, loss, points):
        return np.stack([self._value_grad(loss, p)[1] for p in points])


class _TorchNamespace:
    """The few array operations the wrapping needs, for torch."""

    @staticmethod
    def asarray(x):
        import torch

        return torch.as_tensor(x, dtype=torch.float64)

    @staticmethod
    def zeros(shape, dtype=None):
        import torch

        return torch.zeros(shape, dtype=torch.float64)

    @staticmethod
    def stop(x):
        return x.detach()

    @staticmethod
    def to_float32(x):
        import torch

        return torch.as_tensor(x).to(torch.float32)

    @staticmethod
    def to_float64(x):
        import torch

        return torch.as_tensor(x).to(torch.float64)


class _JaxNamespace:
    """The same for jax (float64: impls.jax_impl turns it on)."""

    @staticmethod
    def asarray(x):
        import jax.numpy as jnp

        return jnp.asarray(x, dtype=jnp.float64)

    @staticmethod
    def zeros(shape, dtype=None):
        import jax.numpy as jnp

        return jnp.zeros(shape, dtype=jnp.float64)

    @staticmethod
    def stop(x):
        import jax

        return jax.lax.stop_gradient(x)

    @staticmethod
    def to_float32(x):
        import jax.numpy as jnp

        return jnp.asarray(x).astype(jnp.float32)

    @staticmethod
    def to_float64(x):
        import jax.numpy as jnp

        return jnp.asarray(x).astype(jnp.float64)


class _JaxCriticLoss(_CriticLossVariant):
    @staticmethod
    def _namespace():
        import impls.jax_impl  # noqa: F401  (turns on float64 before any array is made)

        return _JaxNamespace

    @staticmethod
    def _numpy(x) -> np.ndarray:
        return np.asarray(x, dtype=np.float64)

    def _compiled(self, loss):
        """Values and gradients at a stack of 2n points, compiled once per loss (one fit): the curvature's
        2n difference points, and Newton's single points padded to the same shape (one compilation)."""
        import jax

        cached = getattr(self, "_jitted", None)
        if cached is None or cached[0] is not loss:
            f = lambda t: loss(t, _JaxNamespace)  # noqa: E731
            cached = self._jitted = (loss, jax.jit(jax.vmap(jax.value_and_grad(f))))
        return cached[1]

    def _value_grad(self, loss, q, compiled=False):
        import jax
        import jax.numpy as jnp

        self._namespace()
        if compiled:                                # Newton's loop: compiled once per fit
            q = np.asarray(q, dtype=np.float64)
            values, grads = self._compiled(loss)(jnp.asarray(np.tile(q, (2 * q.size, 1))))
            return float(values[0]), np.asarray(grads[0], dtype=np.float64)
        x = jnp.asarray(q, dtype=jnp.float64)       # one gradient: not worth compiling
        value, grad = jax.value_and_grad(lambda t: loss(t, _JaxNamespace))(x)
        return float(value), np.asarray(grad, dtype=np.float64)

    def _grads(self, loss, points):
        import jax.numpy as jnp

        self._namespace()
        points = np.asarray(points, dtype=np.float64)
        return np.asarray(self._compiled(loss)(jnp.asarray(points))[1], dtype=np.float64)
