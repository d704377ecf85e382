"""The torch trainer's entry point: ``make_agent(algorithm, cfg, prepared_data, seed, total_steps)``."""

from __future__ import annotations

from impls.common.deep_configs import family_of


def make_agent(algorithm: str, cfg, data, seed: int, total_steps: int):
    family = family_of(algorithm)
    if family == "sac" and getattr(cfg, "update_path", "faithful") != "faithful":
        from impls.torch_impl.deep.fast_sac import FastSACAgent  # issue 8: the fused CVP-SAC update
        agent = FastSACAgent(cfg, data, seed)
    elif family == "sac":
        from impls.torch_impl.deep.sac import SACAgent
        agent = SACAgent(cfg, data, seed)
    elif family == "td3":
        from impls.torch_impl.deep.td3 import TD3Agent
        agent = TD3Agent(cfg, data, seed)
    elif family == "iql":
        from impls.torch_impl.deep.iql import IQLAgent
        agent = IQLAgent(cfg, data, seed, total_steps=total_steps)
    elif family == "bc":
        from impls.torch_impl.deep.bc import BCAgent
        agent = BCAgent(cfg, data, seed)
    else:  # pragma: no cover - family_of only returns the four above
        raise ValueError(f"unknown family {family!r}")
    agent.algorithm = algorithm
    return agent
