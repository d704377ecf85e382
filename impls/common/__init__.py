"""The framework-free deep core (NumPy only; no torch, no jax, at import or inside its functions).

    training.py      the one training loop: runs of one or more seeds, metrics, evaluation,
                     checkpoints, exact resume, the divergence stop
    run_files.py     what a run directory holds (config, metrics, checkpoint, result) and the
                     run fingerprint; checkpoints.py the crash-safe checkpoint files under it
    progress.py      the loop's progress line and phase clock
    frameworks.py    the frameworks the loop trains with: the entry points named in ``FRAMEWORKS``
    deep_configs.py  every setting of the deep agents and of a run, ``build_configs``, validation
    preprocess.py    ``prepare``: what a dataset becomes before training (CORL's normalisation, App. C)
    deep_errata.py   the paper's inconsistent or silent points of the deep half, in one place
    sac_init.py, actors.py   initial weights drawn with NumPy, so both frameworks can start alike
    live_log.py, provenance.py   live learning curves; versions and commit of a run
"""
