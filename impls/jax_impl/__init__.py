"""The JAX implementation of the CVP contract (``reference/contract.py``) and of Alg. 1.

    from impls.jax_impl import IMPLEMENTATION          # the six contract methods
    from impls.jax_impl.alg1 import train_alg1          # App. D's exact-inference CVP agent

Float64. Importing this package turns on ``jax_enable_x64`` for the whole process. JAX
computes in float32 by default and silently downcasts float64 inputs, which breaks this
package twice over: the contract is checked against the float64 NumPy reference to ~1e-8
(float32 carries ~1e-7), and Eq. 3's K_R + σ_r²I is ill-conditioned at App. D's σ_r² = 1e-5
(condition number up to ~N·σ_Q²/σ_r², ~1e7–1e8 for mountain-car-sized data): on 400
mountain-car transitions with lengthscales 3–10x App. D's, the float32 posterior mean is
off by 1e-2–1e-1 on values ≈ 1. The flag is global: other JAX code in the same process
then also defaults to float64 (which is what this suite wants everywhere).
"""

import jax

jax.config.update("jax_enable_x64", True)  # before any array is made; see the docstring

from impls.jax_impl.adapter import JaxImplementation  # noqa: E402 -- x64 must be enabled before any jax array exists

IMPLEMENTATION = JaxImplementation()

__all__ = ["IMPLEMENTATION", "JaxImplementation"]
