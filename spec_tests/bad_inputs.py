"""The bad inputs of issue 11, fed to every built-in implementation: what each one does.

    python -m spec_tests.bad_inputs [--impl reference,torch,jax] [--out FILE.md]

Each row is one malformed call of a contract method (one defect in an otherwise valid
call); each cell says what the implementation did with it:

* ``ValueError naming `arg```  -- the clear error the contract asks for;
* ``ValueError (argument not named)`` -- an error, but it does not say which argument;
* ``<Exception type>``         -- a crash from deep inside (LinAlgError, IndexError, ...);
* ``result: NaN`` / ``result: finite`` -- silent garbage: the call returned numbers.

The script only uses the contract (``impls.contract.load_implementation``), so the same
file runs against any version of the implementations (it produced the before/after table
of issue 11). The spec-suite section that requires the errors is
``spec_tests/test_validation.py``.
"""

from __future__ import annotations

import argparse
import re
import sys
import warnings

import numpy as np

from impls.contract import BUILTIN, ImplementationNotFound, load_implementation

# A small valid tabular problem: |S| = 3, |A| = 2, one terminal transition.
_TABULAR = dict(states=np.array([0, 1, 2]), actions=np.array([0, 1, 0]), rewards=np.array([1.0, 0.5, -1.0]),
                next_states=np.array([1, 2, 0]), terminals=np.array([False, False, True]))
_POLICY = np.array([0, 1, 0])
_Q = np.arange(6, dtype=float).reshape(3, 2) / 6


def _tabular_call(method, **change):
    data = dict(_TABULAR)
    base = {
        "bellman_residuals": dict(q=_Q, **data, policy=_POLICY, gamma=0.9),
        "tabular_posterior_mean": dict(**data, policy=_POLICY, n_states=3, n_actions=2, gamma=0.9, mu_q=0.0,
                                       sigma_q2=1.0, sigma_r2=0.1),
        "fit_tabular_q": dict(**data, policy=_POLICY, p_pseudo=np.full((3, 2), 1 / 6), gamma=0.9, alpha=1.0,
                              mu_q=0.0),
        "alg2_critic_loss": dict(q=_Q, **data, next_actions=_POLICY[data["next_states"]],
                                 pseudo_states=np.repeat(np.concatenate([data["states"], data["next_states"]]), 2),
                                 pseudo_actions=np.tile([0, 1], 6), n_samples=2, gamma=0.9, alpha=1.0, mu_q=0.0),
    }[method]
    base.update(change)
    return base


def _gp_call(**change):
    rng = np.random.default_rng(0)
    x, x_next = np.round(rng.uniform(-1, 1, (4, 2)), 2), np.round(rng.uniform(-1, 1, (4, 2)), 2)
    base = dict(x=x, x_next=x_next, rewards=np.array([1.0, 0.0, 0.5, -0.5]),
                terminals=np.array([False, True, False, False]), x_query=x[:3], kernel="rbf",
                lengthscales=(0.5, 0.5), kernel_variance=1.0, gamma=0.9, mu_q=0.0, sigma_r2=0.1)
    base.update(change)
    return base


def _alg1_call(**change):
    rng = np.random.default_rng(1)
    base = dict(params={"W": np.array([[0.5]]), "b": np.array([0.1])}, states=rng.uniform(-1, 1, (4, 1)),
                actions=rng.uniform(-1, 1, (4, 1)), rewards=np.array([1.0, 0.0, 0.5, -0.5]),
                next_states=rng.uniform(-1, 1, (4, 1)), terminals=np.array([False, True, False, False]),
                lengthscales=(0.5, 0.5), kernel_variance=1.0, gamma=0.9, mu_q=0.0, sigma_r2=0.1)
    base.update(change)
    return base


_NAN_REWARDS = np.array([1.0, np.nan, -1.0])
_EMPTY_INT, _EMPTY_FLOAT = np.zeros(0, dtype=int), np.zeros(0)

#: (description, the argument at fault, method, keyword arguments of the malformed call)
CASES = [
    ("NaN reward", "rewards", "tabular_posterior_mean", _tabular_call("tabular_posterior_mean", rewards=_NAN_REWARDS)),
    ("σ_r² = 0", "sigma_r2", "tabular_posterior_mean", _tabular_call("tabular_posterior_mean", sigma_r2=0.0)),
    ("σ_r² < 0", "sigma_r2", "tabular_posterior_mean", _tabular_call("tabular_posterior_mean", sigma_r2=-0.1)),
    ("σ_Q² = 0", "sigma_q2", "tabular_posterior_mean", _tabular_call("tabular_posterior_mean", sigma_q2=0.0)),
    ("actions shorter than states", "actions", "tabular_posterior_mean",
     _tabular_call("tabular_posterior_mean", actions=np.array([0, 1]))),
    ("state index out of range", "states", "tabular_posterior_mean",
     _tabular_call("tabular_posterior_mean", states=np.array([0, 1, 3]))),
    ("action index out of range", "actions", "tabular_posterior_mean",
     _tabular_call("tabular_posterior_mean", actions=np.array([0, 2, 0]))),
    ("policy action out of range", "policy", "tabular_posterior_mean",
     _tabular_call("tabular_posterior_mean", policy=np.array([0, 5, 0]))),
    ("terminals of length 1", "terminals", "tabular_posterior_mean",
     _tabular_call("tabular_posterior_mean", terminals=np.array([False]))),
    ("γ = 1", "gamma", "tabular_posterior_mean", _tabular_call("tabular_posterior_mean", gamma=1.0)),
    ("γ = 1.5", "gamma", "tabular_posterior_mean", _tabular_call("tabular_posterior_mean", gamma=1.5)),
    ("NaN reward", "rewards", "bellman_residuals", _tabular_call("bellman_residuals", rewards=_NAN_REWARDS)),
    ("next state out of range", "next_states", "bellman_residuals",
     _tabular_call("bellman_residuals", next_states=np.array([1, 2, 7]))),
    ("terminals of length 1", "terminals", "bellman_residuals",
     _tabular_call("bellman_residuals", terminals=np.array([True]))),
    ("policy action out of range", "policy", "bellman_residuals",
     _tabular_call("bellman_residuals", policy=np.array([0, 1, 2]))),
    ("γ = 1", "gamma", "bellman_residuals", _tabular_call("bellman_residuals", gamma=1.0)),
    ("NaN reward", "rewards", "gp_posterior", _gp_call(rewards=np.array([1.0, np.nan, 0.5, -0.5]))),
    ("terminals of length 1", "terminals", "gp_posterior", _gp_call(terminals=np.array([False]))),
    ("x_query of the wrong dimension", "x_query", "gp_posterior", _gp_call(x_query=np.zeros((2, 3)))),
    ("σ_r² = 0", "sigma_r2", "gp_posterior", _gp_call(sigma_r2=0.0)),
    ("σ_Q² = 0 (kernel_variance)", "kernel_variance", "gp_posterior", _gp_call(kernel_variance=0.0)),
    ("γ = 1", "gamma", "gp_posterior", _gp_call(gamma=1.0)),
    ("γ = 1.5", "gamma", "gp_posterior", _gp_call(gamma=1.5)),
    ("empty dataset", "states", "alg1_objective",
     _alg1_call(states=np.zeros((0, 1)), actions=np.zeros((0, 1)), rewards=_EMPTY_FLOAT,
                next_states=np.zeros((0, 1)), terminals=np.zeros(0, dtype=bool))),
    ("NaN reward", "rewards", "alg1_objective", _alg1_call(rewards=np.array([1.0, np.nan, 0.5, -0.5]))),
    ("σ_r² = 0", "sigma_r2", "alg1_objective", _alg1_call(sigma_r2=0.0)),
    ("γ = 1", "gamma", "alg1_objective", _alg1_call(gamma=1.0)),
    ("NaN reward", "rewards", "alg2_critic_loss", _tabular_call("alg2_critic_loss", rewards=_NAN_REWARDS)),
    ("empty batch", "states", "alg2_critic_loss",
     _tabular_call("alg2_critic_loss", states=_EMPTY_INT, actions=_EMPTY_INT, rewards=_EMPTY_FLOAT,
                   next_states=_EMPTY_INT, terminals=np.zeros(0, dtype=bool), next_actions=_EMPTY_INT,
                   pseudo_states=_EMPTY_INT, pseudo_actions=_EMPTY_INT)),
    ("n_samples = 0", "n_samples", "alg2_critic_loss", _tabular_call("alg2_critic_loss", n_samples=0)),
    ("a single pseudo pair (2·B·n = 12 expected)", "pseudo_states", "alg2_critic_loss",
     _tabular_call("alg2_critic_loss", pseudo_states=np.array([0]), pseudo_actions=np.array([1]))),
    ("pseudo state out of range", "pseudo_states", "alg2_critic_loss",
     _tabular_call("alg2_critic_loss", pseudo_states=np.repeat([0, 1, 2, 1, 2, 9], 2))),
    ("next action out of range", "next_actions", "alg2_critic_loss",
     _tabular_call("alg2_critic_loss", next_actions=np.array([1, 0, 3]))),
    ("γ = 1", "gamma", "alg2_critic_loss", _tabular_call("alg2_critic_loss", gamma=1.0)),
    ("NaN reward", "rewards", "fit_tabular_q", _tabular_call("fit_tabular_q", rewards=_NAN_REWARDS)),
    ("policy action out of range", "policy", "fit_tabular_q", _tabular_call("fit_tabular_q", policy=np.array([0, 0, 2]))),
    ("γ = 1.5", "gamma", "fit_tabular_q", _tabular_call("fit_tabular_q", gamma=1.5)),
]


def _finite(result) -> bool:
    parts = result if isinstance(result, tuple) else (result,)
    values = []
    for part in parts:
        values.extend(part.values() if isinstance(part, dict) else [part])
    return all(np.all(np.isfinite(np.asarray(v, dtype=float))) for v in values)


def outcome(impl, method: str, argument: str, kwargs: dict) -> str:
    """What ``impl.method(**kwargs)`` does, in a few words (see the module docstring)."""
    fn = getattr(impl, method, None)
    if not callable(fn):
        return "not provided"
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            result = fn(**kwargs)
    except ValueError as err:
        if re.search(rf"(?<![A-Za-z_]){re.escape(argument)}(?![A-Za-z_0-9])", str(err)):
            return f"ValueError naming `{argument}`"
        return "ValueError (argument not named)"
    except Exception as err:  # noqa: BLE001 -- the point is to see which crash it is
        return f"{type(err).__name__}"
    return "result: finite" if _finite(result) else "result: NaN/inf"


def table(names: list[str]) -> str:
    impls = []
    for name in names:
        try:
            impls.append((name, load_implementation(name)))
        except ImplementationNotFound as err:
            print(f"skipping {name}: {err}", file=sys.stderr)
    lines = ["| method | bad input | argument | " + " | ".join(n for n, _ in impls) + " |",
             "|---|---|---|" + "---|" * len(impls)]
    for description, argument, method, kwargs in CASES:
        cells = [outcome(impl, method, argument, kwargs) for _, impl in impls]
        lines.append(f"| `{method}` | {description} | `{argument}` | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--impl", default=",".join(BUILTIN), help="comma-separated implementations")
    parser.add_argument("--out", help="write the markdown table here (default: stdout)")
    args = parser.parse_args(argv)
    text = table([n.strip() for n in args.impl.split(",") if n.strip()])
    if args.out:
        with open(args.out, "w") as fh:
            fh.write(text)
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
