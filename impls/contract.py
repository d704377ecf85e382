"""The implementation contract, by its historical import path.

The contract lives in :mod:`reference.contract` (below the reference); this module hands on the
same objects, so ``from impls.contract import load_implementation`` (the spec suite, ``cvp-audit``,
third-party variants) keeps working.
"""

from reference.contract import (  # noqa: F401  (every public name of the contract)
    BUILTIN,
    METHODS,
    CVPImplementation,
    ImplementationNotFound,
    load_implementation,
    provided_methods,
)
