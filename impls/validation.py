"""The contract's input validation, by its historical import path.

The layer lives in :mod:`reference.validation` (NumPy only, below the reference, which calls it
first); this module hands on the same objects, so ``from impls.validation import validate_inputs``
and ``from impls import validation`` keep working for variants written against the old path. The
project's own code and the skeletons ``cvp-audit --new`` writes import :mod:`reference.validation`.
"""

from reference.validation import *  # noqa: F403  (every check_* function, CHECKS, ContractInputError, validate_inputs)
