"""The fused update paths (CVP-SAC and, since the speed issue, CQL) by their former import path.

The update is :class:`impls.torch_impl.deep.sac.FastSACAgent` (beside the faithful one, with a
step-by-step walk-through against Alg. 2 in ``sac.py``'s docstring); the hand-written pseudo pass
and the tanh-Gaussian sample are in ``networks.py``. This module hands on their names.
"""

from impls.torch_impl.deep.networks import pseudo_backward, pseudo_forward, squashed_sample  # noqa: F401
from impls.torch_impl.deep.sac import UPDATE_PATHS, FastSACAgent  # noqa: F401
