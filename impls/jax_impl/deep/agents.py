"""The jax trainer's entry point, which ``impls.common.training`` loads by name for
``framework="jax"`` (``training.FRAMEWORKS``):

    make_agent(algorithm, cfg, prepared_data, seed, total_steps)   one seed
    make_seed_batch(algorithm, cfg, prepared_data, seeds)           several seeds vmapped in one process
    check_supported(algorithm, cfg)                                 a ValueError for what jax does not train

The checkpoint container and the thread setting are the torch entry's (a jax run's checkpoints are
the same torch files, so either trainer resumes the other's runs; ``num_threads`` sets torch's
threads only -- XLA's come from ``XLA_FLAGS``, see ``impls/jax_impl/deep/__init__.py``).
"""

from __future__ import annotations

from impls.common.deep_configs import family_of
from impls.torch_impl.deep.agents import (  # noqa: F401  (this entry's checkpoint container and threads)
    digest_leaf,
    load_checkpoint,
    num_threads,
    save_checkpoint,
)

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


class _SeedBatchTrainer:
    """:class:`~impls.jax_impl.deep.sac.SeedBatch` as the loop drives a batch: ``agent(i)``,
    ``load(states)`` (one state dict per seed) and ``train_logged`` giving each seed's diagnostics."""

    def __init__(self, cfg, data, seeds):
        from impls.jax_impl.deep.sac import SeedBatch

        self.batch = SeedBatch(cfg, data, seeds)
        self.n = len(seeds)

    def agent(self, i: int):
        return self.batch.agent(i)

    def load(self, states: list) -> None:
        from impls.jax_impl.deep.sac import stack_states

        agents = []
        for i, state in enumerate(states):
            agent = self.batch.agent(i)
            agent.load_state_dict(state)
            agents.append(agent)
        self.batch.states = stack_states([a.state for a in agents])

    def train_logged(self, n_steps: int, log_every: int):
        for mark, diags in self.batch.train_logged(n_steps, log_every):
            yield mark, [{k: float(v[i]) for k, v in diags.items()} for i in range(self.n)]


def make_seed_batch(algorithm: str, cfg, data, seeds: list[int]):
    check_supported(algorithm, cfg)
    return _SeedBatchTrainer(cfg, data, seeds)
