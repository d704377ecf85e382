"""Named tolerances, each with its reason. All comparisons run in float64."""

#: Direct float64 solves of small well-conditioned systems (Eq. 3, Eq. 6 with λ ≥ 1e-3):
#: rounding error is ~1e-13; 1e-8 leaves room for different factorisation orders across
#: frameworks while still catching any formula difference (those are O(λ) or O(1)).
EXACT_RTOL = 1e-8
EXACT_ATOL = 1e-8

#: λ used to probe the λ → 0+ limits (Lemma 3, Lemma 4, Corollary 2). The distance to the
#: limit is O(λ ‖(ΦᵀΦ)⁺‖ |Q0 - μ|) ≲ 1e-8 · 400 · 20 for the suite's MDPs (γ ≤ 0.95,
#: |r| ≤ 1), while the condition number of ΦᵀΦ + λI stays ≤ 1e9 (≈ 1e-7 relative error).
LIMIT_LAMBDA = 1e-8
#: Tolerance for "equal to the limit", relative to the scale 1 + |μ_Q| + max|Q0|.
LIMIT_RTOL = 1e-4

#: Central finite differences of smooth objectives with step 1e-6: truncation O(h²) ≈ 1e-12,
#: cancellation ≈ 1e-16 / 1e-6 = 1e-10 relative to the objective's scale.
FD_STEP = 1e-6
FD_RTOL = 1e-5
FD_ATOL = 1e-6

#: An optimiser's answer (Eq. 5 by SciPy, Eq. 8 by the implementation's own optimiser) is
#: only as exact as its stopping rule; 1e-6 is well inside any formula difference.
OPTIMISER_ATOL = 1e-6

#: Eq. 8 is a quadratic, so "its own optimiser" is a linear solve or a converged iterative
#: one; the suite's p_pseudo keeps every positive entry ≥ 0.2/|X| before normalising, so the
#: identified part is well conditioned and an exact solve lands within ~1e-12. 1e-8 (relative
#: to 1 + |μ_Q|) catches a solver that stops short (a 6e-7 gap) and any other minimiser.
EQ8_FIT_ATOL = 1e-8

#: Monte Carlo checks of prior moments and posterior expectations: the estimate of a mean
#: has standard error σ/√n; we allow 5 standard errors (a false alarm once in ~3.5 million).
MC_SAMPLES = 40_000
MC_SIGMAS = 5.0
