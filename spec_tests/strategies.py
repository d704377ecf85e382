"""Hypothesis strategies for the spec suite, all in one module (as array-api-tests does).

* ``mdps``              random deterministic tabular MDPs (terminal states allowed)
* ``datasets``          offline datasets drawn from an MDP: free (s, a) pairs with exact
                        duplicates, or whole episodic traces; self-loops and hanging next
                        states arise naturally
* ``policies``          deterministic policies
* ``tabular_problems``  (MDP, dataset, policy) bundles, printed as pasteable Python
* ``gp_problems``       small continuous datasets for the RBF kernel (Eq. 3, Alg. 1)

Rewards are multiples of 1/4 in [-1, 1] and γ is rounded to two decimals so that
counter-examples stay short and exactly reproducible.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from hypothesis import strategies as st

from reference.mdp import TabularDataset, TabularMDP, dataset_from_pairs, rollout_pairs, sa_index

REWARDS = st.sampled_from([-1.0, -0.75, -0.5, -0.25, 0.0, 0.25, 0.5, 0.75, 1.0])
#: γ ∈ (0, 1): the Appendix B analysis (γ = 0 is its own clause, appB:gamma0).
POSITIVE_GAMMAS = st.floats(0.3, 0.95).map(lambda g: round(g, 2))
GAMMAS = st.one_of(st.just(0.0), POSITIVE_GAMMAS)


@dataclass(frozen=True)
class TabularProblem:
    """An MDP, a dataset drawn from it and a deterministic policy to evaluate.

    Its repr is valid Python (with ``from reference.mdp import *`` and
    ``from spec_tests.strategies import TabularProblem``), so a Hypothesis counter-example
    can be pasted into a regression test.
    """

    mdp: TabularMDP
    dataset: TabularDataset
    policy: tuple[int, ...]

    @property
    def gamma(self) -> float:
        return self.mdp.gamma

    @property
    def pi(self) -> np.ndarray:
        return np.asarray(self.policy, dtype=int)

    def data_args(self) -> tuple:
        """(states, actions, rewards, next_states, terminals) as NumPy arrays."""
        d = self.dataset
        return d.s, d.a, d.r, d.s_next, d.done

    def gp_inputs(self):
        """The tabular problem in Eq. 3's form: x = (s, a) vectors for the delta kernel.

        Returns (x, x_next, x_query) with x_next = (s', π(s')) and x_query all of S × A
        in flat-index order.
        """
        d = self.dataset
        x = np.stack([d.s, d.a], axis=1).astype(float)
        x_next = np.stack([d.s_next, self.pi[d.s_next]], axis=1).astype(float)
        ss, aa = np.meshgrid(np.arange(d.n_states), np.arange(d.n_actions), indexing="ij")
        x_query = np.stack([ss.ravel(), aa.ravel()], axis=1).astype(float)
        return x, x_next, x_query


@st.composite
def mdps(draw, max_states: int = 5, max_actions: int = 3, gammas=GAMMAS) -> TabularMDP:
    n_s = draw(st.integers(2, max_states))
    n_a = draw(st.integers(1, max_actions))
    next_state = draw(st.tuples(*[st.tuples(*[st.integers(0, n_s - 1)] * n_a)] * n_s))
    reward = draw(st.tuples(*[st.tuples(*[REWARDS] * n_a)] * n_s))
    # state 0 is never terminal, so there is always something to observe
    terminal = (False,) + draw(st.tuples(*[st.booleans()] * (n_s - 1)))
    return TabularMDP(next_state=next_state, reward=reward, terminal=terminal, gamma=draw(gammas))


@st.composite
def datasets(draw, mdp: TabularMDP, max_transitions: int = 10) -> TabularDataset:
    live = [s for s in range(mdp.n_states) if not mdp.terminal[s]]
    pair = st.tuples(st.sampled_from(live), st.integers(0, mdp.n_actions - 1))
    if draw(st.booleans()):
        # non-episodic: free transitions, duplicates likely
        pairs = draw(st.lists(pair, min_size=1, max_size=max_transitions))
    else:
        # episodic: whole traces from start states (they stop at terminal states)
        traces = draw(st.lists(st.tuples(st.sampled_from(live),
                                         st.lists(st.integers(0, mdp.n_actions - 1), min_size=1, max_size=6)),
                               min_size=1, max_size=3))
        pairs = [p for start, acts in traces for p in rollout_pairs(mdp, start, acts)]
    return dataset_from_pairs(mdp, pairs)


def policies(n_states: int, n_actions: int):
    return st.tuples(*[st.integers(0, n_actions - 1)] * n_states)


@st.composite
def tabular_problems(draw, gammas=GAMMAS, max_states: int = 5, max_actions: int = 3,
                     max_transitions: int = 10) -> TabularProblem:
    mdp = draw(mdps(max_states, max_actions, gammas))
    data = draw(datasets(mdp, max_transitions))
    pi = draw(policies(mdp.n_states, mdp.n_actions))
    return TabularProblem(mdp=mdp, dataset=data, policy=pi)


# ---------------------------------------------------------------- continuous data

@dataclass(frozen=True)
class GPProblem:
    """A small continuous dataset for Eq. 3 / Alg. 1 (states and actions in [-1, 1])."""

    states: tuple[tuple[float, ...], ...]
    actions: tuple[tuple[float, ...], ...]
    rewards: tuple[float, ...]
    next_states: tuple[tuple[float, ...], ...]
    terminals: tuple[bool, ...]
    lengthscales: tuple[float, ...]
    gamma: float

    def arrays(self):
        return (np.asarray(self.states, float), np.asarray(self.actions, float), np.asarray(self.rewards, float),
                np.asarray(self.next_states, float), np.asarray(self.terminals, bool))


def _coords(dim: int):
    return st.tuples(*[st.floats(-1, 1).map(lambda v: round(v, 2))] * dim)


@st.composite
def gp_problems(draw, max_points: int = 6) -> GPProblem:
    d_s = draw(st.integers(1, 2))
    d_a = draw(st.integers(1, 2))
    n = draw(st.integers(1, max_points))
    return GPProblem(
        states=tuple(draw(_coords(d_s)) for _ in range(n)),
        actions=tuple(draw(_coords(d_a)) for _ in range(n)),
        rewards=tuple(draw(REWARDS) for _ in range(n)),
        next_states=tuple(draw(_coords(d_s)) for _ in range(n)),
        terminals=tuple(draw(st.booleans()) for _ in range(n)),
        lengthscales=tuple(draw(st.sampled_from([0.3, 0.5, 1.0, 2.0])) for _ in range(d_s + d_a)),
        gamma=draw(GAMMAS),
    )


def tanh_actor_params(d_s: int, d_a: int):
    """Parameters θ = (W, b) of the contract's probe actor π_θ(s) = tanh(s W + b)."""
    coef = st.floats(-1.5, 1.5).map(lambda v: round(v, 2))
    return st.builds(lambda w, b: {"W": np.asarray(w, float).reshape(d_s, d_a), "b": np.asarray(b, float)},
                     st.lists(coef, min_size=d_s * d_a, max_size=d_s * d_a),
                     st.lists(coef, min_size=d_a, max_size=d_a))


def flat(problem: TabularProblem, s, a):
    return sa_index(s, a, problem.dataset.n_actions)
