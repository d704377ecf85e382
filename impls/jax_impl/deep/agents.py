"""The jax trainer's entry point, which ``impls.common.training`` loads by name for
``framework="jax"`` (``impls.common.frameworks.FRAMEWORKS``):

    make_agent(algorithm, cfg, prepared_data, seed, total_steps)   one seed
    make_seed_batch(algorithm, cfg, prepared_data, seeds)           several seeds vmapped in one process
    check_supported(algorithm, cfg)                                 a ValueError for what jax does not train

    save_checkpoint(record, fh) / load_checkpoint(path) / digest_leaf(obj)   the checkpoint container
    num_threads(n)                                                  a no-op: XLA's threads come from XLA_FLAGS

The checkpoint container is Python's pickle (a jax run's state is jax and NumPy arrays, which pickle
as they are), so the jax trainer needs nothing of torch; ``digest_leaf`` gives a jax array's dtype,
shape and bytes to the loop's checkpoint digest. Both jax trainers (one seed, a vmapped batch) write
and read the same files, so either resumes the other's runs. XLA's thread count cannot change once
jax has started; it comes from ``XLA_FLAGS`` (see ``impls/jax_impl/deep/__init__.py``).
"""

from __future__ import annotations

import contextlib
import pickle
import sys

import numpy as np

from impls.common.deep_configs import JAX_ALGORITHMS, family_of
from impls.jax_impl.deep.sac import JaxSACAgent, SeedBatch, stack_states


@contextlib.contextmanager
def num_threads(n: int):
    """Nothing to set: XLA's intra-op threads are fixed when jax starts (``XLA_FLAGS``)."""
    yield


def save_checkpoint(record: dict, fh) -> None:
    """Write a checkpoint record to the open binary file ``fh`` (pickle)."""
    pickle.dump(record, fh, protocol=pickle.HIGHEST_PROTOCOL)


def load_checkpoint(path):
    """The object in a checkpoint file (any exception: the file cannot be read)."""
    with open(path, "rb") as fh:
        return pickle.load(fh)                  # our own run directory's files


def digest_leaf(obj) -> bytes | None:
    """The bytes by which a jax array enters a checkpoint's digest (dtype, shape, data); None for
    anything else (NumPy arrays and Python values are the loop's to digest)."""
    jax = sys.modules.get("jax")              # no jax array can exist before jax is imported
    if jax is None or not isinstance(obj, jax.Array):
        return None
    a = np.ascontiguousarray(np.asarray(obj))
    return f"J{a.dtype.str}{a.shape}".encode() + a.tobytes()


# JAX_ALGORITHMS, the algorithms this trainer implements, lives in deep_configs (a planner asks without jax)


def check_supported(algorithm: str, cfg) -> None:
    """A ValueError unless the jax trainer implements ``algorithm`` with this config."""
    if algorithm not in JAX_ALGORITHMS or family_of(algorithm) != "sac" or cfg.regulariser not in ("cvp", "none"):
        raise ValueError(f"algorithm {algorithm!r} has no jax implementation yet (jax trains "
                         f"{list(JAX_ALGORITHMS)}); use --framework torch")


def make_agent(algorithm: str, cfg, data, seed: int, total_steps: int, **kw):
    check_supported(algorithm, cfg)
    agent = JaxSACAgent(cfg, data, seed, **kw)
    agent.algorithm = algorithm
    return agent


class _SeedBatchTrainer:
    """:class:`~impls.jax_impl.deep.sac.SeedBatch` as the loop drives a batch: ``agent(i)``,
    ``load(states)`` (one state dict per seed) and ``train_logged`` giving each seed's diagnostics."""

    def __init__(self, cfg, data, seeds):
        self.batch = SeedBatch(cfg, data, seeds)
        self.n = len(seeds)

    def agent(self, i: int):
        return self.batch.agent(i)

    def load(self, states: list) -> None:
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
