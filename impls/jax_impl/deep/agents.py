"""The jax trainer's entry point: ``make_agent(algorithm, cfg, prepared_data, seed, total_steps)``
(``impls.common.training`` calls it for ``--framework jax``)."""

from __future__ import annotations

from impls.common.deep_configs import family_of

#: the algorithms the jax trainer implements (the rest train with --framework torch)
JAX_ALGORITHMS = ("cvp_sac", "sac")


def check_supported(algorithm: str, cfg) -> None:
    """A ValueError unless the jax trainer implements ``algorithm`` with this config."""
    if algorithm not in JAX_ALGORITHMS or family_of(algorithm) != "sac" or cfg.regulariser not in ("cvp", "none"):
        raise ValueError(f"algorithm {algorithm!r} has no jax implementation yet (jax trains "
                         f"{list(JAX_ALGORITHMS)}); use --framework torch")


def make_agent(algorithm: str, cfg, data, seed: int, total_steps: int, **kw):
    check_supported(algorithm, cfg)
    from impls.jax_impl.deep.sac import JaxSACAgent

    agent = JaxSACAgent(cfg, data, seed, **kw)
    agent.algorithm = algorithm
    return agent
