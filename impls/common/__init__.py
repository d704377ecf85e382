"""The framework-free deep core (NumPy only; no torch, no jax, at import or inside its functions).

    training.py      the one training loop: runs of one or more seeds, metrics, evaluation,
                     checkpoints, exact resume, the divergence stop; frameworks plug in through
                     the entry points named in ``training.FRAMEWORKS``
    deep_configs.py  every setting of the deep agents and of a run, ``build_configs``, validation
    preprocess.py    ``prepare``: what a dataset becomes before training (CORL's normalisation, App. C)
    deep_errata.py   the paper's inconsistent or silent points of the deep half, in one place
    sac_init.py, actors.py   initial weights drawn with NumPy, so both frameworks can start alike
    live_log.py, provenance.py   live learning curves; versions and commit of a run
"""
