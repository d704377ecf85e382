"""Validation of contract inputs: one layer that every built-in implementation calls first.

The reference, the PyTorch and the JAX implementations call ``check_<method>(...)`` with
their own arguments before any framework work, so the same malformed input gets the same
error from all three. Every error is a :class:`ContractInputError` (a ``ValueError``)
whose message names the method, the argument, what was expected and what came, e.g.

    tabular_posterior_mean: argument 'terminals' must have one entry per transition
    (length 3, like 'states'); got length 1

What is checked (the domain on which the paper's equations are defined):

* arrays: shapes and lengths agree (one entry per transition, an |S| x |A| table, ...),
  every float is finite, every index is an integer in range (states, actions,
  next states, next actions, pseudo pairs and the policy's actions);
* scalars: 0 ≤ γ < 1 (Sec. 3), σ_r² > 0 and σ_Q² > 0 (the Gaussian noise and prior of
  Eq. 1 and Eq. 5), μ_Q finite, α ≥ 0, n ≥ 1 pseudo-actions per state;
* Alg. 1 needs a non-empty dataset (J is a mean over D); Alg. 2 a non-empty batch and
  exactly 2|B|n pseudo pairs (n actions at each of the 2|B| batch states and next states:
  its normaliser α/(|B|n) assumes that count);
* ``fit_tabular_q``'s p_pseudo is a probability table (non-negative, summing to 1).

This module imports NumPy only: it runs before any framework is touched, and the
framework-free reference uses it too (it sits below ``reference/``, with the contract;
``impls.validation`` hands on its names). Each ``check_*`` returns nothing; implementations
keep their own conversions. A third-party variant can reuse the layer with the class
decorator :func:`validate_inputs`.
"""

from __future__ import annotations

import functools
import inspect
import numbers

import numpy as np


class ContractInputError(ValueError):
    """A malformed argument of a contract method.

    Attributes: ``method``, ``argument`` (the parameter's name), ``expected``, ``got``.
    """

    def __init__(self, method: str, argument: str, expected: str, got: str):
        self.method, self.argument, self.expected, self.got = method, argument, expected, got
        super().__init__(f"{method}: argument {argument!r} must be {expected}; got {got}")


def _describe(value) -> str:
    """A short description of what came: a scalar's or a string's value, an array's shape and dtype."""
    if isinstance(value, (str, bytes)):
        return f"{type(value).__name__} {value!r}"
    if np.ndim(value) == 0 and not isinstance(value, dict):
        return repr(value.item() if isinstance(value, np.generic) else value)
    if isinstance(value, dict):
        return f"a dict with keys {sorted(value)}"
    arr = np.asarray(value)
    return f"an array of shape {arr.shape} and dtype {arr.dtype}"


def _as_array(method: str, name: str, value) -> np.ndarray:
    try:
        return np.asarray(value)
    except Exception as err:  # noqa: BLE001 -- ragged lists and the like
        raise ContractInputError(method, name, "an array", f"{type(value).__name__} ({err})") from None


# ------------------------------------------------------------------------ scalars

def _real(method: str, name: str, value) -> float:
    if isinstance(value, bool) or np.ndim(value) != 0 or not isinstance(value, (numbers.Real, np.generic)):
        raise ContractInputError(method, name, "a real number", _describe(value))
    value = float(value)
    if not np.isfinite(value):
        raise ContractInputError(method, name, "a finite number", repr(value))
    return value


def check_gamma(method: str, gamma, name: str = "gamma") -> None:
    """0 ≤ γ < 1: the discount of Sec. 3 (γ = 1 makes Eq. 1's Φ singular on cycles)."""
    g = _real(method, name, gamma)
    if not 0.0 <= g < 1.0:
        raise ContractInputError(method, name, "a discount in [0, 1)", repr(g))


def check_positive(method: str, name: str, value, what: str) -> None:
    """value > 0 and finite (a variance: σ_r², σ_Q², a kernel variance)."""
    v = _real(method, name, value)
    if not v > 0.0:
        raise ContractInputError(method, name, f"{what} > 0", repr(v))


def check_non_negative(method: str, name: str, value, what: str) -> None:
    v = _real(method, name, value)
    if not v >= 0.0:
        raise ContractInputError(method, name, f"{what} ≥ 0", repr(v))


def check_finite_scalar(method: str, name: str, value) -> None:
    _real(method, name, value)


def check_count(method: str, name: str, value, minimum: int, what: str) -> int:
    """An integer ≥ minimum (a count such as |S|, |A| or n)."""
    if isinstance(value, bool) or not isinstance(value, (numbers.Integral, np.integer)):
        if isinstance(value, (numbers.Real, np.floating)) and not isinstance(value, bool) \
                and np.isfinite(value) and float(value).is_integer():
            value = int(value)
        else:
            raise ContractInputError(method, name, f"an integer ({what})", _describe(value))
    if int(value) < minimum:
        raise ContractInputError(method, name, f"{what}, an integer ≥ {minimum}", repr(int(value)))
    return int(value)


# ------------------------------------------------------------------------- arrays

def _vector(method: str, name: str, value) -> np.ndarray:
    arr = _as_array(method, name, value)
    if arr.ndim != 1:
        raise ContractInputError(method, name, "a 1-D array (one entry per transition)", _describe(arr))
    return arr


def _finite_floats(method: str, name: str, arr: np.ndarray) -> np.ndarray:
    if arr.dtype.kind not in "biuf":
        raise ContractInputError(method, name, "an array of real numbers", f"dtype {arr.dtype}")
    floats = arr.astype(np.float64)
    if not np.all(np.isfinite(floats)):
        bad = np.flatnonzero(~np.isfinite(floats.ravel()))
        raise ContractInputError(method, name, "finite (no NaN or inf)",
                                 f"{bad.size} non-finite entr{'y' if bad.size == 1 else 'ies'}, "
                                 f"the first at flat index {int(bad[0])} ({floats.ravel()[bad[0]]!r})")
    return floats


def _indices(method: str, name: str, value, upper: int, what: str, length: int | None = None,
             like: str | None = None) -> np.ndarray:
    """A 1-D array of integer indices in [0, upper) (whole floats such as 2.0 are accepted)."""
    arr = _vector(method, name, value)
    if length is not None and arr.size != length:
        raise ContractInputError(method, name, f"of length {length} (like {like!r})", f"length {arr.size}")
    if arr.size == 0:
        return arr.astype(np.int64)
    if arr.dtype.kind == "f":
        if not np.all(np.isfinite(arr)) or not np.all(arr == np.round(arr)):
            raise ContractInputError(method, name, f"integer {what} indices", "non-integer values")
        arr = arr.astype(np.int64)
    elif arr.dtype.kind not in "iu":
        raise ContractInputError(method, name, f"integer {what} indices", f"dtype {arr.dtype}")
    out = (arr < 0) | (arr >= upper)
    if np.any(out):
        i = int(np.flatnonzero(out)[0])
        raise ContractInputError(method, name, f"{what} indices in [0, {upper})",
                                 f"{int(arr[i])} at position {i}")
    return arr.astype(np.int64)


def _terminals(method: str, value, length: int, like: str = "states") -> np.ndarray:
    arr = _vector(method, "terminals", value)
    if arr.size != length:
        raise ContractInputError(method, "terminals", f"one flag per transition (length {length}, like {like!r})",
                                 f"length {arr.size}")
    if arr.dtype.kind == "b":
        return arr
    if arr.dtype.kind not in "iuf" or not np.all(np.isin(arr, (0, 1))):
        raise ContractInputError(method, "terminals", "booleans (or 0/1)", _describe(arr))
    return arr.astype(bool)


def _table(method: str, name: str, value, shape: tuple[int, int] | None = None) -> np.ndarray:
    """A finite |S| x |A| float table (|S|, |A| ≥ 1)."""
    arr = _as_array(method, name, value)
    expected = "an |S| x |A| table" if shape is None else f"an |S| x |A| = {shape[0]} x {shape[1]} table"
    if arr.ndim != 2 or arr.shape[0] < 1 or arr.shape[1] < 1 or (shape is not None and arr.shape != shape):
        raise ContractInputError(method, name, expected, _describe(arr))
    return _finite_floats(method, name, arr)


def check_tabular_data(method: str, states, actions, rewards, next_states, terminals, *, n_states: int,
                       n_actions: int, min_transitions: int = 0) -> int:
    """The dataset D of a tabular method: five arrays of one length N, indices in range,
    finite rewards, and N ≥ min_transitions. Returns N."""
    s = _vector(method, "states", states)
    n = s.size
    if n < min_transitions:
        raise ContractInputError(method, "states", f"at least {min_transitions} transition(s) (a non-empty "
                                 f"{'batch' if method == 'alg2_critic_loss' else 'dataset'})", f"length {n}")
    _indices(method, "states", s, n_states, "state")
    _indices(method, "actions", actions, n_actions, "action", n, "states")
    r = _vector(method, "rewards", rewards)
    if r.size != n:
        raise ContractInputError(method, "rewards", f"of length {n} (like 'states')", f"length {r.size}")
    _finite_floats(method, "rewards", r)
    _indices(method, "next_states", next_states, n_states, "state", n, "states")
    _terminals(method, terminals, n)
    return n


def check_policy(method: str, policy, n_states: int, n_actions: int) -> None:
    """A deterministic π: one action index in [0, |A|) per state."""
    arr = _vector(method, "policy", policy)
    if arr.size != n_states:
        raise ContractInputError(method, "policy", f"one action per state (length |S| = {n_states})",
                                 f"length {arr.size}")
    _indices(method, "policy", arr, n_actions, "action")


# ------------------------------------------------------------- one per contract method

def check_bellman_residuals(q, states, actions, rewards, next_states, terminals, policy, *, gamma) -> None:
    m = "bellman_residuals"
    q = _table(m, "q", q)
    n_s, n_a = q.shape
    check_tabular_data(m, states, actions, rewards, next_states, terminals, n_states=n_s, n_actions=n_a)
    check_policy(m, policy, n_s, n_a)
    check_gamma(m, gamma)


def check_tabular_posterior_mean(states, actions, rewards, next_states, terminals, policy, *, n_states,
                                 n_actions, gamma, mu_q, sigma_q2, sigma_r2) -> None:
    m = "tabular_posterior_mean"
    n_s = check_count(m, "n_states", n_states, 1, "the number of states")
    n_a = check_count(m, "n_actions", n_actions, 1, "the number of actions")
    check_tabular_data(m, states, actions, rewards, next_states, terminals, n_states=n_s, n_actions=n_a)
    check_policy(m, policy, n_s, n_a)
    check_gamma(m, gamma)
    check_finite_scalar(m, "mu_q", mu_q)
    check_positive(m, "sigma_q2", sigma_q2, "the prior variance σ_Q²")
    check_positive(m, "sigma_r2", sigma_r2, "the noise variance σ_r²")


def _points(method: str, name: str, value, dim: int | None, rows: int | None = None,
            like: str | None = None) -> np.ndarray:
    """A finite (rows, dim) array of state-action (or state) vectors."""
    arr = _as_array(method, name, value)
    what = f"a 2-D array of vectors (rows, {dim if dim is not None else 'd'})"
    if arr.ndim != 2 or (dim is not None and arr.shape[1] != dim) or arr.shape[1] < 1:
        got = _describe(arr)
        if arr.ndim == 2 and dim is not None:
            got += f" ({arr.shape[1]} columns where {like or 'the other inputs'} ha{'s' if like else 've'} {dim})"
        raise ContractInputError(method, name, what, got)
    if rows is not None and arr.shape[0] != rows:
        raise ContractInputError(method, name, f"{rows} rows, one per transition (like {like!r})",
                                 f"{arr.shape[0]} rows")
    return _finite_floats(method, name, arr)


def _kernel(method: str, kernel, lengthscales, kernel_variance, dim: int) -> None:
    if kernel not in ("rbf", "delta"):
        raise ContractInputError(method, "kernel", "'rbf' or 'delta'", _describe(kernel))
    if kernel == "rbf":
        ell = _as_array(method, "lengthscales", lengthscales)
        if ell.ndim != 1 or ell.size != dim:
            raise ContractInputError(method, "lengthscales", f"{dim} lengthscales, one per input dimension",
                                     _describe(ell))
        ell = _finite_floats(method, "lengthscales", ell)
        if np.any(ell <= 0):
            raise ContractInputError(method, "lengthscales", "positive", repr(tuple(ell.tolist())))
    check_positive(method, "kernel_variance", kernel_variance, "the prior variance σ_Q²")


def check_gp_posterior(x, x_next, rewards, terminals, x_query, *, kernel, lengthscales, kernel_variance,
                       gamma, mu_q, sigma_r2) -> None:
    m = "gp_posterior"
    x = _points(m, "x", x, None)
    n, dim = x.shape
    _points(m, "x_next", x_next, dim, n, "x")
    r = _vector(m, "rewards", rewards)
    if r.size != n:
        raise ContractInputError(m, "rewards", f"of length {n}, one per row of 'x'", f"length {r.size}")
    _finite_floats(m, "rewards", r)
    _terminals(m, terminals, n, like="x")
    _points(m, "x_query", x_query, dim, like="x")
    _kernel(m, kernel, lengthscales, kernel_variance, dim)
    check_gamma(m, gamma)
    check_finite_scalar(m, "mu_q", mu_q)
    check_positive(m, "sigma_r2", sigma_r2, "the noise variance σ_r²")


def check_alg1_objective(params, states, actions, rewards, next_states, terminals, *, lengthscales,
                         kernel_variance, gamma, mu_q, sigma_r2) -> None:
    m = "alg1_objective"
    if not isinstance(params, dict) or not {"W", "b"} <= set(params):
        raise ContractInputError(m, "params", "a dict {'W': (d_s, d_a), 'b': (d_a,)}", _describe(params))
    W = _as_array(m, "params", params["W"])
    if W.ndim != 2 or min(W.shape) < 1:
        raise ContractInputError(m, "params", "params['W'] of shape (d_s, d_a)", _describe(W))
    d_s, d_a = W.shape
    _finite_floats(m, "params", W)
    b = _as_array(m, "params", params["b"])
    if b.shape != (d_a,):
        raise ContractInputError(m, "params", f"params['b'] of shape ({d_a},), like params['W'] has d_a = {d_a}",
                                 _describe(b))
    _finite_floats(m, "params", b)
    S = _points(m, "states", states, d_s, like="params['W']")
    n = S.shape[0]
    if n < 1:
        raise ContractInputError(m, "states", "at least one transition (J is a mean over the dataset)",
                                 f"shape {S.shape}")
    _points(m, "actions", actions, d_a, n, "states")
    r = _vector(m, "rewards", rewards)
    if r.size != n:
        raise ContractInputError(m, "rewards", f"of length {n} (like 'states')", f"length {r.size}")
    _finite_floats(m, "rewards", r)
    _points(m, "next_states", next_states, d_s, n, "states")
    _terminals(m, terminals, n)
    _kernel(m, "rbf", lengthscales, kernel_variance, d_s + d_a)
    check_gamma(m, gamma)
    check_finite_scalar(m, "mu_q", mu_q)
    check_positive(m, "sigma_r2", sigma_r2, "the noise variance σ_r²")


def check_alg2_critic_loss(q, states, actions, rewards, next_states, terminals, next_actions, pseudo_states,
                           pseudo_actions, *, n_samples, gamma, alpha, mu_q) -> None:
    m = "alg2_critic_loss"
    q = _table(m, "q", q)
    n_s, n_a = q.shape
    n = check_tabular_data(m, states, actions, rewards, next_states, terminals, n_states=n_s, n_actions=n_a,
                           min_transitions=1)
    _indices(m, "next_actions", next_actions, n_a, "action", n, "states")
    n_per_state = check_count(m, "n_samples", n_samples, 1, "the number n of pseudo-actions per state")
    expected = 2 * n * n_per_state
    sp = _vector(m, "pseudo_states", pseudo_states)
    if sp.size != expected:
        raise ContractInputError(m, "pseudo_states", f"2|B|n = 2 x {n} x {n_per_state} = {expected} entries "
                                 "(n pseudo-actions at each batch state and next state, Alg. 2)", f"{sp.size}")
    _indices(m, "pseudo_states", sp, n_s, "state")
    _indices(m, "pseudo_actions", pseudo_actions, n_a, "action", expected, "pseudo_states")
    check_gamma(m, gamma)
    check_non_negative(m, "alpha", alpha, "the prior weight α")
    check_finite_scalar(m, "mu_q", mu_q)


def check_fit_tabular_q(states, actions, rewards, next_states, terminals, policy, p_pseudo, *, gamma, alpha,
                        mu_q) -> None:
    m = "fit_tabular_q"
    p = _table(m, "p_pseudo", p_pseudo)
    n_s, n_a = p.shape
    if np.any(p < 0) or not np.isclose(p.sum(), 1.0, rtol=0, atol=1e-9):
        raise ContractInputError(m, "p_pseudo", "a probability table (non-negative, summing to 1)",
                                 f"min {p.min():g}, sum {p.sum():.12g}")
    check_tabular_data(m, states, actions, rewards, next_states, terminals, n_states=n_s, n_actions=n_a)
    check_policy(m, policy, n_s, n_a)
    check_gamma(m, gamma)
    check_non_negative(m, "alpha", alpha, "the prior weight α")
    check_finite_scalar(m, "mu_q", mu_q)


def sigma_r2_too_small(sigma_r2: float, tol: float, eigenvalue: float | None = None) -> ContractInputError:
    """The error of Eq. 3 (``gp_posterior``) where K_R is singular to rounding (eigenvalues ≤ ``tol``)
    along a direction the query values depend on and σ_r² < 1e3 · tol: (K_R + σ_r² I)⁻¹ has no
    accurate value there. Raised by every implementation after its eigendecomposition of K_R."""
    seen = f"eigenvalue {eigenvalue:.3g}" if eigenvalue is not None else "eigenvalues"
    return ContractInputError(
        "gp_posterior", "sigma_r2",
        f"at least {1e3 * tol:.3g} for these inputs: K_R is singular to rounding ({seen} ≤ {tol:.3g}) in a direction "
        "the query values depend on, so (K_R + σ_r² I)⁻¹ has no accurate value (or remove near-duplicate "
        "transitions)", repr(float(sigma_r2)))


def check_finite_result(method: str, result, **inputs) -> None:
    """After the computation: a result that is not finite although every input was (overflow,
    e.g. rewards of 1e200 squared in a loss) is a ContractInputError naming the input of
    largest magnitude, never a returned inf or NaN."""
    values = [np.asarray(v, dtype=float) for v in (result if isinstance(result, tuple) else (result,))]
    if all(np.all(np.isfinite(v)) for v in values):
        return
    sizes = {name: float(np.max(np.abs(np.asarray(v, dtype=float)), initial=0.0)) for name, v in inputs.items()}
    name = max(sizes, key=sizes.get)
    raise ContractInputError(method, name, "small enough in magnitude for the result to be representable in "
                             "float64 (the loss squares it)", f"max |{name}| = {sizes[name]:.3g}, and the result "
                             "overflowed; rescale the rewards (App. C's reward preprocessing) or the table")


#: contract method -> its check (same arguments as the method)
CHECKS = {
    "bellman_residuals": check_bellman_residuals,
    "tabular_posterior_mean": check_tabular_posterior_mean,
    "gp_posterior": check_gp_posterior,
    "alg1_objective": check_alg1_objective,
    "alg2_critic_loss": check_alg2_critic_loss,
    "fit_tabular_q": check_fit_tabular_q,
}


def validate_inputs(cls):
    """Class decorator for a contract implementation: each contract method it defines checks
    its arguments with ``CHECKS[method]`` before running (parameter names as in the contract).

        @validate_inputs
        class MyVariant:
            name = "my-variant"
            def tabular_posterior_mean(self, states, ...): ...
    """
    for method_name, check in CHECKS.items():
        method = cls.__dict__.get(method_name)
        if method is not None:
            setattr(cls, method_name, _checked(method, check))
    return cls


def _checked(method, check):
    signature = inspect.signature(method)

    @functools.wraps(method)
    def checked(self, *args, **kwargs):
        arguments = signature.bind(self, *args, **kwargs).arguments
        check(**{k: v for k, v in arguments.items() if k != "self"})
        return method(self, *args, **kwargs)

    return checked
