"""The project's torch CVP agents as ``cvp-audit --agent`` factories, and broken variants.

    cvp-audit --agent examples.deep_variants.agents:cvp_sac                   conforms
    cvp-audit --agent examples.deep_variants.agents:cvp_td3                   conforms
    cvp-audit --agent examples.deep_variants.agents:cvp_sac_prior_on_target   does not (the prior term's
                                                                              pseudo values come from the
                                                                              target critics)
    cvp-audit --agent examples.deep_variants.agents:cvp_sac_pseudo_at_source  does not (pseudo pairs
                                                                              (s, a ~ π(·|s')), CORL-CQL style)
    cvp-audit --agent examples.deep_variants.agents:cvp_sac_reversed_tau      does not (target = τ·target
                                                                              + (1 − τ)·online; agent:polyak)
    cvp-audit --agent examples.deep_variants.agents:cvp_sac_frozen_pseudo     does not (the first update's
                                                                              pseudo pairs reused for the
                                                                              whole run; agent:pseudo-pairs)
    cvp-audit --agent examples.deep_variants.agents:cvp_sac_max_target        does not (the TD target from
                                                                              max_i Q'_i; agent:min-target)
    cvp-audit --agent examples.deep_variants.agents:cvp_td3_max_target        does not (the same in CVP-TD3)

The last four pass the end-point clause (``alg:2-target``: 4000 full-batch updates with a
deterministic policy leave them where the correct agent ends) and are caught by the one-step
clauses (spec_tests/tools/agent_audit.py).

Each factory builds the agent class the trainer uses (``SACAgent`` on its faithful update path,
``TD3Agent``) with the audit's settings and swaps in a tabular critic (one entry per state-action,
looked up from the one-hot inputs; the twin critics and their target copies) and the fixed policy
(no parameters the update can move). Everything else -- the update, its Adam, the TD3 target
smoothing and delayed updates, the Polyak averaging, the order of the steps, the batch draw -- is
the agent's own. ``settings["batch_size"]`` None: every update on the whole dataset
(``full_batch``), else mini-batches of that size drawn by the agent.

The policy is (|S|,) action indices (deterministic) or (|S|, |A|) probabilities. SAC's
``actor.sample(obs, ε)`` draws a ~ π(·|s) from the agent's own noise ε (inverse CDF of Φ(ε_0)), so
every update's pseudo actions are fresh draws exactly when the agent's noise is; log π = 0. TD3's
deterministic actor outputs a score vector (one-hot π(s) when deterministic; 0.5 on the support of
π(·|s), -1 elsewhere when stochastic), which the tabular critic reads at its arg-max: TD3's own
noise (σ_a for the pseudo actions, the target smoothing for a') then draws from the support.

The one-step hooks (``agent.audit_probe``, the contract in spec_tests/tools/agent_audit.py): the twin
tables and their targets read and set as (2, |S|, |A|) arrays, and a record of every evaluation
of the tabular critics -- states, actions, the values read, the gradient the update's losses
sent back to them, and which term made it ("bellman": the critic loss's Q(s, a); "prior": its
Q(s_p, a_p), the calls with (M, n, |A|) actions; None: anything else, the TD target and the actor
loss included). The jax agent's factories are in ``jax_agents.py``.
"""

from __future__ import annotations

import copy

import numpy as np
import torch

F32 = torch.float32


class _Reads:
    """The evaluations recorded while ``on`` (shared by the twin critics and their target copy)."""

    def __init__(self):
        self.on, self.reads = False, []


class TabularCritics(torch.nn.Module):
    """Twin tabular critics with StackedCritics' call: ``(obs, act) -> (2, ...)``, obs one-hot states
    (M, |S|), act one-hot actions (M, |A|) or (M, n, |A|); Q is read at the arg-max entries. The
    output carries a zero-valued dependence on ``act`` so that an actor loss can backpropagate."""

    def __init__(self, n_states: int, n_actions: int, mu_q: float):
        super().__init__()
        self.n_actions = n_actions
        self.table = torch.nn.Parameter(torch.full((2, n_states * n_actions), float(mu_q), dtype=F32))
        self.recorder = _Reads()
        self.is_target = False

    def _index(self, obs, act):
        s, a = obs.argmax(-1), act.argmax(-1)
        if act.dim() == 3:
            s = s[:, None].expand_as(a)
        return s * self.n_actions + a

    def lookup(self, table, obs, act, role=None):
        index = self._index(obs, act)
        q = table[:, index] + 0.0 * act.sum(-1)
        if self.recorder.on:
            self._record(q, index, role)
        return q

    def _record(self, q, index, role):
        flat = index.reshape(-1)
        read = {"states": (flat // self.n_actions).numpy().copy(), "actions": (flat % self.n_actions).numpy().copy(),
                "values": q.detach().reshape(2, -1).double().numpy().copy(), "grad": None, "role": role}
        if q.requires_grad:
            def keep(grad):
                read["grad"] = grad.detach().reshape(2, -1).double().numpy().copy()

            q.register_hook(keep)
        self.recorder.reads.append(read)

    def role(self, act, detached: bool):
        """Which term of the update this call serves (declared for the audit's record)."""
        if self.is_target or detached:
            return None                                             # TD target, actor loss
        return "prior" if act.dim() == 3 else "bellman"

    def forward(self, obs, act, detached: bool = False, hidden_dtype=None):
        return self.lookup(self.table.detach() if detached else self.table, obs, act, self.role(act, detached))


def probabilities(policy: np.ndarray, n_actions: int) -> np.ndarray:
    """(|S|, |A|) rows of π(·|s): the policy as given, or one-hot rows of (|S|,) action indices."""
    policy = np.asarray(policy)
    if policy.ndim == 1:
        return np.eye(n_actions)[policy.astype(int)]
    return policy.astype(float)


class FixedPolicy(torch.nn.Module):
    """The fixed policy for SAC's (sample, deterministic) and TD3's forward; log π = 0. Its one
    parameter never changes the output (the actor's optimiser steps on a zero gradient).

    ``sample(obs, ε)``: a ~ π(·|s) by the inverse CDF at u = Φ(ε_0) (π(s) for a deterministic policy).
    ``deterministic(obs)`` (TD3's forward): a score vector read at its arg-max by the critics: one-hot
    π(s) for a deterministic policy; 0.5 on the support of π(·|s), -1 elsewhere for a stochastic one
    (TD3's own noise then picks among the supported actions)."""

    def __init__(self, policy: np.ndarray, n_actions: int):
        super().__init__()
        probs = probabilities(policy, n_actions)
        deterministic = bool(((probs == 0) | (probs == 1)).all())
        cdf = np.cumsum(probs, -1)
        cdf[:, -1] = 1.0
        self.register_buffer("cdf", torch.as_tensor(cdf, dtype=F32))
        self.register_buffer("eye", torch.eye(n_actions, dtype=F32))
        scores = probs if deterministic else np.where(probs > 0, 0.5, -1.0)
        self.register_buffer("scores", torch.as_tensor(scores, dtype=F32))
        self.unused = torch.nn.Parameter(torch.zeros((), dtype=F32))
        self.max_action = 1.0

    def deterministic(self, obs):
        return self.scores[obs.argmax(-1)] + 0.0 * self.unused

    forward = deterministic

    def sample(self, obs, eps):
        cdf = self.cdf[obs.argmax(-1)]                                 # (M, |A|)
        if eps.dim() == 3:                                              # (M, n, d_a) pseudo actions
            cdf = cdf[:, None, :].expand(*eps.shape[:2], cdf.shape[-1])
        u = torch.special.ndtr(eps[..., 0]).clamp(0.0, 1.0 - 1e-6)
        actions = self.eye[(cdf <= u[..., None]).sum(-1)]               # the first a with CDF(a) > u
        return actions + 0.0 * self.unused, torch.zeros(actions.shape[:-1], dtype=F32) + 0.0 * self.unused


class TorchTabularProbe:
    """The one-step hooks of a torch agent on :class:`TabularCritics` (spec_tests/tools/agent_audit.py)."""

    def __init__(self, agent):
        self.agent = agent

    def _shape(self):
        critics = self.agent.critics
        return 2, critics.table.shape[1] // critics.n_actions, critics.n_actions

    def tables(self) -> tuple[np.ndarray, np.ndarray]:
        """(online, target): the twin tables and their target copies, (2, |S|, |A|) each."""
        return tuple(m.table.detach().double().numpy().reshape(self._shape()).copy()
                     for m in (self.agent.critics, self.agent.target_critics))

    def set_tables(self, online, target) -> None:
        with torch.no_grad():
            for m, values in ((self.agent.critics, online), (self.agent.target_critics, target)):
                m.table.copy_(torch.as_tensor(np.asarray(values), dtype=F32).reshape(2, -1))

    def record(self, on: bool) -> None:
        self.agent.critics.recorder.on = bool(on)
        self.agent.critics.recorder.reads.clear()

    def reads(self) -> list[dict]:
        recorder = self.agent.critics.recorder
        out, recorder.reads = recorder.reads, []
        return out


def _prepared(dataset, cfg):
    from impls.common.preprocess import prepare

    return prepare(dataset, cfg)


def _tabularise(agent, dataset, policy, settings, critics_cls=TabularCritics, target_cls=TabularCritics):
    n_states, n_actions = dataset.observations.shape[1], dataset.actions.shape[1]
    agent.critics = critics_cls(n_states, n_actions, settings["mu_q"])
    agent.target_critics = target_cls(n_states, n_actions, settings["mu_q"])
    agent.target_critics.load_state_dict(agent.critics.state_dict())
    agent.target_critics.table.requires_grad_(False)
    agent.target_critics.is_target = True
    agent.target_critics.recorder = agent.critics.recorder          # one record of both tables' reads
    agent.actor = FixedPolicy(policy, n_actions)
    if hasattr(agent, "target_actor"):
        agent.target_actor = copy.deepcopy(agent.actor)
    opt_kw = getattr(agent, "adam_options", {})
    agent.critic_opt = torch.optim.Adam(agent.critics.parameters(), lr=agent.cfg.critic_lr, **opt_kw)
    agent.actor_opt = torch.optim.Adam(agent.actor.parameters(), lr=agent.cfg.actor_lr, **opt_kw)
    agent.audit_probe = TorchTabularProbe(agent)
    return agent


def _batching(settings) -> dict:
    """``full_batch`` when ``settings["batch_size"]`` is None (the end-point clause), else mini-batches."""
    size = settings.get("batch_size")
    return {"full_batch": True} if size is None else {"full_batch": False, "batch_size": int(size)}


def _sac_config(dataset, settings, **extra):
    from impls.common.deep_configs import SACConfig

    return SACConfig(gamma=settings["gamma"], alpha=settings["alpha"], mu_q=settings["mu_q"],
                     critic_lr=settings["critic_lr"], tau=settings["tau"], n_samples=settings["n_samples"],
                     bellman_reduction=settings["bellman_reduction"], **_batching(settings),
                     normalize_states=False, reward_normalization="none", update_path="faithful", **extra)


def _sac_agent(dataset, settings, agent_cls=None, **extra):
    from impls.torch_impl.deep.sac import SACAgent

    cfg = _sac_config(dataset, settings, **extra)
    return (agent_cls or SACAgent)(cfg, _prepared(dataset, cfg), settings["seed"])


def tabular_agent(agent_cls, dataset, policy, settings, **config):
    """An audit agent of any SACAgent subclass (its own ``update``, ``apply_steps`` ...): built with the
    audit's settings (and ``config``: more SACConfig fields) on the tabular critic and the fixed policy,
    with the one-step hooks -- what ``cvp-audit --new agent`` files call."""
    return _tabularise(_sac_agent(dataset, settings, agent_cls, **config), dataset, policy, settings)


def cvp_sac(dataset, policy, settings):
    """The project's CVP-SAC (SACAgent, faithful update) on a tabular critic with the policy fixed."""
    return _tabularise(_sac_agent(dataset, settings), dataset, policy, settings)


def _td3_agent(dataset, settings):
    from impls.common.deep_configs import TD3Config
    from impls.torch_impl.deep.td3 import TD3Agent

    cfg = TD3Config(gamma=settings["gamma"], alpha=settings["alpha"], mu_q=settings["mu_q"],
                    critic_lr=settings["critic_lr"], tau=settings["tau"], n_samples=settings["n_samples"],
                    bellman_reduction=settings["bellman_reduction"], **_batching(settings),
                    normalize_states=False, regulariser="cvp")
    return TD3Agent(cfg, _prepared(dataset, cfg), settings["seed"])


def cvp_td3(dataset, policy, settings):
    """The project's CVP-TD3 (TD3Agent: target smoothing, delayed target updates) on a tabular critic."""
    return _tabularise(_td3_agent(dataset, settings), dataset, policy, settings)


# ---------------------------------------------------------------------------- broken variants

class _PseudoFromTarget(TabularCritics):
    """A broken critic: the pseudo pairs (the calls with (M, n, |A|) actions) are read from the target
    table, so the prior term moves nothing -- the bug of a prior term that reaches the target critics."""

    target = None

    def forward(self, obs, act, detached: bool = False, hidden_dtype=None):
        if act.dim() == 3 and self.target is not None:
            return self.lookup(self.target.table.detach(), obs, act, self.role(act, detached))
        return super().forward(obs, act, detached=detached)


def cvp_sac_prior_on_target(dataset, policy, settings):
    """CVP-SAC whose prior term evaluates the target critics (no gradient reaches the critics)."""
    agent = _tabularise(_sac_agent(dataset, settings), dataset, policy, settings, critics_cls=_PseudoFromTarget)
    object.__setattr__(agent.critics, "target", agent.target_critics)   # not a submodule: no parameters of its own
    return agent


def cvp_sac_pseudo_at_source(dataset, policy, settings):
    """CVP-SAC with pseudo_next_eval="state": pseudo pairs (s, a ~ π(·|s')) instead of Alg. 2's S_B = {s, s'}."""
    return _tabularise(_sac_agent(dataset, settings, pseudo_next_eval="state"), dataset, policy, settings)


def cvp_sac_reversed_tau(dataset, policy, settings):
    """CVP-SAC with the Polyak average written the wrong way round, target = τ·target + (1 − τ)·online:
    what the update's ``lerp(target, online, weight)`` computes with weight 1 − τ in place of τ."""
    return _tabularise(_sac_agent(dataset, {**settings, "tau": 1.0 - settings["tau"]}), dataset, policy, settings)


class _FrozenPseudo(TabularCritics):
    """A broken critic: the first update's pseudo pairs (states and actions, the calls with (M, n, |A|)
    actions) are kept and evaluated in every later update -- pseudo pairs sampled once for the run."""

    frozen = None

    def forward(self, obs, act, detached: bool = False, hidden_dtype=None):
        if act.dim() == 3:
            if self.frozen is None:
                self.frozen = (obs.detach().clone(), act.detach().clone())
            obs, act = self.frozen
        return super().forward(obs, act, detached=detached)


def cvp_sac_frozen_pseudo(dataset, policy, settings):
    """CVP-SAC whose pseudo pairs are drawn once, in the first update, and reused for the whole run."""
    return _tabularise(_sac_agent(dataset, settings), dataset, policy, settings, critics_cls=_FrozenPseudo)


class _MaxTarget(TabularCritics):
    """A broken target critic: both rows of its (2, ...) output are max_i Q'_i, so the agent's min over
    the twin targets is their max -- the TD target y = r + γ max_i Q'_i(s', a')."""

    def forward(self, obs, act, detached: bool = False, hidden_dtype=None):
        q = super().forward(obs, act, detached=detached)
        top = q.max(0).values
        return torch.stack([top, top])


def cvp_sac_max_target(dataset, policy, settings):
    """CVP-SAC whose TD target takes the max of the twin target critics in place of the min."""
    return _tabularise(_sac_agent(dataset, settings), dataset, policy, settings, target_cls=_MaxTarget)


def cvp_td3_max_target(dataset, policy, settings):
    """CVP-TD3 whose TD target takes the max of the twin target critics in place of the min."""
    return _tabularise(_td3_agent(dataset, settings), dataset, policy, settings, target_cls=_MaxTarget)
