"""Hypothesis strategies for the spec suite, all in one module (as array-api-tests does).

* ``mdps``              random deterministic tabular MDPs (terminal states allowed)
* ``datasets``          offline datasets drawn from an MDP: free (s, a) pairs with exact
                        duplicates, or whole episodic traces; self-loops and hanging next
                        states arise naturally
* ``policies``          deterministic policies
* ``tabular_problems``  (MDP, dataset, policy) bundles, printed as pasteable Python
* ``gp_problems``       small continuous datasets for the RBF kernel (Eq. 3, Alg. 1), empty
                        ones too where asked (``min_points=0``)
* ``malformed_calls``   a valid contract call with one defect (``DEFECTS``), for the
                        input-validation section (``test_validation.py``)
* ``lambdas_any_scale`` λ = σ_r²/σ_Q² over the audited range: the contract's [1e-300, 1e3], or
                        [--min-lambda, 1e3] in a restricted audit (``spec_tests/tolerances.py``)

Rewards are multiples of 1/4 in [-1, 1] and γ is rounded to two decimals so that
counter-examples stay short and exactly reproducible. γ is drawn from {0} ∪ [0.3, 0.95]
wherever the paper states a clause for γ ∈ [0, 1); only Lemmas 3 and 4 (stated for
γ ∈ (0, 1)) draw γ > 0 alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from hypothesis import strategies as st

from reference.mdp import TabularDataset, TabularMDP, dataset_from_pairs, rollout_pairs, sa_index
from spec_tests import tolerances

REWARDS = st.sampled_from([-1.0, -0.75, -0.5, -0.25, 0.0, 0.25, 0.5, 0.75, 1.0])
#: γ ∈ (0, 1): the Appendix B analysis (γ = 0 is its own clause, appB:gamma0).
POSITIVE_GAMMAS = st.floats(0.3, 0.95).map(lambda g: round(g, 2))
GAMMAS = st.one_of(st.just(0.0), POSITIVE_GAMMAS)


def lambdas_any_scale():
    """λ = 10^(u/2) for whole u, from the audited minimum (``tolerances.min_lambda()``: 1e-300 unless a
    restricted audit raises it) to 1e3. Read when first drawn, so a ``--min-lambda`` given on the command
    line applies however early the test module was imported."""
    def build():
        lowest = tolerances.min_lambda()
        u_min = math.ceil(2 * math.log10(lowest) - 1e-9)
        while 10.0 ** (u_min / 2) < lowest:
            u_min += 1
        return st.integers(u_min, int(2 * math.log10(tolerances.MAX_LAMBDA))).map(lambda u: 10.0 ** (u / 2))
    return st.deferred(build)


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
    """|S| from 1 (a single state, every transition a self-loop) and |A| from 1."""
    n_s = draw(st.integers(1, max_states))
    n_a = draw(st.integers(1, max_actions))
    next_state = draw(st.tuples(*[st.tuples(*[st.integers(0, n_s - 1)] * n_a)] * n_s))
    reward = draw(st.tuples(*[st.tuples(*[REWARDS] * n_a)] * n_s))
    # state 0 is never terminal, so there is always something to observe
    terminal = (False,) + draw(st.tuples(*[st.booleans()] * (n_s - 1)))
    return TabularMDP(next_state=next_state, reward=reward, terminal=terminal, gamma=draw(gammas))


@st.composite
def datasets(draw, mdp: TabularMDP, max_transitions: int = 10, min_transitions: int = 1) -> TabularDataset:
    """``min_transitions=0`` lets the dataset be empty (about one draw in eight) for the clauses
    that are stated for it (the posterior is then the prior)."""
    live = [s for s in range(mdp.n_states) if not mdp.terminal[s]]
    pair = st.tuples(st.sampled_from(live), st.integers(0, mdp.n_actions - 1))
    if min_transitions == 0 and draw(st.integers(0, 7)) == 0:
        pairs = []
    elif draw(st.booleans()):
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
                     max_transitions: int = 10, min_transitions: int = 1) -> TabularProblem:
    mdp = draw(mdps(max_states, max_actions, gammas))
    data = draw(datasets(mdp, max_transitions, min_transitions))
    pi = draw(policies(mdp.n_states, mdp.n_actions))
    return TabularProblem(mdp=mdp, dataset=data, policy=pi)


def next_action_matters(problem: TabularProblem) -> bool:
    """Some transition bootstraps (γ_i > 0) from a next state whose action π(s'_i) differs from
    π(s_i): there, an implementation that evaluates Q(s'_i, π(s_i)) gets another residual."""
    d = problem.dataset
    return problem.gamma > 0 and any(not done and problem.policy[s2] != problem.policy[s]
                                     for s, s2, done in zip(d.states, d.next_states, d.terminals))


@st.composite
def problems_where_next_action_matters(draw, max_states: int = 5, max_actions: int = 3,
                                       max_transitions: int = 10) -> TabularProblem:
    """A tabular problem with |A| ≥ 2, γ > 0 and a policy that differs between the source
    and the next state of a bootstrapped transition (see :func:`next_action_matters`)."""
    problem = draw(tabular_problems(POSITIVE_GAMMAS, max(2, max_states), max(2, max_actions), max_transitions)
                   .filter(lambda p: p.dataset.n_actions >= 2
                           and any(s != s2 and not done for s, s2, done in
                                   zip(p.dataset.states, p.dataset.next_states, p.dataset.terminals))))
    d = problem.dataset
    i = next(i for i in range(len(d)) if d.states[i] != d.next_states[i] and not d.terminals[i])
    s, s2 = d.states[i], d.next_states[i]
    shift = draw(st.integers(1, d.n_actions - 1))
    policy = list(problem.policy)
    policy[s2] = (policy[s] + shift) % d.n_actions
    return TabularProblem(mdp=problem.mdp, dataset=d, policy=tuple(policy))


@st.composite
def pseudo_tables(draw, n_states: int, n_actions: int, zeros: bool = True) -> np.ndarray:
    """A p_pseudo table over S × A. With ``zeros``, some entries are exactly 0 (about half the
    draws), so that Eq. 8 can leave directions free; every positive entry is at least
    0.2/|X| of the mass before normalising, which keeps the rest well conditioned."""
    n_x = n_states * n_actions
    seed = draw(st.integers(0, 2**16))
    mask = np.ones(n_x, dtype=bool)
    if zeros and draw(st.booleans()):
        mask = np.asarray(draw(st.lists(st.booleans(), min_size=n_x, max_size=n_x)), dtype=bool)
        if not mask.any():
            mask[draw(st.integers(0, n_x - 1))] = True
    p = (0.2 / n_x + 0.8 * np.random.default_rng(seed).dirichlet(np.ones(n_x))) * mask
    return (p / p.sum()).reshape(n_states, n_actions)


# ---------------------------------------------------------------- continuous data

@dataclass(frozen=True)
class GPProblem:
    """A small continuous dataset for Eq. 3 / Alg. 1 (states and actions in [-1, 1]).

    ``state_dim`` and ``action_dim`` (d_s, d_a) are only needed when the dataset is empty, where the
    rows cannot tell them; when given they must agree with the rows.
    """

    states: tuple[tuple[float, ...], ...]
    actions: tuple[tuple[float, ...], ...]
    rewards: tuple[float, ...]
    next_states: tuple[tuple[float, ...], ...]
    terminals: tuple[bool, ...]
    lengthscales: tuple[float, ...]
    gamma: float
    state_dim: int | None = None
    action_dim: int | None = None

    def dims(self) -> tuple[int, int]:
        """(d_s, d_a)."""
        if self.states:
            d_s, d_a = len(self.states[0]), len(self.actions[0])
            if (self.state_dim not in (None, d_s)) or (self.action_dim not in (None, d_a)):
                raise ValueError(f"GPProblem: state_dim={self.state_dim}, action_dim={self.action_dim} disagree "
                                 f"with the rows (d_s = {d_s}, d_a = {d_a}); drop them or make them agree")
            return d_s, d_a
        if self.state_dim is None or self.action_dim is None:
            raise ValueError("GPProblem with an empty dataset: give state_dim and action_dim (d_s, d_a), "
                             "which empty rows cannot tell")
        return self.state_dim, self.action_dim

    def arrays(self):
        """(S (n, d_s), A (n, d_a), r (n,), S' (n, d_s), terminals (n,)), 2-D also when n = 0."""
        d_s, d_a = self.dims()
        n = len(self.rewards)
        return (np.asarray(self.states, float).reshape(n, d_s), np.asarray(self.actions, float).reshape(n, d_a),
                np.asarray(self.rewards, float), np.asarray(self.next_states, float).reshape(n, d_s),
                np.asarray(self.terminals, bool))


def _coords(dim: int):
    return st.tuples(*[st.floats(-1, 1).map(lambda v: round(v, 2))] * dim)


@st.composite
def gp_problems(draw, max_points: int = 6, min_points: int = 1) -> GPProblem:
    """``min_points=0`` lets the dataset be empty (about one draw in eight, as ``datasets`` does) for
    the clauses that are stated for it (Eq. 3 is then the prior); ``max_points=0`` draws only empty
    ones. The default (at least one point) draws exactly what it drew before the option existed."""
    if min_points < 0 or max_points < min_points:
        raise ValueError(f"gp_problems: need 0 <= min_points <= max_points, got {min_points}, {max_points}")
    d_s = draw(st.integers(1, 2))
    d_a = draw(st.integers(1, 2))
    if min_points == 0 and (max_points == 0 or draw(st.integers(0, 7)) == 0):
        n = 0
    else:
        n = draw(st.integers(max(min_points, 1), max_points))
    return GPProblem(
        states=tuple(draw(_coords(d_s)) for _ in range(n)),
        actions=tuple(draw(_coords(d_a)) for _ in range(n)),
        rewards=tuple(draw(REWARDS) for _ in range(n)),
        next_states=tuple(draw(_coords(d_s)) for _ in range(n)),
        terminals=tuple(draw(st.booleans()) for _ in range(n)),
        lengthscales=tuple(draw(st.sampled_from([0.3, 0.5, 1.0, 2.0])) for _ in range(d_s + d_a)),
        gamma=draw(GAMMAS),
        state_dim=d_s,
        action_dim=d_a,
    )


def tanh_actor_params(d_s: int, d_a: int):
    """Parameters θ = (W, b) of the contract's probe actor π_θ(s) = tanh(s W + b)."""
    coef = st.floats(-1.5, 1.5).map(lambda v: round(v, 2))
    return st.builds(lambda w, b: {"W": np.asarray(w, float).reshape(d_s, d_a), "b": np.asarray(b, float)},
                     st.lists(coef, min_size=d_s * d_a, max_size=d_s * d_a),
                     st.lists(coef, min_size=d_a, max_size=d_a))


def flat(problem: TabularProblem, s, a):
    return sa_index(s, a, problem.dataset.n_actions)


# ------------------------------------------------------- malformed contract calls

@dataclass(frozen=True, eq=False)
class MalformedCall:
    """A contract call with exactly one defect (``spec_tests/test_validation.py``).

    ``valid`` is the call before the defect (it passes ``reference.validation``); ``kwargs`` the
    call with it; an implementation must raise a ValueError whose message names one of
    ``arguments`` (usually one; an empty batch may be blamed on any of its arrays).
    """

    method: str
    defect: str
    arguments: tuple[str, ...]
    kwargs: dict
    valid: dict


def _rounded_table(draw, shape):
    return np.asarray(draw(st.lists(st.sampled_from([-1.0, -0.5, 0.0, 0.5, 1.0]), min_size=int(np.prod(shape)),
                                    max_size=int(np.prod(shape))))).reshape(shape)


@st.composite
def valid_calls(draw, method: str) -> dict:
    """Keyword arguments of a valid call of ``method`` (small problems from the strategies above)."""
    if method in ("gp_posterior", "alg1_objective"):
        g = draw(gp_problems(max_points=4))
        S, A, R, S2, T = g.arrays()
        if method == "alg1_objective":
            return dict(params=draw(tanh_actor_params(S.shape[1], A.shape[1])), states=S, actions=A, rewards=R,
                        next_states=S2, terminals=T, lengthscales=g.lengthscales, kernel_variance=1.0,
                        gamma=g.gamma, mu_q=0.0, sigma_r2=0.1)
        x, x_next = np.hstack([S, A]), np.hstack([S2, A[::-1]])
        kernel = draw(st.sampled_from(["rbf", "delta"]))
        return dict(x=x, x_next=x_next, rewards=R, terminals=T, x_query=x[:draw(st.integers(1, len(x)))],
                    kernel=kernel, lengthscales=g.lengthscales if kernel == "rbf" else (), kernel_variance=1.0,
                    gamma=g.gamma, mu_q=0.0, sigma_r2=0.1)
    p = draw(tabular_problems(max_states=4, max_actions=3, max_transitions=5))
    d = p.dataset
    data = dict(states=d.s, actions=d.a, rewards=d.r, next_states=d.s_next, terminals=d.done)
    shape = (d.n_states, d.n_actions)
    if method == "bellman_residuals":
        return dict(q=_rounded_table(draw, shape), **data, policy=p.pi, gamma=p.gamma)
    if method == "tabular_posterior_mean":
        return dict(**data, policy=p.pi, n_states=d.n_states, n_actions=d.n_actions, gamma=p.gamma, mu_q=0.0,
                    sigma_q2=1.0, sigma_r2=0.1)
    if method == "fit_tabular_q":
        return dict(**data, policy=p.pi, p_pseudo=np.full(shape, 1.0 / d.n_state_actions), gamma=p.gamma,
                    alpha=1.0, mu_q=0.0)
    n = draw(st.integers(1, 2))
    pseudo_states = np.repeat(np.concatenate([d.s, d.s_next]), n)         # S_B: 2|B| states, n actions each
    pseudo_actions = np.asarray(draw(st.lists(st.integers(0, d.n_actions - 1), min_size=pseudo_states.size,
                                              max_size=pseudo_states.size)), dtype=int)
    return dict(q=_rounded_table(draw, shape), **data, next_actions=p.pi[d.s_next], pseudo_states=pseudo_states,
                pseudo_actions=pseudo_actions, n_samples=n, gamma=p.gamma, alpha=1.0, mu_q=0.0)


def _set(name, value):
    """A defect that replaces one argument by a fixed bad value."""
    return lambda draw, kw: {name: value}


def _entry(name, bad_value):
    """A defect that puts ``bad_value(kwargs)`` at one drawn position of an array argument."""
    def apply(draw, kw):
        arr = np.array(kw[name])
        flat = arr.reshape(-1).astype(np.result_type(arr, np.asarray(bad_value(kw))))
        flat[draw(st.integers(0, flat.size - 1))] = bad_value(kw)
        return {name: flat.reshape(arr.shape)}
    return apply


def _shorter(name):
    return lambda draw, kw: {name: np.asarray(kw[name])[:-1]}


def _longer(name):
    return lambda draw, kw: {name: np.concatenate([np.asarray(kw[name]), np.asarray(kw[name])[:1]])}


def _terminals_of_length_one(draw, kw):
    n = len(kw["terminals"])
    return {"terminals": np.zeros(1 if n > 1 else 2, dtype=bool)}


def _n_states(kw):
    return np.shape(kw["q"])[0] if "q" in kw else np.shape(kw["p_pseudo"])[0] if "p_pseudo" in kw else kw["n_states"]


def _n_actions(kw):
    return np.shape(kw["q"])[1] if "q" in kw else np.shape(kw["p_pseudo"])[1] if "p_pseudo" in kw else kw["n_actions"]


_GAMMA_DEFECTS = {"γ = 1": (("gamma",), _set("gamma", 1.0)), "γ = 1.5": (("gamma",), _set("gamma", 1.5)),
                  "γ < 0": (("gamma",), _set("gamma", -0.1)), "γ = NaN": (("gamma",), _set("gamma", float("nan")))}
_MU_DEFECTS = {"μ_Q = NaN": (("mu_q",), _set("mu_q", float("nan"))), "μ_Q = inf": (("mu_q",), _set("mu_q", float("inf")))}


def _dataset_defects(rewards_nonfinite=True) -> dict:
    """Defects of the tabular dataset (states, actions, rewards, next_states, terminals)."""
    return {
        "NaN reward": (("rewards",), _entry("rewards", lambda kw: np.nan)),
        "infinite reward": (("rewards",), _entry("rewards", lambda kw: np.inf)),
        "rewards shorter than states": (("rewards",), _shorter("rewards")),
        "actions shorter than states": (("actions",), _shorter("actions")),
        "next_states longer than states": (("next_states",), _longer("next_states")),
        "terminals of length 1": (("terminals",), _terminals_of_length_one),
        "state index = |S|": (("states",), _entry("states", _n_states)),
        "negative state index": (("states",), _entry("states", lambda kw: -1)),
        "action index = |A|": (("actions",), _entry("actions", _n_actions)),
        "next state index = |S|": (("next_states",), _entry("next_states", _n_states)),
        "non-integer action index": (("actions",), _entry("actions", lambda kw: 0.5)),
    }


_POLICY_DEFECTS = {
    "policy action = |A|": (("policy",), _entry("policy", _n_actions)),
    "negative policy action": (("policy",), _entry("policy", lambda kw: -1)),
    "policy shorter than |S|": (("policy",), _shorter("policy")),
}


def _empty_batch(names):
    def apply(draw, kw):
        out = {}
        for name in names:
            arr = np.asarray(kw[name])
            out[name] = arr[:0]
        return out
    return apply


#: contract method -> {defect: (arguments an error may name, how to apply it)}
DEFECTS: dict[str, dict] = {
    "bellman_residuals": {
        **_dataset_defects(), **_POLICY_DEFECTS, **_GAMMA_DEFECTS,
        "NaN in q": (("q",), _entry("q", lambda kw: np.nan)),
        "q flattened to 1-D": (("q",), lambda draw, kw: {"q": np.asarray(kw["q"]).ravel()}),
    },
    "tabular_posterior_mean": {
        **_dataset_defects(), **_POLICY_DEFECTS, **_GAMMA_DEFECTS, **_MU_DEFECTS,
        "σ_r² = 0": (("sigma_r2",), _set("sigma_r2", 0.0)),
        "σ_r² < 0": (("sigma_r2",), _set("sigma_r2", -0.1)),
        "σ_Q² = 0": (("sigma_q2",), _set("sigma_q2", 0.0)),
        "σ_Q² < 0": (("sigma_q2",), _set("sigma_q2", -1.0)),
        "n_actions = 0": (("n_actions",), _set("n_actions", 0)),
    },
    "fit_tabular_q": {
        **_dataset_defects(), **_POLICY_DEFECTS, **_GAMMA_DEFECTS, **_MU_DEFECTS,
        "p_pseudo not summing to 1": (("p_pseudo",), lambda draw, kw: {"p_pseudo": 2.0 * np.asarray(kw["p_pseudo"])}),
        "negative p_pseudo": (("p_pseudo",), _entry("p_pseudo", lambda kw: -0.5)),
        "α < 0": (("alpha",), _set("alpha", -1.0)),
    },
    "alg2_critic_loss": {
        **_dataset_defects(), **_GAMMA_DEFECTS, **_MU_DEFECTS,
        "NaN in q": (("q",), _entry("q", lambda kw: np.nan)),
        "next action = |A|": (("next_actions",), _entry("next_actions", _n_actions)),
        "next_actions shorter than states": (("next_actions",), _shorter("next_actions")),
        "pseudo state = |S|": (("pseudo_states",), _entry("pseudo_states", _n_states)),
        "pseudo action = |A|": (("pseudo_actions",), _entry("pseudo_actions", _n_actions)),
        "a single pseudo pair": (("pseudo_states", "pseudo_actions"),
                                 lambda draw, kw: {"pseudo_states": np.asarray(kw["pseudo_states"])[:1],
                                                   "pseudo_actions": np.asarray(kw["pseudo_actions"])[:1]}),
        "pseudo pairs for one state too many": (("pseudo_states", "pseudo_actions"),
                                                lambda draw, kw: {"pseudo_states": _longer("pseudo_states")(draw, kw)["pseudo_states"],
                                                                  "pseudo_actions": _longer("pseudo_actions")(draw, kw)["pseudo_actions"]}),
        "n_samples = 0": (("n_samples",), _set("n_samples", 0)),
        "n_samples = 1.5": (("n_samples",), _set("n_samples", 1.5)),
        "empty batch": (("states", "actions", "rewards", "next_states", "terminals", "next_actions"),
                        _empty_batch(["states", "actions", "rewards", "next_states", "terminals", "next_actions",
                                      "pseudo_states", "pseudo_actions"])),
        "α = NaN": (("alpha",), _set("alpha", float("nan"))),
    },
    "gp_posterior": {
        **_GAMMA_DEFECTS, **_MU_DEFECTS,
        "NaN reward": (("rewards",), _entry("rewards", lambda kw: np.nan)),
        "rewards longer than x": (("rewards",), _longer("rewards")),
        "terminals of length 1": (("terminals",), _terminals_of_length_one),
        "x_next with one row fewer": (("x_next",), _shorter("x_next")),
        "x_query of the wrong dimension": (("x_query",), lambda draw, kw: {
            "x_query": np.hstack([kw["x_query"], np.zeros((len(kw["x_query"]), 1))])}),
        "NaN in x": (("x",), _entry("x", lambda kw: np.nan)),
        "x flattened to 1-D": (("x",), lambda draw, kw: {"x": np.asarray(kw["x"]).ravel()}),
        "σ_r² = 0": (("sigma_r2",), _set("sigma_r2", 0.0)),
        "σ_r² < 0": (("sigma_r2",), _set("sigma_r2", -0.1)),
        "σ_Q² = 0 (kernel_variance)": (("kernel_variance",), _set("kernel_variance", 0.0)),
        "unknown kernel": (("kernel",), _set("kernel", "matern")),
        "RBF with one lengthscale too few": (("lengthscales",), lambda draw, kw: {
            "kernel": "rbf", "lengthscales": (0.5,) * (np.shape(kw["x"])[1] - 1)}),
        "RBF with a zero lengthscale": (("lengthscales",), lambda draw, kw: {
            "kernel": "rbf", "lengthscales": (0.0,) + (0.5,) * (np.shape(kw["x"])[1] - 1)}),
    },
    "alg1_objective": {
        **_GAMMA_DEFECTS, **_MU_DEFECTS,
        "empty dataset": (("states", "actions", "rewards", "next_states", "terminals"),
                          _empty_batch(["states", "actions", "rewards", "next_states", "terminals"])),
        "NaN reward": (("rewards",), _entry("rewards", lambda kw: np.nan)),
        "terminals of length 1": (("terminals",), _terminals_of_length_one),
        "actions with one row fewer": (("actions",), _shorter("actions")),
        "NaN in states": (("states",), _entry("states", lambda kw: np.nan)),
        "states of the wrong dimension": (("states",), lambda draw, kw: {
            "states": np.hstack([kw["states"], np.zeros((len(kw["states"]), 1))])}),
        "W of the wrong shape": (("params", "states"), lambda draw, kw: {
            "params": {"W": np.zeros((np.shape(kw["states"])[1] + 1, np.shape(kw["actions"])[1])), "b": kw["params"]["b"]}}),
        "σ_r² = 0": (("sigma_r2",), _set("sigma_r2", 0.0)),
        "σ_Q² = 0 (kernel_variance)": (("kernel_variance",), _set("kernel_variance", 0.0)),
        "one lengthscale too many": (("lengthscales",), lambda draw, kw: {"lengthscales": tuple(kw["lengthscales"]) + (1.0,)}),
    },
}


@st.composite
def malformed_calls(draw, method: str, defect: str) -> MalformedCall:
    """A valid call of ``method`` with the one defect named (see ``DEFECTS``)."""
    arguments, apply = DEFECTS[method][defect]
    valid = draw(valid_calls(method))
    change = apply(draw, valid)
    return MalformedCall(method=method, defect=defect, arguments=arguments, kwargs={**valid, **change}, valid=valid)
