"""Example CVP variants to audit (``nox -s audit -- examples.variants.<module>:IMPL``).

Known-bad variants, each a plausible design change that breaks a clause of the paper; correct
but fragile variants, right formulas solved in a way that loses accuracy at small λ; and one
correct variant that states the same equations differently:

* ``cql_penalty``               a CQL-style log-sum-exp penalty in place of the CVP prior term
* ``prior_at_dataset_actions``  the prior term applied only at the dataset's actions
* ``alpha_ignores_pseudo``      α applied uniformly, ignoring the p_pseudo weighting of Eq. 8/9
* ``gp_drops_gamma``            a GP posterior whose K_R drops the γ-terms
* ``eq8_nearest_zero``          Eq. 8's free directions filled nearest 0 instead of μ_Q
* ``single_state_prior``        Eq. 6 returning μ_Q on single-state MDPs
* ``empty_data_zeros``          Eq. 8 returning zeros on an empty dataset
* ``eq6_normal_equations``      correct but fragile: Eq. 6 by the normal equations and a Cholesky
                                factor (accuracy lost below λ ≈ 1e-8; conforms with --min-lambda 1e-6)
* ``eq3_cholesky``              correct but fragile: Eq. 3 by a Cholesky factor of K_R + σ_r²I (raises
                                LinAlgError at σ_r² ≈ 1e-16 with a repeated transition; conforms with
                                --min-lambda 1e-6)
* ``reparametrised``            correct: push-through forms of Eq. 3/6, a Newton solve of Eq. 8

Each is self-contained NumPy/SciPy, as a third-party variant would be; it implements only
the contract methods its change touches (the others are reported "not provided").
"""
