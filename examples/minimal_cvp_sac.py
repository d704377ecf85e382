"""The whole CVP-SAC update (Alg. 2 on CORL's SAC backbone) in one file, numpy + jax + optax only:

    python examples/minimal_cvp_sac.py        # 300 updates on a tiny point-mass dataset, in seconds

It is ``impls/jax_impl/deep/sac.py``'s ``update`` at ``SACConfig``'s defaults (automatic entropy
tuning, no entropy in the TD target, targets averaged every update, Adam everywhere) and nothing
else; tests/test_minimal_cvp_sac.py checks that the two agree to ~1e-10 in float64. Alg. 2's lines:
    1    a batch B of transitions (s, a, r, s') from the dataset D                     (Require)
    2-3  for every (s, a, r, s') in B and s_p in {s, s'}: n actions a_p ~ π(·|s_p)      (stochastic π)
    4    S_B = {s, s' | (s, a, r, s') in B}        (the empirical state distribution stands in for ρ(s))
    5    L = L_B(θ) + α/(|B| n) Σ_{s_p ∈ S_B} Σ_{a_p} (Q_θ(s_p, a_p) - μ_Q)²            (Eq. 4's sample form)
Steps 0-8 below are numbered as in impls/torch_impl/deep/sac.py's docstring. Two α's: Eq. 4's
prior weight is ``prior_weight`` here (``SACConfig.alpha``); SAC's entropy coefficient is
c = exp(log_ent_coef) (the agents' ``log_ent_coef``, learning rate ``SACConfig.alpha_lr``).
Parameters as the project lays them out (``impls.jax_impl.deep.sac.params_from_numpy``):
    actor   {"W": [(in, out), ...], "b": [(out,), ...], "log_std_multiplier": (), "log_std_offset": ()}
    critics {"W": [(2, in, out), ...], "b": [(2, 1, out), ...]}    (both critics stacked; targets alike)
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import optax

KEYS = ("observations", "actions", "rewards", "next_observations", "terminals")


@dataclass(frozen=True)
class Config:                       # SACConfig's defaults (paper Table 3 = CORL's cql.py)
    gamma: float = 0.99
    tau: float = 5e-3               # Polyak rate of the target critics, every update
    actor_lr: float = 3e-5
    critic_lr: float = 3e-4
    ent_lr: float = 3e-5            # the entropy coefficient's Adam (SACConfig.alpha_lr)
    target_entropy: float = -2.0    # -|A| (here |A| = 2)
    prior_weight: float = 1e-4      # Alg. 2's α (SACConfig.alpha; Table 4 tunes it per task)
    mu_q: float = 0.0               # Alg. 2's μ_Q, the conservative prior mean
    n_samples: int = 10             # Alg. 2's n pseudo actions per pseudo state
    bellman_reduction: str = "mean"  # L_B as CORL's F.mse_loss (the scale α was tuned at); "sum": Eq. 4 as printed
    log_std_min: float = -20.0
    log_std_max: float = 2.0
    batch_size: int = 256
    hidden: tuple = (256, 256, 256)  # actor and critics (only init_params reads it)


# ----------------------------------------------------------------------------- networks

def actor_sample(actor, obs, eps, cfg: Config):
    """CORL's tanh-Gaussian policy, reparametrised: a = tanh(μ(s) + σ(s) ε) and log π(a|s).
    eps (N, d_a) gives one action per state, (N, n, d_a) gives n."""
    h = obs
    for W, b in zip(actor["W"][:-1], actor["b"][:-1]):
        h = jax.nn.relu(h @ W + b)
    mean, log_std = jnp.split(h @ actor["W"][-1] + actor["b"][-1], 2, axis=-1)
    log_std = jnp.clip(actor["log_std_multiplier"] * log_std + actor["log_std_offset"], cfg.log_std_min, cfg.log_std_max)
    if eps.ndim == 3:
        mean, log_std = mean[:, None], log_std[:, None]
    u = mean + jnp.exp(log_std) * eps
    # Gaussian log-density of u minus Σ log(1 - tanh²u), written 2 (log 2 - u - softplus(-2u)) as torch does
    log_prob = (-0.5 * eps * eps - log_std - 0.5 * math.log(2 * math.pi)
                - 2.0 * (math.log(2.0) - u - jax.nn.softplus(-2.0 * u))).sum(-1)
    return jnp.tanh(u), log_prob


def q_values(critics, obs, actions):
    """Both critics on (s, a) pairs -> (2, N); actions (N, n, d_a) pair each state with its n actions."""
    if actions.ndim == 3:
        obs = jnp.repeat(obs, actions.shape[1], axis=0)
        actions = actions.reshape(-1, actions.shape[-1])
    h = jnp.concatenate([obs, actions], -1)             # (N, d) @ (2, d, out) -> (2, N, out)
    for W, b in zip(critics["W"][:-1], critics["b"][:-1]):
        h = jax.nn.relu(h @ W + b)
    return (h @ critics["W"][-1] + critics["b"][-1])[..., 0]


def optimisers(cfg: Config):
    return optax.adam(cfg.ent_lr), optax.adam(cfg.actor_lr), optax.adam(cfg.critic_lr)


# ----------------------------------------------------------------------------- the update

def update(state, batch, noise, cfg: Config):
    """One CVP-SAC update: every loss at the step's starting parameters, then the optimiser steps.
    ``noise``: "pi" (B, d_a) for ã, "next" (B, d_a) for a', "pseudo" (2B, n, d_a) for the a_p."""
    actor, critics, target = state["actor"], state["critics"], state["target_critics"]
    s, a, r, s2, done = (batch[k] for k in KEYS)       # 0. the batch B (drawn in sample_step below)
    B = s.shape[0]

    # 1. (Alg. 2 lines 2-4) ã ~ π(·|s) (its gradient is taken in step 3), a' ~ π(·|s') for the
    #    target, and n pseudo actions a_p ~ π(·|s_p) for every s_p in S_B = {s, s'}: no gradient
    #    reaches the actor through a' or a_p (they are inputs of the critics' loss only)
    _, log_pi = actor_sample(actor, s, noise["pi"], cfg)
    a2, _ = actor_sample(actor, s2, noise["next"], cfg)
    s_p = jnp.concatenate([s, s2], 0)                                   # S_B, (2B, d_s)
    a_p, _ = actor_sample(actor, s_p, noise["pseudo"], cfg)             # (2B, n, d_a)

    # 2. entropy coefficient (SAC's automatic tuning): L_c = -mean(log c · (log π(ã|s) + H̄)), c = exp(log c)
    def ent_loss_fn(log_c):
        return -jnp.mean(log_c * (log_pi + cfg.target_entropy))
    ent_loss, ent_grad = jax.value_and_grad(ent_loss_fn)(state["log_ent_coef"])
    c = jnp.exp(state["log_ent_coef"])

    # 3. actor: L_π = mean(c · log π(ã|s) - min_i Q_i(s, ã)), the critics' parameters held fixed
    frozen = jax.lax.stop_gradient(critics)

    def actor_loss_fn(actor_p):
        a_pi, logp = actor_sample(actor_p, s, noise["pi"], cfg)
        return jnp.mean(c * logp - jnp.min(q_values(frozen, s, a_pi), axis=0))
    actor_loss, actor_grad = jax.value_and_grad(actor_loss_fn)(actor)

    # 4. TD target from the min of the twin target critics (CORL: no entropy term): y = r + (1-d) γ min_i Q'_i(s', a')
    y = jax.lax.stop_gradient(r + (1.0 - done) * cfg.gamma * jnp.min(q_values(target, s2, a2), axis=0))

    # 5.-6. (Alg. 2 line 5 = Eq. 4) critic i: L_i = L_B,i + α/(|B| n) Σ_{s_p ∈ S_B} Σ_{a_p} (Q_i(s_p, a_p) - μ_Q)²
    def critic_loss_fn(critics_p):
        td = q_values(critics_p, s, a) - y                              # (2, B)
        bellman = jnp.mean(td * td, -1) if cfg.bellman_reduction == "mean" else jnp.sum(td * td, -1)
        dev = q_values(critics_p, s_p, a_p) - cfg.mu_q                  # (2, 2Bn): |S_B| n = 2|B|n pairs
        # |B| n, not |S_B| n = 2|B| n, divides, as Alg. 2 prints it (erratum alg2-normaliser)
        prior = (cfg.prior_weight / (B * cfg.n_samples)) * jnp.sum(dev * dev, -1)
        return jnp.sum(bellman + prior), (bellman, prior, dev + cfg.mu_q)
    (_, (bellman, prior, q_pseudo)), critic_grad = jax.value_and_grad(critic_loss_fn, has_aux=True)(critics)

    # 7. the optimiser steps in CORL's order (entropy coefficient, actor, critics), each from its
    #    own loss above, then Polyak averaging of the targets: Q'_i <- Q'_i + τ (Q_i - Q'_i)
    ent_opt, actor_opt, critic_opt = optimisers(cfg)
    new = dict(state, step=state["step"] + 1)
    upd, new["ent_opt"] = ent_opt.update(ent_grad, state["ent_opt"], state["log_ent_coef"])
    new["log_ent_coef"] = optax.apply_updates(state["log_ent_coef"], upd)
    upd, new["actor_opt"] = actor_opt.update(actor_grad, state["actor_opt"], actor)
    new["actor"] = optax.apply_updates(actor, upd)
    upd, new["critic_opt"] = critic_opt.update(critic_grad, state["critic_opt"], critics)
    new["critics"] = optax.apply_updates(critics, upd)
    new["target_critics"] = jax.tree_util.tree_map(lambda t, q: t + cfg.tau * (q - t), target, new["critics"])

    # 8. diagnostics (a few of App. H's)
    return new, {"qf1_loss": bellman[0], "qf2_loss": bellman[1], "reg1_loss": prior[0], "reg2_loss": prior[1],
                 "policy_loss": actor_loss, "alpha_loss": ent_loss, "entropy_coef": c,
                 "q_data": jnp.mean(q_values(critics, s, a)), "q_pseudo": jnp.mean(q_pseudo), "y": jnp.mean(y)}


# ----------------------------------------------------------------------------- training loop

def sample_step(key, data, cfg: Config):
    """0. (Alg. 2 line 1) a batch B drawn uniformly from D, and the update's standard-normal noise."""
    k_idx, k_pi, k_next, k_p = jax.random.split(key, 4)
    idx = jax.random.randint(k_idx, (cfg.batch_size,), 0, data["rewards"].shape[0])
    B, d_a, dt = cfg.batch_size, data["actions"].shape[1], data["actions"].dtype
    noise = {"pi": jax.random.normal(k_pi, (B, d_a), dt), "next": jax.random.normal(k_next, (B, d_a), dt),
             "pseudo": jax.random.normal(k_p, (2 * B, cfg.n_samples, d_a), dt)}
    return {k: data[k][idx] for k in KEYS}, noise


@partial(jax.jit, static_argnames=("cfg", "n_updates"))
def train(state, data, key, cfg: Config, n_updates: int):
    """``n_updates`` updates in one compiled lax.scan; returns (state, each update's diagnostics)."""
    def one(state, k):
        return update(state, *sample_step(k, data, cfg), cfg)
    return jax.lax.scan(one, state, jax.random.split(key, n_updates))


def init_params(seed, obs_dim, act_dim, hidden, dtype=jnp.float32):
    """CORL's init (impls/common/sac_init.py's "corl_2023", drawn with NumPy): critics orthogonal
    with gain √2 (last layer 1e-2), the actor's hidden layers U(±1/√fan_in) and its last layer
    xavier-uniform with gain 1e-2; biases 0; the target critics start as copies of the critics."""
    rng = np.random.default_rng(seed)

    def orthogonal(n_in, n_out, gain):
        q, r = np.linalg.qr(rng.standard_normal((max(n_in, n_out), min(n_in, n_out))))
        q = q * np.sign(np.diag(r))
        return gain * (q if n_in >= n_out else q.T)
    sizes = [obs_dim, *hidden, 2 * act_dim]                    # the actor's output: μ and log σ
    bounds = [1 / math.sqrt(n) for n in sizes[:-2]] + [1e-2 * math.sqrt(6 / (sizes[-2] + sizes[-1]))]
    actor = {"W": [jnp.asarray(rng.uniform(-c, c, (i, o)), dtype) for c, i, o in zip(bounds, sizes, sizes[1:])],
             "b": [jnp.zeros(o, dtype) for o in sizes[1:]],
             "log_std_multiplier": jnp.ones((), dtype), "log_std_offset": -jnp.ones((), dtype)}
    sizes, gains = [obs_dim + act_dim, *hidden, 1], [math.sqrt(2)] * len(hidden) + [1e-2]
    critics = {"W": [jnp.asarray(np.stack([orthogonal(i, o, g), orthogonal(i, o, g)]), dtype)
                     for g, i, o in zip(gains, sizes, sizes[1:])],
               "b": [jnp.zeros((2, 1, o), dtype) for o in sizes[1:]]}
    return {"actor": actor, "critics": critics, "target_critics": critics}


def init_state(params, cfg: Config):
    ent_opt, actor_opt, critic_opt = optimisers(cfg)
    log_c = jnp.zeros((), params["critics"]["W"][0].dtype)            # c = exp(0) = 1 at the start (CORL)
    return {**params, "log_ent_coef": log_c, "ent_opt": ent_opt.init(log_c), "step": jnp.zeros((), jnp.int32),
            "actor_opt": actor_opt.init(params["actor"]), "critic_opt": critic_opt.init(params["critics"])}


def point_mass_dataset(n=500, seed=0):
    """A 2-D point mass s' = s + 0.1 a, a in [-1, 1]²; reward exp(-|s'|²) in (0, 1], so μ_Q = 0 lies
    below every value (a conservative prior mean); behaviour: a noisy step towards the origin."""
    rng = np.random.default_rng(seed)
    s = rng.uniform(-1, 1, (n, 2))
    a = np.clip(-s + 0.5 * rng.normal(size=(n, 2)), -1, 1)
    arrays = (s, a, np.exp(-((s + 0.1 * a) ** 2).sum(1)), s + 0.1 * a, np.zeros(n))
    return {k: jnp.asarray(v, jnp.float32) for k, v in zip(KEYS, arrays)}


#: printed: L_B and the prior term of critic 1, L_π, c, and the mean Q at the data's pairs, at the pseudo pairs and of y
SHOWN = ("qf1_loss", "reg1_loss", "policy_loss", "entropy_coef", "q_data", "q_pseudo", "y")


def main(n_updates=300, log_every=100, seed=0):
    cfg = Config(prior_weight=0.1, batch_size=64, hidden=(64, 64))    # small, so that a CPU runs it in seconds
    data = point_mass_dataset(seed=seed)
    state = init_state(init_params(seed, 2, 2, cfg.hidden), cfg)
    t0, logs = time.perf_counter(), []
    for k in jax.random.split(jax.random.PRNGKey(seed), n_updates // log_every):
        state, diag = train(state, data, k, cfg, log_every)
        logs.append({name: float(v[-1]) for name, v in diag.items()})
        print(f"update {int(state['step']):4d}  " + "  ".join(f"{n} {logs[-1][n]:+.4f}" for n in SHOWN))
    print(f"{n_updates} updates in {time.perf_counter() - t0:.1f} s (compilation included); μ_Q = {cfg.mu_q}")
    return state, logs


if __name__ == "__main__":
    main()
