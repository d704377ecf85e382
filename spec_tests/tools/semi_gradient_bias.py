"""The semi-gradient bias of Alg. 2 with target networks, measured on random tabular problems.

    python -m spec_tests.tools.semi_gradient_bias [--draws 300] [--seed 0] [--out reports/spec/semi_gradient_bias.md]

For each (γ, α) and each of two generators of random problems it draws ``--draws`` datasets, a
random policy and uniform p_pseudo, and compares (a) the fixed point a target-network critic
converges to, ``reference.losses.semi_gradient_fixed_point`` (clause ``alg:2-target``), with
(b) Eq. 8's minimiser, Claim 5's posterior mean, ``reference.losses.eq8_minimiser``: the table
gives max_x |a(x) - b(x)| over the draws (median, 90th percentile, max) and the same relative to
max_x |b(x)|. The paper does not discuss this gap; at γ = 0 it is zero.

The two generators (``GENERATORS``), both 2-5 states, 1-3 actions, 3-10 transitions, rewards
uniform in [0, 1]:

* ``independent transitions`` (:func:`independent_transitions_problem`): every transition's
  state, action, reward, next state and terminal flag drawn independently, so a (s, a) pair that
  occurs twice usually has two different rewards and next states -- the data of a stochastic
  MDP; 20 % of transitions terminal. (``spec_tests.tools.agent_audit.random_problem`` draws the same
  way.)
* ``deterministic MDP`` (:func:`deterministic_mdp_problem`): one next state and one reward per
  (s, a) (a ``reference.mdp.TabularMDP``), 20 % of the states other than state 0 terminal, and
  the dataset is (s, a) pairs drawn uniformly from the non-terminal states and observed in that
  MDP -- the paper's tabular setting.

The size of the gap depends on the generator, most at small α (the report says why and shows both).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from reference import losses
from reference.mdp import TabularDataset, TabularMDP, dataset_from_pairs

GAMMAS = (0.5, 0.9, 0.99)
ALPHAS = (0.01, 0.1, 1.0, 10.0)


def _sizes(rng: np.random.Generator) -> tuple[int, int, int]:
    return int(rng.integers(2, 6)), int(rng.integers(1, 4)), int(rng.integers(3, 11))


def independent_transitions_problem(rng: np.random.Generator):
    """(dataset, policy, p_pseudo): every transition drawn independently (see the module docstring)."""
    n_s, n_a, n = _sizes(rng)
    data = TabularDataset(n_states=n_s, n_actions=n_a, states=tuple(int(v) for v in rng.integers(0, n_s, n)),
                          actions=tuple(int(v) for v in rng.integers(0, n_a, n)),
                          rewards=tuple(float(v) for v in rng.random(n)),
                          next_states=tuple(int(v) for v in rng.integers(0, n_s, n)),
                          terminals=tuple(bool(v) for v in rng.random(n) < 0.2))
    return data, tuple(int(v) for v in rng.integers(0, n_a, n_s)), np.full((n_s, n_a), 1.0 / (n_s * n_a))


#: the generator of the first version of this report, under its former name
random_problem = independent_transitions_problem


def deterministic_mdp(rng: np.random.Generator, n_states: int, n_actions: int) -> TabularMDP:
    """A random deterministic MDP: next state and reward (uniform in [0, 1]) fixed per (s, a); each
    state but state 0 terminal with probability 0.2 (γ is irrelevant here: the report sets it)."""
    next_state = tuple(tuple(int(v) for v in row) for row in rng.integers(0, n_states, (n_states, n_actions)))
    reward = tuple(tuple(float(v) for v in row) for row in rng.random((n_states, n_actions)))
    terminal = (False,) + tuple(bool(v) for v in rng.random(n_states - 1) < 0.2)
    return TabularMDP(next_state=next_state, reward=reward, terminal=terminal, gamma=0.0)


def deterministic_mdp_problem(rng: np.random.Generator):
    """(dataset, policy, p_pseudo): (s, a) pairs, uniform over the live states, observed in a random
    deterministic MDP -- one next state and one reward per (s, a) (see the module docstring)."""
    n_s, n_a, n = _sizes(rng)
    mdp = deterministic_mdp(rng, n_s, n_a)
    live = [s for s in range(n_s) if not mdp.terminal[s]]
    pairs = [(live[int(i)], int(a)) for i, a in zip(rng.integers(0, len(live), n), rng.integers(0, n_a, n))]
    data = dataset_from_pairs(mdp, pairs)
    return data, tuple(int(v) for v in rng.integers(0, n_a, n_s)), np.full((n_s, n_a), 1.0 / (n_s * n_a))


#: name -> (problem generator, what it draws: one line for the report)
GENERATORS = {
    "independent transitions": (
        independent_transitions_problem,
        ("every transition's state, action, reward (uniform in [0, 1]), next state and terminal flag (20 %) drawn "
         "independently, so a repeated (s, a) usually has different rewards and next states (a stochastic MDP's "
         "data); `spec_tests.tools.agent_audit.random_problem` draws the same way")),
    "deterministic MDP": (
        deterministic_mdp_problem,
        ("a random deterministic MDP -- one next state and one reward (uniform in [0, 1]) per (s, a), 20 % of the "
         "states but state 0 terminal -- observed at (s, a) pairs drawn uniformly from its non-terminal states, so "
         "a repeated (s, a) repeats its transition exactly (the paper's tabular setting)")),
}


def measure(draws: int, seed: int, gammas=GAMMAS, alphas=ALPHAS, generator: str = "independent transitions") -> list[dict]:
    make = GENERATORS[generator][0]
    salt = list(GENERATORS).index(generator)   # the independent generator keeps the report's first seeds
    rows = []
    for gamma in gammas:
        for alpha in alphas:
            key = [seed, int(gamma * 100), int(alpha * 10)] + ([salt] if salt else [])
            if salt or alpha < 0.1:
                key.append(round(alpha * 1000))     # α < 0.1: a cell of its own (int(α·10) would be 0)
            rng = np.random.default_rng(key)
            gaps, rel = [], []
            for _ in range(draws):
                data, policy, p = make(rng)
                a = losses.semi_gradient_fixed_point(data, policy, gamma, p, alpha, 0.0)
                b = losses.eq8_minimiser(data, policy, gamma, p, alpha, 0.0)
                gaps.append(float(np.abs(a - b).max()))
                rel.append(gaps[-1] / max(float(np.abs(b).max()), 1e-12))
            rows.append({"generator": generator, "gamma": gamma, "alpha": alpha, "draws": draws,
                         "abs": np.quantile(gaps, [0.5, 0.9, 1.0]), "rel": np.quantile(rel, [0.5, 0.9, 1.0])})
    return rows


_HEADER = ["| γ | α | draws | max\\|a − b\\|: median | 90th pct | max | relative to max\\|b\\|: median | 90th pct | max |",
           "|---|---|---|---|---|---|---|---|---|"]


def _table(rows: list[dict]) -> list[str]:
    return _HEADER + [f"| {r['gamma']:g} | {r['alpha']:g} | {r['draws']} | " + " | ".join(f"{v:.3g}" for v in r["abs"])
                      + " | " + " | ".join(f"{v:.3g}" for v in r["rel"]) + " |" for r in rows]


def _median_comparison(rows: list[dict]) -> list[str]:
    """γ × α: the median gap under each generator side by side (where both were measured)."""
    by = {(r.get("generator", "independent transitions"), r["gamma"], r["alpha"]): r["abs"][0] for r in rows}
    names = list(GENERATORS)
    cells = sorted({(g, a) for (_, g, a) in by}, key=lambda c: (c[0], c[1]))
    if not all((n, g, a) in by for n in names for g, a in cells):
        return []
    out = ["## Median max|a − b| by generator", "",
           "| γ | α | " + " | ".join(names) + " | deterministic / independent |", "|---|---|" + "---|" * (len(names) + 1)]
    for g, a in cells:
        ind, det = by[names[0], g, a], by[names[1], g, a]
        ratio = f"{det / ind:.3g}" if ind > 0 else "—"
        out.append(f"| {g:g} | {a:g} | {ind:.3g} | {det:.3g} | {ratio} |")
    return out + [""]


def markdown(rows: list[dict], seed: int) -> str:
    lines = ["# The semi-gradient bias of Alg. 2 with target networks", "",
             (f"Generated by `python -m spec_tests.tools.semi_gradient_bias` (seed {seed}). (a): the fixed point a "
             "target-network critic converges to (`reference.losses.semi_gradient_fixed_point`, clause "
             "`alg:2-target`); (b): Eq. 8's minimiser, Claim 5's posterior mean (`reference.losses.eq8_minimiser`). "
             "Datasets of 2-5 states, 1-3 actions and 3-10 transitions from each generator below, a random policy, "
             "uniform p_pseudo, μ_Q = 0."), "",
             ("**The size of the gap depends on the generator**, most at small α, so quote the generator with the "
              "gap. On a deterministic MDP the data are consistent: as α → 0 both (a) and (b) solve the Bellman "
              "equations exactly wherever the data determine Q, and at γ = 0.5 the gap shrinks with α (it is what "
              "the data leave free, and an O(α) term). With independent transitions a repeated (s, a) brings "
              "rewards and next states that disagree: (a) and (b) are two different least-squares compromises "
              "and differ at every α. Near γ = 1 another effect dominates: on a cycle the data close, Eq. 8 weighs "
              "each Bellman equation through Φ (on a self-loop a row 1 − γ, so (1 − γ)² against the prior) and "
              "the target-network update through the one-hot rows of (s, a) only (1 − γ), so (b) is pulled much "
              "further towards μ_Q than (a) on values of order 1/(1 − γ); at γ = 0.99 and small α the "
              "deterministic generator's gap is the larger."), ""]
    lines += _median_comparison(rows)
    generators = list(dict.fromkeys(r.get("generator", "independent transitions") for r in rows))
    for name in generators:
        lines += [f"## Generator: {name}", "", f"{GENERATORS[name][1][0].upper()}{GENERATORS[name][1][1:]}.", ""]
        lines += _table([r for r in rows if r.get("generator", "independent transitions") == name]) + [""]
    return "\n".join(lines).rstrip("\n") + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--draws", type=int, default=300, help="random problems per (generator, γ, α) cell (default 300)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("reports/spec/semi_gradient_bias.md"))
    args = parser.parse_args(argv)
    if args.draws < 1:
        parser.error("--draws must be at least 1")
    rows = [r for name in GENERATORS for r in measure(args.draws, args.seed, generator=name)]
    text = markdown(rows, args.seed)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
