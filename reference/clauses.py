"""The clause registry: every statement of the paper that the suite checks.

Each clause has an id (used by the spec tests' ``@clause(...)`` marker), the paper's
section, the statement in words, the reference function(s) that state it in code, and a
note for someone designing a variant (what the clause asks of it). The suite fails if a
clause here has no test, or a test names a clause that is not here.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Clause:
    id: str
    section: str
    statement: str
    functions: tuple[str, ...]
    for_designers: str
    #: the γ range the paper states the clause for: "[0, 1)", "(0, 1)" or "{0}"; the
    #: conformance report sets it beside the γ values the strategies actually drew
    gamma_domain: str = "[0, 1)"


CLAUSES: dict[str, Clause] = {c.id: c for c in [
    Clause("eq:1", "Sec. 3, Eq. 1; App. B (rows φ_i)",
           "r_i = Q(s_i,a_i) - γ_i Q(s'_i, π(s'_i)) + ε_i with γ_i = 0 into terminal states; "
           "the row φ_i has +1, -γ_i, or 1-γ_i on a self-loop.",
           ("reference.model.transition_discounts", "reference.model.phi_row",
            "reference.model.design_matrix", "reference.model.bellman_residuals"),
           "Each transition is an observation of Q(s_i,a_i) - γ_i Q(s'_i, π(s'_i)) with γ_i = 0 into a "
           "terminal state; the true Q^π leaves zero residual on every transition, self-loops "
           "included."),
    Clause("eq:2", "Sec. 5.1, Eq. 2",
           "J(π) ≈ (1/|D|) Σ_{s∈D} Q^π(s, π(s)); its posterior mean is the mean of posterior means.",
           ("reference.gp.objective_estimate",),
           "The actor's objective is the average over the dataset states of the posterior mean of Q(s, "
           "π(s)); its posterior mean is the average of the posterior means."),
    Clause("eq:3", "Sec. 5.1, Eq. 3",
           "GP posterior mean μ_Q + K_QRᵀ(K_R + σ_r²I)⁻¹(r - m_r) and covariance "
           "K_Q - K_QRᵀ(K_R + σ_r²I)⁻¹K_QR, with m_r, K_R, K_QR the moments of Eq. 1 under the prior; "
           "the delta kernel gives the tabular posterior.",
           ("reference.gp.reward_prior_mean", "reference.gp.reward_covariance",
            "reference.gp.cross_covariance", "reference.gp.posterior"),
           "The GP posterior is exact Gaussian conditioning on Eq. 1: m_r, K_R and K_QR are the prior "
           "moments of the TD observations, so with a delta kernel it equals the tabular posterior."),
    Clause("eq:4", "Sec. 6.1, Eq. 4; Alg. 2",
           "L(θ) = L_B(θ) + α E_{p_pseudo}(Q̂_θ(s,a) - μ_Q)²; Alg. 2's prior term estimates it "
           "with pseudo-actions at batch states and next states.",
           ("reference.losses.eq4_loss", "reference.losses.alg2_loss"),
           "The critic loss is the Bellman loss plus α times the expected squared distance to μ_Q "
           "under p_pseudo, the batch states with the policy's actions; Alg. 2's normaliser fixes what "
           "α means (erratum alg2-normaliser)."),
    Clause("eq:5", "App. B, Eq. 5",
           "The MAP objective Σ_D (Q(x_i) - r_i - γ_i Q(x'_i))² + λ Σ_{x∈X} (Q(x) - μ_Q)², "
           "λ = σ_r²/σ_Q², is -2σ_r² log p(Q|D) up to a constant.",
           ("reference.model.map_objective",),
           "The prior term runs over all state-actions, observed or not, with weight λ = σ_r²/σ_Q²."),
    Clause("eq:6", "App. B, Eq. 6",
           "The minimiser of Eq. 5 is Q̂_λ(μ) = (ΦᵀΦ + λI)⁻¹(Φᵀr + λμ).",
           ("reference.tabular.posterior_mean",),
           "The tabular posterior mean is the unique minimiser of Eq. 5."),
    Clause("eq:7", "App. B, Eq. 7 and the choice of μ0",
           "For μ_Q < μ0(δ) every gap Δ_ij between the limit at a supported node i and an "
           "unsupported node j exceeds δ.",
           ("reference.tabular.theorem1_mu0", "reference.tabular.limit_gaps"),
           "How conservative μ_Q must be depends on the data, through Q0, Φ⁺r and C.",
           gamma_domain="(0, 1)"),
    Clause("eq:8", "App. E, Eq. 8",
           "The tabular loss L_B(Q) + α E_{p_pseudo}(Q - μ_Q)² is a quadratic whose minimiser an "
           "optimiser must reach.",
           ("reference.losses.eq8_loss", "reference.losses.eq8_minimiser"),
           "The tabular critic an optimiser returns is the unique minimiser of Eq. 8."),
    Clause("eq:9", "App. E, Eq. 9",
           "σ_Q²(s,a) = σ_r² / (α p_pseudo(s,a)); uniform p_pseudo gives the constant-variance "
           "prior of Eq. 5 with λ = α/|X|.",
           ("reference.losses.eq9_prior_variance", "reference.losses.claim5_pseudo_distribution"),
           "α and p_pseudo together set the prior variance σ_Q² = σ_r²/(α p_pseudo); uniform p_pseudo "
           "is Eq. 5 with λ = α/|X|."),
    Clause("def:1", "Sec. 4, Definition 1",
           "A prior is conservative w.r.t. π if μ_Q(s,a) < Q^π(s,a) for all a and s ∈ supp(η^π); "
           "at γ = 0 this makes greedy posterior action selection stay on supported actions.",
           ("reference.priors.is_conservative",),
           "μ_Q is conservative for π when it is below Q^π at every action of every state π visits; at "
           "γ = 0 greedy selection then stays on observed actions."),
    Clause("thm:1", "Sec. 4, Theorem 1; App. B",
           "With μ_Q < μ0 and λ small enough, every unsupported posterior mean is below every "
           "supported one.",
           ("reference.tabular.posterior_mean", "reference.tabular.supported_mask",
            "reference.tabular.theorem1_mu0"),
           "With μ_Q below μ0 and a wide enough prior, every unsupported posterior mean is below every "
           "supported one: greedy selection prefers actions whose value the data identify."),
    Clause("lem:3", "App. B, Lemma 3",
           "On a supported component Q̂_λ → Q0 = Φ⁻¹r (the ground truth) as λ → 0+.",
           ("reference.tabular.supported_limit",),
           "As the prior widens, supported posterior means tend to the true Q^π, whatever μ_Q.",
           gamma_domain="(0, 1)"),
    Clause("lem:4", "App. B, Lemma 4",
           "On an unsupported component Q̂_λ → Φ⁺r + μ_Q C with C_i = (Σγ^d(j)/Σγ^2d(k)) γ^d(i).",
           ("reference.tabular.unsupported_coefficients", "reference.tabular.posterior_mean_limit"),
           "As the prior widens, unsupported posterior means tend to Φ⁺r + μ_Q C with C > 0: they keep "
           "a dependence on μ_Q, the lever a conservative prior pulls.",
           gamma_domain="(0, 1)"),
    Clause("cor:2", "Sec. 4, Corollary 2",
           "For any ε > 0 there is σ0² such that σ_Q² > σ0² puts every supported posterior mean "
           "within ε of Q^π.",
           ("reference.tabular.posterior_mean", "reference.mdp.policy_evaluation"),
           "With a wide prior, every value the data identify is recovered to any accuracy."),
    Clause("claim:5", "App. E, Claim 5",
           "The minimiser of Eq. 8 with p_pseudo = σ_r²/(α σ_Q²(s,a)) is the posterior mean under "
           "independent priors N(μ_Q, σ_Q²(s,a)).",
           ("reference.losses.eq8_minimiser", "reference.losses.gaussian_posterior_mean"),
           "Minimising Eq. 8 with p_pseudo = σ_r²/(α σ_Q²) gives the posterior mean under the prior "
           "N(μ_Q, σ_Q²(s,a))."),
    Clause("appB:partition", "App. B, supported / unsupported partition",
           "A state-action is supported (its component of G_π has a cycle or a terminal "
           "transition; every observed source when γ = 0) exactly when its value is identifiable "
           "from the data.",
           ("reference.tabular.transition_graph", "reference.tabular.supported_mask"),
           "Being observed is not being supported: a state-action is supported exactly when the data "
           "identify its value."),
    Clause("appB:gamma0", "App. B, the γ = 0 case",
           "At γ = 0 Q̂ = (n r + λμ_Q)/(n + λ) on observed pairs and μ_Q elsewhere; greedy selection "
           "stays supported iff μ_Q is below the best supported reward.",
           ("reference.tabular.gamma_zero_posterior", "reference.tabular.gamma_zero_greedy_is_supported"),
           "At γ = 0 each observed pair's posterior mean shrinks its mean reward towards μ_Q, "
           "unobserved pairs keep μ_Q, and greedy selection stays on observed actions iff μ_Q is below "
           "the best observed reward.",
           gamma_domain="{0}"),
    Clause("appC:rp", "Sec. 4 and App. C, reward preprocessing",
           "After r → r - r_min, with r_min the smallest reward and D containing it, every "
           "policy's Q is ≥ 0, so any μ_Q < 0 is globally conservative.",
           ("reference.priors.reward_preprocessing", "reference.priors.unshifted_conservative_bound"),
           "Shifting rewards by the smallest one in D makes every policy's Q ≥ 0, so any μ_Q < 0 is "
           "conservative."),
    Clause("appF:hanging", "App. F, hanging states",
           "As σ_r → 0 a hanging node reached by one transition keeps posterior variance "
           "σ_Q²/(1+γ²) (σ_Q²/2 as γ → 1); in general σ_Q² γ^2d(i)/Σ_k γ^2d(k) on an unsupported tree.",
           ("reference.tabular.posterior_variance_limit", "reference.tabular.hanging_std_ratio"),
           "As σ_r → 0 posterior variance vanishes on supported nodes, stays σ_Q² off the data, and is "
           "σ_Q² γ^2d(i)/Σ_k γ^2d(k) on an unsupported tree (σ_Q²/(1+γ²) for one hanging transition)."),
    Clause("alg:1", "Sec. 5.1, Alg. 1; App. D",
           "J(θ) is the dataset mean of the Eq. 3 posterior mean at (s, π_θ(s)); its gradient "
           "treats the next-state terms as stop-gradients.",
           ("reference.gp.alg1_objective",),
           "J(θ) is the dataset mean of the Eq. 3 posterior mean at (s, π_θ(s)), and ∇_θJ holds the "
           "next-state actions π_θ(s') fixed (stop-gradients, App. D)."),
    Clause("alg:2", "Sec. 6.1, Alg. 2",
           "The critic loss L_B + α/(|B|n) Σ (Q̂(s_p, a_p) - μ_Q)² and its gradient.",
           ("reference.losses.alg2_loss",),
           "The critic loss and its gradient are L_B + α/(|B|n) Σ (Q̂(s_p, a_p) - μ_Q)² for the given "
           "pseudo-data."),
    Clause("alg:2-target", "Sec. 6.1, Alg. 2 with a target network (a consequence; not stated in the paper)",
           "For a tabular critic and a fixed policy, Alg. 2's update with a target network that tracks the "
           "critic converges to the fixed point of semi-gradient TD with the prior term, (EᵀΦ + αP)Q = Eᵀr + "
           "αPμ_Q; it is Eq. 8's minimiser only when no transition bootstraps.",
           ("reference.losses.semi_gradient_fixed_point",),
           "A deep CVP critic trained with target networks estimates the semi-gradient fixed point, not Eq. 8's "
           "minimiser (Claim 5's posterior mean); the gap is the semi-gradient bias, zero at γ = 0."),
]}


@dataclass(frozen=True)
class ValidationClause(Clause):
    """Not a statement of the paper: a contract method's domain (``reference/validation.py``).

    Malformed input (one defect at a time) must raise a ValueError that names the argument,
    never return a result. Reported apart from the paper's clauses.
    """

    method: str = ""


def _validation_clause(method: str) -> ValidationClause:
    return ValidationClause(
        f"input:{method}", "Implementation contract (input validation)",
        f"{method} rejects malformed input -- wrong lengths or shapes, out-of-range indices, non-finite values, "
        "σ² ≤ 0, γ outside [0, 1), empty data where a mean needs some -- with a ValueError naming the argument.",
        ("reference.validation.check_" + method,),
        "A variant that returns numbers for malformed input gives silent garbage: a NaN loss, a padded or "
        "clamped answer, a posterior for a γ the model does not define.",
        method=method)


#: one input-validation clause per contract method (same order as reference.contract.METHODS)
VALIDATION_CLAUSES: dict[str, ValidationClause] = {c.id: c for c in map(_validation_clause, (
    "bellman_residuals", "tabular_posterior_mean", "gp_posterior", "alg1_objective", "alg2_critic_loss",
    "fit_tabular_q"))}


def get_clause(clause_id: str) -> Clause:
    try:
        return CLAUSES.get(clause_id) or VALIDATION_CLAUSES[clause_id]
    except KeyError:
        raise KeyError(f"unknown clause {clause_id!r}; registered clauses: "
                       f"{', '.join([*CLAUSES, *VALIDATION_CLAUSES])}") from None
