"""The implementation contract, by its historical import path.

The contract lives in :mod:`reference.contract` (below the reference); this module hands on the
same objects, so ``from impls.contract import load_implementation`` keeps working for code outside the project
written against the old path (third-party variants; spec_tests/tools/bad_inputs.py, which measures
checkouts from before the move). The project's own code imports :mod:`reference.contract`.
"""

from reference.contract import (  # noqa: F401  (every public name of the contract)
    BUILTIN,
    METHODS,
    CVPImplementation,
    ImplementationNotFound,
    load_implementation,
    provided_methods,
)
