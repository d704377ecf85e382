"""The tabular posterior (Eq. 6) and the constructions of Appendix B.

Independent Gaussian priors N(μ_Q, σ_Q²) on every Q(s, a) and the observation model of
Eq. 1 give a Gaussian posterior whose mean minimises Eq. 5. Appendix B characterises its
λ = σ_r²/σ_Q² → 0 limit through the transition graph G_π:

* supported components (a cycle, or -- with Eq. 1's γ_i = 0 -- a transition into a
  terminal state, which Appendix B models as an absorbing self-loop) tend to the ground
  truth Q0 = Φ⁻¹ r (Lemma 3);
* unsupported components (a tree whose sink is a "hanging" state-action never observed
  as a source) tend to Φ⁺ r + μ_Q C (Lemma 4);
* Theorem 1's μ0(δ) separates the two (Eq. 7), and γ = 0 is treated on its own.

Functions call ``model.<fn>`` through the module so that a deliberately broken Eq. 1
(the suite's mutants) propagates everywhere, as a real bug would.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from reference import model
from reference.mdp import TabularDataset, sa_index

# --------------------------------------------------------------------------- Eq. 6

def posterior_mean(dataset: TabularDataset, policy, gamma: float, mu_q: float, lam: float) -> np.ndarray:
    """Eq. 6: Q̂_λ(μ) = (ΦᵀΦ + λI)⁻¹ (Φᵀ r + λ μ), over all |S||A| state-actions.

    Appendix B states Eq. 6 per component; Eq. 5 decomposes over components, so one joint
    solve over the block-diagonal Φ is the same minimiser (isolated state-actions get μ_Q).
    Returned as an |S| x |A| table.

    Computed in the spectral form :func:`ridge_solution` (Q = μ1 + δ, δ from the SVD of Φ),
    which is the same expression and stays accurate for every λ ≥ 0: the normal equations
    lose all accuracy once λ falls below ~1e-12 (their condition number is ‖Φ‖²/λ), while
    here λ only ever meets the non-zero singular values σ² it is added to. At λ = 0 this is
    the λ → 0+ limit of Lemmas 3 and 4, μ1 + Φ⁺(r - Φμ1).
    """
    Phi = model.design_matrix(dataset, policy, gamma)
    mu = float(mu_q) * np.ones(Phi.shape[1])
    q = mu + ridge_solution(Phi, dataset.r - Phi @ mu, lam)
    return q.reshape(dataset.n_states, dataset.n_actions)


def ridge_solution(Phi: np.ndarray, b: np.ndarray, lam: float) -> np.ndarray:
    """argmin_δ ‖Φδ - b‖² + λ‖δ‖² = V diag(σ/(σ² + λ)) Uᵀ b, from the thin SVD Φ = U diag(σ) Vᵀ.

    Singular values below rounding (≤ max(shape) · ε · σ_max, NumPy's rank rule) are Φ's
    exact kernel -- unobserved state-actions, App. B's unsupported trees -- and contribute
    nothing: for them σ/(σ² + λ) is 0 at any λ > 0 and the λ → 0 limit is 0 too. Keeping
    rounding-level σ would turn ε-sized errors into ε/λ-sized ones.
    """
    Phi = np.asarray(Phi, dtype=float)
    if Phi.shape[0] == 0 or not np.isfinite(lam):
        return np.zeros(Phi.shape[1])                  # no data, or λ = ∞: the prior alone
    U, sigma, Vt = np.linalg.svd(Phi, full_matrices=False)
    keep = sigma > max(Phi.shape) * np.finfo(float).eps * (sigma[0] if sigma.size else 0.0)
    U, sigma, Vt = U[:, keep], sigma[keep], Vt[keep]
    return Vt.T @ (sigma / (sigma**2 + lam) * (U.T @ np.asarray(b, dtype=float)))


def posterior_covariance(dataset: TabularDataset, policy, gamma: float,
                         sigma_q2: float, sigma_r2: float) -> np.ndarray:
    """Posterior covariance σ_r² (ΦᵀΦ + λI)⁻¹ implied by Eq. 5 (its Hessian is (ΦᵀΦ + λI)/σ_r²)."""
    Phi = model.design_matrix(dataset, policy, gamma)
    lam = sigma_r2 / sigma_q2
    A = Phi.T @ Phi + lam * np.eye(Phi.shape[1])
    return sigma_r2 * scipy.linalg.cho_solve(scipy.linalg.cho_factor(A), np.eye(Phi.shape[1]))


# ------------------------------------------------------------------ App. B: graph G_π

@dataclass
class TransitionGraph:
    """G_π of Appendix B on flat state-action indices.

    successor[x]  -- the node (s', π(s')) that the observed transition from x leads to
                     (duplicates of a transition collapse to one edge);
    anchored      -- sources whose transition enters a terminal state (γ_i = 0); Appendix B
                     models the terminal state as an absorbing node with a self-loop;
    nodes         -- every state-action that is a source or a successor.
    """

    successor: dict[int, int] = field(default_factory=dict)
    anchored: set[int] = field(default_factory=set)
    nodes: set[int] = field(default_factory=set)

    def components(self) -> list[set[int]]:
        """Weakly connected components (union-find over the edges)."""
        parent = {x: x for x in self.nodes}

        def find(x: int) -> int:
            while parent[x] != x:
                parent[x] = parent[parent[x]]
                x = parent[x]
            return x

        for x, y in self.successor.items():
            parent[find(x)] = find(y)
        groups: dict[int, set[int]] = {}
        for x in self.nodes:
            groups.setdefault(find(x), set()).add(x)
        return sorted(groups.values(), key=min)

    def is_supported_component(self, component: set[int]) -> bool:
        """A component is supported iff it holds a directed cycle or an anchored node.

        Out-degree ≤ 1 makes every component either one cycle with trees hanging into it
        (|edges| = |nodes|) or a tree with a single sink (|edges| = |nodes| - 1); the sink
        is then either anchored (terminal transition: supported) or hanging (unsupported).
        """
        n_edges = sum(1 for x in component if x in self.successor)
        return n_edges == len(component) or bool(component & self.anchored)

    def sink_distances(self, component: set[int]) -> dict[int, int]:
        """d(i): number of edges from node i to the sink of a tree component."""
        dist: dict[int, int] = {}
        for x in component:
            path, y = [], x
            while y in self.successor and y not in dist:
                path.append(y)
                y = self.successor[y]
            base = dist.get(y, 0)
            for k, node in enumerate(reversed(path), start=1):
                dist[node] = base + k
            dist.setdefault(y, base)
        return dist


def transition_graph(dataset: TabularDataset, policy) -> TransitionGraph:
    """G_π: connect (s_i, a_i) → (s'_i, π(s'_i)) for each observed transition (Appendix B)."""
    g = TransitionGraph()
    n_a = dataset.n_actions
    for s, a, s2, done in zip(dataset.states, dataset.actions, dataset.next_states, dataset.terminals):
        x = int(sa_index(s, a, n_a))
        g.nodes.add(x)
        if done:
            g.anchored.add(x)
        else:
            y = int(sa_index(s2, policy[s2], n_a))
            g.successor[x] = y
            g.nodes.add(y)
    return g


def supported_mask(dataset: TabularDataset, policy, gamma: float) -> np.ndarray:
    """X_sup as a boolean |S| x |A| table (appB:partition; appB:gamma0 for γ = 0).

    For γ ∈ (0, 1): nodes of components with a cycle (or a terminal transition).
    For γ = 0: Eq. 1 reads r_i = Q(s_i, a_i) + ε_i, so exactly the observed sources are
    identified, whatever the graph looks like.
    """
    mask = np.zeros(dataset.n_state_actions, dtype=bool)
    if gamma == 0.0:
        mask[sa_index(dataset.s, dataset.a, dataset.n_actions)] = True
    else:
        g = transition_graph(dataset, policy)
        for comp in g.components():
            if g.is_supported_component(comp):
                mask[list(comp)] = True
    return mask.reshape(dataset.n_states, dataset.n_actions)


# --------------------------------------------------------------- App. B: the limits

def _unique_rows(dataset: TabularDataset, policy, gamma: float):
    """One row of Φ (and its reward) per distinct observed source node."""
    Phi = model.design_matrix(dataset, policy, gamma)
    x_src = sa_index(dataset.s, dataset.a, dataset.n_actions)
    _, first = np.unique(x_src, return_index=True)
    return Phi[first], dataset.r[first], x_src[first]


def supported_limit(dataset: TabularDataset, policy, gamma: float) -> dict[int, float]:
    """Lemma 3: on a supported component Φ = I - γP is square and Q0 = Φ⁻¹ r.

    Returns {node: Q0} for every supported node (γ > 0; for γ = 0 see ``gamma_zero_posterior``).
    """
    Phi_u, r_u, x_u = _unique_rows(dataset, policy, gamma)
    g = transition_graph(dataset, policy)
    out: dict[int, float] = {}
    for comp in g.components():
        if not g.is_supported_component(comp):
            continue
        cols = sorted(comp)
        rows = [k for k, x in enumerate(x_u) if x in comp]
        Phi_k = Phi_u[np.ix_(rows, cols)]
        q0 = np.linalg.solve(Phi_k, r_u[rows])
        out.update(zip(cols, q0))
    return out


def unsupported_coefficients(dataset: TabularDataset, policy, gamma: float) -> dict[int, float]:
    """C_i = (Σ_j γ^d(j) / Σ_k γ^2d(k)) γ^d(i) on each unsupported tree (Appendix B, Lemma 4).

    z_i = γ^d(i) spans ker Φ of the component, and μ_N = (zᵀμ / zᵀz) z = μ_Q C.
    """
    g = transition_graph(dataset, policy)
    out: dict[int, float] = {}
    for comp in g.components():
        if g.is_supported_component(comp):
            continue
        d = g.sink_distances(comp)
        z = {x: gamma ** d[x] for x in comp}
        scale = sum(z.values()) / sum(v * v for v in z.values())
        out.update({x: scale * z[x] for x in comp})
    return out


def posterior_mean_limit(dataset: TabularDataset, policy, gamma: float, mu_q: float) -> np.ndarray:
    """lim_{λ→0+} Q̂_λ over all of X (Lemmas 3 and 4).

    supported: Q0;  unsupported nodes of G_π: (Φ⁺r)_i + μ_Q C_i;  nodes outside G_π: μ_Q.
    Stated for γ ∈ (0, 1); the formula also holds at γ = 0 (with γ^0 = 1, C is 1 at a
    tree's sink and 0 elsewhere, so observed pairs tend to r and the rest to μ_Q), which
    the Eq. 7 test uses as an independent check of ``limit_gaps`` there.
    """
    limit = np.full(dataset.n_state_actions, float(mu_q))
    Phi = model.design_matrix(dataset, policy, gamma)
    pinv_r = np.linalg.pinv(Phi) @ dataset.r
    for x, c in unsupported_coefficients(dataset, policy, gamma).items():
        limit[x] = pinv_r[x] + mu_q * c
    for x, q0 in supported_limit(dataset, policy, gamma).items():
        limit[x] = q0
    return limit.reshape(dataset.n_states, dataset.n_actions)


def posterior_variance_limit(dataset: TabularDataset, policy, gamma: float, sigma_q2: float) -> np.ndarray:
    """lim_{σ_r→0} of the marginal posterior variances (σ_Q² fixed), over all of X.

    σ_r²(ΦᵀΦ + λI)⁻¹ = σ_Q² λ(ΦᵀΦ + λI)⁻¹ → σ_Q² · (projection onto ker Φ). On an
    unsupported tree that is σ_Q² z_i² / zᵀz with z_i = γ^d(i); supported nodes → 0;
    state-actions outside G_π keep σ_Q². For a hanging node reached by one transition
    this is σ_Q² / (1 + γ²) -- Appendix F's σ²/2 is the γ → 1 case (see the errata).
    """
    var = np.full(dataset.n_state_actions, float(sigma_q2))
    var[supported_mask(dataset, policy, gamma).ravel()] = 0.0
    g = transition_graph(dataset, policy)
    for comp in g.components():
        if g.is_supported_component(comp):
            continue
        d = g.sink_distances(comp)
        z2 = {x: gamma ** (2 * d[x]) for x in comp}
        total = sum(z2.values())
        for x in comp:
            var[x] = sigma_q2 * z2[x] / total
    return var.reshape(dataset.n_states, dataset.n_actions)


def hanging_std_ratio(gamma: float) -> float:
    """Posterior/prior std at a hanging node reached by a single transition: 1/√(1+γ²)."""
    return 1.0 / np.sqrt(1.0 + gamma**2)


# ------------------------------------------------------------- Theorem 1 and Eq. 7

def _limits_on_graph(dataset, policy, gamma):
    """(Q0 on X_sup, Φ⁺r on X_unsup, C on X_unsup) from the partition of G_π (γ ∈ (0, 1)).

    Both sets in flat-index order, as ``supported_mask`` lists them.
    """
    sup = supported_limit(dataset, policy, gamma)
    coeff = unsupported_coefficients(dataset, policy, gamma)
    pinv_r = np.linalg.pinv(model.design_matrix(dataset, policy, gamma)) @ dataset.r
    unsup_nodes = [x for x in range(dataset.n_state_actions) if x not in sup]
    # state-actions outside G_π: Φ⁺r = 0 there and C = 1 (a one-node tree), posterior = μ_Q
    base = np.array([pinv_r[x] if x in coeff else 0.0 for x in unsup_nodes])
    c = np.array([coeff.get(x, 1.0) for x in unsup_nodes])
    q0 = np.array([sup[x] for x in sorted(sup)])
    return q0, base, c


def _limits_at_gamma_zero(dataset):
    """The same triple at γ = 0 (App. B, "γ = 0 case"): X_sup is the observed pairs, whose
    limit is their reward (Q = r; duplicates of a deterministic transition agree, and the
    λ → 0 limit of (n r̄ + λμ_Q)/(n + λ) is their mean r̄); every other pair tends to μ_Q,
    i.e. Φ⁺r = 0 and C = 1 there.

    The graph partition does not apply: at γ = 0 a source inside an unsupported tree of G_π
    is identified (its row of Φ is e_x), its C_j = γ^d(j)(...) is 0, and μ0's division by
    C_j would give ±inf or a wrong finite value.
    """
    x = sa_index(dataset.s, dataset.a, dataset.n_actions)
    counts = np.bincount(x, minlength=dataset.n_state_actions)
    reward_sum = np.bincount(x, weights=dataset.r, minlength=dataset.n_state_actions)
    observed = counts > 0
    q0 = reward_sum[observed] / counts[observed]
    n_unsup = int((~observed).sum())
    return q0, np.zeros(n_unsup), np.ones(n_unsup)


def _limits_on_partition(dataset, policy, gamma):
    """(Q0 on X_sup, Φ⁺r on X_unsup, C on X_unsup), X_sup / X_unsup as ``supported_mask``
    partitions S × A (flat-index order): rows i and columns j of Eq. 7."""
    if gamma == 0.0:
        return _limits_at_gamma_zero(dataset)
    return _limits_on_graph(dataset, policy, gamma)


def theorem1_mu0(dataset: TabularDataset, policy, gamma: float, delta: float = 0.0) -> float:
    """Theorem 1's μ0(δ): any μ_Q < μ0 makes every limit gap Δ_ij of Eq. 7 exceed δ.

    μ0 = min_{i ∈ X_sup, j ∈ X_unsup} ((Q0)_i - (Φ⁺r)_j - δ) / C_j.
    (The paper prints the negated numerator; see erratum ``appB-mu0-sign``.)
    For γ = 0 (App. B's separate case) X_sup is the observed pairs, Q0 = r, Φ⁺r = 0 and
    C = 1 elsewhere, so μ0 = min_{(s,a) ∈ D} r(s, a) - δ.
    Returns +inf when X_sup or X_unsup is empty (Theorem 1 is then vacuous).
    """
    q0, base, c = _limits_on_partition(dataset, policy, gamma)
    if q0.size == 0 or base.size == 0:
        return float("inf")
    return float(np.min((q0[:, None] - base[None, :] - delta) / c[None, :]))


def theorem1_mu0_as_printed(dataset: TabularDataset, policy, gamma: float, delta: float = 0.0) -> float:
    """μ0 exactly as Appendix B prints it: min (δ + (Φ⁺r)_j - (Q0)_i) / C_j (kept for the erratum test)."""
    q0, base, c = _limits_on_partition(dataset, policy, gamma)
    if q0.size == 0 or base.size == 0:
        return float("inf")
    return float(np.min((delta + base[None, :] - q0[:, None]) / c[None, :]))


def limit_gaps(dataset: TabularDataset, policy, gamma: float, mu_q: float) -> np.ndarray:
    """Eq. 7: Δ_ij = (Q0)_i - (Φ⁺r)_j - C_j μ_Q, supported i (rows) × unsupported j (columns),
    shape (|X_sup|, |X_unsup|) with both sets as ``supported_mask`` gives them (γ = 0 included)."""
    q0, base, c = _limits_on_partition(dataset, policy, gamma)
    return q0[:, None] - base[None, :] - c[None, :] * mu_q


# ---------------------------------------------------------------- App. B: γ = 0

def gamma_zero_posterior(dataset: TabularDataset, mu_q: float, lam: float) -> np.ndarray:
    """γ = 0: Eq. 5 decouples per state-action (appB:gamma0).

    Q̂(s, a) = (n r + λ μ_Q) / (n + λ) if (s, a) is observed n times (reward r), else μ_Q.
    Appendix B prints (Q + λμ_Q)/(1 + λ), i.e. n = 1, after assuming "without loss of
    generality" one observation per pair; duplicates do change the finite-λ posterior
    (erratum ``appB-duplicates``).
    """
    x = sa_index(dataset.s, dataset.a, dataset.n_actions)
    counts = np.bincount(x, minlength=dataset.n_state_actions).astype(float)
    reward_sum = np.bincount(x, weights=dataset.r, minlength=dataset.n_state_actions)
    q = (reward_sum + lam * mu_q) / (counts + lam)
    return q.reshape(dataset.n_states, dataset.n_actions)


def gamma_zero_greedy_is_supported(dataset: TabularDataset, mu_q: float, state: int) -> bool:
    """γ = 0, λ → 0: the greedy posterior action at ``state`` is a supported one.

    Supported actions tend to their reward, unsupported ones sit at μ_Q, so (with at least
    one unsupported action at the state) greedy selection stays supported iff
    μ_Q < max_{a: (state, a) ∈ D} r(state, a).
    """
    rewards = [r for s, r in zip(dataset.states, dataset.rewards) if s == state]
    return bool(rewards) and mu_q < max(rewards)
