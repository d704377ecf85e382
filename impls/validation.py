"""The contract's input validation, by its historical import path.

The layer lives in :mod:`reference.validation` (NumPy only, below the reference, which calls it
first); this module hands on the same objects, so ``from impls.validation import validate_inputs``
(third-party variants, ``cvp-audit``) and ``from impls import validation`` keep working.
"""

from reference.validation import *  # noqa: F403  (every check_* function, CHECKS, ContractInputError, validate_inputs)
