"""CVP-SAC (Alg. 2) and naive SAC (α = 0) in JAX, the update of ``impls.torch_impl.deep.sac``
(CORL's ``ContinuousCQL.train`` backbone) written for speed.

One update, every loss at the step's starting parameters, then the optimisers in CORL's order
(the torch module's docstring states it step by step; :func:`update` carries its ``# step N:``
comments):

    ã, log π(ã|s) = π(s)                      L_c = -mean(ℓ · (log π(ã|s) + H̄)),  c = exp(ℓ)·mult
    L_π = mean(c · log π(ã|s) - min_i Q_i(s, ã))       (c and the critics' parameters stopped)
    y = r + (1 - d) γ min_i Q'_i(s', a'),  a' ~ π(·|s')
    L_i = L_B,i + α/(|B| n) Σ_{s_p ∈ {s, s'}} Σ_{a_p ~ π(·|s_p)} (Q_i(s_p, a_p) - μ_Q)²   (Alg. 2)
    step c, π, both critics (Adam, optax); Q'_i <- (1 - τ) Q'_i + τ Q_i

α is the prior weight (the setting ``alpha``, ``hp.alpha``); ℓ = log c is the entropy coefficient's
log (``state["log_alpha"]``, a checkpoint key). μ_Q is the prepared data's (``Prepared.mu_q``: the
setting ``mu_q`` after reward preprocessing), which ``Hyper.from_config`` puts in ``hp.mu_q``.

Speed: :func:`update` is pure; ``train_chunk`` runs ``n`` of them in one compiled ``lax.fori_loop``
(``n`` traced, so one compilation serves every chunk length), drawing each step's batch indices and noise on the device from a key folded with the
step number (so how a run is cut into chunks never changes its random numbers, and a resumed run
repeats the uninterrupted one). The data-pair and pseudo-pair critic evaluations run as one
batched matrix product per layer (both critics stacked, all 2|B|n + |B| rows at once).
:class:`SeedBatch` vmaps the loop over seeds.

Precision: the parameters' dtype (float32 for training; float64 for the torch/jax equivalence
test) sets every array's dtype. ``impls.jax_impl`` turns on ``jax_enable_x64``, so everything
made here is given its dtype explicitly.

Randomness differs from torch's (JAX's threefry, not torch's generator): the two frameworks run
the same algorithm on different draws, and are compared on the same draws by passing ``noise``.
"""

from __future__ import annotations

import dataclasses
import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import optax

from impls.common.deep_configs import SACConfig
from impls.common.preprocess import Prepared
from impls.common.sac_init import sac_initial_parameters
from impls.jax_impl.deep import regularisers

HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)
LOG_2 = math.log(2.0)
DATA_KEYS = ("observations", "actions", "rewards", "next_observations", "terminals")


class _HyperMethods:
    @classmethod
    def from_config(cls, cfg: SACConfig, obs_dim: int, action_dim: int, mu_q: float) -> Hyper:
        """``cfg``'s settings, each as its annotated type, with what the data fix: the dimensions,
        μ_Q (a number, after reward preprocessing) and the entropy target (-|A| when unset)."""
        if getattr(cfg, "adaptive_alpha", False):
            raise ValueError("adaptive_alpha is implemented by the torch agents only; use --framework torch")
        if cfg.regulariser not in ("cvp", "none"):
            raise ValueError(f"the jax SAC implements regulariser 'cvp' and 'none', not {cfg.regulariser!r}; "
                             "use --framework torch for cql")
        settings = {f.name: _AS_TYPE.get(f.type, _same)(getattr(cfg, f.name)) for f in dataclasses.fields(cfg)}
        settings.update(obs_dim=obs_dim, action_dim=action_dim, mu_q=float(mu_q),
                        target_entropy=-float(action_dim) if cfg.target_entropy is None else float(cfg.target_entropy))
        return cls(**settings)

    def optimisers(self):
        """(actor's, critics', entropy coefficient's) optax optimisers (``alpha_lr`` and
        ``alpha_optimizer`` are the entropy coefficient's settings, CORL's key names)."""
        ent_opt = optax.adam(self.alpha_lr) if self.alpha_optimizer == "adam" else optax.sgd(self.alpha_lr)
        return optax.adam(self.actor_lr), optax.adam(self.critic_lr), ent_opt


def _same(value):
    return value


_AS_TYPE = {"float": float, "int": int, "bool": bool}

#: The static (hashable) settings one compiled update depends on: every field of
#: :class:`~impls.common.deep_configs.SACConfig` by its own name (frozen), plus the data's
#: dimensions; built by ``Hyper.from_config``.
Hyper = dataclasses.make_dataclass(
    "Hyper", [(f.name, f.type) for f in dataclasses.fields(SACConfig)] + [("obs_dim", "int"), ("action_dim", "int")],
    bases=(_HyperMethods,), frozen=True)
Hyper.__module__ = __name__


# ------------------------------------------------------------------------------- networks

def actor_mean_log_std(actor, obs, hp: Hyper):
    """CORL's TanhGaussianPolicy: one MLP gives μ and ℓ; log σ = clip(m ℓ + o, min, max)."""
    h = obs
    for W, b in zip(actor["W"][:-1], actor["b"][:-1]):
        h = jax.nn.relu(h @ W + b)
    out = h @ actor["W"][-1] + actor["b"][-1]
    mean, log_std = out[..., :hp.action_dim], out[..., hp.action_dim:]
    log_std = actor["log_std_multiplier"] * log_std + actor["log_std_offset"]
    return mean, jnp.clip(log_std, hp.log_std_min, hp.log_std_max)


def actor_sample(actor, obs, eps, hp: Hyper):
    """a = max_action tanh(μ + σ ε) and log π(a|s) (Gaussian density of u minus Σ log(1 - tanh²u),
    the latter as 2 (log 2 - u - softplus(-2u)), torch's TanhTransform). eps (N, d_a) or (N, n, d_a)."""
    mean, log_std = actor_mean_log_std(actor, obs, hp)
    if eps.ndim == 3:
        mean, log_std = mean[:, None, :], log_std[:, None, :]
    u = mean + jnp.exp(log_std) * eps
    log_prob = (-0.5 * eps * eps - log_std - HALF_LOG_2PI
                - 2.0 * (LOG_2 - u - jax.nn.softplus(-2.0 * u))).sum(-1)
    return hp.max_action * jnp.tanh(u), log_prob


def actor_deterministic(actor, obs, hp: Hyper):
    mean, _ = actor_mean_log_std(actor, obs, hp)
    return hp.max_action * jnp.tanh(mean)


def critics_on_inputs(critics, x):
    """Stacked critics on cat(s, a) rows: x (N, d) -> (C, N); weights (C, in, out), biases (C, 1, out)."""
    n_critics = critics["W"][0].shape[0]
    h = jnp.broadcast_to(x, (n_critics, *x.shape))
    for W, b in zip(critics["W"][:-1], critics["b"][:-1]):
        h = jax.nn.relu(jnp.matmul(h, W) + b)
    return (jnp.matmul(h, critics["W"][-1]) + critics["b"][-1])[..., 0]


def pair_rows(obs, actions):
    """cat(s, a) rows; actions (N, n, d_a) pair each state with its n actions (state-major)."""
    if actions.ndim == 3:
        n = actions.shape[1]
        obs = jnp.broadcast_to(obs[:, None, :], (obs.shape[0], n, obs.shape[-1])).reshape(-1, obs.shape[-1])
        actions = actions.reshape(-1, actions.shape[-1])
    return jnp.concatenate([obs, actions], -1)


@dataclasses.dataclass(frozen=True)
class Networks:
    """The functions an update evaluates its networks with: the MLPs above by default (:data:`MLP`).

    Static, like :class:`Hyper` (one compiled update per instance). Another instance puts other
    networks under the same update -- the agent audit's tabular critic and fixed policy
    (``examples/deep_variants/agents.py``), another architecture -- with the losses, optimisers,
    target averaging and update order unchanged. Signatures: ``critics(params, rows (N, d_s + d_a))
    -> (C, N)``; ``actor_sample(params, obs, eps, hp) -> (actions, log π)`` with ``eps`` (N, d_a) or
    (N, n, d_a); ``actor_deterministic(params, obs, hp) -> actions``.
    """

    critics: object = critics_on_inputs
    actor_sample: object = actor_sample
    actor_deterministic: object = actor_deterministic

    def q(self, critics, obs, actions):
        return self.critics(critics, pair_rows(obs, actions))


#: CORL's MLP actor and critics (every trainer run)
MLP = Networks()


# ------------------------------------------------------------------------------- the update

def init_state(params: dict, hp: Hyper, key) -> dict:
    """The training state: parameters, optimiser states, step and PRNG key. The entropy
    coefficient's log and optimiser state sit under the keys ``log_alpha`` and ``alpha_opt``: a
    checkpoint stores the state's leaves in the keys' sorted order (``JaxSACAgent.state_dict``), so
    the keys are the checkpoints' layout and keep the names they were written with."""
    actor_opt, critic_opt, ent_opt = hp.optimisers()
    dtype = jax.tree_util.tree_leaves(params["critics"])[0].dtype
    log_ent_coef = jnp.zeros((), dtype)                                   # CORL Scalar(0.0)
    return {"actor": params["actor"], "critics": params["critics"], "target_critics": params["target_critics"],
            "log_alpha": log_ent_coef, "actor_opt": actor_opt.init(params["actor"]),
            "critic_opt": critic_opt.init(params["critics"]), "alpha_opt": ent_opt.init(log_ent_coef),
            "step": jnp.zeros((), jnp.int32), "key": key}


def update(state: dict, batch: dict, noise: dict, hp: Hyper, nets: Networks = MLP):
    """One full update (entropy coefficient, actor, both critics, targets); returns (new state,
    diagnostics). The ``# step N:`` comments are the steps of ``impls/torch_impl/deep/sac.py``'s
    docstring (Alg. 2's lines there).

    ``state["step"]`` is the number of updates done before this one. ``noise``: ``pi`` (B, d_a),
    ``next`` (B, d_a) and, for cvp, ``pseudo`` (2B, n, d_a): the torch agent's noise dict.
    ``nets``: the network functions (:class:`Networks`; CORL's MLPs by default)."""
    # step 0: the batch B and the step's noise, as given (sample_batch_and_noise draws them)
    actor, critics, target = state["actor"], state["critics"], state["target_critics"]
    log_ent_coef = state["log_alpha"]                  # the entropy coefficient's log (checkpoint key)
    obs, act, rew = batch["observations"], batch["actions"], batch["rewards"]
    nxt, done = batch["next_observations"], batch["terminals"]
    step = state["step"] + 1
    actor_opt, critic_opt, ent_opt = hp.optimisers()

    # step 2: c (its loss L_c below, from step 1's log π)
    if hp.use_automatic_entropy_tuning:
        ent_coef = jnp.exp(log_ent_coef) * hp.alpha_multiplier
    else:
        ent_coef = jnp.asarray(hp.alpha_multiplier, log_ent_coef.dtype)
    frozen_critics = jax.lax.stop_gradient(critics)                      # critic grads would be discarded

    def policy_loss_fn(actor_p):
        # step 1: ã, log π(ã|s) = π(s), reparametrised; step 3: the actor's loss, critics stopped
        new_actions, log_pi = nets.actor_sample(actor_p, obs, noise["pi"], hp)
        q_new = nets.q(frozen_critics, obs, new_actions)
        q_min = jnp.minimum(q_new[0], q_new[1])
        return (ent_coef * log_pi - q_min).mean(), (log_pi, q_min)

    (policy_loss, (log_pi, q_policy)), actor_grad = jax.value_and_grad(policy_loss_fn, has_aux=True)(actor)
    log_pi = jax.lax.stop_gradient(log_pi)

    def ent_loss_fn(ell):
        # step 2: the entropy coefficient's loss L_c
        return -(ell * (log_pi + hp.target_entropy)).mean()

    if hp.use_automatic_entropy_tuning:
        ent_loss, ent_grad = jax.value_and_grad(ent_loss_fn)(log_ent_coef)
    else:
        ent_loss, ent_grad = jnp.zeros((), log_ent_coef.dtype), None

    # step 1: a' ~ π(·|s'); step 4: the TD target from the target critics
    next_actions, next_log_pi = nets.actor_sample(actor, nxt, noise["next"], hp)
    q_next = nets.q(target, nxt, next_actions)
    target_q = jnp.minimum(q_next[0], q_next[1])
    if hp.backup_entropy:
        target_q = target_q - ent_coef * next_log_pi
    y = jax.lax.stop_gradient(rew + (1.0 - done) * hp.gamma * target_q)
    B = obs.shape[0]
    rows = pair_rows(obs, act)
    if hp.regulariser == "cvp":
        # step 1: n pseudo actions a_p ~ π(·|s_p) for every s_p ∈ S_B = {s, s'}, no gradient into
        # the actor (Alg. 2 lines 2-4)
        states_p = jnp.concatenate([obs, nxt], 0)
        a_p, _ = nets.actor_sample(actor, states_p, noise["pseudo"], hp)  # (2B, n, d_a)
        if hp.pseudo_next_eval == "state":
            states_p = jnp.concatenate([obs, obs], 0)
        rows = jnp.concatenate([rows, jax.lax.stop_gradient(pair_rows(states_p, a_p))], 0)

    def critic_loss_fn(critics_p):
        q_all = nets.critics(critics_p, rows)             # data pairs and pseudo pairs in one pass
        q_pred = q_all[:, :B]
        if hp.regulariser == "cvp":
            # steps 5 and 6: L_B and the prior term, Alg. 2 line 5; the prior weight α is the
            # setting alpha (the jax trainer has no adaptive_alpha)
            q_pseudo = q_all[:, B:]
            bellman, reg = regularisers.cvp_critic_loss(
                q_pred, y, q_pseudo, alpha=hp.alpha, mu_q=hp.mu_q, n_samples=hp.n_samples,
                bellman_reduction=hp.bellman_reduction)
            q_pseudo_stats = (q_pseudo.mean(), q_pseudo[0].max())
        else:
            # step 5: L_B; step 6: no critic term (naive SAC)
            td = q_pred - y
            bellman = (td * td).mean(-1) if hp.bellman_reduction == "mean" else (td * td).sum(-1)
            reg = jnp.zeros_like(bellman)
            q_pseudo_stats = None
        return (bellman + reg).sum(), (q_pred, bellman, reg, q_pseudo_stats)

    (_, (q_pred, bellman, reg, q_pseudo_stats)), critic_grad = jax.value_and_grad(
        critic_loss_fn, has_aux=True)(critics)

    # step 7: the optimiser steps in CORL's order (c, π, critics; each from its own loss at the
    # starting parameters), then the targets' Polyak average
    new = dict(state)
    if hp.use_automatic_entropy_tuning:
        upd, new["alpha_opt"] = ent_opt.update(ent_grad, state["alpha_opt"], log_ent_coef)
        new["log_alpha"] = optax.apply_updates(log_ent_coef, upd)
    upd, new["actor_opt"] = actor_opt.update(actor_grad, state["actor_opt"], actor)
    new["actor"] = optax.apply_updates(actor, upd)
    upd, new["critic_opt"] = critic_opt.update(critic_grad, state["critic_opt"], critics)
    new_critics = optax.apply_updates(critics, upd)
    new["critics"] = new_critics
    do_target = (step % hp.target_update_period) == 0
    new["target_critics"] = jax.tree_util.tree_map(
        lambda t, s: jnp.where(do_target, t + hp.tau * (s - t), t), target, new_critics)
    new["step"] = step

    # step 8: the Appendix H diagnostics (the run files' keys: alpha_loss is L_c)
    diag = {"qf1_loss": bellman[0], "qf2_loss": bellman[1], "reg1_loss": reg[0], "reg2_loss": reg[1],
            "q1_mean": q_pred[0].mean(), "q1_max": q_pred[0].max(), "q2_mean": q_pred[1].mean(),
            "q2_max": q_pred[1].max(), "q_abs_max": jnp.abs(q_pred).max(),
            "target_q_mean": target_q.mean(), "target_q_max": target_q.max(),
            "entropy_coef": ent_coef, "alpha_loss": ent_loss, "log_pi": log_pi.mean(),
            "policy_loss": policy_loss, "q_policy_max": jax.lax.stop_gradient(q_policy).max()}
    if q_pseudo_stats is not None:
        diag["q_pseudo_mean"], diag["q_pseudo_max"] = q_pseudo_stats
    return new, diag


def sample_batch_and_noise(key, data: dict, hp: Hyper, dtype):
    """One step's batch (uniform indices into the dataset arrays, or every transition when
    ``hp.full_batch``) and noise, drawn on the device."""
    k_idx, k_pi, k_next, k_pseudo = jax.random.split(key, 4)
    n = data["rewards"].shape[0]
    if hp.full_batch:
        batch, B = {k: data[k] for k in DATA_KEYS}, n
    else:
        idx = jax.random.randint(k_idx, (hp.batch_size,), 0, n)
        batch, B = {k: data[k][idx] for k in DATA_KEYS}, hp.batch_size
    d_a = hp.action_dim
    noise = {"pi": jax.random.normal(k_pi, (B, d_a), dtype), "next": jax.random.normal(k_next, (B, d_a), dtype)}
    if hp.regulariser == "cvp":
        noise["pseudo"] = jax.random.normal(k_pseudo, (2 * B, hp.n_samples, d_a), dtype)
    return batch, noise


def _run_steps(state: dict, data: dict, hp: Hyper, n_steps, nets: Networks = MLP):
    """``n_steps`` (a traced integer) updates in one compiled loop; returns (state, last diagnostics)."""
    dtype = jax.tree_util.tree_leaves(state["critics"])[0].dtype

    def one(carry):
        key = jax.random.fold_in(carry["key"], carry["step"])            # depends on the step only
        batch, noise = sample_batch_and_noise(key, data, hp, dtype)
        return update(carry, batch, noise, hp, nets)

    shapes = jax.eval_shape(lambda st: one(st)[1], state)
    diag0 = jax.tree_util.tree_map(lambda x: jnp.zeros(x.shape, x.dtype), shapes)
    return jax.lax.fori_loop(0, n_steps, lambda i, carry: one(carry[0]), (state, diag0))


@partial(jax.jit, static_argnames=("hp", "nets"), donate_argnums=(0,))
def train_chunk(state: dict, data: dict, hp: Hyper, n_steps, nets: Networks = MLP):
    """``n_steps`` updates in one compiled loop (the step count is traced: one compilation serves
    every chunk length); returns (state, the last update's diagnostics)."""
    return _run_steps(state, data, hp, n_steps, nets)


@partial(jax.jit, static_argnames=("hp", "nets"), donate_argnums=(0,))
def train_chunk_seeds(states: dict, data: dict, hp: Hyper, n_steps, nets: Networks = MLP):
    """``train_chunk`` vmapped over a leading seed axis of ``states`` (one shared dataset)."""
    return jax.vmap(lambda s: _run_steps(s, data, hp, n_steps, nets))(states)


update_jit = jax.jit(update, static_argnames=("hp", "nets"))


# ------------------------------------------------------------------------------- parameters

def params_from_numpy(flat: dict[str, np.ndarray], dtype) -> dict:
    """The torch naming (``TorchAgent.parameters_numpy()`` / ``sac_initial_parameters``) -> pytrees."""
    def layers(prefix):
        ls = sorted({int(k.split(".")[2]) for k in flat if k.startswith(prefix + ".weights.")})
        return ({"W": [jnp.asarray(flat[f"{prefix}.weights.{l}"], dtype) for l in ls],
                 "b": [jnp.asarray(flat[f"{prefix}.biases.{l}"], dtype) for l in ls]})

    idx = sorted({int(k.split(".")[2]) for k in flat if k.startswith("actor.base.") and k.endswith(".weight")})
    actor = {"W": [jnp.asarray(np.asarray(flat[f"actor.base.{i}.weight"]).T, dtype) for i in idx],
             "b": [jnp.asarray(flat[f"actor.base.{i}.bias"], dtype) for i in idx],
             "log_std_multiplier": jnp.asarray(flat["actor.log_std_multiplier"], dtype),
             "log_std_offset": jnp.asarray(flat["actor.log_std_offset"], dtype)}
    return {"actor": actor, "critics": layers("critics"), "target_critics": layers("target_critics")}


def params_to_numpy(state: dict) -> dict[str, np.ndarray]:
    """The inverse of :func:`params_from_numpy` (torch's naming and layouts)."""
    out = {}
    for i, (W, b) in enumerate(zip(state["actor"]["W"], state["actor"]["b"])):
        out[f"actor.base.{2 * i}.weight"] = np.asarray(W).T.copy()
        out[f"actor.base.{2 * i}.bias"] = np.asarray(b).copy()
    out["actor.log_std_multiplier"] = np.asarray(state["actor"]["log_std_multiplier"]).copy()
    out["actor.log_std_offset"] = np.asarray(state["actor"]["log_std_offset"]).copy()
    for prefix in ("critics", "target_critics"):
        for l, (W, b) in enumerate(zip(state[prefix]["W"], state[prefix]["b"])):
            out[f"{prefix}.weights.{l}"] = np.asarray(W).copy()
            out[f"{prefix}.biases.{l}"] = np.asarray(b).copy()
    return out


def data_arrays(data: Prepared, dtype) -> dict:
    return {k: jnp.asarray(getattr(data, k), dtype) for k in DATA_KEYS}


def log_windows(start: int, n_steps: int, log_every: int) -> list[tuple[int, int, bool]]:
    """The compiled-loop calls that take ``n_steps`` updates from step ``start``: (step reached,
    updates in the call, whether the step is a multiple of ``log_every`` and so logged)."""
    end = start + n_steps
    marks = list(range((start // log_every + 1) * log_every, end + 1, log_every))
    out, at = [], start
    for mark in [*marks, end]:
        if mark > at:
            out.append((mark, mark - at, mark in marks))
            at = mark
    return out


# ------------------------------------------------------------------------------- the agent

class JaxSACAgent:
    """The jax trainer's agent (the interface of ``impls.common.training``).

    ``initial_params``: weights in torch's naming (e.g. a torch agent's ``parameters_numpy()``);
    default: :func:`impls.common.sac_init.sac_initial_parameters` with the run's seed.
    ``dtype``: float32 (training) or float64 (the equivalence test).
    ``networks``: the network functions (:class:`Networks`; CORL's MLPs by default). Other networks
    come with their own parameters: set ``agent.state = init_state(params, agent.hp, key)``.
    """

    algorithm = "sac_family"

    def __init__(self, cfg, data: Prepared, seed: int, *, initial_params: dict | None = None, dtype=jnp.float32,
                 arrays: dict | None = None, networks: Networks = MLP):
        self.cfg, self.seed, self.dtype = cfg, int(seed), jnp.dtype(dtype)
        self.networks = networks
        self.obs_dim, self.action_dim = data.observations.shape[1], data.actions.shape[1]
        if len(data) < 1:
            raise ValueError("the dataset is empty")
        self.hp = Hyper.from_config(cfg, self.obs_dim, self.action_dim, data.mu_q)
        # ``arrays``: data_arrays(data, dtype) made once elsewhere (SeedBatch's seeds share one copy)
        self.data = data_arrays(data, self.dtype) if arrays is None else arrays
        self.state_mean = np.asarray(data.state_mean, np.float64)
        self.state_std = np.asarray(data.state_std, np.float64)
        if initial_params is None:
            initial_params = sac_initial_parameters(self.obs_dim, self.action_dim, cfg, self.seed)
        self.state = init_state(params_from_numpy(initial_params, self.dtype), self.hp,
                                jax.random.PRNGKey(self.seed))
        self._act_count = 0

    @property
    def step(self) -> int:
        return int(self.state["step"])

    def train_steps(self, n_steps: int, log_every: int) -> list[tuple[int, dict]]:
        """``n_steps`` updates; the diagnostics of every update whose number is a multiple of
        ``log_every`` (one compiled loop per logged window, one host transfer per log)."""
        logs = []
        for mark, n, logged in log_windows(self.step, int(n_steps), log_every):
            self.state, diag = train_chunk(self.state, self.data, self.hp, jnp.int32(n), self.networks)
            if logged:
                logs.append((mark, {k: float(v) for k, v in jax.device_get(diag).items()}))
        return logs

    def update(self, batch: dict, noise: dict) -> dict:
        """One update on a given batch and noise (the torch agent's ``update(batch, noise)``)."""
        batch = {k: jnp.asarray(np.asarray(batch[k]), self.dtype) for k in DATA_KEYS}
        noise = {k: jnp.asarray(np.asarray(v), self.dtype) for k, v in noise.items()}
        self.state, diag = update_jit(self.state, batch, noise, self.hp, self.networks)
        return {k: float(v) for k, v in diag.items()}

    def act(self, observations: np.ndarray, deterministic: bool = True) -> np.ndarray:
        obs = (np.atleast_2d(np.asarray(observations, np.float64)) - self.state_mean) / self.state_std
        obs = jnp.asarray(obs, self.dtype)
        if deterministic:
            a = _act_deterministic(self.state["actor"], obs, self.hp, self.networks)
        else:
            self._act_count += 1
            # a stream apart from the training steps' (which fold in step numbers < 2^31 - 1)
            key = jax.random.fold_in(jax.random.fold_in(self.state["key"], 2**31 - 1), self._act_count)
            eps = jax.random.normal(key, (obs.shape[0], self.action_dim), self.dtype)
            a = _act_sample(self.state["actor"], obs, eps, self.hp, self.networks)
        return np.asarray(a, np.float64)

    def q_values(self, observations: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """min_i Q_i(s, a) for raw observations (the value the actor maximises); (N,)."""
        obs = (np.atleast_2d(np.asarray(observations, np.float64)) - self.state_mean) / self.state_std
        q = _q_values(self.state["critics"], jnp.asarray(obs, self.dtype),
                      jnp.asarray(np.atleast_2d(actions), self.dtype), self.networks)
        return np.asarray(q, np.float64)

    def parameters_numpy(self) -> dict[str, np.ndarray]:
        return params_to_numpy(self.state)

    # ---- checkpoints (NumPy leaves; torch.save pickles them)
    def state_dict(self) -> dict:
        leaves = jax.tree_util.tree_leaves(self.state)
        return {"format": "jax_sac_1", "dtype": str(self.dtype), "act_count": self._act_count,
                "leaves": [np.asarray(x).copy() for x in leaves]}

    def load_state_dict(self, sd: dict) -> None:
        if sd.get("format") != "jax_sac_1":
            raise ValueError(f"not a jax SAC checkpoint (format {sd.get('format')!r}); was it written by "
                             "--framework torch?")
        leaves, treedef = jax.tree_util.tree_flatten(self.state)
        new = sd["leaves"]
        if len(new) != len(leaves) or any(np.shape(a) != np.shape(b) for a, b in zip(new, leaves)):
            raise ValueError("the checkpoint's networks have other shapes than this config's")
        self.state = jax.tree_util.tree_unflatten(
            treedef, [jnp.asarray(a, dtype=b.dtype) for a, b in zip(new, leaves)])
        self._act_count = int(sd.get("act_count", 0))


@partial(jax.jit, static_argnames=("hp", "nets"))
def _act_deterministic(actor, obs, hp, nets=MLP):
    return nets.actor_deterministic(actor, obs, hp)


@partial(jax.jit, static_argnames=("hp", "nets"))
def _act_sample(actor, obs, eps, hp, nets=MLP):
    return nets.actor_sample(actor, obs, eps, hp)[0]


@partial(jax.jit, static_argnames=("nets",))
def _q_values(critics, obs, actions, nets=MLP):
    q = nets.q(critics, obs, actions)
    return jnp.minimum(q[0], q[1])


def stack_states(states: list[dict]) -> dict:
    """Per-seed training states -> one state with a leading seed axis (what SeedBatch trains)."""
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *states)


class SeedBatch:
    """Several seeds of one config trained in one process: the loop of ``train_chunk`` vmapped over
    a leading seed axis (same dataset, per-seed initial weights and PRNG keys).

        seeds = SeedBatch(cfg, prepared, seeds=[0, 1, 2, 3, 4])
        diags = seeds.train_steps(1000)        # {name: (n_seeds,)}, the 1000th update's
        logs = seeds.train_logged(1000, 100)   # [(step, {name: (n_seeds,)})] every 100th update
        seeds.agent(2)                          # seed 2 as a JaxSACAgent (for evaluation, checkpoints)
    """

    def __init__(self, cfg, data: Prepared, seeds, *, dtype=jnp.float32):
        self.seeds = [int(s) for s in seeds]
        if not self.seeds:
            raise ValueError("SeedBatch needs at least one seed")
        self.cfg, self.prepared, self.dtype = cfg, data, jnp.dtype(dtype)
        first = JaxSACAgent(cfg, data, self.seeds[0], dtype=dtype)
        # one device copy of the dataset for every seed (and every view below)
        self._views = [first] + [JaxSACAgent(cfg, data, s, dtype=dtype, arrays=first.data) for s in self.seeds[1:]]
        self.hp, self.data = first.hp, first.data
        self.states = stack_states([a.state for a in self._views])

    @property
    def step(self) -> int:
        return int(self.states["step"][0])

    def train_steps(self, n_steps: int) -> dict:
        """``n_steps`` updates of every seed; the last update's diagnostics, {name: (n_seeds,)}."""
        self.states, diags = train_chunk_seeds(self.states, self.data, self.hp, jnp.int32(n_steps))
        return diags

    def train_logged(self, n_steps: int, log_every: int) -> list[tuple[int, dict]]:
        """``n_steps`` updates of every seed; [(step, {name: (n_seeds,) array})] for every step that
        is a multiple of ``log_every`` (the windows of JaxSACAgent.train_steps)."""
        logs = []
        for mark, n, logged in log_windows(self.step, int(n_steps), log_every):
            diags = self.train_steps(n)
            if logged:
                logs.append((mark, {k: np.asarray(v) for k, v in jax.device_get(diags).items()}))
        return logs

    def agent(self, index: int) -> JaxSACAgent:
        """Seed ``index`` as a JaxSACAgent holding the batch's current state (a view, reused between
        calls: call again after training for the new state)."""
        view = self._views[index]
        view.state = jax.tree_util.tree_map(lambda x: x[index], self.states)
        return view
