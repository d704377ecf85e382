"""The implementation contract: what an implementation provides for the spec suite to check it.

Every implementation -- the NumPy reference, the PyTorch and JAX implementations in
``impls/``, or a third-party CVP variant -- is an object with a ``name`` and any subset of
the methods below. Arguments and results are NumPy arrays (float64, int64 for indices)
so that the suite can compare implementations without knowing their framework. A method
an implementation lacks is reported as "not provided" for the clauses that need it.

Tabular methods index state-actions by integers: ``states``/``actions``/``next_states`` are
int arrays of length N (the dataset D), ``terminals[i]`` says whether s'_i is terminal
(γ_i = 0 in Eq. 1), ``policy`` is an int array of length |S| (a deterministic π), and a
Q table has shape (|S|, |A|).

Continuous (GP) methods take state-action vectors x = (s, a) as float arrays of shape
(N, d_s + d_a); ``x_next`` holds (s'_i, π(s'_i)).

Select an implementation by name (``reference``, ``torch``, ``jax``) or import path
(``my_pkg.my_module:IMPL``) with :func:`load_implementation`; the built-in ones are named by
import path in ``BUILTIN`` and imported only when asked for, so this module (the lowest layer,
with :mod:`reference.validation`) imports nothing of them. ``impls.contract`` hands on its names.
"""

from __future__ import annotations

import importlib
from typing import Protocol, runtime_checkable

import numpy as np

#: Contract methods, in the order the conformance report lists them.
METHODS = (
    "bellman_residuals",
    "tabular_posterior_mean",
    "gp_posterior",
    "alg1_objective",
    "alg2_critic_loss",
    "fit_tabular_q",
)

#: Built-in implementations, found by name.
BUILTIN = {
    "reference": "reference.impl:IMPLEMENTATION",
    "torch": "impls.torch_impl:IMPLEMENTATION",
    "jax": "impls.jax_impl:IMPLEMENTATION",
}


@runtime_checkable
class CVPImplementation(Protocol):
    """The typed interface. Implement any subset; ``name`` is required."""

    name: str

    def bellman_residuals(self, q: np.ndarray, states, actions, rewards, next_states, terminals,
                          policy, *, gamma: float) -> np.ndarray:
        """Eq. 1 solved for the noise: ε_i = r_i - (Q(s_i, a_i) - γ_i Q(s'_i, π(s'_i))). Shape (N,)."""

    def tabular_posterior_mean(self, states, actions, rewards, next_states, terminals, policy, *,
                               n_states: int, n_actions: int, gamma: float, mu_q: float,
                               sigma_q2: float, sigma_r2: float) -> np.ndarray:
        """Eq. 6: posterior mean of Q under independent N(μ_Q, σ_Q²) priors. Shape (|S|, |A|)."""

    def gp_posterior(self, x, x_next, rewards, terminals, x_query, *, kernel: str,
                     lengthscales: tuple, kernel_variance: float, gamma: float, mu_q: float,
                     sigma_r2: float) -> tuple[np.ndarray, np.ndarray]:
        """Eq. 3: (posterior mean (M,), posterior covariance (M, M)) of Q at ``x_query``.

        kernel: "rbf" (product of per-dimension RBFs with ``lengthscales``) or "delta"
        (k = σ_Q² when the inputs are exactly equal); ``kernel_variance`` is σ_Q².
        """

    def alg1_objective(self, params: dict, states, actions, rewards, next_states, terminals, *,
                       lengthscales: tuple, kernel_variance: float, gamma: float, mu_q: float,
                       sigma_r2: float) -> tuple[float, dict]:
        """Alg. 1: J(θ) = mean_{s ∈ D} Q̂(s, π_θ(s)) with Q̂ from Eq. 3 (RBF kernel), and ∇_θ J.

        π_θ(s) = tanh(s W + b), params = {"W": (d_s, d_a), "b": (d_a,)}. The next-state
        actions π_θ(s'_i) are stop-gradients (Appendix D). Returns (J, {"W": .., "b": ..}).
        """

    def alg2_critic_loss(self, q: np.ndarray, states, actions, rewards, next_states, terminals,
                         next_actions, pseudo_states, pseudo_actions, *, n_samples: int,
                         gamma: float, alpha: float, mu_q: float) -> tuple[float, np.ndarray]:
        """Alg. 2 / Eq. 4 for a tabular critic and given pseudo-data: (L, ∂L/∂Q).

        L = Σ_B (Q(s,a) - r - γ_i Q(s', a'))² + α/(|B| n) Σ_p (Q(s_p, a_p) - μ_Q)², with a' =
        ``next_actions`` and the pseudo pairs given; the gradient is the full derivative
        with respect to the table (next-state terms included).
        """

    def fit_tabular_q(self, states, actions, rewards, next_states, terminals, policy, p_pseudo, *,
                      gamma: float, alpha: float, mu_q: float) -> np.ndarray:
        """Minimise Eq. 8 over a Q table of shape p_pseudo.shape with the implementation's own
        optimiser (gradient descent, L-BFGS, ...). Claim 5: the result is the posterior mean
        under the prior variances of Eq. 9.

        Where the minimiser is not unique (α = 0, or p_pseudo = 0 on state-actions the data
        do not pin down), return the minimiser nearest μ_Q: the one with the smallest
        ‖Q - μ_Q‖, so a state-action that neither the data nor the prior term touch stays at
        μ_Q. This is the limit of the proper-prior posterior means as the infinite variances
        σ_Q² = σ_r²/(α p) of Eq. 9 are approached from finite ones (erratum
        ``eq8-nearest-minimiser``). Gradient descent or L-BFGS started at Q ≡ μ_Q gives it."""


class ImplementationNotFound(LookupError):
    """Raised when an implementation name or import path cannot be resolved."""


def load_implementation(spec: str):
    """Resolve ``reference`` / ``torch`` / ``jax`` or ``package.module:ATTRIBUTE`` to an object.

    Raises ImplementationNotFound with a message that says how to fix the problem (unknown
    name, missing optional dependency, missing attribute).
    """
    target = BUILTIN.get(spec, spec)
    if ":" not in target:
        raise ImplementationNotFound(
            f"unknown implementation {spec!r}: use one of {sorted(BUILTIN)} or an import path "
            "'package.module:ATTRIBUTE'")
    module_name, attr = target.split(":", 1)
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as err:
        hint = {"torch": "pip install 'cvp-suite[torch]'", "jax": "pip install 'cvp-suite[jax]'"}
        missing = err.name or module_name
        fix = hint.get(missing.split(".")[0], f"check that {module_name!r} is importable (is it on PYTHONPATH?)")
        raise ImplementationNotFound(f"cannot import {module_name!r} for implementation {spec!r}: "
                                     f"module {missing!r} is missing; {fix}") from err
    try:
        impl = getattr(module, attr)
    except AttributeError as err:
        raise ImplementationNotFound(f"module {module_name!r} has no attribute {attr!r}") from err
    if not isinstance(getattr(impl, "name", None), str):
        raise ImplementationNotFound(f"{target} has no string attribute 'name'; the contract requires one")
    return impl


def provided_methods(impl) -> list[str]:
    """The contract methods that ``impl`` provides."""
    return [m for m in METHODS if callable(getattr(impl, m, None))]
