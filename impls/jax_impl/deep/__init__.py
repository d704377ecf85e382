"""Deep agents in JAX, written for speed: CVP-SAC (Alg. 2) and naive SAC (α = 0).

    from impls.jax_impl.deep.agents import make_agent        # what ``--framework jax`` calls
    from impls.jax_impl.deep.sac import JaxSACAgent, SeedBatch

The whole update is one jitted function; many updates run per call in one compiled loop
(``lax.fori_loop`` with a traced length, which XLA runs as a scan, so one compilation serves
every chunk length) with the batches drawn on the device from the dataset arrays; ``SeedBatch``
vmaps the same loop over seeds. The critic loss is :func:`impls.jax_impl.deep.regularisers.cvp_critic_loss`, the function
behind the jax contract's ``alg2_critic_loss``.
"""
