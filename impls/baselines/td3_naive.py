"""Naive offline TD3 (App. D): TD3 trained on the fixed dataset as its replay buffer.

Paper, App. D: 50,000 training steps of full-batch gradient descent, the CVP agent's actor
(MLP 2 x 256), an equivalent critic, default TD3 hyperparameters -- target soft-update
coefficient τ = 0.005, target policy noise 0.2 clipped at 0.5, policy (and target) updates
every 2 critic updates -- and Adam with learning rate 3e-4 for actor and critic. The paper
reports that, with no regularisation towards the data, actor and critic losses diverge; the
loss histories are recorded (every ``log_every`` steps) so that a run shows whether they do.
(What they do on our mountain-car data, over seeds and with App. D's settings varied, is in
reports/gp/README.md, "Naive TD3: what could make its losses diverge".)

Details the paper leaves to "default TD3" follow Fujimoto et al.'s reference implementation
(``TD3.py``): twin critics Q1, Q2 on cat(s, a) with 2 x 256 ReLU layers; critic loss
MSE(Q1, y) + MSE(Q2, y) with y = r + γ (1 - terminal) min(Q1', Q2')(s', clip(π'(s') + ε, -1, 1)),
ε = clip(N(0, 0.2²), -0.5, 0.5) drawn anew for every transition at every step; actor loss
-mean Q1(s, π(s)); Adam betas (0.9, 0.999), eps 1e-8; the actor and both target networks are
updated on every second step (steps 2, 4, ...); targets start as copies of the networks.
Actor: ReLU hidden layers and a tanh output (max action 1: both GP environments have actions
in [-1, 1]), the layout of ``impls.common.actors`` so the result runs in ``mlp_actor_numpy``.

Initialisation: ``rng = np.random.default_rng(seed)``; the actor is ``mlp_init(rng, (d_s, 256,
256, d_a))`` -- the same weights ``impls.common.actors.mlp_init`` gives any other agent started
from a fresh ``default_rng(seed)`` -- then critic 1 and critic 2 from the same stream (PyTorch's
nn.Linear default distribution). The target-noise stream is a ``torch.Generator`` seeded with
``seed``.

Speed (2 CPU cores, float32): the two critics run as one batched network (``baddbmm`` over a
leading critic axis); the actor loss sees the critic's weights detached, so backward skips the
critic weight gradients; the target actor's output π'(s') is cached between target updates (it
only changes every second step); Adam is the fused CPU kernel and the soft update a single
``_foreach_lerp_``. The cost is dominated by ~11 (N x 256) @ (256 x 256) matmuls per step.
Measured on the mountain-car dataset (433 transitions), 2-core Xeon (Sapphire Rapids class)
shared with other jobs (load average ~3): 50,000 float32 steps with the defaults took 542 s
wall (10.8 ms/step); one thread needs 7.7-9.5 ms CPU per step. ``matmul_dtype="bfloat16"``
(CPU autocast on AMX/AVX512-BF16; float32 master weights, bf16 matmul precision): 50,000 steps
in 321 s on one thread.

Checkpoint / resume: with ``checkpoint_path``, the full training state (networks, targets,
optimisers, noise-generator state, histories, step) is written atomically every
``checkpoint_every`` steps and at the end; a later call with the same path, data and settings
resumes from it and gives bit-identical results to an uninterrupted run (with the same
thread count; MKL's summation order can depend on it).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import sys
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

# OpenMP worker threads that spin while they wait make a 2-thread run 8-10x slower whenever
# another process holds one of the two cores (measured on the project's shared 2-core machines:
# 63 ms/step vs 8 ms/step with one thread); sleeping waiters cost nothing measurable. Takes
# effect only if torch is not imported yet; an explicit OMP_WAIT_POLICY in the environment wins.
if "torch" not in sys.modules:
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import torch  # noqa: E402

from impls.common.actors import mlp_actor_numpy, mlp_init

HIDDEN = (256, 256)
#: 2: the history also holds q_abs_data, q_abs_policy and q_policy_mean
CHECKPOINT_FORMAT = 2


@dataclass
class TD3Result:
    """Outcome of :func:`train_td3_naive`.

    actor_params -- list of (W (fan_in, fan_out), b (fan_out,)) float64 arrays, usable with
                    ``impls.common.actors.mlp_actor_numpy``.
    critic_params -- {"q1": [(W, b), ...], "q2": [...]} float64 (input cat(s, a)).
    history      -- every ``log_every`` steps: "step", "critic_loss" (MSE(Q1,y)+MSE(Q2,y)),
                    "actor_loss" (-mean Q1(s, π(s)) at the most recent actor update, i.e. at
                    that step when log_every is even), "q_mean" (mean Q1 on the data's (s, a)),
                    "q_abs_data" (mean |Q1(s, a)| on the data's (s, a)), "q_abs_policy" and
                    "q_policy_mean" (mean |Q1(s, π(s))| and mean Q1(s, π(s)) at the data's states
                    and the current actor's actions) -- the quantities that show whether the
                    values diverge where the data has no support (App. D).
    wall_time_s / cpu_time_s -- wall-clock and process CPU time of the training loop of this
                    call (steps since resume); CPU time over all threads.
    """

    actor_params: list
    critic_params: dict
    history: dict
    steps: int
    wall_time_s: float
    cpu_time_s: float
    resumed_from_step: int
    config: dict = field(default_factory=dict)

    def policy(self, states: np.ndarray) -> np.ndarray:
        """The trained deterministic actor in NumPy: (M, d_s) -> (M, d_a)."""
        return mlp_actor_numpy(self.actor_params, states)


# --------------------------------------------------------------------------------------------
# networks as plain tensors


def _actor_forward(params, s):
    h = s
    for W, b in params[:-1]:
        h = torch.relu(torch.addmm(b, h, W))
    W, b = params[-1]
    return torch.tanh(torch.addmm(b, h, W))


def _critic_forward(params, sa):
    """Both critics at once: params are (W (2, fan_in, fan_out), b (2, 1, fan_out)); -> (2, N, 1)."""
    h = sa.unsqueeze(0).expand(params[0][0].shape[0], -1, -1)
    for W, b in params[:-1]:
        h = torch.relu(torch.baddbmm(b, h, W))
    W, b = params[-1]
    return torch.baddbmm(b, h, W)


def _q1_forward(params, sa):
    """Critic 1 only, from the stacked parameters."""
    h = sa
    for W, b in params[:-1]:
        h = torch.relu(torch.addmm(b[0], h, W[0]))
    W, b = params[-1]
    return torch.addmm(b[0], h, W[0])


def _flat(params):
    return [t for pair in params for t in pair]


def _to_numpy_pairs(pairs):
    return [(W.detach().double().numpy().copy(), b.detach().double().numpy().reshape(-1).copy())
            for W, b in pairs]


def _fingerprint(*arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a, dtype=np.float64)
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()[:16]


def _validate(states, actions, rewards, next_states, terminals):
    from impls.data.gp_datasets import validate_transitions

    s, a, r, s2, d = validate_transitions(states, actions, rewards, next_states, terminals)
    if np.max(np.abs(a)) > 1.0:
        raise ValueError("actions must lie in [-1, 1] (the actor's tanh output range)")
    return s, a, r, s2, d


# --------------------------------------------------------------------------------------------


def train_td3_naive(states, actions, rewards, next_states, terminals, gamma: float,
                    steps: int = 50_000, seed: int = 0,
                    progress: Callable[[int, int, dict], None] | bool | None = None,
                    checkpoint_path: str | os.PathLike | None = None, *,
                    checkpoint_every: int = 5_000, log_every: int = 100,
                    lr_actor: float = 3e-4, lr_critic: float = 3e-4, tau: float = 0.005,
                    policy_noise: float = 0.2, noise_clip: float = 0.5, policy_delay: int = 2,
                    hidden: tuple[int, ...] = HIDDEN, num_threads: int | None = 2,
                    matmul_dtype: str = "float32") -> TD3Result:
    """Train naive TD3 offline on the full dataset (every step uses all N transitions).

    states (N, d_s), actions (N, d_a) in [-1, 1], rewards (N,), next_states (N, d_s),
    terminals (N,) 0/1; gamma in [0, 1). ``progress(step, steps, record)`` is called every
    ``log_every`` steps with the latest history record (``progress=True`` prints to stderr every
    10% of the run). ``num_threads`` sets torch's intra-op threads for the run (restored after);
    None leaves them alone.
    """
    s_np, a_np, r_np, s2_np, d_np = _validate(states, actions, rewards, next_states, terminals)
    if not (0.0 <= float(gamma) < 1.0):
        raise ValueError(f"gamma must lie in [0, 1), got {gamma!r}")
    for name, val in (("steps", steps), ("checkpoint_every", checkpoint_every),
                      ("log_every", log_every), ("policy_delay", policy_delay)):
        if isinstance(val, bool) or not isinstance(val, (int, np.integer)) or val < 1:
            raise ValueError(f"{name} must be a positive integer, got {val!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if matmul_dtype not in ("float32", "bfloat16"):
        raise ValueError(f"matmul_dtype must be 'float32' or 'bfloat16', got {matmul_dtype!r}")
    if progress is True:
        every = max(log_every, (steps // 10) // log_every * log_every)

        def progress(step, total, rec, _every=every):  # noqa: F811 - default printer
            if step % _every == 0 or step == total:
                print(f"[td3_naive] step {step}/{total} critic_loss {rec['critic_loss']:.4g} "
                      f"actor_loss {rec['actor_loss']:.4g} q_mean {rec['q_mean']:.4g}",
                      file=sys.stderr, flush=True)

    d_s, d_a = s_np.shape[1], a_np.shape[1]
    config = {
        "algorithm": "td3_naive", "gamma": float(gamma), "seed": int(seed),
        "lr_actor": lr_actor, "lr_critic": lr_critic, "tau": tau, "policy_noise": policy_noise,
        "noise_clip": noise_clip, "policy_delay": int(policy_delay), "hidden": tuple(hidden),
        "log_every": int(log_every), "matmul_dtype": matmul_dtype, "full_batch": True,
        "n_transitions": len(r_np), "data_fingerprint": _fingerprint(s_np, a_np, r_np, s2_np, d_np),
    }

    old_threads = torch.get_num_threads()
    if num_threads is not None:
        torch.set_num_threads(int(num_threads))
    try:
        return _train(s_np, a_np, r_np, s2_np, d_np, d_s, d_a, config, int(steps), progress,
                      checkpoint_path, int(checkpoint_every))
    finally:
        if num_threads is not None:
            torch.set_num_threads(old_threads)


def _train(s_np, a_np, r_np, s2_np, d_np, d_s, d_a, config, steps, progress, checkpoint_path,
           checkpoint_every) -> TD3Result:
    f32 = torch.float32
    S = torch.as_tensor(s_np, dtype=f32)
    A = torch.as_tensor(a_np, dtype=f32)
    R = torch.as_tensor(r_np, dtype=f32)[:, None]
    S2 = torch.as_tensor(s2_np, dtype=f32)
    NOT_DONE = torch.as_tensor(1.0 - d_np, dtype=f32)[:, None]
    SA = torch.cat([S, A], dim=1)
    gamma, tau = config["gamma"], config["tau"]
    policy_noise, noise_clip, delay = config["policy_noise"], config["noise_clip"], config["policy_delay"]
    hidden, log_every = config["hidden"], config["log_every"]

    # ---- initial parameters (float64 NumPy -> float32 tensors)
    rng = np.random.default_rng(config["seed"])
    actor_np = mlp_init(rng, (d_s, *hidden, d_a))
    q_np = [mlp_init(rng, (d_s + d_a, *hidden, 1)) for _ in range(2)]
    actor = [(torch.tensor(W, dtype=f32, requires_grad=True),
              torch.tensor(b, dtype=f32, requires_grad=True)) for W, b in actor_np]
    critic = [(torch.tensor(np.stack([q_np[0][l][0], q_np[1][l][0]]), dtype=f32, requires_grad=True),
               torch.tensor(np.stack([q_np[0][l][1], q_np[1][l][1]])[:, None, :], dtype=f32,
                            requires_grad=True))
              for l in range(len(q_np[0]))]
    actor_t = [(W.detach().clone(), b.detach().clone()) for W, b in actor]
    critic_t = [(W.detach().clone(), b.detach().clone()) for W, b in critic]
    opt_actor = torch.optim.Adam(_flat(actor), lr=config["lr_actor"], fused=True)
    opt_critic = torch.optim.Adam(_flat(critic), lr=config["lr_critic"], fused=True)
    gen = torch.Generator().manual_seed(config["seed"])
    history = {"step": [], "critic_loss": [], "actor_loss": [], "q_mean": [], "q_abs_data": [],
               "q_abs_policy": [], "q_policy_mean": []}
    start = 0

    def state_dict(step):
        return {
            "format": CHECKPOINT_FORMAT, "step": step, "config": config,
            "actor": [t.detach().clone() for t in _flat(actor)],
            "critic": [t.detach().clone() for t in _flat(critic)],
            "actor_t": [t.clone() for t in _flat(actor_t)],
            "critic_t": [t.clone() for t in _flat(critic_t)],
            "opt_actor": opt_actor.state_dict(), "opt_critic": opt_critic.state_dict(),
            "gen": gen.get_state(), "history": {k: list(v) for k, v in history.items()},
        }

    if checkpoint_path is not None and os.path.exists(checkpoint_path):
        ck = torch.load(checkpoint_path, map_location="cpu", weights_only=True)
        if ck.get("format") != CHECKPOINT_FORMAT:
            raise ValueError(f"{checkpoint_path}: unknown checkpoint format {ck.get('format')!r}")
        mismatch = {k: (ck["config"].get(k), v) for k, v in config.items() if ck["config"].get(k) != v}
        if mismatch:
            raise ValueError(f"{checkpoint_path} was written for other data or settings "
                             f"(checkpoint vs now: {mismatch}); delete it or use another path")
        if ck["step"] > steps:
            raise ValueError(f"{checkpoint_path} is at step {ck['step']}, beyond steps={steps}")
        with torch.no_grad():
            for dst, src in zip(_flat(actor) + _flat(critic) + _flat(actor_t) + _flat(critic_t),
                                ck["actor"] + ck["critic"] + ck["actor_t"] + ck["critic_t"]):
                dst.copy_(src)
        opt_actor.load_state_dict(ck["opt_actor"])
        opt_critic.load_state_dict(ck["opt_critic"])
        gen.set_state(ck["gen"])
        history = {k: list(v) for k, v in ck["history"].items()}
        start = int(ck["step"])

    def save(step):
        if checkpoint_path is None:
            return
        tmp = f"{checkpoint_path}.tmp"
        torch.save(state_dict(step), tmp)
        os.replace(tmp, checkpoint_path)

    use_bf16 = config["matmul_dtype"] == "bfloat16"

    def ctx():
        return torch.autocast("cpu", dtype=torch.bfloat16) if use_bf16 else contextlib.nullcontext()

    flat_actor, flat_critic = _flat(actor), _flat(critic)
    flat_actor_t, flat_critic_t = _flat(actor_t), _flat(critic_t)
    noise_shape = (len(S2), d_a)
    pi_target_next = None  # cached π'(s'); valid until the next target update
    last_actor_loss = None

    t0, c0 = time.perf_counter(), time.process_time()
    for step in range(start + 1, steps + 1):
        # ---- critic update
        with ctx():
            with torch.no_grad():
                if pi_target_next is None:
                    pi_target_next = _actor_forward(actor_t, S2).float()
                noise = (torch.randn(noise_shape, generator=gen) * policy_noise).clamp_(-noise_clip, noise_clip)
                a2 = (pi_target_next + noise).clamp_(-1.0, 1.0)
                q_t = _critic_forward(critic_t, torch.cat([S2, a2], dim=1)).float()
                y = R + gamma * NOT_DONE * torch.minimum(q_t[0], q_t[1])
            q = _critic_forward(critic, SA).float()
            critic_loss = (q - y).pow(2).mean(dim=(1, 2)).sum()
        opt_critic.zero_grad(set_to_none=True)
        critic_loss.backward()
        opt_critic.step()

        if step % delay == 0:
            # ---- actor update through critic 1 (critic weights detached: no critic grads)
            with ctx():
                pi = _actor_forward(actor, S).float()
                det = [(W.detach(), b.detach()) for W, b in critic]
                actor_loss = -_q1_forward(det, torch.cat([S, pi], dim=1)).float().mean()
            opt_actor.zero_grad(set_to_none=True)
            actor_loss.backward()
            opt_actor.step()
            last_actor_loss = actor_loss.detach()
            # ---- soft target updates
            with torch.no_grad():
                torch._foreach_lerp_(flat_actor_t, [p.detach() for p in flat_actor], tau)
                torch._foreach_lerp_(flat_critic_t, [p.detach() for p in flat_critic], tau)
            pi_target_next = None

        if step % log_every == 0:
            with torch.no_grad(), ctx():   # Q1 at the current actor's actions (no update)
                q_pi = _q1_forward(critic, torch.cat([S, _actor_forward(actor, S).float()], dim=1)).float()
            rec = {"step": step, "critic_loss": critic_loss.item(),
                   "actor_loss": float("nan") if last_actor_loss is None else last_actor_loss.item(),
                   "q_mean": q[0].mean().item(), "q_abs_data": q[0].abs().mean().item(),
                   "q_abs_policy": q_pi.abs().mean().item(), "q_policy_mean": q_pi.mean().item()}
            for k, v in rec.items():
                history[k].append(v)
            if progress:
                progress(step, steps, rec)
        if checkpoint_path is not None and step % checkpoint_every == 0 and step < steps:
            save(step)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    save(steps)

    critic_pairs = [(W.detach(), b.detach()) for W, b in critic]
    critic_params = {f"q{i + 1}": [(W[i].double().numpy().copy(), b[i].double().numpy().reshape(-1).copy())
                                   for W, b in critic_pairs] for i in range(2)}
    return TD3Result(actor_params=_to_numpy_pairs(actor), critic_params=critic_params,
                     history={k: np.asarray(v, dtype=np.float64 if k != "step" else np.int64)
                              for k, v in history.items()},
                     steps=steps, wall_time_s=wall, cpu_time_s=cpu, resumed_from_step=start, config=dict(config))

