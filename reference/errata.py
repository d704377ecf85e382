"""Errata: where the paper's text is inconsistent, what it says, what the reference does.

Each erratum names the spec test that shows the literal text is wrong (or differs) and
the right form holds. The conformance report lists them all.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Erratum:
    id: str
    clause: str
    where: str
    text_says: str
    correct: str
    test: str


ERRATA: tuple[Erratum, ...] = (
    Erratum("eq3-prior-mean", "eq:3", "Sec. 5.1, Eq. 3 (posterior mean)",
            "μ_{Q|D} = m_r + K_QRᵀ(K_R + σ_r²I)⁻¹(r - m_r), m_r the prior mean of the rewards",
            "μ_{Q|D} = μ_Q 1 + K_QRᵀ(K_R + σ_r²I)⁻¹(r - m_r): the leading term is the prior mean of Q "
            "at the query points (m_r has the wrong length and the wrong value (1-γ_i)μ_Q). "
            "The two agree only when μ_Q = 0, as in the paper's experiments.",
            "spec_tests/test_errata.py::test_eq3_leading_term_is_prior_mean_of_q"),
    Erratum("appB-supported-rewrite", "lem:3", "App. B, 'Supported components'",
            "Q̂_λ(μ) = Q0 - λ(ΦᵀΦ + λI)⁻¹(Φr - μ)",
            "Q̂_λ(μ) = Q0 - λ(ΦᵀΦ + λI)⁻¹(Q0 - μ)  (Q0 = Φ⁻¹r); the limit Q0 is unaffected.",
            "spec_tests/test_errata.py::test_supported_rewrite"),
    Erratum("appB-lemma4-sign", "lem:4", "App. B, Lemma 4",
            "|Q̂_λ(μ)_i - ((Φ)⁺r)_i + μ_Q C_i| < ε",
            "|Q̂_λ(μ)_i - ((Φ⁺r)_i + μ_Q C_i)| < ε  (brackets lost: the limit is Φ⁺r + μ_Q C)",
            "spec_tests/test_errata.py::test_lemma4_limit_sign"),
    Erratum("appB-cor2-sigma0", "cor:2", "App. B, after Lemma 3",
            "σ0² = min_k λ_c^(k)(ε, μ) / σ_r²",
            "σ0² = σ_r² / min_k λ_c^(k)(ε, μ), since λ = σ_r²/σ_Q² < λ_c  ⇔  σ_Q² > σ_r²/λ_c",
            "spec_tests/test_errata.py::test_corollary2_sigma0"),
    Erratum("appB-mu0-sign", "eq:7", "App. B, 'Choosing μ_Q to separate components type'",
            "μ0 = min_{i,j} (δ + (Φ⁺r)_j - (Q0)_i) / C_j",
            "μ0 = min_{i,j} ((Q0)_i - (Φ⁺r)_j - δ) / C_j: Δ_ij > δ ⇔ μ_Q < ((Q0)_i - (Φ⁺r)_j - δ)/C_j "
            "because C_j > 0. The printed μ0 can leave supported values below unsupported ones.",
            "spec_tests/test_errata.py::test_mu0_as_printed_does_not_separate"),
    Erratum("appB-gamma0-condition", "appB:gamma0", "App. B, end ('γ = 0 case', second bullet)",
            "a necessary condition ... is that μ_Q < Q(s, a) for all (s, a) ∈ X_unsup",
            "the condition is on supported pairs: greedy selection stays supported at s iff "
            "μ_Q < max_{a:(s,a)∈X_sup} Q(s, a). Unsupported pairs sit at μ_Q whatever their true "
            "value, so a bound against their Q cannot decide the choice; Definition 1 (all a) "
            "implies the right condition.",
            "spec_tests/test_errata.py::test_gamma0_condition_is_on_supported_pairs"),
    Erratum("appB-duplicates", "appB:gamma0", "App. B, first paragraph and γ = 0 formula",
            "duplicate observations do not provide additional information (so assume one "
            "observation per pair); Q̂ = (Q + λμ_Q)/(1 + λ)",
            "duplicates leave the partition and the λ → 0 limits unchanged, but under Eq. 1's "
            "independent noise they change the finite-λ posterior: Q̂ = (n r + λμ_Q)/(n + λ) for a "
            "pair observed n times. The reference keeps duplicates, as Eq. 3 does.",
            "spec_tests/test_errata.py::test_duplicates_change_finite_lambda_posterior"),
    Erratum("appC-shifted-V", "appC:rp", "App. C, expression for Q'^π",
            "Q'^π(s,a) = (R(s,a) - r_min) + γ E[V^π(s')]  ('a sum of two non-zero terms')",
            "Q'^π(s,a) = (R(s,a) - r_min) + γ E[V'^π(s')] with the shifted V'^π ≥ 0: a sum of two "
            "non-negative terms. With the unshifted V^π the sum can be negative.",
            "spec_tests/test_errata.py::test_shifted_q_uses_shifted_v"),
    Erratum("appC-unshifted-bound", "appC:rp", "App. C, last paragraph",
            "alternatively choose μ_Q < r_min/(1 - γ) in the original MDP",
            "with terminal states a return can end after one step, so Q^π ≥ min(r_min, r_min/(1-γ)); "
            "for r_min > 0 in an episodic MDP μ_Q just below r_min/(1-γ) is not conservative.",
            "spec_tests/test_errata.py::test_unshifted_bound_fails_in_episodic_mdps"),
    Erratum("appF-hanging-variance", "appF:hanging", "App. F, last paragraphs",
            "the posterior variance at a hanging state is σ²/2, std ≈ 0.71σ",
            "conditioning on Q(s,a) - γV(s') = 0 gives Var(V|·) = σ²/(1+γ²): σ²/2 only as γ → 1; "
            "at the maze's γ = 0.9 the ratio is 1/√1.81 ≈ 0.743 (delta kernel).",
            "spec_tests/test_errata.py::test_hanging_variance_depends_on_gamma"),
    Erratum("eq4-terminal-discount", "eq:4", "Sec. 6.1 Eq. 4, App. B Eq. 5, App. E Eq. 8",
            "L_B = Σ (Q(s,a) - r - γ Q(s', π(s')))²",
            "with Eq. 1's γ_i (0 into terminal states); γ is right only under App. B's convention "
            "of absorbing terminal self-loops that are themselves in D. CORL's (1 - done) mask is γ_i.",
            "spec_tests/test_errata.py::test_bellman_loss_needs_gamma_i"),
    Erratum("alg2-normaliser", "eq:4", "Sec. 6.1, Alg. 2 (last line)",
            "α/(|B| n) Σ_{s_p ∈ S_B} Σ_{a_p} (Q̂(s_p,a_p) - μ_Q)², S_B = {s, s'}",
            "S_B has 2|B| states, so the sum has 2|B|n terms: Alg. 2's term is 2α E_{p_pseudo}(...). "
            "Alg. 2 with α equals Eq. 4 with 2α. The reference keeps Alg. 2 literal.",
            "spec_tests/test_errata.py::test_alg2_normaliser_is_twice_eq4"),
    Erratum("eq8-nearest-minimiser", "claim:5", "App. E, Claim 5 and Eq. 9",
            "the minimiser of Eq. 8 is the posterior mean under independent priors with "
            "σ_Q²(s, a) = σ_r²/(α p_pseudo(s, a))",
            "where α p_pseudo(s, a) = 0 that variance is infinite, the prior improper, and Eq. 8 can have "
            "many minimisers (α = 0, or p_pseudo = 0 on state-actions the data leave free). The suite reads "
            "Claim 5 there as the limit of proper priors σ_Q² → ∞: the minimiser nearest μ_Q (smallest "
            "‖Q - μ_Q 1‖), so a state-action neither the data nor the prior term touch stays at μ_Q. The "
            "contract's fit_tabular_q must return that minimiser.",
            "spec_tests/test_errata.py::test_claim5_at_zero_pseudo_mass_is_the_proper_prior_limit"),
)
