"""The frameworks the training loop can train with, by name: the one table the loop asks.

    framework("torch")                  -> the torch trainer's entry-point module
    register_framework("mine", "pkg.mod")  -> ``framework=mine`` becomes a valid run setting

No framework is imported here: an entry point is imported when a run names its framework.
"""

from __future__ import annotations

import importlib

from impls.common import deep_configs

#: framework -> the module of its entry point, imported when a run names the framework. An entry
#: provides ``make_agent(algorithm, cfg, data, seed, total_steps)``, ``num_threads(n)`` (a context
#: manager) and the checkpoint container ``save_checkpoint(record, fh)``, ``load_checkpoint(path)``,
#: ``digest_leaf(obj)``; one that vmaps seeds also ``make_seed_batch(algorithm, cfg, data, seeds)``
#: and ``check_supported(algorithm, cfg)``. The loop names no framework: it asks this table.
FRAMEWORKS: dict[str, str] = {
    "torch": "impls.torch_impl.deep.agents",
    "jax": "impls.jax_impl.deep.agents",
}

#: the framework whose container reads and writes checkpoints when none is named (a run's own
#: checkpoints use its framework's container: torch files for torch runs, pickle for jax runs)
DEFAULT_CONTAINER = "torch"


def register_framework(name: str, module: str) -> None:
    """Make ``framework=name`` train with the entry point in ``module`` (an import path); the run
    setting ``framework`` then accepts ``name``."""
    FRAMEWORKS[name] = module
    choices = deep_configs._CHOICES["framework"]
    if name not in choices:
        deep_configs._CHOICES["framework"] = (*choices, name)


def framework(name: str):
    """The entry-point module of framework ``name`` (see ``FRAMEWORKS``)."""
    if name not in FRAMEWORKS:
        raise ValueError(f"unknown framework {name!r}; use one of {sorted(FRAMEWORKS)}")
    try:
        return importlib.import_module(FRAMEWORKS[name])
    except ModuleNotFoundError as err:
        raise ValueError(f"framework {name!r} cannot be loaded ({err}); use --framework torch") from err
