"""Named tolerances, each with its reason, and the range of λ the suite audits. All comparisons run in float64."""

import os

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

# ------------------------------------------------------------------ the range of λ audited

#: The contract's range of λ = σ_r²/σ_Q² (σ_r² itself where σ_Q² = 1): Eq. 3 and Eq. 6 must be accurate
#: from 1e-300 -- the paper's σ_r → 0 limits (Lemmas 3 and 4, Corollary 2, App. F) live there -- to 1e3.
CONTRACT_MIN_LAMBDA = 1e-300
MAX_LAMBDA = 1e3
#: How ``cvp-audit --min-lambda`` (``pytest spec_tests --min-lambda``) restricts the range for a
#: variant meant only for larger λ: the suite reads the minimum from this environment variable.
MIN_LAMBDA_ENV = "CVP_MIN_LAMBDA"


def parse_min_lambda(text) -> float:
    """The minimum λ given on a command line, or ValueError saying what is allowed."""
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise ValueError(f"--min-lambda {text!r}: not a number") from None
    if not CONTRACT_MIN_LAMBDA <= value <= MAX_LAMBDA:
        raise ValueError(f"--min-lambda {text!r}: must lie in the contract's range [{CONTRACT_MIN_LAMBDA:g}, "
                         f"{MAX_LAMBDA:g}]")
    return value


def min_lambda() -> float:
    """The smallest λ this run audits: the contract's 1e-300 unless ``CVP_MIN_LAMBDA`` restricts it."""
    text = os.environ.get(MIN_LAMBDA_ENV)
    return parse_min_lambda(text) if text else CONTRACT_MIN_LAMBDA


def range_is_restricted() -> bool:
    return min_lambda() > CONTRACT_MIN_LAMBDA


#: Telling fragile from wrong: an accuracy-over-λ check that fails at a small λ is re-run on the same
#: inputs at these well-conditioned λ (where every correct float64 solve is accurate to ~1e-13). If it
#: passes at all of them, the formula is right and the failure is one of conditioning; the λ where
#: accuracy is lost is then found by bisection in log10 λ to this many decades (≈ 5 % in λ).
WELL_CONDITIONED_LAMBDAS = (1e-2, 1.0, 1e2)
BISECTION_DECADES = 0.02

# ------------------------------------------------------------------ float32 critic losses

#: Float32-aware verdicts (issue 36). A deep critic loss that computes in float32
#: (``deep_variants._CriticLossVariant.precision``) is judged against tolerances derived from what
#: float32 rounding does to a correct loss on the same inputs: every check is run once more on the
#: project's own loss computed in float32 (``float32_calibration``), whose error at each assertion,
#: in units of the float64 tolerance written there, is r; the float32 loss then passes an assertion
#: when its error is within FLOAT32_FACTOR · max(1, r) float64 tolerances -- an order of magnitude
#: of float32 rounding on those very inputs, which a fit's conditioning may amplify far beyond
#: float32's 1.2e-7 -- plus FLOAT32_ULPS float32 ulps of the expected value: a loss that sums in
#: another order than the project's (a stack against its rows, say) rounds differently where the
#: calibration happens to round to the exact answer. A formula error (a prior weight off by 1e-3,
#: a normaliser off by 2) stays far outside: float32's relative rounding is ~6e-8.
FLOAT32_FACTOR = 10.0
FLOAT32_EPS = 2.0 ** -23          # the spacing of float32 numbers at 1 (numpy.finfo(numpy.float32).eps)
FLOAT32_ULPS = 10
