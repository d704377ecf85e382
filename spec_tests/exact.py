"""Exact rational arithmetic for small linear systems: the suite's independent answers.

Every float64 number is a dyadic rational, so ``Fraction(x)`` holds it exactly, and Gaussian
elimination over ``Fraction`` has no rounding at all: a singular matrix is singular, a free
direction is free, and λ = 1e-300 is as easy as λ = 1. The spec tests use these functions
to check the floating-point solves of Eq. 6, Eq. 3 (delta kernel) and Eq. 8 at any
conditioning, on problems small enough for exact arithmetic (|S||A| ≤ 15, |D| ≤ 10).

Nothing here imports the reference: Φ is built from the transitions directly.
"""

from __future__ import annotations

from fractions import Fraction

Matrix = list[list[Fraction]]


def _frac(v) -> Fraction:
    return v if isinstance(v, Fraction) else Fraction(float(v))


def design_matrix(states, actions, next_states, terminals, policy, n_actions: int, n_state_actions: int,
                  gamma) -> Matrix:
    """Φ of App. B: row i is e_{x_i} - γ_i e_{x'_i}, γ_i = 0 into a terminal state (Eq. 1)."""
    g = _frac(gamma)
    rows = []
    for s, a, s2, done in zip(states, actions, next_states, terminals):
        row = [Fraction(0)] * n_state_actions
        row[int(s) * n_actions + int(a)] += 1
        if not bool(done):
            row[int(s2) * n_actions + int(policy[int(s2)])] -= g
        rows.append(row)
    return rows


def transpose(a: Matrix) -> Matrix:
    return [list(col) for col in zip(*a)] if a else []


def matvec(a: Matrix, v: list[Fraction]) -> list[Fraction]:
    return [sum((x * y for x, y in zip(row, v)), Fraction(0)) for row in a]


def gram(a: Matrix, n_cols: int) -> Matrix:
    """AᵀA (n_cols × n_cols), zero when A has no rows."""
    if not a:
        return [[Fraction(0)] * n_cols for _ in range(n_cols)]
    at = transpose(a)
    return [[sum((x * y for x, y in zip(ci, cj)), Fraction(0)) for cj in at] for ci in at]


def rref(a: Matrix) -> tuple[Matrix, list[int]]:
    """Reduced row echelon form and the pivot columns (exact)."""
    m = [list(row) for row in a]
    pivots: list[int] = []
    r = 0
    n_cols = len(m[0]) if m else 0
    for c in range(n_cols):
        p = next((i for i in range(r, len(m)) if m[i][c] != 0), None)
        if p is None:
            continue
        m[r], m[p] = m[p], m[r]
        inv = 1 / m[r][c]
        m[r] = [x * inv for x in m[r]]
        for i in range(len(m)):
            if i != r and m[i][c] != 0:
                f = m[i][c]
                m[i] = [x - f * y for x, y in zip(m[i], m[r])]
        pivots.append(c)
        r += 1
        if r == len(m):
            break
    return m, pivots


def null_space(a: Matrix, n_cols: int) -> list[list[Fraction]]:
    """A basis of {x : A x = 0} (exact; not orthonormal)."""
    if not a:
        return [[Fraction(int(i == j)) for i in range(n_cols)] for j in range(n_cols)]
    m, pivots = rref(a)
    free = [c for c in range(n_cols) if c not in pivots]
    basis = []
    for f in free:
        v = [Fraction(0)] * n_cols
        v[f] = Fraction(1)
        for row, pc in zip(m, pivots):
            v[pc] = -row[f]
        basis.append(v)
    return basis


def solve(a: Matrix, b: list[Fraction]) -> list[Fraction]:
    """The unique solution of a square non-singular system A x = b (exact)."""
    n = len(a)
    m, pivots = rref([list(row) + [bi] for row, bi in zip(a, b)])
    if pivots != list(range(n)):
        raise ZeroDivisionError("singular system")
    return [m[i][n] for i in range(n)]


def min_norm_solution(h: Matrix, g: list[Fraction]) -> list[Fraction]:
    """x = H⁺ g for a symmetric positive semi-definite H and g in its range: the solution of
    H x = g with the smallest Euclidean norm (x ⊥ ker H). Exact."""
    n = len(g)
    m, pivots = rref([list(row) + [gi] for row, gi in zip(h, g)])
    for row in m[len(pivots):]:
        if row[n] != 0:
            raise ValueError("g is not in the range of H")
    x0 = [Fraction(0)] * n                       # a particular solution: free variables at 0
    for row, pc in zip(m, pivots):
        x0[pc] = row[n]
    basis = null_space(h, n)
    if not basis:
        return x0
    # project x0 onto ker(H)^⊥: x = x0 - N c with (NᵀN) c = Nᵀ x0
    ntn = [[sum((p * q for p, q in zip(u, v)), Fraction(0)) for v in basis] for u in basis]
    c = solve(ntn, [sum((p * q for p, q in zip(u, x0)), Fraction(0)) for u in basis])
    return [xi - sum((ck * u[i] for ck, u in zip(c, basis)), Fraction(0)) for i, xi in enumerate(x0)]


def _shifted_normal_equations(phi: Matrix, rewards, mu, n_x: int, diag) -> tuple[Matrix, list[Fraction]]:
    """With Q = μ1 + δ, the normal equations of Σ(Φ Q - r)² + Σ_x d_x (Q_x - μ)² in δ:
    (ΦᵀΦ + diag(d)) δ = Φᵀ(r - Φ μ1)."""
    mu = _frac(mu)
    h = gram(phi, n_x)
    for i in range(n_x):
        h[i][i] += diag[i]
    resid = [_frac(r) - mu * sum(row, Fraction(0)) for r, row in zip(rewards, phi)]
    rhs = matvec(transpose(phi), resid) if phi else [Fraction(0)] * n_x
    return h, rhs


def eq6_posterior_mean(states, actions, rewards, next_states, terminals, policy, *, n_states: int, n_actions: int,
                       gamma, mu_q, lam) -> list[float]:
    """Eq. 6 exactly: (ΦᵀΦ + λI)⁻¹(Φᵀr + λμ1) for λ > 0 (as a flat list of floats); at λ = 0
    the limit λ → 0+, Φ⁺(r - Φμ1) + μ1 (Lemmas 3 and 4)."""
    n_x = n_states * n_actions
    phi = design_matrix(states, actions, next_states, terminals, policy, n_actions, n_x, gamma)
    lam = _frac(lam)
    h, rhs = _shifted_normal_equations(phi, rewards, mu_q, n_x, [lam] * n_x)
    delta = min_norm_solution(h, rhs)
    return [float(_frac(mu_q) + d) for d in delta]


def eq8_nearest_minimiser(states, actions, rewards, next_states, terminals, policy, p_pseudo, *, n_states: int,
                          n_actions: int, gamma, alpha, mu_q) -> list[float]:
    """The minimiser of Eq. 8 nearest μ_Q1 (exact): δ = H⁺Φᵀ(r - Φμ1), H = ΦᵀΦ + α diag(p)."""
    n_x = n_states * n_actions
    phi = design_matrix(states, actions, next_states, terminals, policy, n_actions, n_x, gamma)
    alpha = _frac(alpha)
    h, rhs = _shifted_normal_equations(phi, rewards, mu_q, n_x, [alpha * _frac(p) for p in p_pseudo])
    delta = min_norm_solution(h, rhs)
    return [float(_frac(mu_q) + d) for d in delta]


def eq8_free_directions(states, actions, next_states, terminals, policy, p_pseudo, *, n_states: int, n_actions: int,
                        gamma, alpha) -> list[list[float]]:
    """A basis of the directions Eq. 8 leaves free, ker(ΦᵀΦ + α diag(p)) (exact, as floats)."""
    n_x = n_states * n_actions
    phi = design_matrix(states, actions, next_states, terminals, policy, n_actions, n_x, gamma)
    alpha = _frac(alpha)
    h, _ = _shifted_normal_equations(phi, [0.0] * len(phi), 0.0, n_x, [alpha * _frac(p) for p in p_pseudo])
    return [[float(v) for v in u] for u in null_space(h, n_x)]


def semi_gradient_fixed_point(states, actions, rewards, next_states, terminals, policy, p_pseudo, *, n_states: int,
                              n_actions: int, gamma, alpha, mu_q) -> list[float]:
    """The fixed point of semi-gradient TD on Eq. 8 (exact): (EᵀΦ + α diag(p)) Q = Eᵀr + α p μ on the
    state-actions with data or pseudo mass, μ on the others. E's row i is e_{x_i}; built here from
    the transitions (Eᵀ v adds v_i at x_i)."""
    n_x = n_states * n_actions
    phi = design_matrix(states, actions, next_states, terminals, policy, n_actions, n_x, gamma)
    alpha, mu = _frac(alpha), _frac(mu_q)
    x = [int(s) * n_actions + int(a) for s, a in zip(states, actions)]
    diag = [alpha * _frac(p) for p in p_pseudo]
    seen = [k for k in range(n_x) if k in x or diag[k] != 0]
    a = [[Fraction(0)] * n_x for _ in range(n_x)]            # EᵀΦ + diag(α p)
    for i, row in enumerate(phi):
        for j, v in enumerate(row):
            a[x[i]][j] += v
    rhs = [Fraction(0)] * n_x                                 # Eᵀ(r - Φ μ1)
    for i, row in enumerate(phi):
        rhs[x[i]] += _frac(rewards[i]) - mu * sum(row, Fraction(0))
    for k in range(n_x):
        a[k][k] += diag[k]
    delta = solve([[a[i][j] for j in seen] for i in seen], [rhs[i] for i in seen]) if seen else []
    q = [mu] * n_x
    for k, d in zip(seen, delta):
        q[k] = mu + d
    return [float(v) for v in q]
