"""The bench's machinery against facts fixed by hand: the rounds' rotation and what they record
(benchmarks/pinned.py), the matrix products counted in a torch and a jax computation of known
shapes (benchmarks/paths.py), /proc's cpu-list format, and where `nox -s bench` writes."""

from __future__ import annotations

import os

import pytest

from benchmarks import pinned


class FakeWorker:
    """A worker whose round advances a fake clock by its cost and reports that as wall and CPU time."""

    def __init__(self, name, cost, now, calls):
        self.name, self.cost, self.now, self.calls = name, cost, now, calls

    def start_round(self):
        self.calls.append(self.name)
        self.now[0] += self.cost

    def finish_round(self):
        return {"name": self.name, "cores": [0], "wall": self.cost, "cpu": self.cost, "extra": {"steps": 1}}


def test_rounds_rotate_the_order_and_record_ticks_per_entry():
    now, calls = [0.0], []
    workers = {k: [FakeWorker(k, c, now, calls)] for k, c in (("a", 1.0), ("b", 2.0), ("c", 4.0))}
    ticks = iter(range(1000))

    def stat():                                   # busy and total ticks both count up by one per reading
        t = next(ticks)
        return {0: (t, 2 * t), 1: (0, 2 * t)}

    rounds = pinned.interleaved_rounds(workers, rounds=3, warmup_rounds=1, stat=stat, clock=lambda: now[0])
    assert calls[:3] == ["a", "b", "c"]                                   # the warm-up, untimed
    assert [r["order"] for r in rounds] == [["a", "b", "c"], ["b", "c", "a"], ["c", "a", "b"]]
    assert calls[3:] == ["a", "b", "c", "b", "c", "a", "c", "a", "b"]
    assert [r["entries"]["c"]["elapsed"] for r in rounds] == [4.0, 4.0, 4.0]
    assert all(e["ticks"] == {"0": [1, 2], "1": [0, 2]} for r in rounds for e in r["entries"].values())
    with pytest.raises(ValueError, match="rounds must be at least 1"):
        pinned.interleaved_rounds(workers, rounds=0)


def test_load_summary_separates_our_cpu_from_other_work():
    """Core 0: 100 of 100 ticks busy, our worker 0.6 s of CPU at 100 ticks/s: 40% other work. Core 1: 10 of 100."""
    rnd = {"entries": {"x": {"workers": [{"cores": [0], "cpu": 0.6}], "ticks": {"0": [100, 100], "1": [10, 100]}}}}
    s = pinned.load_summary([rnd], hz=100)
    assert s["per_core"]["0"] == pytest.approx({"busy": 1.0, "ours": 0.6, "others": 0.4})
    assert s["per_core"]["1"] == pytest.approx({"busy": 0.1, "ours": 0.0, "others": 0.1})
    assert s["others_max"] == pytest.approx(0.4) and not s["quiet"]
    rnd["entries"]["x"]["ticks"] = {"0": [60, 100], "1": [4, 100]}
    assert pinned.load_summary([rnd], hz=100)["quiet"]


def test_cpu_lists_and_this_process_threads():
    assert pinned.parse_cpu_list("0-2,5\n") == {0, 1, 2, 5}
    assert pinned.parse_cpu_list("3") == {3}
    assert os.sched_getaffinity(0) in pinned.thread_cores()          # the main thread's, among this process's


def test_torch_products_of_a_known_network():
    """nn.Linear stores W (out, in) and computes x Wᵀ: for a batch of 8 through 17 -> 32 -> 32, forward
    only, two products (8 x 17 x 32 and 8 x 32 x 32), the weight read transposed."""
    torch = pytest.importorskip("torch")
    from benchmarks.paths import torch_products

    net = torch.nn.Sequential(torch.nn.Linear(17, 32), torch.nn.ReLU(), torch.nn.Linear(32, 32))
    x = torch.randn(8, 17)
    with torch.no_grad():
        got = torch_products(torch, lambda: net(x))
    assert got == [["float32", 1, 8, 17, 32, "N", "T", 1], ["float32", 1, 8, 32, 32, "N", "T", 1]]
    a, b = torch.randn(2, 5, 3), torch.randn(2, 3, 4)
    assert torch_products(torch, lambda: torch.bmm(a, b)) == [["float32", 2, 5, 3, 4, "N", "N", 1]]


def test_jax_products_count_the_gradient_too():
    """sum(tanh(x w)) and its gradient w.r.t. w, x (8, 17), w (17, 32): the forward product and the one
    of the gradient (xᵀ g), each 2 · 8 · 17 · 32 FLOPs."""
    jax = pytest.importorskip("jax")
    import jax.numpy as jnp

    from benchmarks.paths import jax_products, product_flops

    def f(w, x):
        return jnp.sum(jnp.tanh(x @ w))

    traced = jax.make_jaxpr(jax.value_and_grad(f))(jnp.ones((17, 32), jnp.float32), jnp.ones((8, 17), jnp.float32))
    got = jax_products(traced)
    assert ["float32", 1, 8, 17, 32, "N", "N", 1] in got
    assert sum(p[-1] for p in got) == 2
    assert sum(product_flops(p) * p[-1] for p in got) == 2 * (2 * 8 * 17 * 32)
    scanned = jax.make_jaxpr(lambda w, x: jax.lax.scan(lambda c, _: (c, x @ w), 0.0, None, length=3)[1])(
        jnp.ones((17, 32), jnp.float32), jnp.ones((8, 17), jnp.float32))
    assert jax_products(scanned) == [["float32", 1, 8, 17, 32, "N", "N", 3]]


@pytest.mark.parametrize("layouts", ["NN", "TN", "NT", "TT"])
def test_every_library_computes_the_same_product(layouts):
    """The roofline's products: from the same stored operands, torch, numpy and XLA give the same
    C (b, m, n) for every layout (three implementations agreeing), and a product A·B where A is
    stored transposed is the product of the transposes' transposes."""
    import numpy as np

    from benchmarks.paths import _product_call

    libs = [lib for lib in ("torch", "numpy", "jax") if lib == "numpy" or pytest.importorskip(lib)]
    outs = {lib: np.asarray(_product_call(lib, "float32", np.random.default_rng(1), 2, 4, 3, 5, *layouts)())
            for lib in libs}
    rng = np.random.default_rng(1)
    a = rng.standard_normal((2, 3, 4) if layouts[0] == "T" else (2, 4, 3)).astype(np.float32)
    b = rng.standard_normal((2, 5, 3) if layouts[1] == "T" else (2, 3, 5)).astype(np.float32)
    expect = (a.swapaxes(1, 2) if layouts[0] == "T" else a) @ (b.swapaxes(1, 2) if layouts[1] == "T" else b)
    for lib, out in outs.items():
        assert out.shape == (2, 4, 5), lib
        np.testing.assert_allclose(out, expect, rtol=1e-5, atol=1e-5, err_msg=lib)


def test_the_paths_a_run_times():
    """bf16 paths only where the CPU has bfloat16 matrix units (or asked for); the smoke run leaves the
    vmap path out unless it is asked for by name."""
    from benchmarks.bench import PATHS, choose_paths

    bf16 = {n for n, spec in PATHS.items() if spec[2] == "bf16"}
    chosen, left = choose_paths(None, smoke=False, bf16="auto", has_bf16_units=False)
    assert bf16 == {"fused_bf16", "bf16", "cql_fused_bf16", "cql_bf16"} and not bf16 & set(chosen)
    assert all("no bfloat16 matrix units" in left[n] for n in bf16)
    chosen, _ = choose_paths(None, smoke=False, bf16="auto", has_bf16_units=True)
    assert bf16 <= set(chosen)
    chosen, left = choose_paths(None, smoke=True, bf16="always", has_bf16_units=False)
    assert "jax_vmap5" not in chosen and bf16 <= set(chosen)
    assert choose_paths(["fused"], smoke=True, bf16="never", has_bf16_units=True)[0] == ["fused"]
    with pytest.raises(SystemExit, match="unknown paths"):
        choose_paths(["nope"], smoke=False, bf16="auto", has_bf16_units=False)


def test_the_nox_session_writes_a_smoke_run_outside_reports(tmp_path):
    import noxfile

    smoke = noxfile.bench_plan(["--smoke"], [3, 5], tmp_root=str(tmp_path))
    assert smoke["smoke"] and smoke["core"] == 3 and smoke["bench_args"] == ["--smoke", "--core", "3"]
    assert smoke["out_dir"].startswith(str(tmp_path)) and "reports" not in smoke["report"]
    assert smoke["results"] == os.path.join(smoke["out_dir"], "bench", "results.json")
    full = noxfile.bench_plan(["--rounds", "9"], [1])
    assert full["report"] == os.path.join("reports", "bench", "README.md")
    assert full["gp_report"] == os.path.join("reports", "gp", "bench.md")
    assert full["bench_args"] == ["--rounds", "9", "--core", "1"]
    chosen = noxfile.bench_plan(["--smoke", "--out-dir", str(tmp_path / "x"), "--core", "1"], [0, 1])
    assert chosen["out_dir"] == str(tmp_path / "x") and chosen["bench_args"] == ["--smoke", "--core", "1"]
