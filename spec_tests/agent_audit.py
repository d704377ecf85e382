"""Audit a deep CVP agent's whole update rule on tabular MDPs (``cvp-audit --agent``).

    cvp-audit --agent package.module:FACTORY [--draws 4] [--steps 4000] [--seed 0] [--out-dir reports/audit]

``FACTORY(dataset, policy, settings) -> agent`` builds the agent to audit: ``dataset`` an
:class:`~impls.data.offline.OfflineDataset` whose observations are one-hot states and whose actions
are one-hot actions of a random deterministic tabular MDP, ``policy`` the fixed policy (|S|,) of
action indices, ``settings`` the hyperparameters the audit fixes (``gamma``, ``alpha``, ``mu_q``,
``critic_lr``, ``tau``, ``n_samples``, ``bellman_reduction``, ``seed``). The agent must train with
its own update rule -- its optimiser, target networks, Polyak averaging, update order -- on a
*tabular* critic (one entry per state-action) with the policy fixed, every update on the whole
dataset, and expose ``train_steps(n, log_every)`` and ``q_values(observations, actions)`` (the
trainer's interface). ``examples/deep_variants/agents.py`` makes such agents of the project's
torch SAC / TD3 agents, ``examples/deep_variants/jax_agents.py`` of the jax SAC agent.

The audit trains it on ``--draws`` random problems and compares its critic with two closed forms
of the reference, at the α and p_pseudo that Alg. 2 implies for these settings (every transition
once per update, S_B = {s, s'} of all of them, a_p = π(s_p)): with C(x) the number of s_p in S_B
with (s_p, π(s_p)) = x, p = C/(2N) and α_ref = 2Nα ("mean" Bellman reduction) or 2α ("sum"),

(a) ``reference.losses.semi_gradient_fixed_point`` -- what a target-network critic converges to
    (clause ``alg:2-target``); the agent **conforms** if its table is within the tolerance of (a)
    on every draw. The tolerance follows from the training length K: the target lags the critic
    by a factor ρ = 1 - τ(1 - γ) per update, and Adam with a constant step size ends within about
    a few step sizes of a fixed point, so tol = (ρ^K + 5·lr)(1 + max|a|) + 1e-4 (float32);
(b) ``reference.losses.eq8_minimiser`` -- Eq. 8's minimiser, Claim 5's posterior mean, which the
    paper identifies with the critic; the report gives |Q - b| and b - a, the semi-gradient bias
    of Alg. 2 with target networks (not discussed in the paper).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from reference import losses
from reference.mdp import TabularDataset
from spec_tests import deep_variants

#: the settings every audited agent trains with (small problems, so a faster step and target than CORL's)
SETTINGS = {"gamma": 0.8, "alpha": 0.05, "mu_q": 0.0, "critic_lr": 1e-3, "tau": 0.05, "n_samples": 2,
            "bellman_reduction": "mean", "seed": 0}


@dataclass
class Draw:
    dataset: TabularDataset
    policy: tuple
    table: np.ndarray        # the agent's critic after training, min(Q1, Q2), (|S|, |A|)
    a: np.ndarray            # the semi-gradient fixed point
    b: np.ndarray            # Eq. 8's minimiser
    tol: float
    wall_s: float

    @property
    def dist_a(self) -> float:
        return float(np.abs(self.table - self.a).max())

    @property
    def dist_b(self) -> float:
        return float(np.abs(self.table - self.b).max())

    @property
    def bias(self) -> float:
        return float(np.abs(self.b - self.a).max())


def random_problem(rng: np.random.Generator) -> tuple[TabularDataset, tuple]:
    """A random deterministic tabular dataset (2-4 states, 2-3 actions, 4-8 transitions, rewards in
    [0, 1], 20 % terminal) and a random fixed policy."""
    n_s, n_a, n = int(rng.integers(2, 5)), int(rng.integers(2, 4)), int(rng.integers(4, 9))
    data = TabularDataset(n_states=n_s, n_actions=n_a, states=tuple(int(v) for v in rng.integers(0, n_s, n)),
                          actions=tuple(int(v) for v in rng.integers(0, n_a, n)),
                          rewards=tuple(round(float(v), 3) for v in rng.random(n)),
                          next_states=tuple(int(v) for v in rng.integers(0, n_s, n)),
                          terminals=tuple(bool(v) for v in rng.random(n) < 0.2))
    return data, tuple(int(v) for v in rng.integers(0, n_a, n_s))


def alg2_prior(data: TabularDataset, policy, settings: dict) -> tuple[np.ndarray, float]:
    """(p_pseudo, α_ref): Alg. 2's prior term on the whole dataset as Eq. 8's (see the module docstring)."""
    counts = np.zeros((data.n_states, data.n_actions))
    for s in (*data.states, *data.next_states):           # S_B = {s, s'}, a_p = π(s_p)
        counts[s, policy[s]] += 1
    n = len(data)
    return counts / (2 * n), deep_variants.eq8_alpha(settings["alpha"], settings["bellman_reduction"], n)


def one_hot_dataset(data: TabularDataset):
    """The problem as an OfflineDataset: one-hot states and one-hot actions."""
    from impls.data.offline import OfflineDataset

    eye_s, eye_a = np.eye(data.n_states), np.eye(data.n_actions)
    n = len(data)
    return OfflineDataset(observations=eye_s[list(data.states)], actions=eye_a[list(data.actions)],
                          rewards=np.asarray(data.rewards, dtype=float),
                          next_observations=eye_s[list(data.next_states)],
                          terminals=np.asarray(data.terminals, dtype=float), timeouts=np.zeros(n),
                          name="audit/tabular", provenance={"source": "spec_tests.agent_audit"})


def tolerance(a: np.ndarray, settings: dict, steps: int) -> float:
    rho = 1.0 - settings["tau"] * (1.0 - settings["gamma"])
    return float((rho ** steps + 5.0 * settings["critic_lr"]) * (1.0 + np.abs(a).max()) + 1e-4)


def load_factory(path: str):
    """The factory at ``package.module:FACTORY``."""
    from spec_tests.deep_variants import load_function

    return load_function(path, "--agent")


def audit_draw(factory, data: TabularDataset, policy, settings: dict, steps: int) -> Draw:
    p, alpha_ref = alg2_prior(data, policy, settings)
    a = losses.semi_gradient_fixed_point(data, policy, settings["gamma"], p, alpha_ref, settings["mu_q"])
    b = losses.eq8_minimiser(data, policy, settings["gamma"], p, alpha_ref, settings["mu_q"])
    start = time.perf_counter()
    agent = factory(one_hot_dataset(data), np.asarray(policy), dict(settings))
    agent.train_steps(steps, steps)
    eye_s, eye_a = np.eye(data.n_states), np.eye(data.n_actions)
    s_idx, a_idx = np.divmod(np.arange(data.n_states * data.n_actions), data.n_actions)
    table = np.asarray(agent.q_values(eye_s[s_idx], eye_a[a_idx]), dtype=float).reshape(data.n_states, data.n_actions)
    return Draw(data, tuple(policy), table, a, b, tolerance(a, settings, steps), time.perf_counter() - start)


def run(path: str, draws: int, steps: int, seed: int, settings: dict | None = None) -> list[Draw]:
    factory = load_factory(path)
    settings = {**SETTINGS, **(settings or {})}
    rng = np.random.default_rng(seed)
    return [audit_draw(factory, *random_problem(rng), settings, steps) for _ in range(draws)]


def markdown(path: str, results: list[Draw], steps: int, seed: int, settings: dict) -> tuple[str, int]:
    ok = all(d.dist_a <= d.tol for d in results)
    verdict = ("conforms -- its critic reaches the semi-gradient fixed point of Alg. 2 on every draw" if ok else
               "does not conform -- its critic ends away from the semi-gradient fixed point of Alg. 2 on "
               f"{sum(d.dist_a > d.tol for d in results)} of {len(results)} draws")
    lines = [f"# Agent audit: `{path}`", "", f"**Verdict: {verdict}.**", "",
             f"Generated by `cvp-audit --agent {path} --draws {len(results)} --steps {steps} --seed {seed}` "
             "(spec_tests/agent_audit.py). Each draw: a random deterministic tabular MDP with one-hot state and "
             f"action inputs, a fixed policy, {steps} updates of the agent's own update rule on a tabular critic, "
             "every update on the whole dataset; settings " + ", ".join(f"{k} = {v}" for k, v in settings.items())
             + ". (a) the semi-gradient fixed point (`reference.losses.semi_gradient_fixed_point`, clause "
             "`alg:2-target`), (b) Eq. 8's minimiser, Claim 5's posterior mean (`reference.losses.eq8_minimiser`), "
             "both at the α and p_pseudo Alg. 2 implies here. The agent conforms when max|Q − a| ≤ tol on every "
             "draw; tol = (ρ^K + 5·lr)(1 + max|a|) + 1e-4 with ρ = 1 − τ(1 − γ), K the updates.", "",
             ("| draw | \\|S\\| | \\|A\\| | N | max\\|Q − a\\| | tol | within | max\\|Q − b\\| | max\\|b − a\\| "
             "(semi-gradient bias) | wall s |"), "|---|---|---|---|---|---|---|---|---|---|"]
    for i, d in enumerate(results):
        lines.append(f"| {i} | {d.dataset.n_states} | {d.dataset.n_actions} | {len(d.dataset)} | {d.dist_a:.2e} | "
                     f"{d.tol:.2e} | {'yes' if d.dist_a <= d.tol else '**no**'} | {d.dist_b:.3g} | {d.bias:.3g} | "
                     f"{d.wall_s:.1f} |")
    return "\n".join(lines) + "\n", 0 if ok else 1
