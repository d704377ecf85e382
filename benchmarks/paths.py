"""What the bench measures, built inside each path's own pinned process (benchmarks/pinned.py).

Every factory returns ``(run, info)``: ``run()`` does one round's work (``info["steps_per_round"]``
updates, calibrated here to take about ``round_seconds`` on this core) and returns
``{"steps": ...}`` (and the loop's phase seconds); ``info`` says what one update computes:

* ``products``: its matrix products, ``[dtype, b, m, k, n, layout_a, layout_b, count]`` each (C = A B
  with A (b, m, k), B (b, k, n); layout "N" as stored, "T" the transpose of a stored matrix), for
  ``products_steps`` updates. torch paths: counted on one update under a dispatch mode (the ops of
  ``torch.utils.flop_counter``: mm, addmm, bmm, baddbmm, forward and backward); jax paths: the
  ``dot_general`` equations of the update's jaxpr (gradients included).
* ``gemm_time_share`` (torch): the share of one update's self CPU time in matrix-product kernels.

``gemm_path`` measures one library's rate on given products (the core's limit, benchmarks/bench.py
takes the best library per product). Shapes: ``FULL`` (the paper's: halfcheetah observation 17,
action 6, 3 x 256 networks, batch 256, n = 10) or ``SMOKE`` (tiny, for the pipeline's smoke run).
"""

from __future__ import annotations

import math
import time
from collections import Counter

import numpy as np

FULL = {"obs": 17, "act": 6, "batch": 256, "n": 10, "hidden": 256, "layers": 3, "data": 100_000}
SMOKE = {"obs": 17, "act": 6, "batch": 16, "n": 2, "hidden": 32, "layers": 2, "data": 2_000}
GEMM_OPS = ("aten::mm", "aten::bmm", "aten::addmm", "aten::baddbmm", "mkldnn::_linear_pointwise")


# ---------------------------------------------------------------------------------------- data, configs

def dataset(shapes: dict, seed: int = 0):
    """A halfcheetah-shaped dataset of ``shapes["data"]`` random transitions (the costs depend on shapes only)."""
    from impls.data.offline import OfflineDataset

    n, obs, act = shapes["data"], shapes["obs"], shapes["act"]
    rng = np.random.default_rng(seed)
    s = rng.normal(size=(n, obs))
    a = rng.uniform(-1, 1, (n, act))
    return OfflineDataset(s, a, rng.normal(size=n), s + 0.1 * rng.normal(size=(n, obs)), np.zeros(n), np.zeros(n),
                          name="halfcheetah-shaped")


def config(algorithm: str, path: str, shapes: dict):
    """The algorithm's config with the bench's shapes and ``update_path``."""
    from impls.common import deep_configs as dc

    hidden = tuple([shapes["hidden"]] * shapes["layers"])
    over = {"update_path": path, "actor_hidden": hidden, "critic_hidden": hidden, "batch_size": shapes["batch"],
            ("cql_n_actions" if algorithm == "cql" else "n_samples"): shapes["n"]}
    return dc.apply_overrides(dc.algorithm_config(algorithm), over)


def _calibrate(step, round_seconds: float, *, warm: int = 2) -> int:
    """How many updates one round does: ``step(k)`` runs k updates; after ``warm`` untimed calls
    (compilation, lazy initialisation), one timed update sets k so that a round takes ``round_seconds``."""
    for _ in range(warm):
        step(1)
    t0 = time.perf_counter()
    step(1)
    return max(1, round(round_seconds / max(time.perf_counter() - t0, 1e-9)))


# ---------------------------------------------------------------------------------------- counting products

def _layout(t) -> str:
    """"N" where the last dimension is the contiguous one, "T" where the one before it is."""
    if t.shape[-1] == 1 or t.stride(-1) == 1:
        return "N"
    return "T" if t.stride(-2) == 1 else "N"


def product_flops(p) -> float:
    """2·b·m·k·n of one product entry (per occurrence)."""
    _, b, m, k, n = p[:5]
    return 2.0 * b * m * k * n


def torch_products(torch, fn) -> list[list]:
    """The matrix products ``fn()`` runs, by (dtype, b, m, k, n, layouts), with their counts."""
    from torch.utils._python_dispatch import TorchDispatchMode
    from torch.utils.flop_counter import flop_registry

    counts: Counter = Counter()

    class Count(TorchDispatchMode):
        def __torch_dispatch__(self, func, types, args=(), kwargs=None):
            kwargs = kwargs or {}
            out = func(*args, **kwargs)
            if flop_registry.get(func._overloadpacket) is not None:
                mats = [a for a in args if isinstance(a, torch.Tensor) and a.dim() >= 2][-2:]
                if len(mats) == 2:
                    a, b = mats
                    batch = a.shape[0] if a.dim() == 3 else 1
                    key = (str(a.dtype).removeprefix("torch."), batch, a.shape[-2], a.shape[-1], b.shape[-1],
                           _layout(a), _layout(b))
                    counts[key] += 1
            return out

    with Count():
        fn()
    return [[*key, c] for key, c in sorted(counts.items())]


def jax_products(closed_jaxpr) -> list[list]:
    """The ``dot_general`` products of a jaxpr (sub-jaxprs included: pjit, custom_jvp/vjp, cond's
    branches each, a scan's body times its length, a while loop's body once)."""
    counts: Counter = Counter()

    def walk(jaxpr, times):
        for eqn in jaxpr.eqns:
            if eqn.primitive.name == "dot_general":
                lhs, rhs = (v.aval for v in eqn.invars)
                (lc, rc), (lb, rb) = eqn.params["dimension_numbers"]
                lc, rc, lb, rb = (tuple(int(d) for d in x) for x in (lc, rc, lb, rb))
                b = math.prod(lhs.shape[d] for d in lb)
                k = math.prod(lhs.shape[d] for d in lc)
                m = math.prod(s for d, s in enumerate(lhs.shape) if d not in lc + lb)
                n = math.prod(s for d, s in enumerate(rhs.shape) if d not in rc + rb)
                ta = "N" if lc == (lhs.ndim - 1,) else "T"
                tb = "N" if rc == (len(rb),) else "T"
                counts[(str(lhs.dtype), b, m, k, n, ta, tb)] += times
            inner = times * int(eqn.params.get("length", 1)) if eqn.primitive.name == "scan" else times
            for value in eqn.params.values():
                for sub in value if isinstance(value, (tuple, list)) else (value,):
                    if hasattr(sub, "eqns"):
                        walk(sub, inner)
                    elif hasattr(sub, "jaxpr") and hasattr(sub.jaxpr, "eqns"):
                        walk(sub.jaxpr, inner)

    walk(closed_jaxpr.jaxpr, 1)
    return [[*key, c] for key, c in sorted(counts.items())]


def _gemm_time_share(torch, fn):
    """Share of ``fn()``'s self CPU time (torch.profiler) in matrix-product kernels (``GEMM_OPS``)."""
    from torch.profiler import profile

    with profile() as prof:
        fn()
    events = prof.key_averages()
    total = sum(e.self_cpu_time_total for e in events)
    gemm = sum(e.self_cpu_time_total for e in events if e.key in GEMM_OPS)
    return gemm / total if total else None


def _torch_info(torch, one_update, kind: str, algorithm: str) -> dict:
    from impls.torch_impl.deep import networks

    # the flop formulas do not see oneDNN's fused Linear+ReLU: count with the same products as addmm
    fused_op, networks._HAS_LINEAR_POINTWISE = networks._HAS_LINEAR_POINTWISE, False
    try:
        products = torch_products(torch, one_update)
    finally:
        networks._HAS_LINEAR_POINTWISE = fused_op
    return {"kind": kind, "framework": "torch", "algorithm": algorithm, "products": products, "products_steps": 1,
            "gemm_time_share": _gemm_time_share(torch, one_update), "torch_threads": torch.get_num_threads()}


# ---------------------------------------------------------------------------------------- update paths

def update_path(kind: str, shapes: dict, round_seconds: float, algorithm: str = "cvp_sac", path: str = "fused",
                seeds: int = 5, k: int | None = None):
    """One round = k updates of one path. ``kind``: "corl" (benchmarks/corl_style.py; ``algorithm``
    "cql" or "cvp_sac" picks its regulariser), "suite" (impls.torch_impl.deep via make_agent, at
    ``path``), "jax_scan" (JaxSACAgent.train_steps: jit + the compiled loop), "jax_vmap" (SeedBatch
    over ``seeds`` seeds; a step is a seed-update). ``k`` given: no calibration (a copy of a path
    that must do the same work per round as the original, e.g. on another core)."""
    if kind == "corl":
        import torch

        from benchmarks.corl_style import CorlStyleSAC
        from impls.common.preprocess import prepare

        data = prepare(dataset(shapes), config("cvp_sac", "faithful", shapes))
        agent = CorlStyleSAC(shapes["obs"], shapes["act"], regulariser="cql" if algorithm == "cql" else "cvp",
                             n_actions=shapes["n"], hidden=shapes["hidden"], layers=shapes["layers"])
        arrays = [torch.as_tensor(getattr(data, k)) for k in
                  ("observations", "actions", "rewards", "next_observations", "terminals")]
        gen = torch.Generator().manual_seed(0)

        def step(k):
            for _ in range(k):
                idx = torch.randint(len(data), (shapes["batch"],), generator=gen)
                agent.train(tuple(a[idx] for a in arrays))

        info = _torch_info(torch, lambda: step(1), kind, algorithm)
    elif kind == "suite":
        import torch

        from impls.common.preprocess import prepare
        from impls.torch_impl.deep.agents import make_agent

        cfg = config(algorithm, path, shapes)
        agent = make_agent(algorithm, cfg, prepare(dataset(shapes), cfg), 0, 10**9)

        def step(k):
            agent.train_steps(k, k)

        info = _torch_info(torch, lambda: step(1), kind, algorithm)
    elif kind in ("jax_scan", "jax_vmap"):
        import jax

        from impls.common.preprocess import prepare
        from impls.jax_impl.deep import sac

        cfg = config("cvp_sac", "faithful", shapes)
        data = prepare(dataset(shapes), cfg)
        if kind == "jax_scan":
            agent = sac.JaxSACAgent(cfg, data, 0)

            def step(k):
                # XLA dispatches asynchronously, and train_steps transfers nothing back unless a window
                # ends on a multiple of log_every: without the block a round would end before its updates
                # (they then run in the next path's round, on the same core)
                agent.train_steps(k, k)
                jax.block_until_ready(agent.state)

            state, hp, per = agent.state, agent.hp, 1
            arrays = agent.data
        else:
            batch = sac.SeedBatch(cfg, data, seeds=range(seeds))

            def step(k):
                jax.block_until_ready(batch.train_steps(k))     # asynchronous dispatch: see jax_scan
                jax.block_until_ready(batch.states)

            state, hp, per = batch.states, batch.hp, seeds
            arrays = batch.data
        dtype = jax.tree_util.tree_leaves(state["critics"])[0].dtype

        def one(st):                                   # one update of one seed, its batch drawn as in training
            b, noise = sac.sample_batch_and_noise(jax.random.fold_in(st["key"], st["step"]), arrays, hp, dtype)
            return sac.update(st, b, noise, hp)

        traced = jax.make_jaxpr(jax.vmap(one) if kind == "jax_vmap" else one)(state)
        info = {"kind": kind, "framework": "jax", "algorithm": "cvp_sac", "products": jax_products(traced),
                "products_steps": per, "devices": [str(d) for d in jax.devices()]}
    else:
        raise ValueError(f"unknown kind {kind!r}")
    calibrated = _calibrate(step, round_seconds)         # also the warm-up (compilation, first touch)
    k = calibrated if k is None else int(k)
    steps = k * (seeds if kind == "jax_vmap" else 1)            # jax_vmap: k updates of every seed
    info["steps_per_round"] = steps

    def run():
        step(k)
        return {"steps": steps}
    return run, info


def loop_path(algorithm: str, path: str, shapes: dict, round_seconds: float, out_dir: str):
    """One round = train() (impls.common.training) extending one run by k updates, with one log record
    and one checkpoint (the loop's overheads at their most frequent), evaluation off; train()'s own
    phase clock (``time_s``, from after its set-up) comes back with the round."""
    import dataclasses
    from pathlib import Path

    import torch

    from impls.common import deep_configs as dc
    from impls.common.preprocess import prepare
    from impls.common.training import train
    from impls.torch_impl.deep.agents import make_agent

    cfg = config(algorithm, path, shapes)
    data = dataset(shapes)
    prepared = prepare(data, cfg)
    bare = make_agent(algorithm, cfg, prepared, 0, 10**9)
    k = _calibrate(lambda n: bare.train_steps(n, n), round_seconds)
    rc = dc.apply_overrides(dc.RunConfig(), {"steps": k, "log_every": k, "eval_every": k, "eval_episodes": 0,
                                             "checkpoint_every": k, "progress": False, "num_threads": torch.get_num_threads()})
    out, done = Path(out_dir) / f"loop_{algorithm}_{path}", [0]

    def run():
        done[0] += 1
        result = train(algorithm, cfg, dataclasses.replace(rc, steps=k * done[0]), data, out, echo=lambda m: None,
                       prepared=prepared)
        return {"steps": k, "phases": {"n_updates": k, **result.time_s}}
    return run, {"kind": "loop", "framework": "torch", "algorithm": algorithm, "steps_per_round": k}


# ---------------------------------------------------------------------------------------- the core's limit

def _blas_name(library: str) -> str:
    if library == "torch":
        import torch

        lines = [ln.strip("- ").strip() for ln in torch.__config__.show().splitlines()]
        blas = next((ln for ln in lines if "Math Kernel Library" in ln or "OpenBLAS" in ln), None)
        dnn = next((ln for ln in lines if "MKL-DNN" in ln or "oneDNN" in ln), None)
        return f"torch {torch.__version__}: " + "; ".join(x for x in (blas, dnn) if x) if blas or dnn else \
            f"torch {torch.__version__}"
    if library == "numpy":
        try:
            blas = np.show_config(mode="dicts")["Build Dependencies"]["blas"]
            return f"numpy {np.__version__}: {blas.get('name')} {blas.get('version')}"
        except Exception:  # noqa: BLE001 - older numpy: the version alone
            return f"numpy {np.__version__}"
    import jax
    import jaxlib

    return f"XLA (jax {jax.__version__}, jaxlib {jaxlib.__version__})"


def _product_call(library: str, dtype: str, rng, b: int, m: int, k: int, n: int, ta: str, tb: str):
    """A callable computing one product C (b, m, k, n) in ``library``, its operands stored as the layouts
    say ("T": A or B is the transpose of a stored matrix); torch and numpy write into a preallocated C."""
    lead = (b,) if b > 1 else ()

    def stored(rows, cols, layout):
        return rng.standard_normal(lead + ((cols, rows) if layout == "T" else (rows, cols))).astype(np.float32)

    a_np, b_np = stored(m, k, ta), stored(k, n, tb)
    if library == "torch":
        import torch

        dt = getattr(torch, dtype)
        A, B = (torch.from_numpy(x).to(dt) for x in (a_np, b_np))
        A, B = (t.transpose(-1, -2) if layout == "T" else t for t, layout in ((A, ta), (B, tb)))
        C = torch.empty(lead + (m, n), dtype=dt)
        fn = torch.bmm if b > 1 else torch.mm

        def call():
            return fn(A, B, out=C)
        return call
    if library == "numpy":
        if dtype != "float32":
            raise ValueError("numpy has no bfloat16 products")
        A, B = (x.swapaxes(-1, -2) if layout == "T" else x for x, layout in ((a_np, ta), (b_np, tb)))
        C = np.empty(lead + (m, n), np.float32)

        def call():
            return np.matmul(A, B, out=C)
        return call
    if library == "jax":
        import jax
        import jax.numpy as jnp

        dt = getattr(jnp, dtype)
        A, B = jnp.asarray(a_np, dt), jnp.asarray(b_np, dt)

        def product(x, y):
            return jnp.matmul(jnp.swapaxes(x, -1, -2) if ta == "T" else x, jnp.swapaxes(y, -1, -2) if tb == "T" else y)

        f = jax.jit(product)
        return lambda: f(A, B)
    raise ValueError(f"unknown library {library!r}")


def gemm_path(library: str, dtype: str, products: list[list], product_seconds: float):
    """One round = every product of ``products`` ([dtype, b, m, k, n, layout_a, layout_b]) in
    ``library`` ("torch", "numpy", "jax"), each repeated ``reps`` times (calibrated to about
    ``product_seconds``), timed one by one; returns the seconds of each. The operands are stored as the
    update stores them ("T": the transpose of a stored matrix); torch and numpy write into a
    preallocated output."""
    rng = np.random.default_rng(0)
    calls = [_product_call(library, dtype, rng, *p[1:7]) for p in products]

    def timed(call, reps):
        t0 = time.perf_counter()
        for _ in range(reps):
            out = call()
        if hasattr(out, "block_until_ready"):         # XLA dispatches asynchronously
            out.block_until_ready()
        return time.perf_counter() - t0

    reps = []
    for call in calls:
        timed(call, 2)                                  # compile, first touch
        reps.append(max(1, round(product_seconds / max(timed(call, 1), 1e-9))))

    def run():
        return {"seconds": [timed(c, r) for c, r in zip(calls, reps)]}
    return run, {"kind": "gemm", "library": library, "dtype": dtype, "products": [list(p[:7]) for p in products],
                 "reps": reps, "blas": _blas_name(library)}
