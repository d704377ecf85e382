"""The executable paper: a NumPy/SciPy statement of Eq. 1-9 and Appendices B, C, E.

Modules, one concept each, one function per equation:

* ``mdp``      deterministic tabular MDPs, offline datasets, exact policy evaluation
* ``model``    Eq. 1 (observation model, rows φ_i) and Eq. 5 (MAP objective)
* ``tabular``  Eq. 6 and Appendix B (G_π, partition, Lemma 3/4 limits, Theorem 1's μ0, γ = 0)
* ``gp``       Eq. 2, Eq. 3 (kernels, m_r, K_R, K_QR, K_Q) and the Alg. 1 objective
* ``losses``   Eq. 4, Eq. 8, Eq. 9 and the Alg. 2 critic loss
* ``priors``   Definition 1 and Appendix C (reward preprocessing)
* ``clauses``  the clause registry;  ``errata`` the paper's errata
* ``contract`` the implementation contract (the methods an implementation provides, and
               ``load_implementation``); ``validation`` its input checks, run before any work
* ``impl``     the reference as an implementation of the contract

No framework imports here, and nothing of ``impls/``: NumPy and SciPy only. The contract and its
validation are the lowest layer; ``impls.contract`` and ``impls.validation`` hand them on.
"""
