"""One CVP-SAC update, every path side by side, halfcheetah shapes (observation 17,
action 6), the paper's networks (3 x 256), batch 256, n = 10, one thread per path:

    corl_cql      eager CORL-style CQL update (benchmarks/corl_style.py): the yardstick
    corl_cvp      the same with the CVP term in place of CQL's
    faithful      impls.torch_impl.deep.sac (the agents issue's CVP-SAC)
    fused         impls.torch_impl.deep.sac.FastSACAgent, float32
    fused_bf16    the same with the pseudo-data pass's hidden layers in bfloat16 (AMX)
    bf16          every hidden layer in bfloat16 (pseudo pass, Bellman term, actor, target), Q in float32
    cql_faithful  CQL (regulariser cql, CORL's settings, cql_n_actions = 10) through SACAgent.update
    cql_fused, cql_fused_bf16, cql_bf16   CQL through FastSACAgent's fused CQL path, as above (the
                  3|B|n sampled-action rows in place of the 2|B|n pseudo rows)
    jax_scan      impls.jax_impl.deep.sac: jit + the compiled multi-step loop, one seed
    jax_vmap5     the same vmapped over 5 seeds (seed-steps per second)
    gemm_fp32/bf16  one (2, 5120, 256) x (2, 256, 256) batched matrix product: the roofline
    gemm_jax_float32  the same product in XLA (the jax paths' roofline)

    loop_fused, loop_cql_fused   train() itself (impls.common.training: logging, checkpoint, the
                  loop's bookkeeping) on the fused path, evaluation off; its phases say where the time goes

    nox -s bench   (pytest benchmarks/test_sac_update.py --benchmark-only --benchmark-json=FILE)

``test_interleaved`` times every path round by round in one process (benchmarks/interleaved.py:
the order rotated each round, the load read after each): the rates and ratios the report leads
with, which hold under a changing load. The per-path tests time each path on its own (pytest-benchmark's
rounds) and count its FLOPs and its time in matrix products. Each round times ``STEPS[path]``
updates; benchmarks/sac_report.py turns the JSON into reports/bench/README.md. FLOPs per update
are counted on one update with torch.utils.flop_counter's formulas, per dtype (matrix products;
``_flops_by_dtype``), for jax by XLA's cost analysis of the compiled update.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

OBS, ACT, BATCH, N_SAMPLES, DATA = 17, 6, 256, 10, 100_000
ROUNDS = int(os.environ.get("CVP_BENCH_ROUNDS", "3"))
INTERLEAVED_ROUNDS = int(os.environ.get("CVP_BENCH_INTERLEAVED_ROUNDS", "5"))
STEPS = {"corl_cql": 3, "corl_cvp": 3, "faithful": 3, "fused": 3, "fused_bf16": 5, "bf16": 6, "jax_scan": 10,
         "jax_vmap5": 4, "cql_faithful": 3, "cql_fused": 3, "cql_fused_bf16": 4, "cql_bf16": 5, "loop_fused": 10,
         "loop_cql_fused": 10}
#: the train() loop entries: name -> (algorithm, update_path); one log record and one checkpoint per round
LOOP_PATHS = {"loop_fused": ("cvp_sac", "fused"), "loop_cql_fused": ("cql", "fused")}
GEMM_REPS = {"float32": 10, "bfloat16": 50}


@pytest.fixture(scope="module")
def torch1():
    torch = pytest.importorskip("torch")
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield torch
    torch.set_num_threads(old)


def halfcheetah_shaped(n=DATA, seed=0):
    from impls.data.offline import OfflineDataset

    rng = np.random.default_rng(seed)
    s = rng.normal(size=(n, OBS))
    a = rng.uniform(-1, 1, (n, ACT))
    return OfflineDataset(s, a, rng.normal(size=n), s + 0.1 * rng.normal(size=(n, OBS)), np.zeros(n), np.zeros(n),
                          name="halfcheetah-shaped")


def _info(benchmark, path, **kw):
    benchmark.extra_info.update(bench="sac_update", path=path, steps_per_round=STEPS.get(path, 1),
                                load_average=list(os.getloadavg()), batch=BATCH, n=N_SAMPLES, **kw)


GEMM_OPS = ("aten::mm", "aten::bmm", "aten::addmm", "aten::baddbmm", "mkldnn::_linear_pointwise")


def _gemm_time_share(torch, fn):
    """Share of one update's self CPU time spent in matrix products (torch.profiler): what the
    roofline covers; the rest is elementwise work, copies, optimiser steps and dispatch."""
    from torch.profiler import profile

    with profile() as prof:
        fn()
    events = prof.key_averages()
    total = sum(e.self_cpu_time_total for e in events)
    gemm = sum(e.self_cpu_time_total for e in events if e.key in GEMM_OPS)
    return gemm / total if total else None


def _torch_batch(torch, data, gen):
    idx = torch.randint(len(data), (BATCH,), generator=gen)
    return tuple(torch.as_tensor(getattr(data, k))[idx]
                 for k in ("observations", "actions", "rewards", "next_observations", "terminals"))


@pytest.mark.parametrize("regulariser", ["cql", "cvp"])
def test_corl_style(benchmark, torch1, regulariser):
    from benchmarks.corl_style import CorlStyleSAC
    from impls.common import deep_configs as dc
    from impls.common.preprocess import prepare

    torch = torch1
    data = prepare(halfcheetah_shaped(), dc.algorithm_config("cvp_sac"))
    agent = CorlStyleSAC(OBS, ACT, regulariser=regulariser, n_actions=N_SAMPLES)
    gen = torch.Generator().manual_seed(0)
    path = f"corl_{regulariser}"
    flops = sum(_flops_by_dtype(torch, lambda: agent.train(_torch_batch(torch, data, gen))).values())
    share = _gemm_time_share(torch, lambda: agent.train(_torch_batch(torch, data, gen)))

    def run():
        for _ in range(STEPS[path]):
            loss = agent.train(_torch_batch(torch, data, gen))
        return loss

    _info(benchmark, path, flops=flops, gemm_time_share=share)
    assert np.isfinite(benchmark.pedantic(run, rounds=ROUNDS, iterations=1, warmup_rounds=1))


def _suite_agent(update_path, algorithm="cvp_sac"):
    from impls.common import deep_configs as dc
    from impls.common.preprocess import prepare
    from impls.torch_impl.deep.agents import make_agent

    cfg = dc.apply_overrides(dc.algorithm_config(algorithm), {"update_path": update_path})
    return make_agent(algorithm, cfg, prepare(halfcheetah_shaped(), cfg), 0, 10**6)


@pytest.mark.parametrize("path", ["faithful", "fused", "fused_bf16", "bf16"])
def test_suite_torch(benchmark, torch1, path):
    _bench_suite(benchmark, torch1, _suite_agent(path), path)


@pytest.mark.parametrize("path", ["faithful", "fused", "fused_bf16", "bf16"])
def test_suite_torch_cql(benchmark, torch1, path):
    """CQL, the baseline every claim is compared with, on the same paths (rows ``cql_<path>``)."""
    agent = _suite_agent(path, "cql")
    assert agent.cfg.cql_n_actions == N_SAMPLES
    _bench_suite(benchmark, torch1, agent, f"cql_{path}")


def _bench_suite(benchmark, torch, agent, path):
    from impls.torch_impl.deep import networks

    # the flop formulas do not see oneDNN's fused Linear+ReLU: count with the same products as addmm
    fused_op, networks._HAS_LINEAR_POINTWISE = networks._HAS_LINEAR_POINTWISE, False
    try:
        by_dtype = _flops_by_dtype(torch, lambda: agent.train_steps(1, 1))
    finally:
        networks._HAS_LINEAR_POINTWISE = fused_op
    extra = {"gemm_time_share": _gemm_time_share(torch, lambda: agent.train_steps(1, 1))}
    flops = sum(by_dtype.values())
    if by_dtype.get("torch.bfloat16"):
        extra["flops_bf16"] = by_dtype["torch.bfloat16"]

    def run():
        logs = agent.train_steps(STEPS[path], STEPS[path])
        return logs[-1][1]["qf1_loss"]

    _info(benchmark, path, flops=flops, **extra)
    assert np.isfinite(benchmark.pedantic(run, rounds=ROUNDS, iterations=1, warmup_rounds=1))


def _flops_by_dtype(torch, fn) -> dict[str, int]:
    """Matrix-product FLOPs of ``fn`` by the dtype the product ran in (what the roofline needs: the
    bf16 paths run some products at the bfloat16 rate, the rest at float32's). The formulas are
    torch.utils.flop_counter's own (2·m·n·k per product, the backward's products included)."""
    from torch.utils._python_dispatch import TorchDispatchMode
    from torch.utils.flop_counter import flop_registry

    counts: dict[str, int] = {}

    class Count(TorchDispatchMode):
        def __torch_dispatch__(self, func, types, args=(), kwargs=None):
            kwargs = kwargs or {}
            out = func(*args, **kwargs)
            formula = flop_registry.get(func._overloadpacket)
            if formula is not None:
                dtype = next(str(a.dtype) for a in args if isinstance(a, torch.Tensor) and a.dim() >= 2)
                counts[dtype] = counts.get(dtype, 0) + int(formula(*args, **kwargs, out_val=out))
            return out

    with Count():
        fn()
    return counts


def _jax_setup():
    pytest.importorskip("jax")
    pytest.importorskip("optax")
    from impls.common import deep_configs as dc
    from impls.common.preprocess import prepare

    cfg = dc.algorithm_config("cvp_sac")
    return cfg, prepare(halfcheetah_shaped(), cfg)


def _jax_update_flops(agent):
    import jax
    import jax.numpy as jnp

    from impls.jax_impl.deep import sac

    key = jax.random.PRNGKey(0)
    batch, noise = sac.sample_batch_and_noise(key, agent.data, agent.hp, jnp.float32)
    compiled = jax.jit(sac.update, static_argnames=("hp",)).lower(agent.state, batch, noise, hp=agent.hp).compile()
    cost = compiled.cost_analysis()
    cost = cost[0] if isinstance(cost, (list, tuple)) else cost
    return int(cost.get("flops", 0))


def test_jax_scan(benchmark):
    cfg, data = _jax_setup()
    from impls.jax_impl.deep.sac import JaxSACAgent

    agent = JaxSACAgent(cfg, data, 0)
    flops = _jax_update_flops(agent)

    def run():
        logs = agent.train_steps(STEPS["jax_scan"], STEPS["jax_scan"])
        return logs[-1][1]["qf1_loss"]

    _info(benchmark, "jax_scan", flops=flops)
    assert np.isfinite(benchmark.pedantic(run, rounds=ROUNDS, iterations=1, warmup_rounds=1))


def test_jax_vmap5(benchmark):
    cfg, data = _jax_setup()
    from impls.jax_impl.deep.sac import SeedBatch

    seeds = SeedBatch(cfg, data, seeds=range(5))

    def run():
        diags = seeds.train_steps(STEPS["jax_vmap5"])
        return float(np.asarray(diags["qf1_loss"]).sum())

    _info(benchmark, "jax_vmap5", seeds=5)
    assert np.isfinite(benchmark.pedantic(run, rounds=ROUNDS, iterations=1, warmup_rounds=1))


@pytest.mark.parametrize("dtype", ["float32", "bfloat16"])
def test_gemm(benchmark, torch1, dtype):
    run, flops = _gemm_round(torch1, dtype)
    _info(benchmark, f"gemm_{dtype}", flops=flops)
    benchmark.extra_info["steps_per_round"] = 1
    benchmark.pedantic(run, rounds=ROUNDS, iterations=1, warmup_rounds=1)


def _gemm_round(torch, dtype):
    """One round of the roofline's product, (2, 5120, 256) x (2, 256, 256), ``GEMM_REPS[dtype]`` times;
    and its FLOPs."""
    dt = getattr(torch, dtype)
    a = torch.randn(2, 2 * BATCH * N_SAMPLES, 256, dtype=dt)
    b = torch.randn(2, 256, 256, dtype=dt)

    def run():
        for _ in range(GEMM_REPS[dtype]):
            torch.bmm(a, b)
    return run, 2 * 2 * a.shape[1] * 256 * 256 * GEMM_REPS[dtype]


def test_gemm_jax(benchmark):
    """The same product in XLA (float32): the roofline of the jax paths."""
    pytest.importorskip("jax")
    import jax
    import jax.numpy as jnp

    a = jnp.asarray(np.random.default_rng(0).normal(size=(2, 2 * BATCH * N_SAMPLES, 256)), jnp.float32)
    b = jnp.asarray(np.random.default_rng(1).normal(size=(2, 256, 256)), jnp.float32)
    product = jax.jit(jnp.matmul)
    reps = 10

    def run():
        for _ in range(reps):
            out = product(a, b)
        return out.block_until_ready()

    _info(benchmark, "gemm_jax_float32", flops=2 * 2 * a.shape[1] * 256 * 256 * reps)
    benchmark.extra_info["steps_per_round"] = 1
    benchmark.pedantic(run, rounds=ROUNDS, iterations=1, warmup_rounds=1)


def _loop_round(algorithm, update_path, tmp_dir, record):
    """One round of train(): the same run directory extended by ``STEPS`` updates (train() resumes
    from the last round's checkpoint, as a long run resumes), with one log record and one checkpoint
    (the loop's overheads at their most frequent), evaluation off. The loop's own clock (result.time_s,
    from after the set-up and the checkpoint read) goes to ``record``."""
    import dataclasses

    from impls.common import deep_configs as dc
    from impls.common.preprocess import prepare
    from impls.common.training import train

    name = f"loop_{'cql_' if algorithm == 'cql' else ''}{update_path}"
    n = STEPS[name]
    cfg = dc.apply_overrides(dc.algorithm_config(algorithm), {"update_path": update_path})
    data = halfcheetah_shaped()
    prepared = prepare(data, cfg)
    rc = dc.apply_overrides(dc.RunConfig(), {"steps": n, "log_every": n, "eval_every": n, "eval_episodes": 0,
                                              "checkpoint_every": n, "progress": False, "num_threads": 1})
    out, rounds = tmp_dir / name, iter(range(1, 10**6))

    def run():
        result = train(algorithm, cfg, dataclasses.replace(rc, steps=n * next(rounds)), data, out,
                       echo=lambda m: None, prepared=prepared)
        record.append({"n_updates": n, **result.time_s})
    return run


def test_interleaved(benchmark, torch1, tmp_path):
    """Every torch path, the yardsticks, the GEMM roofline and train()'s loop, timed round by round."""
    from benchmarks.corl_style import CorlStyleSAC
    from benchmarks.interleaved import interleave
    from impls.common import deep_configs as dc
    from impls.common.preprocess import prepare

    torch = torch1
    gen = torch.Generator().manual_seed(0)
    entries, steps, flops = {}, {}, {}
    corl_data = prepare(halfcheetah_shaped(), dc.algorithm_config("cvp_sac"))
    for reg in ("cql", "cvp"):
        agent = CorlStyleSAC(OBS, ACT, regulariser=reg, n_actions=N_SAMPLES)

        def corl(agent=agent, n=STEPS[f"corl_{reg}"]):
            for _ in range(n):
                agent.train(_torch_batch(torch, corl_data, gen))
        entries[f"corl_{reg}"] = corl
    for algorithm, prefix in (("cvp_sac", ""), ("cql", "cql_")):
        for path in ("faithful", "fused", "fused_bf16", "bf16"):
            agent = _suite_agent(path, algorithm)
            entries[prefix + path] = lambda agent=agent, n=STEPS[prefix + path]: agent.train_steps(n, n)
    loop_records: dict[str, list] = {}
    for name, (algorithm, path) in LOOP_PATHS.items():
        loop_records[name] = []
        entries[name] = _loop_round(algorithm, path, tmp_path, loop_records[name])
    for dtype in GEMM_REPS:
        entries[f"gemm_{dtype}"], flops[f"gemm_{dtype}"] = _gemm_round(torch, dtype)
    steps = {name: STEPS.get(name, 1) for name in entries}
    try:
        import jax  # noqa: F401
        import optax  # noqa: F401
    except ImportError:
        pass                                 # the jax rows come from their own tests, or not at all
    else:
        from impls.jax_impl.deep.sac import JaxSACAgent, SeedBatch

        cfg, data = _jax_setup()
        jax_agent, seed_batch = JaxSACAgent(cfg, data, 0), SeedBatch(cfg, data, seeds=range(5))
        entries["jax_scan"] = lambda: jax_agent.train_steps(STEPS["jax_scan"], STEPS["jax_scan"])
        entries["jax_vmap5"] = lambda: np.asarray(seed_batch.train_steps(STEPS["jax_vmap5"])["qf1_loss"])
        steps["jax_scan"], steps["jax_vmap5"] = STEPS["jax_scan"], 5 * STEPS["jax_vmap5"]

    result = {}

    def run():
        # one untimed warm-up round (lazy initialisation, oneDNN's kernel selection), then the timed ones
        result.update(interleave(entries, rounds=INTERLEAVED_ROUNDS, warmup_rounds=1))
        for records in loop_records.values():
            del records[0]                  # the warm-up round's

    benchmark.pedantic(run, rounds=1, iterations=1)
    benchmark.extra_info.update(bench="sac_update_interleaved", batch=BATCH, n=N_SAMPLES, steps_per_round=steps,
                                gemm_flops=flops, loop_phases=loop_records, **result)
    assert all(len(v) == INTERLEAVED_ROUNDS for v in result["seconds"].values())
    assert all(len(v) == INTERLEAVED_ROUNDS for v in loop_records.values())
