"""The project's torch CVP agents as ``cvp-audit --agent`` factories, and two broken variants.

    cvp-audit --agent examples.deep_variants.agents:cvp_sac                 conforms
    cvp-audit --agent examples.deep_variants.agents:cvp_td3                 conforms
    cvp-audit --agent examples.deep_variants.agents:cvp_sac_prior_on_target does not (the prior term's
                                                                            pseudo values come from the
                                                                            target critics)
    cvp-audit --agent examples.deep_variants.agents:cvp_sac_pseudo_at_source does not (pseudo pairs
                                                                            (s, a ~ π(·|s')), CORL-CQL style)

Each factory builds the agent class the trainer uses (``SACAgent`` on its faithful update path,
``TD3Agent``) with the audit's settings and swaps in a tabular critic (one entry per state-action,
looked up from the one-hot inputs; the twin critics and their target copies) and the fixed policy
(one-hot π(s), log π = 0, no parameters the update can move). Everything else -- the update, its
Adam, the TD3 target smoothing and delayed updates, the Polyak averaging, the order of the steps
-- is the agent's own. Every update uses the whole dataset (``full_batch``: no batch sampling noise).
The jax agent's factories are in ``jax_agents.py``.
"""

from __future__ import annotations

import copy

import numpy as np
import torch

F32 = torch.float32


class TabularCritics(torch.nn.Module):
    """Twin tabular critics with StackedCritics' call: ``(obs, act) -> (2, ...)``, obs one-hot states
    (M, |S|), act one-hot actions (M, |A|) or (M, n, |A|); Q is read at the arg-max entries. The
    output carries a zero-valued dependence on ``act`` so that an actor loss can backpropagate."""

    def __init__(self, n_states: int, n_actions: int, mu_q: float):
        super().__init__()
        self.n_actions = n_actions
        self.table = torch.nn.Parameter(torch.full((2, n_states * n_actions), float(mu_q), dtype=F32))

    def _index(self, obs, act):
        s, a = obs.argmax(-1), act.argmax(-1)
        if act.dim() == 3:
            s = s[:, None].expand_as(a)
        return s * self.n_actions + a

    def lookup(self, table, obs, act):
        return table[:, self._index(obs, act)] + 0.0 * act.sum(-1)

    def forward(self, obs, act, detached: bool = False, hidden_dtype=None):
        return self.lookup(self.table.detach() if detached else self.table, obs, act)


class FixedPolicy(torch.nn.Module):
    """π(s) as one-hot actions, for SAC's (sample, deterministic) and TD3's forward; log π = 0. Its one
    parameter never changes the output (the actor's optimiser steps on a zero gradient)."""

    def __init__(self, policy: np.ndarray, n_actions: int):
        super().__init__()
        self.register_buffer("actions", torch.eye(n_actions, dtype=F32)[torch.as_tensor(policy)])
        self.unused = torch.nn.Parameter(torch.zeros((), dtype=F32))
        self.max_action = 1.0

    def deterministic(self, obs):
        return self.actions[obs.argmax(-1)] + 0.0 * self.unused

    forward = deterministic

    def sample(self, obs, eps):
        mean = self.deterministic(obs)
        if eps.dim() == 3:                                          # (M, n, d_a) pseudo actions
            mean = mean[:, None, :].expand(eps.shape)
        return mean, torch.zeros(mean.shape[:-1], dtype=F32) + 0.0 * self.unused


def _prepared(dataset, cfg):
    from impls.common.preprocess import prepare

    return prepare(dataset, cfg)


def _tabularise(agent, dataset, policy, settings, critics_cls=TabularCritics):
    n_states, n_actions = dataset.observations.shape[1], dataset.actions.shape[1]
    agent.critics = critics_cls(n_states, n_actions, settings["mu_q"])
    agent.target_critics = copy.deepcopy(agent.critics)
    agent.target_critics.table.requires_grad_(False)
    agent.actor = FixedPolicy(policy, n_actions)
    if hasattr(agent, "target_actor"):
        agent.target_actor = copy.deepcopy(agent.actor)
    opt_kw = getattr(agent, "adam_options", {})
    agent.critic_opt = torch.optim.Adam(agent.critics.parameters(), lr=agent.cfg.critic_lr, **opt_kw)
    agent.actor_opt = torch.optim.Adam(agent.actor.parameters(), lr=agent.cfg.actor_lr, **opt_kw)
    return agent


def _sac_config(dataset, settings, **extra):
    from impls.common.deep_configs import SACConfig

    return SACConfig(gamma=settings["gamma"], alpha=settings["alpha"], mu_q=settings["mu_q"],
                     critic_lr=settings["critic_lr"], tau=settings["tau"], n_samples=settings["n_samples"],
                     bellman_reduction=settings["bellman_reduction"], full_batch=True,
                     normalize_states=False, reward_normalization="none", update_path="faithful", **extra)


def _sac_agent(dataset, settings, **extra):
    from impls.torch_impl.deep.sac import SACAgent

    cfg = _sac_config(dataset, settings, **extra)
    return SACAgent(cfg, _prepared(dataset, cfg), settings["seed"])


def cvp_sac(dataset, policy, settings):
    """The project's CVP-SAC (SACAgent, faithful update) on a tabular critic with the policy fixed."""
    return _tabularise(_sac_agent(dataset, settings), dataset, policy, settings)


def cvp_td3(dataset, policy, settings):
    """The project's CVP-TD3 (TD3Agent: target smoothing, delayed target updates) on a tabular critic."""
    from impls.common.deep_configs import TD3Config
    from impls.torch_impl.deep.td3 import TD3Agent

    cfg = TD3Config(gamma=settings["gamma"], alpha=settings["alpha"], mu_q=settings["mu_q"],
                    critic_lr=settings["critic_lr"], tau=settings["tau"], n_samples=settings["n_samples"],
                    bellman_reduction=settings["bellman_reduction"], full_batch=True,
                    normalize_states=False, regulariser="cvp")
    agent = TD3Agent(cfg, _prepared(dataset, cfg), settings["seed"])
    return _tabularise(agent, dataset, policy, settings)


class _PseudoFromTarget(TabularCritics):
    """A broken critic: the pseudo pairs (the calls with (M, n, |A|) actions) are read from the target
    table, so the prior term moves nothing -- the bug of a prior term that reaches the target critics."""

    target = None

    def forward(self, obs, act, detached: bool = False, hidden_dtype=None):
        if act.dim() == 3 and self.target is not None:
            return self.lookup(self.target.table.detach(), obs, act)
        return super().forward(obs, act, detached=detached)


def cvp_sac_prior_on_target(dataset, policy, settings):
    """CVP-SAC whose prior term evaluates the target critics (no gradient reaches the critics)."""
    agent = _tabularise(_sac_agent(dataset, settings), dataset, policy, settings, critics_cls=_PseudoFromTarget)
    object.__setattr__(agent.critics, "target", agent.target_critics)   # not a submodule: no parameters of its own
    return agent


def cvp_sac_pseudo_at_source(dataset, policy, settings):
    """CVP-SAC with pseudo_next_eval="state": pseudo pairs (s, a ~ π(·|s')) instead of Alg. 2's S_B = {s, s'}."""
    return _tabularise(_sac_agent(dataset, settings, pseudo_next_eval="state"), dataset, policy, settings)
