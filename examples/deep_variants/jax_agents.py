"""The project's jax CVP-SAC as a ``cvp-audit --agent`` factory, and broken variants.

    cvp-audit --agent examples.deep_variants.jax_agents:cvp_sac                    conforms
    cvp-audit --agent examples.deep_variants.jax_agents:cvp_sac_pseudo_at_source   does not (pseudo pairs
                                                                                  (s, a ~ π(·|s')))
    cvp-audit --agent examples.deep_variants.jax_agents:cvp_sac_reversed_tau       does not (target =
                                                                                  τ·target + (1 − τ)·online)
    cvp-audit --agent examples.deep_variants.jax_agents:cvp_sac_frozen_pseudo_draws does not (the pseudo
                                                                                  actions' draws made once)
    cvp-audit --agent examples.deep_variants.jax_agents:cvp_sac_max_target         does not (TD target from
                                                                                  max_i Q'_i)

Each factory builds the jax trainer's agent (``JaxSACAgent``: the compiled update of
``impls/jax_impl/deep/sac.py``, optax's Adam, the Polyak averaging, CORL's update order, its batch
draw) with the audit's settings (``settings["batch_size"]`` None: every update on the whole dataset,
``full_batch``; else mini-batches of that size) and puts a tabular critic and the fixed policy under
that update through its network hook (``sac.Networks``): the critics are one table per twin,
(2, |S|, |A|), read at the one-hot inputs' arg-max entries; the policy, (|S|,) action indices or
(|S|, |A|) probabilities, draws a ~ π(·|s) from the update's own noise ε (inverse CDF at Φ(ε_0)),
log π = 0. The losses, optimisers, targets and update order are the agent's own; only the networks
differ. The torch factories are in ``agents.py``.

The one-step hooks (``agent.audit_probe``, spec_tests/tools/agent_audit.py): the tables are the state's
``critics`` / ``target_critics`` leaves. While recording, the update runs with networks that report
every critic evaluation to the host (``jax.debug.callback``): the calls through ``Networks.q`` (the
actor loss, the TD target) with their values, and the critic loss's one call on the data rows and
the pseudo rows with the values and, from its backward pass (a ``custom_vjp``), the gradient the
loss sends back to them. The update's layout splits that call: its first |B| rows are the
Bellman term's (s, a), the other 2|B|n the prior term's (s_p, a_p).
"""

from __future__ import annotations

import dataclasses

import numpy as np

#: the host's record while an agent's probe records (None: nothing is recorded)
_ACTIVE: list = [None]


def _tabular_index(params, rows):
    import jax.numpy as jnp

    n_states = params["table"].shape[1]
    return jnp.argmax(rows[:, :n_states], -1), jnp.argmax(rows[:, n_states:], -1)


def _tabular_critics(params, rows):
    """(2, N): the twin tables at the rows' (arg-max state, arg-max action) entries. The arg-max
    has no gradient, so Q has no dependence on the action (the fixed policy needs none)."""
    s, a = _tabular_index(params, rows)
    return params["table"][:, s, a]


def _policy_actions(params, obs, eps):
    """One-hot a ~ π(·|s): the first action whose CDF exceeds u = Φ(ε_0); eps (M, d_a) or (M, n, d_a)."""
    import jax.numpy as jnp
    from jax.scipy.special import ndtr

    cdf = params["cdf"][jnp.argmax(obs, -1)]                         # (M, |A|)
    if eps.ndim == 3:                                               # (M, n, d_a) pseudo actions
        cdf = jnp.broadcast_to(cdf[:, None, :], (*eps.shape[:2], cdf.shape[-1]))
    u = jnp.clip(ndtr(eps[..., 0]), 0.0, 1.0 - 1e-6)
    index = (cdf <= u[..., None]).sum(-1)
    return jnp.eye(cdf.shape[-1], dtype=eps.dtype)[index]


def _fixed_policy_sample(params, obs, eps, hp):
    """a ~ π(·|s) from the update's noise (π(s) for a deterministic policy), log π = 0."""
    import jax.numpy as jnp

    actions = _policy_actions(params, obs, eps)
    return actions, jnp.zeros(actions.shape[:-1], actions.dtype)


def _fixed_policy_deterministic(params, obs, hp):
    import jax.numpy as jnp

    cdf = params["cdf"][jnp.argmax(obs, -1)]
    probs = jnp.diff(cdf, prepend=0.0, axis=-1)
    return jnp.eye(cdf.shape[-1], dtype=cdf.dtype)[jnp.argmax(probs, -1)]


# ---------------------------------------------------------------------------- recording (the probe)

def _host_read(role, s, a, values, grad=None):
    record = _ACTIVE[0]
    if record is None:
        return
    s, a, values = np.asarray(s), np.asarray(a), np.asarray(values, np.float64)
    grad = None if grad is None else np.asarray(grad, np.float64)
    if role is None:
        record["reads"].append({"states": s, "actions": a, "values": values, "grad": grad, "role": None})
        return
    batch = len(s) // (1 + 2 * record["n_samples"])                  # the loss call: B data rows, 2Bn pseudo
    for name, part in (("bellman", slice(0, batch)), ("prior", slice(batch, None))):
        record["reads"].append({"states": s[part], "actions": a[part], "values": values[:, part],
                                "grad": None if grad is None else grad[:, part], "role": name})


def _host_evaluation(s, a, values):
    _host_read(None, s, a, values)


def _host_loss(s, a, values, grad):
    _host_read("loss", s, a, values, grad)


def _loss_read_impl(table, s, a):
    return table[:, s, a]


def _make_loss_read():
    import jax
    import jax.numpy as jnp

    @jax.custom_vjp
    def loss_read(table, s, a):
        return _loss_read_impl(table, s, a)

    def fwd(table, s, a):
        return _loss_read_impl(table, s, a), (table, s, a)

    def bwd(res, grad):
        table, s, a = res
        jax.debug.callback(_host_loss, s, a, table[:, s, a], grad)
        return jnp.zeros_like(table).at[:, s, a].add(grad), None, None

    loss_read.defvjp(fwd, bwd)
    return loss_read


_LOSS_READ = []


def _recorded_loss_critics(params, rows):
    """The critic loss's call, recorded with its gradient (from the backward pass)."""
    if not _LOSS_READ:
        _LOSS_READ.append(_make_loss_read())
    s, a = _tabular_index(params, rows)
    return _LOSS_READ[0](params["table"], s, a)


_CLASSES: dict = {}


def _recording_networks_class():
    """Networks whose evaluations through ``q`` (actor loss, TD target) report to the host (made once:
    one class, so equal instances hit the same compilation)."""
    if "recording" not in _CLASSES:
        from impls.jax_impl.deep.sac import Networks

        @dataclasses.dataclass(frozen=True)
        class RecordingNetworks(Networks):
            def q(self, critics, obs, actions):
                import jax

                from impls.jax_impl.deep.sac import pair_rows

                s, a = _tabular_index(critics, pair_rows(obs, actions))
                values = critics["table"][:, s, a]
                jax.debug.callback(_host_evaluation, s, a, values)
                return values

        _CLASSES["recording"] = RecordingNetworks
    return _CLASSES["recording"]


def _networks(recording: bool = False, cls=None):
    from impls.jax_impl.deep.sac import Networks

    # module-level functions: one Networks value for every draw, so one compilation serves them all
    cls = cls or (_recording_networks_class() if recording else Networks)
    critics = _recorded_loss_critics if recording else _tabular_critics
    return cls(critics=critics, actor_sample=_fixed_policy_sample, actor_deterministic=_fixed_policy_deterministic)


class JaxTabularProbe:
    """The one-step hooks of the jax agent on the tabular critic (spec_tests/tools/agent_audit.py)."""

    def __init__(self, agent, recording_networks):
        self.agent, self.recording_networks, self.plain_networks = agent, recording_networks, agent.networks
        self.record_ = {"reads": [], "n_samples": agent.hp.n_samples}

    def tables(self) -> tuple[np.ndarray, np.ndarray]:
        state = self.agent.state
        return (np.asarray(state["critics"]["table"], np.float64).copy(),
                np.asarray(state["target_critics"]["table"], np.float64).copy())

    def set_tables(self, online, target) -> None:
        import jax.numpy as jnp

        dtype = self.agent.dtype
        self.agent.state = {**self.agent.state, "critics": {"table": jnp.asarray(np.asarray(online), dtype)},
                            "target_critics": {"table": jnp.asarray(np.asarray(target), dtype)}}

    def record(self, on: bool) -> None:
        self.record_["reads"] = []
        _ACTIVE[0] = self.record_ if on else None
        self.agent.networks = self.recording_networks if on else self.plain_networks

    def reads(self) -> list[dict]:
        import jax

        jax.effects_barrier()                     # every callback of the updates so far has run
        out, self.record_["reads"] = self.record_["reads"], []
        return out


def _jax_sac_agent(dataset, policy, settings, networks=None, recording_networks=None, **extra):
    import jax
    import jax.numpy as jnp

    from examples.deep_variants.agents import probabilities
    from impls.common.deep_configs import SACConfig
    from impls.common.preprocess import prepare
    from impls.jax_impl.deep.sac import JaxSACAgent, init_state

    size = settings.get("batch_size")
    batching = {"full_batch": True} if size is None else {"full_batch": False, "batch_size": int(size)}
    cfg = SACConfig(gamma=settings["gamma"], alpha=settings["alpha"], mu_q=settings["mu_q"],
                    critic_lr=settings["critic_lr"], tau=settings["tau"], n_samples=settings["n_samples"],
                    bellman_reduction=settings["bellman_reduction"], **batching, normalize_states=False,
                    reward_normalization="none", **extra)
    agent = JaxSACAgent(cfg, prepare(dataset, cfg), settings["seed"], networks=networks or _networks())
    n_states, n_actions = dataset.observations.shape[1], dataset.actions.shape[1]
    cdf = np.cumsum(probabilities(policy, n_actions), -1)
    cdf[:, -1] = 1.0
    table = jnp.full((2, n_states, n_actions), float(settings["mu_q"]), agent.dtype)
    params = {"actor": {"cdf": jnp.asarray(cdf, agent.dtype)},
              "critics": {"table": table}, "target_critics": {"table": jnp.array(table)}}  # two buffers: the update donates the state
    agent.state = init_state(params, agent.hp, jax.random.PRNGKey(settings["seed"]))
    agent.audit_probe = JaxTabularProbe(agent, recording_networks or _networks(recording=True))
    return agent


def cvp_sac(dataset, policy, settings):
    """The project's jax CVP-SAC (JaxSACAgent's compiled update) on a tabular critic, policy fixed."""
    return _jax_sac_agent(dataset, policy, settings)


def cvp_sac_pseudo_at_source(dataset, policy, settings):
    """jax CVP-SAC with pseudo_next_eval="state": pseudo pairs (s, a ~ π(·|s')) instead of S_B = {s, s'}."""
    return _jax_sac_agent(dataset, policy, settings, pseudo_next_eval="state")


def cvp_sac_reversed_tau(dataset, policy, settings):
    """jax CVP-SAC with the Polyak average the wrong way round, target = τ·target + (1 − τ)·online: the
    update's ``t + τ (s − t)`` with 1 − τ in place of τ."""
    return _jax_sac_agent(dataset, policy, {**settings, "tau": 1.0 - settings["tau"]})


def _frozen_pseudo_sample(params, obs, eps, hp):
    """A broken policy call: the pseudo actions' noise (the (M, n, d_a) calls) is one fixed draw, made
    once (a constant key) and reused by every update -- pseudo draws sampled once for the run."""
    import jax

    if eps.ndim == 3:
        eps = jax.random.normal(jax.random.PRNGKey(12345), eps.shape, eps.dtype)
    return _fixed_policy_sample(params, obs, eps, hp)


def cvp_sac_frozen_pseudo_draws(dataset, policy, settings):
    """jax CVP-SAC whose pseudo actions come from one draw of noise reused in every update."""
    def nets(recording):
        base = _networks(recording)
        return dataclasses.replace(base, actor_sample=_frozen_pseudo_sample)

    return _jax_sac_agent(dataset, policy, settings, networks=nets(False), recording_networks=nets(True))


def _max_target_networks_class(recording: bool):
    from impls.jax_impl.deep.sac import Networks

    base = _recording_networks_class() if recording else Networks

    @dataclasses.dataclass(frozen=True)
    class MaxTarget(base):
        """A broken network hook: both rows of an evaluation through ``q`` (the TD target's, the actor
        loss's) are max_i Q_i, so the update's min over the twin targets is their max."""

        def q(self, critics, obs, actions):
            import jax.numpy as jnp

            values = super().q(critics, obs, actions)
            top = jnp.max(values, 0)
            return jnp.stack([top, top])

    return MaxTarget


_MAX_TARGET = {}


def cvp_sac_max_target(dataset, policy, settings):
    """jax CVP-SAC whose TD target takes the max of the twin target critics in place of the min."""
    for recording in (False, True):
        if recording not in _MAX_TARGET:
            _MAX_TARGET[recording] = _networks(recording, cls=_max_target_networks_class(recording))
    return _jax_sac_agent(dataset, policy, settings, networks=_MAX_TARGET[False], recording_networks=_MAX_TARGET[True])
