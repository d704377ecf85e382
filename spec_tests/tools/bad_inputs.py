"""Bad inputs fed to every built-in implementation: what each one does.

    python -m spec_tests.tools.bad_inputs [--impl reference,torch,jax] [--out FILE.md]
                                    [--before REV] [--no-train]

Three tables. *Malformed calls* (below). *Edge cases*: well-formed calls
at the edge of the domain -- λ = σ_r²/σ_Q² down to 1e-300 on a hanging tree, repeated GP inputs
at σ_r² = 1e-300, rewards of 1e200, a wrong kernel name, Eq. 8 with a state outside data and prior -- each with
the answer it must give (an exact value computed here in rational arithmetic, or a ValueError
naming an argument), judged for the code of this checkout and, with ``--before REV`` (default
b6d73ab, the commit before the edge cases were handled), for that revision too: its tree is taken with
``git archive`` and this same file runs against it in a subprocess, so both columns are
measured. *cvp-train*: ``spec_tests/tools/train_bad_inputs.py``'s settings, datasets and
damaged checkpoints, before and now (``--no-train`` skips it).

Each row is one malformed call of a contract method (one defect in an otherwise valid
call); each cell says what the implementation did with it:

* ``ValueError naming `arg```  -- the clear error the contract asks for;
* ``ValueError (argument not named)`` -- an error, but it does not say which argument;
* ``<Exception type>``         -- a crash from deep inside (LinAlgError, IndexError, ...);
* ``result: NaN`` / ``result: finite`` -- silent garbage: the call returned numbers.

The script only uses the contract, by its old import path ``impls.contract.load_implementation``
(the one checkouts from before ``reference/contract.py`` have too), so the same
file runs against any version of the implementations (the before/after columns). The spec-suite section that requires the errors is
``spec_tests/test_validation.py``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tarfile
import tempfile
import warnings
from pathlib import Path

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


# ------------------------------------------------------------------ edge cases

def _hanging_tree(lam: float) -> dict:
    """One transition 0 -> 1 (γ = 0.9, μ_Q = 1, r = 1): state 1 hangs, Φ = [1, -0.9]."""
    return dict(states=np.array([0]), actions=np.array([0]), rewards=np.array([1.0]), next_states=np.array([1]),
                terminals=np.array([False]), policy=np.array([0, 0]), n_states=2, n_actions=1, gamma=0.9, mu_q=1.0,
                sigma_q2=1.0, sigma_r2=lam)


def _repeated_gp(sigma_r2: float) -> dict:
    x = np.array([[0.1, -0.4], [0.6, 0.3], [0.1, -0.4], [0.6, 0.3]])
    x_next = np.array([[0.2, 0.5], [-0.3, -0.1], [0.2, 0.5], [-0.3, -0.1]])
    return dict(x=x, x_next=x_next, rewards=np.array([1.0, -0.5, 0.5, 0.0]), terminals=np.zeros(4, dtype=bool),
                x_query=x[:2], kernel="rbf", lengthscales=(0.5, 0.5), kernel_variance=1.0, gamma=0.9, mu_q=0.3,
                sigma_r2=sigma_r2)


_EQ8_OUTSIDE_DATA_AND_PRIOR = dict(states=np.array([0]), actions=np.array([0]), rewards=np.array([-0.15519839068920654]),
                next_states=np.array([2]), terminals=np.array([False]), policy=np.array([0, 0, 0]),
                p_pseudo=np.array([[0.6943190033485718], [0.0], [0.3056809966514282]]), gamma=0.99, alpha=10.0,
                mu_q=5.55)

#: (description, method, kwargs, expectation): ("value", None) -- an exact answer computed by
#: :func:`expected_value`; ("error", argument) -- a ValueError naming it
EDGE_CASES = [
    *[(f"Eq. 6 on a hanging tree, λ = {lam:g}", "tabular_posterior_mean", _hanging_tree(lam), ("value", None))
      for lam in (1e-300, 1e-20, 1e-16, 1e-15, 1e-14, 1e-12)],
    ("Eq. 3, repeated transitions, σ_r² = 1e-300", "gp_posterior", _repeated_gp(1e-300), ("value", None)),
    ("Alg. 2 loss with rewards of 1e200", "alg2_critic_loss",
     _tabular_call("alg2_critic_loss", rewards=np.array([1e200, 0.5, -1.0])), ("error", "rewards")),
    ("kernel='RBF' (quoted in the message)", "gp_posterior", _gp_call(kernel="RBF"), ("error", "'RBF'")),
    ("Eq. 8 with a state outside data and prior", "fit_tabular_q", _EQ8_OUTSIDE_DATA_AND_PRIOR, ("value", None)),
]


def expected_value(method: str, kwargs: dict) -> np.ndarray:
    """The exact answer of an edge case (spec_tests.exact: rational arithmetic), as floats."""
    from spec_tests import exact
    k = kwargs
    if method == "tabular_posterior_mean":
        return np.reshape(exact.eq6_posterior_mean(k["states"], k["actions"], k["rewards"], k["next_states"],
                                                   k["terminals"], k["policy"], n_states=k["n_states"],
                                                   n_actions=k["n_actions"], gamma=k["gamma"], mu_q=k["mu_q"],
                                                   lam=k["sigma_r2"] / k["sigma_q2"]), (k["n_states"], k["n_actions"]))
    if method == "fit_tabular_q":
        shape = np.shape(k["p_pseudo"])
        return np.reshape(exact.eq8_nearest_minimiser(k["states"], k["actions"], k["rewards"], k["next_states"],
                                                      k["terminals"], k["policy"], np.ravel(k["p_pseudo"]),
                                                      n_states=shape[0], n_actions=shape[1], gamma=k["gamma"],
                                                      alpha=k["alpha"], mu_q=k["mu_q"]), shape)
    if method == "gp_posterior":
        # repeated transitions: as σ_r² → 0 the posterior of the distinct ones with mean rewards
        import scipy.linalg

        from reference import gp
        half = len(k["rewards"]) // 2
        kern = gp.Kernel("rbf", tuple(k["lengthscales"]), k["kernel_variance"])
        x, x_next = k["x"][:half], k["x_next"][:half]
        gammas = np.full(half, k["gamma"])
        r = 0.5 * (k["rewards"][:half] + k["rewards"][half:])
        K_R = gp.reward_covariance(kern, x, x_next, gammas)
        K_QR = gp.cross_covariance(kern, x, x_next, gammas, k["x_query"])
        return k["mu_q"] + K_QR.T @ scipy.linalg.cho_solve(scipy.linalg.cho_factor(K_R),
                                                           r - (1 - gammas) * k["mu_q"])
    raise KeyError(method)


def raw_outcome(impl, method: str, kwargs: dict) -> dict:
    """What the call returned or raised, JSON-ready (judged by :func:`judge_edge`)."""
    fn = getattr(impl, method, None)
    if not callable(fn):
        return {"kind": "not provided"}
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            result = fn(**kwargs)
    except Exception as err:  # noqa: BLE001 -- which exception it is, is the outcome
        return {"kind": "raised", "type": type(err).__name__, "value_error": isinstance(err, ValueError),
                "message": str(err).splitlines()[0] if str(err) else ""}
    first = result[0] if isinstance(result, tuple) else result
    return {"kind": "value", "value": np.asarray(first, dtype=float).tolist()}


def judge_edge(outcome: dict, expectation: tuple, expected: np.ndarray | None) -> str:
    kind, what = expectation
    if outcome["kind"] == "not provided":
        return "not provided"
    if outcome["kind"] == "raised":
        named = outcome.get("value_error") and what is not None and what in outcome["message"]
        return f"ValueError naming {what} (good)" if named else f"{outcome['type']}: {outcome['message'][:90]}"
    value = np.asarray(outcome["value"], dtype=float)
    if kind == "error":
        return "result: NaN/inf" if not np.all(np.isfinite(value)) else "result: finite (no error)"
    if not np.all(np.isfinite(value)):
        return f"{int(np.sum(~np.isfinite(value)))} of {value.size} values NaN/inf"
    err = float(np.max(np.abs(value - np.reshape(expected, value.shape))))
    return f"accurate (error {err:.1e})" if err <= 1e-9 * (1 + float(np.max(np.abs(expected)))) else \
        f"wrong by {err:.3g}"


def _raw_outcomes(names: list[str]) -> dict:
    out = {}
    for name in names:
        try:
            impl = load_implementation(name)
        except ImplementationNotFound as err:
            out[name] = {"error": str(err)}
            continue
        out[name] = [raw_outcome(impl, method, kwargs) for _, method, kwargs, _ in EDGE_CASES]
    return out


def _raw_outcomes_at(rev: str, names: list[str]) -> dict | None:
    """The raw outcomes of the edge cases for the implementations of revision ``rev`` (its tree
    from ``git archive``, this file run against it in a subprocess); None where git cannot."""
    root = Path(__file__).resolve().parents[2]
    with tempfile.TemporaryDirectory() as tmp:
        archive = Path(tmp) / "tree.tar"
        try:
            subprocess.run(["git", "-C", str(root), "archive", "--format=tar", "-o", str(archive), rev], check=True,
                           capture_output=True)
        except (OSError, subprocess.CalledProcessError) as err:
            print(f"bad_inputs: cannot take revision {rev} ({err}); showing this checkout only", file=sys.stderr)
            return None
        tree = Path(tmp) / "tree"
        with tarfile.open(archive) as tar:
            tar.extractall(tree, filter="data")
        env = dict(os.environ, PYTHONPATH=str(tree), PYTHONWARNINGS="ignore")
        proc = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--raw-json", "--impl", ",".join(names)],
                              cwd=str(tree), env=env, capture_output=True, text=True, timeout=600, check=False)
        if proc.returncode != 0:
            print(f"bad_inputs: revision {rev} failed:\n{proc.stderr[-2000:]}", file=sys.stderr)
            return None
        return json.loads(proc.stdout.strip().splitlines()[-1])


def edge_table(names: list[str], before: str | None) -> str:
    now = _raw_outcomes(names)
    then = _raw_outcomes_at(before, names) if before else None
    cols = [f"{n} ({before})" for n in names] if then else []
    cols += [f"{n} (now)" for n in names]
    lines = ["| method | edge case | " + " | ".join(cols) + " |", "|---|---|" + "---|" * len(cols)]
    for i, (description, method, kwargs, expectation) in enumerate(EDGE_CASES):
        expected = expected_value(method, kwargs) if expectation[0] == "value" else None
        cells = []
        for source in ([then] if then else []) + [now]:
            for n in names:
                rows = source.get(n)
                cells.append("—" if not isinstance(rows, list) else judge_edge(rows[i], expectation, expected))
        lines.append(f"| `{method}` | {description} | " + " | ".join(c.replace("|", "/") for c in cells) + " |")
    return "\n".join(lines) + "\n"


def train_table() -> str:
    """cvp-train's bad inputs (spec_tests/tools/train_bad_inputs.py): before as measured there, and now."""
    from spec_tests.tools.train_bad_inputs import cases, run_case
    lines = ["| cvp-train case | before (b6d73ab) | now |", "|---|---|---|"]
    for case in cases():
        lines.append(f"| {case['name']} | {case['before']} | {run_case(case)} |".replace("\n", " "))
    return "\n".join(lines) + "\n"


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
    parser.add_argument("--out", help="write the markdown tables here (default: stdout)")
    parser.add_argument("--before", default=BEFORE_ISSUE_22,
                        help=f"also judge the edge cases at this git revision (default {BEFORE_ISSUE_22}; '' for none)")
    parser.add_argument("--no-train", action="store_true", help="skip the cvp-train cases (a minute or two)")
    parser.add_argument("--raw-json", action="store_true", help=argparse.SUPPRESS)  # the --before subprocess
    args = parser.parse_args(argv)
    names = [n.strip() for n in args.impl.split(",") if n.strip()]
    if args.raw_json:
        print(json.dumps(_raw_outcomes(names)))
        return 0
    text = ("## Malformed calls\n\n" + table(names)
            + "\n## Edge cases: the answer each must give\n\n" + edge_table(names, args.before or None))
    if not args.no_train:
        text += "\n## cvp-train: its settings checked before anything runs\n\n" + train_table()
    if args.out:
        with open(args.out, "w") as fh:
            fh.write(text)
    else:
        sys.stdout.write(text)
    return 0


#: the commit before the edge cases were handled (the --before default)
BEFORE_ISSUE_22 = "b6d73ab"

if __name__ == "__main__":
    sys.exit(main())
