"""Audit a deep CVP agent's whole update rule on tabular MDPs (``cvp-audit --agent``).

    cvp-audit --agent package.module:FACTORY [--draws 4] [--steps 4000] [--seed 0] [--out-dir reports/audit]

``FACTORY(dataset, policy, settings) -> agent`` builds the agent to audit: ``dataset`` an
:class:`~impls.data.offline.OfflineDataset` whose observations are one-hot states and whose actions
are one-hot actions of a random tabular MDP, ``policy`` the fixed policy -- (|S|,) action indices
(deterministic) or (|S|, |A|) probabilities π(·|s) (stochastic) -- and ``settings`` the
hyperparameters the audit fixes (``gamma``, ``alpha``, ``mu_q``, ``critic_lr``, ``tau``,
``n_samples``, ``bellman_reduction``, ``seed``, ``batch_size``: None for every update on the whole
dataset, else the size of the mini-batches the agent draws itself). The agent must train with its
own update rule -- its optimiser, target networks, Polyak averaging, update order, batch draw, noise
-- on a *tabular* twin critic (one entry per state-action and twin) with the policy fixed, and
expose ``train_steps(n, log_every)`` and ``q_values(observations, actions)`` (the trainer's
interface) and ``audit_probe``, the one-step hooks (:class:`TabularProbe`):

    probe.tables() -> (online, target)   the twin tables and their target copies, (2, |S|, |A|) each
    probe.set_tables(online, target)     set both (before the first update; nothing else changes)
    probe.record(on)                     start (or stop) recording the critics' evaluations
    probe.reads() -> [read, ...]         the evaluations since the last call, in order; each a dict:
        states, actions (M,) ints        the entries read
        values (2, M)                    what each twin table gave there
        grad (2, M) or None              the gradient the update's losses sent back to those values
        role                             "bellman" (the critic loss's Q(s, a) of the batch), "prior"
                                         (its Q(s_p, a_p) of the pseudo pairs) or None (anything else:
                                         the TD target's Q'(s', a'), the actor loss)

A stochastic policy's draws must come from the agent's own noise (so that a fresh draw each
update is the agent's doing). ``examples/deep_variants/agents.py`` makes such agents of the
project's torch SAC / TD3 agents, ``examples/deep_variants/jax_agents.py`` of the jax SAC agent.
Only the role is declared by the factory; which table a read came from, its entries, its values
and its gradient are observed.

**End-point clause** ``alg:2-target``: the audit trains the agent on ``--draws`` random problems
(a deterministic policy, every update on the whole dataset) and compares *each twin* of its
critic with two closed forms of the reference, at the α and p_pseudo that Alg. 2 implies for
these settings (every transition once per update, S_B = {s, s'} of all of them, a_p = π(s_p)):
with C(x) the number of s_p in S_B with (s_p, π(s_p)) = x, p = C/(2N) and α_ref = 2Nα ("mean"
Bellman reduction) or 2α ("sum"),

(a) ``reference.losses.semi_gradient_fixed_point`` -- what a target-network critic converges to;
    the clause holds if both twin tables are within the tolerance of (a) on every draw. The
    tolerance follows from the training length K: the target lags the critic by a factor
    ρ = 1 - τ(1 - γ) per update, and Adam with a constant step size ends within about a few step
    sizes of a fixed point, so tol = (ρ^K + 5·lr)(1 + max|a|) + 1e-4 (float32);
(b) ``reference.losses.eq8_minimiser`` -- Eq. 8's minimiser, Claim 5's posterior mean, which the
    paper identifies with the critic; the report gives |Q - b| and b - a, the semi-gradient bias
    of Alg. 2 with target networks (not discussed in the paper).

The end point does not see bugs that leave it where it is: twin tables that start equal and get
identical gradients have min = max; pseudo pairs of a full batch with a deterministic policy are
the same every update; the fixed point does not depend on τ. **One-step clauses** (on
:data:`ONE_STEP_PROBLEMS` problems drawn from ``--seed``: distinct (s, a) per transition, a
stochastic policy, mini-batches of ``ONE_STEP_SETTINGS["batch_size"]``, *unequal* random twin
tables and target tables set through the probe, then :data:`ONE_STEP_UPDATES` updates, each
judged from the tables before it):

* ``agent:polyak`` -- each target table is unchanged (a delayed target update, as TD3's) or
  (1 - τ)·old target + τ·new online, and the targets move in at least one of the updates;
* ``agent:min-target`` -- the gradient the Bellman term sends to Q_i(s, a) is that of
  (Q_i(s, a) - y)² at y = r + γ(1 - d) min_j Q'_j(s', a'), with Q' the target tables before the
  update, read once per transition at the batch's s' and an a' of π(·|s')'s support;
* ``agent:pseudo-pairs`` -- the prior term's states are the current batch's s and s' (n of each),
  its actions in the support of π(·|s_p), and fresh draws each update: two consecutive updates'
  pseudo pairs differ, and at the rows whose state repeats (8 or more, π drawing from 2 or more
  actions: a fresh draw repeats with probability ≤ 1/2 each) not every action repeats;
* ``agent:prior-mu`` -- the prior term evaluates the online critics, and sends each
  Q_i(s_p, a_p) the gradient of α/(|B|n)(Q_i(s_p, a_p) - μ_Q)²: it reads μ_Q, not the target critic.

Every clause checks both twins (each critic and each target), never one of them or their min.
Each failure prints a counter-example that pastes and reproduces: :func:`check_one_step` or
:func:`check_end_point` on the problem as literals, raising :class:`~spec_tests.checks.CheckFailure`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from reference import losses
from reference.mdp import TabularDataset
from spec_tests import deep_variants
from spec_tests.checks import CheckFailure

#: the settings every audited agent trains with (small problems, so a faster step and target than CORL's)
SETTINGS = {"gamma": 0.8, "alpha": 0.05, "mu_q": 0.0, "critic_lr": 1e-3, "tau": 0.05, "n_samples": 2,
            "bellman_reduction": "mean", "seed": 0, "batch_size": None}
#: the one-step clauses' settings: mini-batches (with replacement) of 8 of the 6 transitions, n = 4 pseudo
#: actions per state (64 pseudo pairs per update), μ_Q ≠ 0 so that a prior reading 0 shows
ONE_STEP_SETTINGS = {**SETTINGS, "batch_size": 8, "n_samples": 4, "mu_q": -0.3}
ONE_STEP_PROBLEMS = 2
ONE_STEP_UPDATES = 2
#: float32 agents: values and gradients of order 1 agree to ~1e-7; the alternatives the clauses tell
#: apart differ by ≥ 1e-3 on these problems
ONE_STEP_TOL = 1e-5

END_POINT = "alg:2-target"
ONE_STEP_CLAUSES = {
    "agent:polyak": "after each update, each target table is unchanged (a delayed update) or (1 − τ)·old target "
                    "+ τ·new online, and the targets move in at least one update",
    "agent:min-target": "the Bellman term's gradient at Q_i(s, a) is that of (Q_i(s, a) − y)² with y = r + "
                        "γ(1 − d)·min_j Q'_j(s', a'): the min of the twin target critics, at the batch's s' and an a' π draws there",
    "agent:pseudo-pairs": "the prior term's pseudo states are the current batch's s and s' (n of each), its "
                          "actions drawn from π at s_p, fresh each update (two consecutive updates compared)",
    "agent:prior-mu": "the prior term evaluates the online critics and sends Q_i(s_p, a_p) the gradient of "
                      "α/(B·n)·(Q_i(s_p, a_p) − μ_Q)² (B the batch size): it reads μ_Q, not the target critic",
}
CLAUSES = {END_POINT: "end point: after K full-batch updates with a deterministic policy, both twin tables are "
                      "within tol of the semi-gradient fixed point (reference.losses.semi_gradient_fixed_point)",
           **ONE_STEP_CLAUSES}
TWINS = ("critic 1", "critic 2")


class TabularProbe(Protocol):
    """The one-step hooks an audited agent exposes as ``agent.audit_probe`` (the module docstring)."""

    def tables(self) -> tuple[np.ndarray, np.ndarray]: ...

    def set_tables(self, online: np.ndarray, target: np.ndarray) -> None: ...

    def record(self, on: bool) -> None: ...

    def reads(self) -> list[dict]: ...


# ---------------------------------------------------------------------------------------- end point

@dataclass
class Draw:
    dataset: TabularDataset
    policy: tuple
    tables: np.ndarray       # the agent's twin critics after training, (2, |S|, |A|) (or (1, ...): the min)
    a: np.ndarray            # the semi-gradient fixed point
    b: np.ndarray            # Eq. 8's minimiser
    tol: float
    wall_s: float
    steps: int = 0
    twins: bool = True       # False: the agent has no audit_probe and only min(Q1, Q2) was read

    @property
    def table(self) -> np.ndarray:
        """min(Q1, Q2), (|S|, |A|)."""
        return self.tables.min(0)

    @property
    def dist_a(self) -> float:
        """max over both twins of |Q_i - a|."""
        return float(np.abs(self.tables - self.a).max())

    @property
    def dist_b(self) -> float:
        return float(np.abs(self.tables - self.b).max())

    @property
    def bias(self) -> float:
        return float(np.abs(self.b - self.a).max())

    @property
    def ok(self) -> bool:
        return self.twins and self.dist_a <= self.tol


def random_problem(rng: np.random.Generator) -> tuple[TabularDataset, tuple]:
    """A random tabular dataset (2-4 states, 2-3 actions, 4-8 transitions drawn independently: a
    repeated (s, a) may have other rewards and next states; rewards in [0, 1], 20 % terminal) and a
    random deterministic fixed policy."""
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
                          name="audit/tabular", provenance={"source": "spec_tests.tools.agent_audit"})


def tolerance(a: np.ndarray, settings: dict, steps: int) -> float:
    rho = 1.0 - settings["tau"] * (1.0 - settings["gamma"])
    return float((rho ** steps + 5.0 * settings["critic_lr"]) * (1.0 + np.abs(a).max()) + 1e-4)


def load_factory(path: str):
    """The factory at ``package.module:FACTORY``."""
    from spec_tests.deep_variants import load_function

    return load_function(path, "--agent")


def _twin_tables(agent, data: TabularDataset) -> tuple[np.ndarray, bool]:
    """The online twin tables (2, |S|, |A|) through the probe; without one, min(Q1, Q2) from q_values."""
    probe = getattr(agent, "audit_probe", None)
    if probe is not None:
        online, _ = probe.tables()
        return np.asarray(online, dtype=float).reshape(2, data.n_states, data.n_actions), True
    eye_s, eye_a = np.eye(data.n_states), np.eye(data.n_actions)
    s_idx, a_idx = np.divmod(np.arange(data.n_states * data.n_actions), data.n_actions)
    q = np.asarray(agent.q_values(eye_s[s_idx], eye_a[a_idx]), dtype=float)
    return q.reshape(1, data.n_states, data.n_actions), False


def audit_draw(factory, data: TabularDataset, policy, settings: dict, steps: int) -> Draw:
    p, alpha_ref = alg2_prior(data, policy, settings)
    a = losses.semi_gradient_fixed_point(data, policy, settings["gamma"], p, alpha_ref, settings["mu_q"])
    b = losses.eq8_minimiser(data, policy, settings["gamma"], p, alpha_ref, settings["mu_q"])
    start = time.perf_counter()
    agent = factory(one_hot_dataset(data), np.asarray(policy), {**settings, "batch_size": None})
    agent.train_steps(steps, steps)
    tables, twins = _twin_tables(agent, data)
    return Draw(data, tuple(policy), tables, a, b, tolerance(a, settings, steps), time.perf_counter() - start,
                steps, twins)


def check_end_point(path: str, data: TabularDataset, policy, steps: int, settings: dict | None = None) -> Draw:
    """``alg:2-target`` on one problem: raises CheckFailure unless both twin tables end within tol of the
    semi-gradient fixed point (the end-point counter-example's snippet calls this)."""
    settings = {**SETTINGS, **(settings or {})}
    d = audit_draw(load_factory(path), data, tuple(policy), settings, steps)
    if not d.twins:
        raise CheckFailure(f"{END_POINT}: the agent has no `audit_probe`, so only min(Q1, Q2) could be read; "
                           "each twin must be checked (spec_tests/tools/agent_audit.py: the one-step hooks)")
    if d.dist_a > d.tol:
        i, s, a = np.unravel_index(int(np.abs(d.tables - d.a).argmax()), d.tables.shape)
        raise CheckFailure(f"{END_POINT}: after {steps} updates {TWINS[i]}'s Q(s={s}, a={a}) = "
                           f"{d.tables[i, s, a]:.6g}, the semi-gradient fixed point {d.a[s, a]:.6g}: "
                           f"|Q − a| = {d.dist_a:.3g} > tol {d.tol:.3g}", ratio=d.dist_a / d.tol)
    return d


# ---------------------------------------------------------------------------------------- one step

def one_step_problem(rng: np.random.Generator) -> dict:
    """A one-step problem: 4 states, 3 actions, 6 transitions with distinct (s, a) (so that a batch row
    names its transition), rewards in [0, 1], about a quarter terminal; a stochastic policy, uniform on
    2 or 3 actions per state; unequal twin tables and target tables (the twins differ by 0.5-1.5 at
    every entry, the targets are drawn apart from the critics). Values are rounded to 3 decimals (the
    snippets print them)."""
    n_s, n_a, n = 4, 3, 6
    pairs = rng.choice(n_s * n_a, n, replace=False)
    data = TabularDataset(n_states=n_s, n_actions=n_a, states=tuple(int(v) // n_a for v in pairs),
                          actions=tuple(int(v) % n_a for v in pairs),
                          rewards=tuple(round(float(v), 3) for v in rng.random(n)),
                          next_states=tuple(int(v) for v in rng.integers(0, n_s, n)),
                          terminals=tuple(bool(v) for v in rng.random(n) < 0.25))
    policy = np.zeros((n_s, n_a))
    for s in range(n_s):
        support = rng.choice(n_a, int(rng.integers(2, n_a + 1)), replace=False)
        policy[s, support] = 1.0 / len(support)

    def twins(shift):
        first = rng.normal(shift, 1.0, (n_s, n_a))
        second = first + rng.choice([-1.0, 1.0], (n_s, n_a)) * rng.uniform(0.5, 1.5, (n_s, n_a))
        return np.round(np.stack([first, second]), 3)

    return {"data": data, "policy": policy, "online": twins(0.0), "target": twins(1.0)}


@dataclass
class Observed:
    """What the one-step protocol saw: the tables before each update and after the last (``tables[k]``
    = (online, target) before update k; ``tables[0]`` the ones set), and each update's reads."""

    data: TabularDataset
    policy: np.ndarray
    settings: dict
    tables: list = field(default_factory=list)
    reads: list = field(default_factory=list)
    missing: str | None = None           # why the protocol could not run (no probe)


def observe(factory, data: TabularDataset, policy, online, target, settings: dict,
            updates: int = ONE_STEP_UPDATES) -> Observed:
    """Build the agent, set the tables, run ``updates`` updates one at a time, recording."""
    policy = np.asarray(policy, dtype=float)
    obs = Observed(data, policy, dict(settings))
    agent = factory(one_hot_dataset(data), policy, dict(settings))
    probe = getattr(agent, "audit_probe", None)
    missing = [m for m in ("tables", "set_tables", "record", "reads") if not callable(getattr(probe, m, None))]
    if missing:
        obs.missing = ("the agent has no `audit_probe`" if probe is None else
                       f"the agent's audit_probe has no {', '.join(missing)}") + \
            " (the one-step hooks: spec_tests/tools/agent_audit.py)"
        return obs
    online, target = np.asarray(online, dtype=float), np.asarray(target, dtype=float)
    probe.set_tables(online, target)
    probe.record(True)
    obs.tables.append((online, target))
    for _ in range(updates):
        agent.train_steps(1, 1)
        obs.reads.append([_read(r) for r in probe.reads()])
        got = probe.tables()
        obs.tables.append(tuple(np.asarray(t, dtype=float).reshape(online.shape) for t in got))
    probe.record(False)
    return obs


def _read(r: dict) -> dict:
    grad = r.get("grad")
    return {"states": np.asarray(r["states"], dtype=int).reshape(-1), "actions": np.asarray(r["actions"], dtype=int).reshape(-1),
            "values": np.asarray(r["values"], dtype=float).reshape(2, -1),
            "grad": None if grad is None else np.asarray(grad, dtype=float).reshape(2, -1), "role": r.get("role")}


def _tol(want) -> float:
    return ONE_STEP_TOL * (1.0 + float(np.abs(want).max(initial=0.0)))


def _close(got, want) -> bool:
    return got.shape == want.shape and bool(np.all(np.abs(got - want) <= _tol(want)))


def _rows(reads: list[dict], role) -> dict | None:
    """The reads of one role concatenated (None if there are none)."""
    mine = [r for r in reads if r["role"] == role]
    if not mine:
        return None
    grads = [r["grad"] for r in mine]
    return {"states": np.concatenate([r["states"] for r in mine]), "actions": np.concatenate([r["actions"] for r in mine]),
            "values": np.concatenate([r["values"] for r in mine], 1),
            "grad": None if any(g is None for g in grads) else np.concatenate(grads, 1)}


def _worst(got, want, what: str, label) -> CheckFailure:
    """The failure at the worst twin and row; ``label(j)`` describes row j."""
    err = np.abs(got - want)
    i, j = np.unravel_index(int(err.argmax()), err.shape)
    tol = _tol(want)
    return CheckFailure(f"{what}: {TWINS[i]}, {label(j)}: got {got[i, j]:.6g}, expected {want[i, j]:.6g} "
                        f"(|Δ| = {err[i, j]:.3g} > tol {tol:.3g})", ratio=float(err[i, j] / tol))


def _which(got, candidates: dict) -> str:
    """'; it matches X' for the first candidate the observed array matches (both twins), else ''."""
    for name, want in candidates.items():
        if _close(got, want):
            return f"; it matches {name}"
    for i in range(2):                                   # one twin right, the other not
        for name, want in candidates.items():
            if want.shape == got.shape and np.all(np.abs(got[i] - want[i]) <= _tol(want)):
                return f"; {TWINS[i]}'s matches {name}"
    return ""


def _batch(obs: Observed, k: int, clause: str) -> np.ndarray:
    """The transition index of each Bellman-term row of update k (rows name transitions by (s, a))."""
    rows = _rows(obs.reads[k], "bellman")
    size = obs.settings["batch_size"]
    if rows is None:
        raise CheckFailure(f"{clause}, update {k + 1}: no evaluation of the critics with role 'bellman' "
                           "(the critic loss's Q(s, a)) was recorded")
    index = {(s, a): i for i, (s, a) in enumerate(zip(obs.data.states, obs.data.actions))}
    pairs = list(zip(rows["states"].tolist(), rows["actions"].tolist()))
    unknown = [p for p in pairs if p not in index]
    if unknown or len(pairs) != size:
        raise CheckFailure(f"{clause}, update {k + 1}: the Bellman term read Q at {len(pairs)} pairs (s, a) "
                           f"{pairs}; expected a mini-batch of |B| = {size} of the dataset's pairs "
                           f"{sorted(index)}" + (f" ({unknown} are not in the dataset)" if unknown else ""))
    return np.array([index[p] for p in pairs])


def _labeller(template: str, states, actions):
    """Row j's description for a failure message."""
    return lambda j: template.format(j=j, s=states[j], a=actions[j])


def _entries(table: np.ndarray, states, actions) -> np.ndarray:
    return table[:, states, actions]


def check_polyak(obs: Observed) -> None:
    tau = obs.settings["tau"]
    moved = 0
    for k in range(len(obs.reads)):
        (o_old, t_old), (o_new, t_new) = obs.tables[k], obs.tables[k + 1]
        polyak = (1.0 - tau) * t_old + tau * o_new
        still = [bool(np.all(np.abs(t_new[i] - t_old[i]) <= _tol(t_old))) for i in range(2)]
        averaged = [bool(np.all(np.abs(t_new[i] - polyak[i]) <= _tol(polyak))) for i in range(2)]
        if all(still):
            continue                                             # a delayed target update
        if all(averaged):
            moved += 1
            continue
        candidates = {"τ·old target + (1 − τ)·new online (τ the wrong way round)": tau * t_old + (1 - tau) * o_new,
                      "(1 − τ)·old target + τ·old online (averaged before the critic step)":
                          (1 - tau) * t_old + tau * o_old,
                      "the new online tables (a hard copy)": o_new,
                      "(1 − τ)·old target + τ·new online of the other twin": (1 - tau) * t_old + tau * o_new[::-1]}
        note = _which(t_new, candidates)
        if any(still) or any(averaged):
            parts = [f"{TWINS[i]}'s target {'is unchanged' if still[i] else 'is averaged' if averaged[i] else 'is neither'}"
                     for i in range(2)]
            note += "; " + ", ".join(parts) + ": the twins' targets must move together"
        flat = np.unravel_index(int(np.abs(t_new - polyak).argmax()), t_new.shape)
        i, s, a = (int(v) for v in flat)
        err, tol = abs(t_new[i, s, a] - polyak[i, s, a]), _tol(polyak)
        raise CheckFailure(f"agent:polyak, update {k + 1}: {TWINS[i]}'s target Q'(s={s}, a={a}) = {t_new[i, s, a]:.6g}; "
                           f"(1 − τ)·{t_old[i, s, a]:.6g} + τ·{o_new[i, s, a]:.6g} = {polyak[i, s, a]:.6g} with τ = "
                           f"{tau} (old target, new online), or {t_old[i, s, a]:.6g} unchanged{note}", ratio=err / tol)
    if not moved:
        raise CheckFailure(f"agent:polyak: neither target table moved in {len(obs.reads)} updates (expected "
                           "(1 − τ)·old target + τ·new online at least once)")


def check_min_target(obs: Observed) -> None:
    gamma, size = obs.settings["gamma"], obs.settings["batch_size"]
    scale = 2.0 / size if obs.settings["bellman_reduction"] == "mean" else 2.0
    d = obs.data
    for k, reads in enumerate(obs.reads):
        (o_old, t_old) = obs.tables[k]
        batch = _batch(obs, k, "agent:min-target")
        rows = _rows(reads, "bellman")
        s, a = rows["states"], rows["actions"]
        label = _labeller("batch row {j} (s={s}, a={a})", s, a)
        if not _close(rows["values"], _entries(o_old, s, a)):
            raise _worst(rows["values"], _entries(o_old, s, a),
                         f"agent:min-target, update {k + 1}: the Bellman term's Q(s, a) is not the online critics'",
                         label)
        if rows["grad"] is None:
            raise CheckFailure(f"agent:min-target, update {k + 1}: no gradient reached the Bellman term's Q(s, a)")
        targets = [r for r in reads if r["role"] is None and _close(r["values"], _entries(t_old, r["states"], r["actions"]))]
        s2 = np.array([d.next_states[i] for i in batch])
        if not targets:
            raise CheckFailure(f"agent:min-target, update {k + 1}: no evaluation of the target critics was recorded "
                               f"(the TD target must read Q'(s', a') at the batch's s' = {s2.tolist()})")
        t_states = np.concatenate([r["states"] for r in targets])
        t_actions = np.concatenate([r["actions"] for r in targets])
        if len(t_states) != size or not np.array_equal(t_states, s2):
            raise CheckFailure(f"agent:min-target, update {k + 1}: the target critics were read at states "
                               f"{t_states.tolist()}; expected the batch's s' = {s2.tolist()}, once per transition")
        off = [j for j in range(size) if obs.policy[t_states[j], t_actions[j]] <= 0]
        if off:
            j = off[0]
            raise CheckFailure(f"agent:min-target, update {k + 1}: batch row {j}'s a' = {t_actions[j]} at s' = "
                               f"{t_states[j]} has π(a'|s') = 0 (π(·|s') = {obs.policy[t_states[j]].tolist()})")
        r = np.array([d.rewards[i] for i in batch])
        g = gamma * (1.0 - np.array([d.terminals[i] for i in batch], dtype=float))
        q_next = _entries(t_old, s2, t_actions)                       # (2, B) at the old target tables
        q_data = _entries(o_old, s, a)

        def grad_for(y, q_data=q_data):
            return scale * (q_data - y)

        want = grad_for(r + g * q_next.min(0))
        if _close(rows["grad"], want):
            continue
        candidates = {"y from max_j Q'_j (the max of the twin targets)": grad_for(r + g * q_next.max(0)),
                      "y from Q'_1 alone": grad_for(r + g * q_next[0]), "y from Q'_2 alone": grad_for(r + g * q_next[1]),
                      "y from the mean of the twin targets": grad_for(r + g * q_next.mean(0)),
                      "y_i from each critic's own target Q'_i (no min)": grad_for(r + g * q_next),
                      "y from min_j Q_j(s', a') of the online critics": grad_for(r + g * _entries(o_old, s2, t_actions).min(0)),
                      "y = r (no bootstrap)": grad_for(r + 0 * g)}
        err = _worst(rows["grad"], want, f"agent:min-target, update {k + 1}: dL/dQ_i(s, a) of the Bellman term (expected "
                     f"{scale:g}·(Q_i(s, a) − y), y = r + γ(1 − d)·min_j Q'_j(s', a'))", label)
        raise CheckFailure(str(err) + _which(rows["grad"], candidates), ratio=err.ratio)


def _counts(states) -> str:
    values, counts = np.unique(np.asarray(states), return_counts=True)
    return "{" + ", ".join(f"{v}: {c}" for v, c in zip(values.tolist(), counts.tolist())) + "}"


def check_pseudo_pairs(obs: Observed) -> None:
    n, size = obs.settings["n_samples"], obs.settings["batch_size"]
    d = obs.data
    seen = []
    for k, reads in enumerate(obs.reads):
        batch = _batch(obs, k, "agent:pseudo-pairs")
        rows = _rows(reads, "prior")
        if rows is None:
            raise CheckFailure(f"agent:pseudo-pairs, update {k + 1}: no evaluation with role 'prior' (the prior term's "
                               "Q(s_p, a_p)) was recorded")
        sp, ap = rows["states"], rows["actions"]
        s = np.array([d.states[i] for i in batch])
        s2 = np.array([d.next_states[i] for i in batch])
        want = np.sort(np.repeat(np.concatenate([s, s2]), n))
        if len(sp) != 2 * size * n or not np.array_equal(np.sort(sp), want):
            note = ""
            if len(sp) == len(want) and np.array_equal(np.sort(sp), np.sort(np.repeat(np.concatenate([s, s]), n))):
                note = "; they are the batch's s twice (pseudo pairs at the source state, not at s')"
            elif seen and len(sp) == len(seen[0][0]) and np.array_equal(sp, seen[0][0]):
                note = "; they are update 1's pseudo states (pseudo pairs reused from an earlier update)"
            raise CheckFailure(f"agent:pseudo-pairs, update {k + 1}: the {len(sp)} pseudo states, counted per state, "
                               f"are {_counts(sp)}; expected n = {n} of each of the batch's s = {s.tolist()} and "
                               f"s' = {s2.tolist()}: {_counts(want)}{note}")
        off = [j for j in range(len(sp)) if obs.policy[sp[j], ap[j]] <= 0]
        if off:
            j = off[0]
            raise CheckFailure(f"agent:pseudo-pairs, update {k + 1}: pseudo pair {j} (s_p = {sp[j]}, a_p = {ap[j]}) has "
                               f"π(a_p|s_p) = 0 (π(·|s_p) = {obs.policy[sp[j]].tolist()})")
        seen.append((sp, ap))
    for k in range(1, len(seen)):
        (sp0, ap0), (sp1, ap1) = seen[k - 1], seen[k]
        if np.array_equal(sp0, sp1) and np.array_equal(ap0, ap1):
            raise CheckFailure(f"agent:pseudo-pairs, updates {k} and {k + 1}: the same {len(sp1)} pseudo pairs, in the "
                               "same order: the pseudo actions must be fresh draws each update")
        same = [j for j in range(min(len(sp0), len(sp1)))
                if sp0[j] == sp1[j] and np.count_nonzero(obs.policy[sp1[j]]) > 1]
        if len(same) >= 8 and all(ap0[j] == ap1[j] for j in same):
            raise CheckFailure(f"agent:pseudo-pairs, updates {k} and {k + 1}: at all {len(same)} pseudo rows whose state "
                               f"is the same in both updates (rows {same[:8]}{'…' if len(same) > 8 else ''}), with 2 or "
                               "more actions to draw from, the pseudo action repeats the previous update's: the draws are "
                               "reused, not fresh")


def check_prior_mu(obs: Observed) -> None:
    n, size = obs.settings["n_samples"], obs.settings["batch_size"]
    alpha, mu = obs.settings["alpha"], obs.settings["mu_q"]
    scale = 2.0 * alpha / (size * n)
    for k, reads in enumerate(obs.reads):
        (o_old, t_old) = obs.tables[k]
        rows = _rows(reads, "prior")
        if rows is None:
            raise CheckFailure(f"agent:prior-mu, update {k + 1}: no evaluation with role 'prior' (the prior term's "
                               "Q(s_p, a_p)) was recorded")
        sp, ap = rows["states"], rows["actions"]
        label = _labeller("pseudo pair {j} (s_p={s}, a_p={a})", sp, ap)
        online, targets = _entries(o_old, sp, ap), _entries(t_old, sp, ap)
        if not _close(rows["values"], online):
            note = _which(rows["values"], {"the target critics' Q'(s_p, a_p) (the prior term evaluates the target "
                                           "critics)": targets})
            err = _worst(rows["values"], online, f"agent:prior-mu, update {k + 1}: the prior term's Q(s_p, a_p) is not the "
                         "online critics'", label)
            raise CheckFailure(str(err) + note, ratio=err.ratio)
        if rows["grad"] is None:
            raise CheckFailure(f"agent:prior-mu, update {k + 1}: no gradient reached the prior term's Q(s_p, a_p): "
                               "the prior term moves nothing")
        want = scale * (online - mu)
        if _close(rows["grad"], want):
            continue
        candidates = {"the gradient of (Q − Q')², toward the target critic": scale * (online - targets),
                      "the gradient of (Q − 0)², μ_Q ignored": scale * online,
                      "the gradient of (Q' − μ_Q)², the target critic's value": scale * (targets - mu)}
        ratio = rows["grad"] / np.where(want == 0, np.nan, want)
        if np.nanmax(ratio) - np.nanmin(ratio) < 1e-4 and np.isfinite(np.nanmax(ratio)):
            candidates[f"{float(np.nanmean(ratio)):.6g}× the expected gradient (another scale than α/(|B|n))"] = rows["grad"]
        err = _worst(rows["grad"], want, f"agent:prior-mu, update {k + 1}: dL/dQ_i(s_p, a_p) of the prior term (expected "
                     f"2α/(|B|n)·(Q_i(s_p, a_p) − μ_Q) = {scale:g}·(Q_i − ({mu:g})))", label)
        raise CheckFailure(str(err) + _which(rows["grad"], candidates), ratio=err.ratio)


CHECKS = {"agent:polyak": check_polyak, "agent:min-target": check_min_target,
          "agent:pseudo-pairs": check_pseudo_pairs, "agent:prior-mu": check_prior_mu}


def judge(obs: Observed, clause: str) -> None:
    """Raise CheckFailure unless ``clause`` holds on what was observed."""
    if obs.missing:
        raise CheckFailure(f"{clause}: cannot run: {obs.missing}")
    CHECKS[clause](obs)


def check_one_step(path: str, clause: str, data: TabularDataset, policy, online, target,
                   settings: dict | None = None) -> None:
    """One one-step clause on one problem (the counter-examples' snippets call this): builds the agent at
    ``path`` with the audit's one-step settings, sets the tables, runs the updates, raises CheckFailure
    unless ``clause`` holds."""
    settings = {**ONE_STEP_SETTINGS, **(settings or {})}
    judge(observe(load_factory(path), data, policy, online, target, settings), clause)


@dataclass
class OneStep:
    """The one-step clauses on one problem: clause -> None (holds) or the CheckFailure message."""

    problem: dict
    outcomes: dict
    ratios: dict
    wall_s: float


def audit_one_step(factory, problem: dict, settings: dict) -> OneStep:
    start = time.perf_counter()
    obs = observe(factory, problem["data"], problem["policy"], problem["online"], problem["target"], settings)
    outcomes, ratios = {}, {}
    for clause in ONE_STEP_CLAUSES:
        try:
            judge(obs, clause)
            outcomes[clause] = None
        except CheckFailure as err:
            outcomes[clause], ratios[clause] = str(err), err.ratio
    return OneStep(problem, outcomes, ratios, time.perf_counter() - start)


# ---------------------------------------------------------------------------------------- the audit

@dataclass
class AgentAudit:
    """Every clause's results: the end-point draws and the one-step problems."""

    draws: list
    one_step: list
    settings: dict
    one_step_settings: dict

    def __iter__(self):                              # the draws, as ``run`` returned before the one-step clauses
        return iter(self.draws)

    def __len__(self):
        return len(self.draws)

    def failing(self) -> list[str]:
        out = [] if all(d.ok for d in self.draws) else [END_POINT]
        return out + [c for c in ONE_STEP_CLAUSES if any(p.outcomes[c] for p in self.one_step)]


def run(path: str, draws: int, steps: int, seed: int, settings: dict | None = None,
        one_step_settings: dict | None = None, one_step_problems: int = ONE_STEP_PROBLEMS) -> AgentAudit:
    factory = load_factory(path)
    settings = {**SETTINGS, **(settings or {})}
    rng = np.random.default_rng(seed)
    results = [audit_draw(factory, *random_problem(rng), settings, steps) for _ in range(draws)]
    one = {**ONE_STEP_SETTINGS, **(one_step_settings or {})}
    rng = np.random.default_rng([seed, 1])
    problems = [audit_one_step(factory, one_step_problem(rng), one) for _ in range(one_step_problems)]
    return AgentAudit(results, problems, settings, one)


def _snippet(call: str, arguments: dict) -> str:
    from spec_tests.counterexamples import render_arguments

    rendered = render_arguments(arguments)
    module, function = call.split(":")
    lines = [*rendered["imports"], f"from {module} import {function}", "", f"{function}("]
    lines += [f"    {name}={source}," for name, source in rendered["arguments"]]
    return "\n".join([*lines, ")"])


def _end_point_snippet(path: str, d: Draw, settings: dict) -> str:
    return _snippet("spec_tests.tools.agent_audit:check_end_point",
                    {"path": path, "data": d.dataset, "policy": d.policy, "steps": d.steps, "settings": settings})


def _one_step_snippet(path: str, clause: str, p: OneStep, settings: dict) -> str:
    pr = p.problem
    return _snippet("spec_tests.tools.agent_audit:check_one_step",
                    {"path": path, "clause": clause, "data": pr["data"], "policy": pr["policy"],
                     "online": pr["online"], "target": pr["target"], "settings": settings})


def markdown(path: str, results: AgentAudit, steps: int, seed: int, settings: dict | None = None) -> tuple[str, int]:
    settings = results.settings
    failing = results.failing()
    draws, problems = results.draws, results.one_step
    n_bad = sum(not d.ok for d in draws)
    if not failing:
        verdict = ("conforms -- both twin critics reach the semi-gradient fixed point of Alg. 2 on every draw, and "
                   "every one-step clause holds")
    else:
        verdict = "does not conform -- fails " + ", ".join(f"`{c}`" for c in failing)
        if END_POINT in failing:
            verdict += (f" (its critic ends away from the semi-gradient fixed point of Alg. 2 on {n_bad} of "
                        f"{len(draws)} draws)")
    one = results.one_step_settings
    lines = [f"# Agent audit: `{path}`", "", f"**Verdict: {verdict}.**", "",
             f"Generated by `cvp-audit --agent {path} --draws {len(draws)} --steps {steps} --seed {seed}` "
             "(spec_tests/tools/agent_audit.py). End point: each draw a random tabular MDP with one-hot state and "
             f"action inputs, a fixed deterministic policy, {steps} updates of the agent's own update rule on a "
             "tabular critic, every update on the whole dataset; settings "
             + ", ".join(f"{k} = {v}" for k, v in settings.items() if k != "batch_size")
             + ". (a) the semi-gradient fixed point (`reference.losses.semi_gradient_fixed_point`, clause "
             "`alg:2-target`), (b) Eq. 8's minimiser, Claim 5's posterior mean (`reference.losses.eq8_minimiser`), "
             "both at the α and p_pseudo Alg. 2 implies here. The clause holds when max|Q_i − a| ≤ tol for both twins "
             "i on every draw; tol = (ρ^K + 5·lr)(1 + max|a|) + 1e-4 with ρ = 1 − τ(1 − γ), K the updates. "
             f"One step: {len(problems)} problems (4 states, 3 actions, 6 transitions with distinct (s, a), a "
             f"stochastic policy), unequal random twin tables and target tables set through the agent's "
             f"`audit_probe`, {ONE_STEP_UPDATES} updates on mini-batches of {one['batch_size']} with n = "
             f"{one['n_samples']}, μ_Q = {one['mu_q']}, each judged from the tables before it (tolerance "
             f"{ONE_STEP_TOL:g}·(1 + max|expected|)).", "",
             "| clause | checks | result |", "|---|---|---|"]
    for cid, what in CLAUSES.items():
        if cid == END_POINT:
            plural = "" if len(draws) == 1 else "s"
            result = f"pass ({len(draws)} draw{plural})" if cid not in failing else f"**FAIL** ({n_bad} of {len(draws)} draws)"
        else:
            bad = sum(bool(p.outcomes[cid]) for p in problems)
            result = (f"pass ({len(problems)} problems × {ONE_STEP_UPDATES} updates)" if not bad else
                      f"**FAIL** ({bad} of {len(problems)} problems)")
        lines.append(f"| `{cid}` | {what} | {result} |")
    lines += ["", "## End point", "",
              ("| draw | \\|S\\| | \\|A\\| | N | max\\|Q − a\\| | tol | within | max\\|Q − b\\| | max\\|b − a\\| "
               "(semi-gradient bias) | wall s |"), "|---|---|---|---|---|---|---|---|---|---|"]
    for i, d in enumerate(draws):
        lines.append(f"| {i} | {d.dataset.n_states} | {d.dataset.n_actions} | {len(d.dataset)} | {d.dist_a:.2e} | "
                     f"{d.tol:.2e} | {'yes' if d.ok else '**no**'} | {d.dist_b:.3g} | {d.bias:.3g} | "
                     f"{d.wall_s:.1f} |")
    lines += ["", "max|Q − a| and max|Q − b|: over both twin tables."
              + ("" if all(d.twins for d in draws) else " **The agent has no `audit_probe`: only min(Q1, Q2) was "
                 "read, so the twins were not checked (the clause fails).**"), "",
              "## One step", "", "| problem | " + " | ".join(f"`{c}`" for c in ONE_STEP_CLAUSES) + " | wall s |",
              "|---|" + "---|" * (len(ONE_STEP_CLAUSES) + 1)]
    for i, p in enumerate(problems):
        lines.append(f"| {i} | " + " | ".join("**FAIL**" if p.outcomes[c] else "pass" for c in ONE_STEP_CLAUSES)
                     + f" | {p.wall_s:.1f} |")
    if failing:
        lines += ["", "## Counter-examples", ""]
    if END_POINT in failing:
        d = next(d for d in draws if not d.ok)
        message = ("the agent has no `audit_probe`: only min(Q1, Q2) could be read" if not d.twins else
                   f"max|Q_i − a| = {d.dist_a:.3g} > tol {d.tol:.3g} after {d.steps} updates")
        lines += [f"### `{END_POINT}`", "", f"Clause: {CLAUSES[END_POINT]}.", "",
                  (f"**Counter-example: draw {draws.index(d)}.** {message}. The snippet trains the agent on the draw "
                   "and raises CheckFailure:"), "", "```python", _end_point_snippet(path, d, settings), "```", ""]
    for cid in ONE_STEP_CLAUSES:
        if cid not in failing:
            continue
        i, p = next((i, p) for i, p in enumerate(problems) if p.outcomes[cid])
        lines += [f"### `{cid}`", "", f"Clause: {CLAUSES[cid]}.", "", f"**Counter-example: problem {i}.** {p.outcomes[cid]}",
                  "", "```python", _one_step_snippet(path, cid, p, one), "```", ""]
    return "\n".join(lines).rstrip("\n") + "\n", 0 if not failing else 1
