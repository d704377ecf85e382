"""Example CVP variants to audit (``nox -s audit -- examples.variants.<module>:IMPL``).

Four known-bad variants, each a plausible design change that breaks a clause of the paper,
and one correct variant that states the same equations differently:

* ``cql_penalty``               a CQL-style log-sum-exp penalty in place of the CVP prior term
* ``prior_at_dataset_actions``  the prior term applied only at the dataset's actions
* ``alpha_ignores_pseudo``      α applied uniformly, ignoring the p_pseudo weighting of Eq. 8/9
* ``gp_drops_gamma``            a GP posterior whose K_R drops the γ-terms
* ``reparametrised``            correct: push-through forms of Eq. 3/6, a Newton solve of Eq. 8

Each is self-contained NumPy/SciPy, as a third-party variant would be; it implements only
the contract methods its change touches (the others are reported "not provided").
"""
