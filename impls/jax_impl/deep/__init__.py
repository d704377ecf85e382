"""Deep agents in JAX, written for speed: CVP-SAC (Alg. 2) and naive SAC (α = 0).

    from impls.jax_impl.deep.agents import make_agent        # what ``--framework jax`` calls
    from impls.jax_impl.deep.sac import JaxSACAgent, SeedBatch

The whole update is one jitted function; many updates run per call in one compiled loop
(``lax.fori_loop`` with a traced length, which XLA runs as a scan, so one compilation serves
every chunk length) with the batches drawn on the device from the dataset arrays; ``SeedBatch``
vmaps the same loop over seeds. The critic loss is :func:`impls.jax_impl.deep.regularisers.cvp_critic_loss`, the function
behind the jax contract's ``alg2_critic_loss``.

Threads: ``RunConfig.num_threads`` sets torch's threads only. XLA's CPU thread pool does not
follow ``XLA_FLAGS``' thread settings: unpinned, one jax run takes about 1.5 cores whatever they
say. What makes a run single-core is CPU affinity (``taskset -c 0``, or ``--pin-cores`` for the
experiment drivers' workers), which is how the benchmarks run every path (benchmarks/pinned.py).

Randomness: JAX's PRNG (a key folded with the step number), not torch's generator, so a jax run
and a torch run with the same seed see different batches and noise; the frameworks are compared
on identical draws by passing them in (``JaxSACAgent.update(batch, noise)``).

Implemented here: ``cvp_sac`` and ``sac``. Not yet: ``cql`` (CORL's CQL term), the TD3 family
(``cvp_td3``, ``td3``, ``td3_bc``), ``iql`` and ``bc``; ``make_agent`` refuses them with a
message pointing to ``--framework torch``.
"""
