"""benchmarks/sac_report.py computes every figure of reports/bench/README.md from the bench's results
JSON: checked on a small fixture file (written here from hand-chosen rounds) against hand computations.

The fixture: one product P = 1000 x 1000 x 1000 (2 GFLOP). The libraries' rates on it per round: torch
20, 10, 20 GFLOP/s; numpy 10, 20, 8; XLA 200 but refused (CPU = 2 x wall on one core), so the core's
limit on P is 20 GFLOP/s in every round: 0.1 s per P. An update of `fused` runs P once, `corl_cql`
twice, `cql_fused` once.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from benchmarks import sac_report

P = ["float32", 1, 1000, 1000, 1000, "N", "N"]
HZ = 100
REPO = Path(__file__).resolve().parents[1]


def _w(wall, cpu=None, cores=(0,), steps=1, **extra):
    """One worker's round: ``cpu`` defaults to the wall time (a path that had its core)."""
    return {"name": "x", "cores": list(cores), "threads": len(cores), "wall": wall,
            "cpu": wall if cpu is None else cpu, "affinity": list(cores), "thread_cores": list(cores),
            "n_threads": 1, "extra": {"steps": steps, **extra}}


def _entry(workers, others_core1=0.0):
    """An entry's round with /proc/stat ticks: core 0 busy with our CPU, core 1 with ``others_core1`` of other work."""
    elapsed = max(w["wall"] for w in workers)
    total = round(elapsed * HZ)
    on = {c: sum(w["cpu"] / len(w["cores"]) for w in workers if c in w["cores"]) for c in (0, 1)}
    return {"workers": workers, "elapsed": elapsed,
            "ticks": {"0": [round(on[0] * HZ), total], "1": [round((on[1] + others_core1 * elapsed) * HZ), total]}}


def _spec(label, role, algorithm, info):
    return {"label": label, "role": role, "algorithm": algorithm, "factory": "f", "kwargs": {},
            "workers": [{"name": label, "cores": [0], "threads": 1, "ready": {"info": info}}]}


def fixture(others_core1=0.0, bf16_units=False, bf16_path=False) -> dict:
    upd = lambda count, algorithm, dtype="float32": {"products": [[dtype, *P[1:], count]], "products_steps": 1,  # noqa: E731
                                                      "gemm_time_share": 0.5, "algorithm": algorithm}
    entries = {
        "corl_cql": _spec("CORL-style CQL (eager, yardstick)", "yardstick", "cql", upd(2, "cql")),
        "faithful": _spec("faithful PyTorch CVP-SAC", "float32", "cvp_sac", upd(1, "cvp_sac")),
        "fused": _spec("fused PyTorch, float32", "float32", "cvp_sac", upd(1, "cvp_sac")),
        "jax_scan": _spec("JAX jit + compiled loop", "float32", "cvp_sac", upd(1, "cvp_sac")),
        "cql_fused": _spec("fused PyTorch CQL, float32", "float32", "cql", upd(1, "cql")),
        "loop_fused": _spec("train() on the fused CVP-SAC path", "loop", "cvp_sac", {"steps_per_round": 10}),
    }
    for lib in ("torch", "numpy", "jax"):
        entries[f"gemm_{lib}_float32"] = _spec(f"{lib}, float32", "gemm", None,
                                               {"library": lib, "dtype": "float32", "products": [P], "reps": [1],
                                                "blas": f"{lib} BLAS"})
    gemm_s = {"torch": [0.1, 0.2, 0.1], "numpy": [0.2, 0.1, 0.25], "jax": [0.01, 0.01, 0.01]}
    fused_wall = [1.0, 0.8, 8 / 8.5]                        # 8, 10 and 8.5 steps/s
    corl_wall = [2.0, 1.6, 2.0]                             # 2, 2.5 and 2 steps/s
    phases = {"n_updates": 10, "updates": 1.0, "log": 0.1, "eval": 0.0, "checkpoint": 0.5, "other": 0.1, "total": 1.7}
    if bf16_path:
        entries["fused_bf16"] = _spec("fused PyTorch, bf16 pseudo pass", "bf16", "cvp_sac", upd(1, "cvp_sac", "bfloat16"))
        entries["gemm_torch_bfloat16"] = _spec("torch, bfloat16", "gemm", None,
                                               {"library": "torch", "dtype": "bfloat16", "products": [["bfloat16", *P[1:]]],
                                                "reps": [1], "blas": "torch BLAS"})
    rounds = []
    for r in range(3):
        e = {"corl_cql": [_w(corl_wall[r], steps=4)],
             "faithful": [_w(1.0, cpu=1.5, steps=20)],           # fastest, but 1.5 cores' CPU on one core: refused
             "fused": [_w(fused_wall[r], steps=8)],
             "jax_scan": [_w(1.0, steps=5)],
             "cql_fused": [_w(1.0, steps=6)],
             "loop_fused": [_w(1.7, steps=10, phases=phases)]}
        for lib, secs in gemm_s.items():
            e[f"gemm_{lib}_float32"] = [_w(secs[r], cpu=2 * secs[r] if lib == "jax" else None, seconds=[secs[r]])]
        if bf16_path:
            e["fused_bf16"] = [_w(1.0, steps=50)]               # 50 steps/s
            e["gemm_torch_bfloat16"] = [_w(0.01, seconds=[0.01])]   # 200 GFLOP/s
        rounds.append({"order": list(e), "loadavg": [1.0, 1.0, 1.0],
                       "entries": {k: _entry(v, others_core1) for k, v in e.items()}})
    par_rounds = []
    for _ in range(3):
        e = {"fused:one": [_w(1.0, steps=8)],
             "fused:two_pinned": [_w(1.2, steps=8), _w(1.25, cores=(1,), steps=8)],       # 16 steps in 1.25 s
             "fused:two_threads": [_w(0.8, cpu=1.5, cores=(0, 1), steps=8)]}              # 10 steps/s
        par_rounds.append({"order": list(e), "loadavg": [1.0, 1.0, 1.0],
                           "entries": {k: _entry(v, others_core1) for k, v in e.items()}})
    return {"schema": sac_report.SCHEMA, "created": "today", "mode": "full", "command": [],
            "shapes": {"obs": 17, "act": 6, "batch": 256, "n": 10, "hidden": 256, "layers": 3, "data": 1000},
            "settings": {"rounds": 3, "warmup": 1, "round_seconds": 1.0, "product_seconds": 0.1,
                         "cpu_over_wall_limit": 1.1, "quiet_others": 0.05},
            "machine": {"cpu": "Test CPU", "logical_cores": 2, "physical_cores": 2,
                        "flags": ["avx2", *(["amx_bf16"] if bf16_units else [])], "bf16_units": bf16_units,
                        "versions": {"python": "3"}},
            "cores": {"mask": [0, 1], "measure": 0, "second": 1},
            "load": {"loadavg_before": [0.5, 0.5, 0.5], "loadavg_after": [1.0, 1.0, 1.0], "clock_ticks_per_s": HZ},
            "entries": entries, "left_out": {"bf16": "no bfloat16 units"}, "rounds": rounds,
            "parallel": {"cores": [0, 1], "paths": ["fused"], "entries": {}, "rounds": par_rounds}}


def _report(tmp_path, res, *precision) -> str:
    src = tmp_path / "results.json"
    src.write_text(json.dumps(res))
    files = []
    for i, pc in enumerate(precision):
        files.append(tmp_path / f"precision_{i}.json")
        files[-1].write_text(json.dumps(pc))
    out = tmp_path / "README.md"
    assert sac_report.main([str(src), "--out", str(out), *(["--precision", *map(str, files)] if files else [])]) == 0
    return out.read_text()


def _cells(text, start):
    row = next(line for line in text.splitlines() if line.startswith(start))
    return [c.strip() for c in row.strip("|").split("|")]


def test_rates_shares_and_limits_come_from_the_rounds(tmp_path):
    text = _report(tmp_path, fixture())
    c = _cells(text, "| fused PyTorch, float32")
    # 8, 10, 8.5 steps/s: median 8.5, best 10; within-round ratios to CORL CQL 4, 4, 4.25: median 4
    assert c[1] == "8.5" and c[2] == "10" and c[3] == "4"
    # 2 GFLOP per update, 17 GFLOP/s achieved; the limit 20 GFLOP/s (torch's and numpy's best per round,
    # XLA's refused 200 left out): 10 steps/s, so 85% of it
    assert c[5] == "2" and c[6] == "17" and c[7] == "20" and c[8] == "85%" and c[9] == "50%"
    corl = _cells(text, "| CORL-style CQL")
    assert corl[1] == "2" and corl[3] == "1" and corl[8] == "40%"          # 4 GFLOP at 2 steps/s over 20 GFLOP/s
    product = _cells(text, "| float32 | 1 × 1000 × 1000 × 1000")
    assert product[4] == "20" and product[5] == "10" and product[6] == "200 (refused)" and product[7] == "20"


def test_rows_over_their_core_are_refused_and_left_out(tmp_path):
    text = _report(tmp_path, fixture())
    faithful = _cells(text, "| `faithful`")
    assert faithful[4:6] == ["3", "4.5"]                                   # 3 rounds of 1 s wall, 1.5 s CPU
    assert faithful[8].startswith("**refused**: CPU/wall up to 1.50 in 3 of 3 rounds, above the limit 1.1 x 1 core")
    jax_gemm = _cells(text, "| `gemm_jax_float32`")
    assert jax_gemm[6] == "2" and "**refused**" in jax_gemm[8]
    assert _cells(text, "| `fused`")[8] == "accepted"
    assert "| faithful PyTorch CVP-SAC (**refused**)" in text
    # the refused faithful path (20 steps/s) is not CVP-SAC's fastest: fused is
    assert "CVP-SAC's fastest faithful float32 path, **fused PyTorch, float32** (`fused`): 85%" in text
    assert "Refused rows, left out of every verdict: `faithful`, `gemm_jax_float32`." in text


def test_the_targets_on_a_quiet_cpu_without_bf16_units(tmp_path):
    text = _report(tmp_path, fixture())
    assert "Quiet: no other work showed on any core" in text and "no acceptance verdict" not in text.lower()
    accept = text.split("## Acceptance")[1].split("## The training loop")[0]
    assert "(`fused`): 85% of the core's float32 limit on its products (target ≥ 80%, moonshot ≥ 90%): **met**" in accept
    assert "(`cql_fused`): 60% of the core's float32 limit" in accept and "**not met**; 3× the CORL" in accept
    # no bf16 units: no bf16 target; the FLOP ratio bounds the speed-up: 4 GFLOP / 2 GFLOP
    assert "**not targets on this CPU**" in accept and "= 2×." in accept
    # train(): 10 updates per 1.7 s; at the quick profile's cadence from the phases, over the bare 8.5 steps/s
    cad = yaml.safe_load((REPO / "impls/experiments/configs/d4rl/quick.yaml").read_text())
    per_update = 1.0 / 10 + (0.1 + 0.1) / cad["log_every"] + 0.5 / cad["checkpoint_every"]
    assert f"train() on `fused`: {100 / per_update / 8.5:.0f}% of the bare update's rate" in accept
    assert 100 / per_update / 8.5 >= 90 and accept.rstrip().endswith("**met**.")
    loop = _cells(text, "| `fused` | 10 |")
    assert loop[2] == "8.5" and loop[3] == f"{10 / 1.7:.3g}" and loop[-2] == f"{1 / per_update:.3g}"


def test_parallel_efficiency_and_the_projection_use_the_pair(tmp_path):
    text = _report(tmp_path, fixture())
    par = _cells(text, "| `fused` | 8 |")
    # two pinned: 16 steps / 1.25 s = 12.8 steps/s = 1.6 x one (80%); two threads 8 / 0.8 s = 10 = 1.25 x (62%)
    assert par[2:5] == ["12.8", "1.6", "80%"] and par[5:8] == ["10", "1.25", "62%"] and par[8] == "accepted"
    days = 75e6 / 8.5 / 86400
    projection = text.split("## Projected wall time")[1]
    proj = _cells(projection, "| fused PyTorch, float32 | ")
    assert proj[1] == f"{1e6 / 8.5 / 3600:.1f}" and proj[2] == f"{days:.0f}" and proj[3] == f"{days / 1.6:.0f}"
    assert _cells(projection, "| JAX jit + compiled loop | ")[3] == "–"          # no pair measured for it


def test_other_work_withholds_every_verdict(tmp_path):
    text = _report(tmp_path, fixture(others_core1=0.5))
    assert "**Warning: the load shows other work, so this report gives no acceptance verdict.**" in text
    assert "other work took up to 50% of a core during the rounds" in text
    load = _cells(text, "| paths | 1 |")
    assert load[2:] == ["50%", "0%", "50%"]
    accept = text.split("## Acceptance")[1].split("## The training loop")[0]
    assert "**met**" not in accept and "**not met**" not in accept
    assert "**no verdict** (loaded; measured: met)" in accept


def test_a_starved_row_is_load_too(tmp_path):
    """Other work on the measured core itself: the path's CPU/wall falls below 0.9."""
    res = fixture()
    for rnd in res["rounds"]:
        w = rnd["entries"]["fused"]["workers"][0]
        w["cpu"] = 0.5 * w["wall"]
        rnd["entries"]["fused"]["ticks"]["0"][0] = rnd["entries"]["fused"]["ticks"]["0"][1]   # the core was busy
    text = _report(tmp_path, res)
    assert "1 rows got less than 90% of their core (CPU/wall, median over rounds): `fused`" in text
    assert "no acceptance verdict" in text


def _precision(path, verdict, algorithm="cvp_sac"):
    diag = {"qf1_loss": [1.0, 1.0], "reg1_loss": [0.5, 0.25]}
    return {"algorithm": algorithm, "paths": ["fused", path], "config": "cvp_sac defaults with α = 0.001", "seeds": 3,
            "steps": 200, "log_every": 100, "dataset": {"name": "hc", "n_transitions": 1000, "env_id": "HalfCheetah-v5"},
            "runs": {"fused": {"0": {"diagnostics": diag}}, path: {"0": {"diagnostics": diag}}},
            "load_average": [1.0, 1.0, 1.0], "seconds_per_update": {"fused": 0.2, path: 0.1},
            "comparison": {"verdict": verdict, "final_returns": {"fused": [1.0], path: [1.0]},
                           "per_diagnostic": {"qf1_loss": {"passes": verdict == "unchanged", "max_gap_over_bound": 0.5,
                                                           "paired_max_abs_diff": 0.01, "seed_std_mean": 0.1,
                                                           "scale": 1.0}}}}


def test_bf16_targets_where_the_cpu_has_the_units(tmp_path):
    """fused_bf16 runs P in bfloat16 at 200 GFLOP/s (0.01 s): a limit of 100 steps/s; at 50 steps/s, 50%.
    It counts only with an unchanged precision check; then it is 25x the yardstick (50 / 2)."""
    res = fixture(bf16_units=True, bf16_path=True)
    text = _report(tmp_path, res, _precision("fused_bf16", "unchanged"))
    row = _cells(text, "| fused PyTorch, bf16 pseudo pass")
    assert row[1] == "50" and row[7] == "200" and row[8] == "50%"
    accept = text.split("## Acceptance")[1].split("## The training loop")[0]
    assert "`fused_bf16`: 50% of the core's limit on its products" in accept and "target ≥ 40%): **met**" in accept
    assert "`fused_bf16`: 25× the CORL-style CQL yardstick (target ≥ 6×): **met**" in accept
    assert "CQL, bfloat16: no accepted bf16 path with an *unchanged* precision check" in accept
    assert "## bfloat16: is training unchanged? (`fused_bf16`" in text
    # a changed check, or a CQL check, is no evidence for CVP-SAC's path
    for check in (_precision("fused_bf16", "changed"), _precision("fused_bf16", "unchanged", algorithm="cql")):
        accept = _report(tmp_path, res, check).split("## Acceptance")[1].split("## The training loop")[0]
        assert "CVP-SAC, bfloat16: no accepted bf16 path with an *unchanged* precision check" in accept
        assert "`fused`: 4× the CORL-style CQL yardstick (target ≥ 6×): **not met**" in accept


def test_a_file_of_the_old_format_is_refused(tmp_path):
    src = tmp_path / "old.json"
    src.write_text(json.dumps({"benchmarks": []}))
    with pytest.raises(SystemExit, match=r"not a results file of benchmarks/bench\.py"):
        sac_report.main([str(src), "--out", str(tmp_path / "x.md")])
