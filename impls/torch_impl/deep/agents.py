"""The torch trainer's entry point, which ``impls.common.training`` loads by name for
``framework="torch"`` (``impls.common.frameworks.FRAMEWORKS``):

    make_agent(algorithm, cfg, prepared_data, seed, total_steps)   an agent of the loop's interface
    make_online_agent(algorithm, cfg, obs_dim, action_dim, seed, total_steps)
                                                                   the same with no dataset, for an
                                                                   online loop (the behaviour policy's)
    num_threads(n)                                                 torch's intra-op threads during a run
    save_checkpoint(record, fh), load_checkpoint(path), digest_leaf(obj)   the checkpoint container

The checkpoint container is torch's file format (``torch.save``), which holds both frameworks'
states (tensors, NumPy arrays, RNG states), so the jax trainer uses it too and either resumes the
other's runs; ``digest_leaf`` is how a tensor enters a checkpoint's SHA-256 digest.
"""

from __future__ import annotations

import contextlib

import torch

from impls.common.deep_configs import family_of
from impls.common.preprocess import online_data
from impls.torch_impl.deep.bc import BCAgent
from impls.torch_impl.deep.iql import IQLAgent
from impls.torch_impl.deep.sac import FastSACAgent, SACAgent
from impls.torch_impl.deep.td3 import TD3Agent


def make_agent(algorithm: str, cfg, data, seed: int, total_steps: int):
    family = family_of(algorithm)
    if family == "sac" and getattr(cfg, "update_path", "faithful") != "faithful":
        # the fused update: CVP-SAC (the reported path) and CQL fused; naive SAC (regulariser none)
        # runs SACAgent.update inside it
        agent = FastSACAgent(cfg, data, seed)
    elif family == "sac":
        agent = SACAgent(cfg, data, seed)
    elif family == "td3":
        agent = TD3Agent(cfg, data, seed)
    elif family == "iql":
        agent = IQLAgent(cfg, data, seed, total_steps=total_steps)
    elif family == "bc":
        agent = BCAgent(cfg, data, seed)
    else:  # pragma: no cover - family_of only returns the four above
        raise ValueError(f"unknown family {family!r}")
    agent.algorithm = algorithm
    return agent


def make_online_agent(algorithm: str, cfg, obs_dim: int, action_dim: int, seed: int, total_steps: int):
    """An agent of ``algorithm`` with no dataset (identity state normalisation), trained with
    ``update(batch)`` on batches from an online replay buffer."""
    return make_agent(algorithm, cfg, online_data(obs_dim, action_dim, cfg), seed, total_steps)


@contextlib.contextmanager
def num_threads(n: int):
    """torch's intra-op thread count set to ``n`` for the block, then restored."""
    old = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(old)


def save_checkpoint(record: dict, fh) -> None:
    """Write a checkpoint record to the open binary file ``fh``."""
    torch.save(record, fh)


def load_checkpoint(path):
    """The object in a checkpoint file (any exception: the file cannot be read)."""
    # our own files; weights_only=False because the states hold NumPy RNG states and arrays
    return torch.load(path, map_location="cpu", weights_only=False)


def digest_leaf(obj) -> bytes | None:
    """The bytes by which a tensor enters a checkpoint's digest (dtype, shape, data); None for
    anything else (NumPy arrays and Python values are the loop's to digest)."""
    if not isinstance(obj, torch.Tensor):
        return None
    t = obj.detach().cpu().contiguous().reshape(-1)
    return f"T{t.dtype}{tuple(obj.shape)}".encode() + t.view(torch.uint8).numpy().tobytes()
