"""Deterministic tabular MDPs, offline datasets drawn from them, and exact policy evaluation.

Paper, Section 3: deterministic transitions s' = P(s, a), rewards R(s, a), discount
γ ∈ [0, 1). A state can be terminal: a transition *into* it ends the episode, and it has
no outgoing transitions (its action-values are 0 by convention and never enter the model).

State-actions are flattened to a single index x = s * n_actions + a, the index used by
every vector over X = S × A in the reference.

All containers are frozen dataclasses of tuples so that their ``repr`` is valid Python:
a Hypothesis counter-example can be pasted straight into a test.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TabularMDP:
    """A deterministic finite MDP (Section 3, "tabular").

    next_state[s][a] -- s' reached from s after a (deterministic transition kernel P).
    reward[s][a]     -- R(s, a), deterministic.
    terminal[s]      -- True if reaching s ends the episode.
    gamma            -- discount factor γ ∈ [0, 1).
    """

    next_state: tuple[tuple[int, ...], ...]
    reward: tuple[tuple[float, ...], ...]
    terminal: tuple[bool, ...]
    gamma: float

    def __post_init__(self) -> None:
        n_s, n_a = self.n_states, self.n_actions
        if not 0.0 <= self.gamma < 1.0:
            raise ValueError(f"gamma must lie in [0, 1), got {self.gamma}")
        if len(self.reward) != n_s or any(len(row) != n_a for row in self.reward):
            raise ValueError("reward must be an n_states x n_actions table matching next_state")
        if any(len(row) != n_a for row in self.next_state):
            raise ValueError("every row of next_state must have n_actions entries")
        if len(self.terminal) != n_s:
            raise ValueError("terminal must have one flag per state")
        if any(not 0 <= s2 < n_s for row in self.next_state for s2 in row):
            raise ValueError("next_state entries must be valid state indices")
        if not np.all(np.isfinite(np.asarray(self.reward, dtype=float))):
            raise ValueError("rewards must be finite (no NaN or inf)")

    @property
    def n_states(self) -> int:
        return len(self.next_state)

    @property
    def n_actions(self) -> int:
        return len(self.next_state[0])

    @property
    def P(self) -> np.ndarray:
        return np.asarray(self.next_state, dtype=int)

    @property
    def R(self) -> np.ndarray:
        return np.asarray(self.reward, dtype=float)

    @property
    def is_terminal(self) -> np.ndarray:
        return np.asarray(self.terminal, dtype=bool)


@dataclass(frozen=True)
class TabularDataset:
    """An offline dataset D of transitions (s_i, a_i, r_i, s'_i, terminal_i).

    terminal_i is True when s'_i is a terminal state (then γ_i = 0 in Eq. 1).
    Repeated (s, a) pairs are allowed (exact duplicates: the environment is deterministic).
    """

    n_states: int
    n_actions: int
    states: tuple[int, ...]
    actions: tuple[int, ...]
    rewards: tuple[float, ...]
    next_states: tuple[int, ...]
    terminals: tuple[bool, ...]

    def __post_init__(self) -> None:
        n = len(self.states)
        lengths = {len(self.actions), len(self.rewards), len(self.next_states), len(self.terminals)}
        if lengths != {n}:
            raise ValueError(
                "states, actions, rewards, next_states and terminals must have the same length; "
                f"got {[len(self.states), len(self.actions), len(self.rewards), len(self.next_states), len(self.terminals)]}"
            )
        if any(not 0 <= s < self.n_states for s in self.states + self.next_states):
            raise ValueError(f"state indices must lie in [0, {self.n_states})")
        if any(not 0 <= a < self.n_actions for a in self.actions):
            raise ValueError(f"action indices must lie in [0, {self.n_actions})")
        if not np.all(np.isfinite(np.asarray(self.rewards, dtype=float))):
            raise ValueError("dataset rewards must be finite (found NaN or inf)")

    def __len__(self) -> int:
        return len(self.states)

    @property
    def s(self) -> np.ndarray:
        return np.asarray(self.states, dtype=int)

    @property
    def a(self) -> np.ndarray:
        return np.asarray(self.actions, dtype=int)

    @property
    def r(self) -> np.ndarray:
        return np.asarray(self.rewards, dtype=float)

    @property
    def s_next(self) -> np.ndarray:
        return np.asarray(self.next_states, dtype=int)

    @property
    def done(self) -> np.ndarray:
        return np.asarray(self.terminals, dtype=bool)

    @property
    def n_state_actions(self) -> int:
        return self.n_states * self.n_actions


def sa_index(s, a, n_actions: int):
    """Flat index x = s * |A| + a of a state-action (works elementwise on arrays)."""
    return np.asarray(s) * n_actions + np.asarray(a)


def dataset_from_pairs(mdp: TabularMDP, pairs) -> TabularDataset:
    """Observe the transitions of ``mdp`` at the given (s, a) pairs (duplicates kept).

    Pairs at terminal states are dropped: a terminal state has no outgoing transition.
    """
    kept = [(int(s), int(a)) for s, a in pairs if not mdp.terminal[int(s)]]
    states = tuple(s for s, _ in kept)
    actions = tuple(a for _, a in kept)
    next_states = tuple(mdp.next_state[s][a] for s, a in kept)
    return TabularDataset(
        n_states=mdp.n_states,
        n_actions=mdp.n_actions,
        states=states,
        actions=actions,
        rewards=tuple(float(mdp.reward[s][a]) for s, a in kept),
        next_states=next_states,
        terminals=tuple(bool(mdp.terminal[s2]) for s2 in next_states),
    )


def rollout_pairs(mdp: TabularMDP, start: int, actions) -> list[tuple[int, int]]:
    """The (s, a) pairs visited by following ``actions`` from ``start`` (an episodic trace).

    The trace stops early when it enters a terminal state.
    """
    pairs, s = [], int(start)
    for a in actions:
        if mdp.terminal[s]:
            break
        pairs.append((s, int(a)))
        s = mdp.next_state[s][int(a)]
    return pairs


def episodic_dataset(mdp: TabularMDP, starts, action_sequences) -> TabularDataset:
    """A dataset made of whole episodic traces, one per (start, action sequence)."""
    pairs = []
    for start, seq in zip(starts, action_sequences):
        pairs.extend(rollout_pairs(mdp, start, seq))
    return dataset_from_pairs(mdp, pairs)


def random_mdp(rng: np.random.Generator, n_states: int, n_actions: int, gamma: float,
               p_terminal: float = 0.2) -> TabularMDP:
    """A random deterministic MDP with rewards in [-1, 1] rounded to 0.25 steps."""
    terminal = tuple(bool(t) for t in rng.random(n_states) < p_terminal)
    return TabularMDP(
        next_state=tuple(tuple(int(v) for v in row) for row in rng.integers(0, n_states, (n_states, n_actions))),
        reward=tuple(tuple(float(v) for v in row) for row in np.round(rng.uniform(-1, 1, (n_states, n_actions)) * 4) / 4),
        terminal=terminal,
        gamma=float(gamma),
    )


def all_deterministic_policies(n_states: int, n_actions: int):
    """Every deterministic policy π: S → A, as tuples (|A|^|S| of them)."""
    return itertools.product(range(n_actions), repeat=n_states)


def policy_evaluation(mdp: TabularMDP, policy) -> np.ndarray:
    """Ground-truth Q^π (|S| x |A|) by an exact linear solve of the Bellman equation (Section 3).

    Q^π(s, a) = R(s, a) + γ (1 - terminal(s')) Q^π(s', π(s')), with Q^π ≡ 0 at terminal states.
    """
    P, R, term = mdp.P, mdp.R, mdp.is_terminal
    pi = np.asarray(policy, dtype=int)
    n = mdp.n_states
    # V(s) = Q(s, π(s)) for non-terminal s; V(s) = 0 at terminal s.
    A = np.eye(n)
    b = np.zeros(n)
    for s in range(n):
        if term[s]:
            continue
        s2 = P[s, pi[s]]
        b[s] = R[s, pi[s]]
        if not term[s2]:
            A[s, s2] -= mdp.gamma
    V = np.linalg.solve(A, b)
    Q = R + mdp.gamma * np.where(term[P], 0.0, V[P])
    Q[term] = 0.0
    return Q


def reachable_states(mdp: TabularMDP, policy, starts) -> set[int]:
    """supp(η^π): the non-terminal states visited by π from the given start states."""
    seen: set[int] = set()
    frontier = [int(s) for s in starts]
    while frontier:
        s = frontier.pop()
        if s in seen or mdp.terminal[s]:
            continue
        seen.add(s)
        frontier.append(mdp.next_state[s][int(policy[s])])
    return seen
