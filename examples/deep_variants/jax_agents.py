"""The project's jax CVP-SAC as a ``cvp-audit --agent`` factory, and a broken variant.

    cvp-audit --agent examples.deep_variants.jax_agents:cvp_sac                  conforms
    cvp-audit --agent examples.deep_variants.jax_agents:cvp_sac_pseudo_at_source does not (pseudo pairs
                                                                                (s, a ~ π(·|s')))

Each factory builds the jax trainer's agent (``JaxSACAgent``: the compiled update of
``impls/jax_impl/deep/sac.py``, optax's Adam, the Polyak averaging, CORL's update order) with the
audit's settings, every update on the whole dataset (``full_batch``), and puts a tabular critic
and the fixed policy under that update through its network hook (``sac.Networks``): the critics
are one table per twin, (2, |S|, |A|), read at the one-hot inputs' arg-max entries; the policy
returns one-hot π(s) with log π = 0. The losses, optimisers, targets and update order are the
agent's own; only the networks differ. The torch factories are in ``agents.py``.
"""

from __future__ import annotations

import numpy as np


def _tabular_critics(params, rows):
    """(2, N): the twin tables at the rows' (arg-max state, arg-max action) entries. The arg-max
    has no gradient, so Q has no dependence on the action (the fixed policy needs none)."""
    import jax.numpy as jnp

    table = params["table"]
    n_states = table.shape[1]
    s, a = jnp.argmax(rows[:, :n_states], -1), jnp.argmax(rows[:, n_states:], -1)
    return table[:, s, a]


def _fixed_policy_sample(params, obs, eps, hp):
    """π(s) as one-hot actions for every sample (the noise is ignored), log π = 0."""
    import jax.numpy as jnp

    actions = params["actions"][jnp.argmax(obs, -1)]
    if eps.ndim == 3:                                               # (M, n, d_a) pseudo actions
        actions = jnp.broadcast_to(actions[:, None, :], eps.shape)
    return actions, jnp.zeros(actions.shape[:-1], actions.dtype)


def _fixed_policy_deterministic(params, obs, hp):
    import jax.numpy as jnp

    return params["actions"][jnp.argmax(obs, -1)]


def _networks():
    from impls.jax_impl.deep.sac import Networks

    # module-level functions: one Networks value for every draw, so one compilation serves them all
    return Networks(critics=_tabular_critics, actor_sample=_fixed_policy_sample,
                    actor_deterministic=_fixed_policy_deterministic)


def _jax_sac_agent(dataset, policy, settings, **extra):
    import jax
    import jax.numpy as jnp

    from impls.common.deep_configs import SACConfig
    from impls.common.preprocess import prepare
    from impls.jax_impl.deep.sac import JaxSACAgent, init_state

    cfg = SACConfig(gamma=settings["gamma"], alpha=settings["alpha"], mu_q=settings["mu_q"],
                    critic_lr=settings["critic_lr"], tau=settings["tau"], n_samples=settings["n_samples"],
                    bellman_reduction=settings["bellman_reduction"], full_batch=True, normalize_states=False,
                    reward_normalization="none", **extra)
    agent = JaxSACAgent(cfg, prepare(dataset, cfg), settings["seed"], networks=_networks())
    n_states, n_actions = dataset.observations.shape[1], dataset.actions.shape[1]
    table = jnp.full((2, n_states, n_actions), float(settings["mu_q"]), agent.dtype)
    params = {"actor": {"actions": jnp.asarray(np.eye(n_actions)[np.asarray(policy)], agent.dtype)},
              "critics": {"table": table}, "target_critics": {"table": jnp.array(table)}}  # two buffers: the update donates the state
    agent.state = init_state(params, agent.hp, jax.random.PRNGKey(settings["seed"]))
    return agent


def cvp_sac(dataset, policy, settings):
    """The project's jax CVP-SAC (JaxSACAgent's compiled update) on a tabular critic, policy fixed."""
    return _jax_sac_agent(dataset, policy, settings)


def cvp_sac_pseudo_at_source(dataset, policy, settings):
    """jax CVP-SAC with pseudo_next_eval="state": pseudo pairs (s, a ~ π(·|s')) instead of S_B = {s, s'}."""
    return _jax_sac_agent(dataset, policy, settings, pseudo_next_eval="state")
