"""benchmarks/sac_report.py computes the bench table from the JSON (ratios, FLOP rates, roofline,
projected wall time), checked on a synthetic benchmark file against hand computations."""

from __future__ import annotations

import json
from pathlib import Path

from benchmarks import sac_report


def _bench(path, min_s, steps, **info):
    return {"stats": {"min": min_s, "median": min_s, "rounds": 3},
            "extra_info": {"bench": "sac_update", "path": path, "steps_per_round": steps,
                           "load_average": [2.0, 2.0, 2.0], **info}}


def test_report_numbers_are_computed_from_the_json(tmp_path):
    data = {"datetime": "today", "machine_info": {"cpu": {"brand_raw": "CPU", "count": 2}}, "benchmarks": [
        _bench("corl_cql", 2.0, 4, flops=10e9),                 # 2 steps/s
        _bench("corl_cvp", 1.0, 3, flops=8e9),                  # 3 steps/s
        _bench("fused_bf16", 0.5, 6, flops=10e9, flops_bf16=8e9, gemm_time_share=0.25),   # 12 steps/s
        _bench("gemm_float32", 1.0, 1, flops=100e9),            # 100 GFLOP/s
        _bench("gemm_bfloat16", 1.0, 1, flops=800e9),           # 800 GFLOP/s
        {"stats": {"min": 1.0, "median": 1.0, "rounds": 1}, "extra_info": {"framework": "torch", "n": 100}},
    ]}
    src = tmp_path / "b.json"
    src.write_text(json.dumps(data))
    out = tmp_path / "README.md"
    precision = tmp_path / "precision_check.json"
    precision.write_text(json.dumps(_precision("fused_bf16", "unchanged")))
    assert sac_report.main([str(src), "--precision", str(precision), "--out", str(out)]) == 0
    text = out.read_text()
    row = next(line for line in text.splitlines() if line.startswith("| fused PyTorch, bf16"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1] == "12" and cells[3] == "6" and cells[5] == "4"          # steps/s, x CQL, x CVP
    assert cells[6] == "10" and cells[7] == "120"                          # GFLOP/update, achieved GFLOP/s
    # roofline: 2 GFLOP at 100 GFLOP/s + 8 GFLOP at 800 GFLOP/s = 0.03 s -> 33.3 steps/s; 12 / 33.3 = 36%
    assert cells[8] == "33.3" and cells[9] == "36" and cells[10] == "25"
    assert "at 6.00× the CORL-style CQL yardstick (target ≥ 6×: **met**" in text
    assert "36% of its roofline (target ≥ 40%: **not met**)" in text
    assert "4.00× the CORL-style CVP update." in text
    assert "each path timed on its own one after another" in text          # no interleaved rounds in this file
    proj = next(line for line in text.splitlines() if line.startswith("| fused PyTorch, bf16") and "|" in line
                and line.count("|") == 5)
    run_h = 1e6 / 12 / 3600
    assert proj.split("|")[2].strip() == f"{run_h:.1f}"
    assert "float32 **100.0 GFLOP/s**, bfloat16 **800.0 GFLOP/s**" in text


def _precision(path, verdict):
    diag = {"qf1_loss": [1.0, 1.0], "reg1_loss": [0.5, 0.25]}
    return {"paths": ["fused", path], "config": "cvp_sac defaults (3x256) with α = 0.001", "seeds": 3, "steps": 200,
            "log_every": 100, "dataset": {"name": "hc", "n_transitions": 1000, "env_id": "HalfCheetah-v5"},
            "runs": {"fused": {"0": {"diagnostics": diag}}, path: {"0": {"diagnostics": diag}}},
            "load_average": [1.0, 1.0, 1.0], "seconds_per_update": {"fused": 0.2, path: 0.1},
            "comparison": {"verdict": verdict, "final_returns": {"fused": [1.0], path: [1.0]},
                           "per_diagnostic": {"qf1_loss": {"passes": verdict == "unchanged", "max_gap_over_bound": 0.5,
                                                           "paired_max_abs_diff": 0.01, "seed_std_mean": 0.1,
                                                           "scale": 1.0}}}}


def test_a_reduced_precision_path_counts_only_with_unchanged_evidence(tmp_path):
    """The acceptance line picks the fastest path among faithful, fused, jax and those bf16 paths
    whose every precision check says unchanged: a faster bf16 path without it is left out."""
    data = {"datetime": "today", "machine_info": {"cpu": {"brand_raw": "CPU", "count": 2}}, "benchmarks": [
        _bench("corl_cql", 1.0, 2, flops=10e9),                 # 2 steps/s
        _bench("corl_cvp", 1.0, 3, flops=8e9),                  # 3 steps/s
        _bench("fused", 1.0, 4, flops=10e9),                    # 4 steps/s
        _bench("fused_bf16", 1.0, 8, flops=10e9, flops_bf16=8e9),   # 8 steps/s
        _bench("bf16", 1.0, 12, flops=10e9, flops_bf16=9.9e9),      # 12 steps/s
        _bench("gemm_float32", 1.0, 1, flops=100e9),
        _bench("gemm_bfloat16", 1.0, 1, flops=800e9),
    ]}
    src = tmp_path / "b.json"
    src.write_text(json.dumps(data))
    checks = {"fused_bf16": "unchanged", "bf16": "changed"}
    files = []
    for path, verdict in checks.items():
        files.append(tmp_path / f"precision_{path}.json")
        files[-1].write_text(json.dumps(_precision(path, verdict)))
    out = tmp_path / "README.md"
    assert sac_report.main([str(src), "--precision", *map(str, files), "--out", str(out)]) == 0
    text = out.read_text()
    assert "Fastest faithful CVP-SAC path in this run: **fused PyTorch, bf16 pseudo pass" in text
    assert "4.00× the CORL" in text
    assert "left out for want of that evidence: `bf16`" in text
    assert "## bfloat16: is training unchanged? (`bf16`" in text and "every hidden layer" in text
    # with no precision file at all, only the float32 paths compete
    assert sac_report.main([str(src), "--out", str(out)]) == 0
    assert "**fused PyTorch, float32 (`update_path=fused`)** at 2.00×" in out.read_text()


def _precision_for(algorithm, path, verdict):
    return {**_precision(path, verdict), "algorithm": algorithm}


def test_cql_reduced_paths_need_cql_evidence(tmp_path):
    """A CVP-SAC precision check is no evidence for CQL's reduced path of the same name."""
    data = {"datetime": "today", "machine_info": {"cpu": {"brand_raw": "CPU", "count": 2}}, "benchmarks": [
        _bench("corl_cql", 1.0, 2, flops=10e9),                 # 2 steps/s
        _bench("fused", 1.0, 4, flops=10e9),
        _bench("cql_faithful", 1.0, 3, flops=10e9),             # 3 steps/s: 1.5x
        _bench("cql_fused", 1.0, 4, flops=10e9),                # 4 steps/s: 2x
        _bench("cql_bf16", 1.0, 8, flops=10e9, flops_bf16=9e9),   # 8 steps/s: 4x
        _bench("gemm_float32", 1.0, 1, flops=100e9),
        _bench("gemm_bfloat16", 1.0, 1, flops=800e9),
    ]}
    src = tmp_path / "b.json"
    src.write_text(json.dumps(data))
    out = tmp_path / "README.md"
    sac_check = tmp_path / "p_sac.json"
    sac_check.write_text(json.dumps(_precision_for("cvp_sac", "bf16", "unchanged")))
    assert sac_report.main([str(src), "--precision", str(sac_check), "--out", str(out)]) == 0
    text = out.read_text()
    assert ("Fastest faithful CQL path: **fused PyTorch CQL, float32 (`update_path=fused`)** at 2.00× the yardstick "
            "(target ≥ 3×: **not met**)") in text
    assert "`cql_bf16`" in text.split("left out for want of that evidence:")[1].splitlines()[0]
    cql_check = tmp_path / "p_cql.json"
    cql_check.write_text(json.dumps(_precision_for("cql", "bf16", "unchanged")))
    assert sac_report.main([str(src), "--precision", str(sac_check), str(cql_check), "--out", str(out)]) == 0
    assert ("**fused PyTorch CQL, every hidden layer in bf16 (`update_path=bf16`)** at 4.00× the yardstick "
            "(target ≥ 3×: **met**)") in out.read_text()


def test_interleave_rotates_the_order_and_times_every_entry():
    from benchmarks.interleaved import interleave

    now = [0.0]
    cost = {"a": 1.0, "b": 2.0, "c": 4.0}
    calls = []

    def entry(name):
        def run():
            calls.append(name)
            now[0] += cost[name]
        return run

    loads = iter([1.5, 2.5, 3.5])
    times = interleave({k: entry(k) for k in cost}, rounds=3, warmup_rounds=1, clock=lambda: now[0],
                       load=lambda: (next(loads), 0.0, 0.0))
    assert calls[:3] == ["a", "b", "c"]                             # the warm-up round, untimed
    assert times["order"] == [["a", "b", "c"], ["b", "c", "a"], ["c", "a", "b"]]
    assert calls[3:] == ["a", "b", "c", "b", "c", "a", "c", "a", "b"]
    assert times["seconds"] == {"a": [1.0] * 3, "b": [2.0] * 3, "c": [4.0] * 3}
    assert times["load_average"] == [1.5, 2.5, 3.5]


def test_summarise_takes_ratios_within_a_round():
    """Round 2 runs at half speed for everyone (load): the within-round ratio is 2 in both rounds,
    though the path's median rate over the yardstick's median rate would say otherwise."""
    from benchmarks.interleaved import summarise

    times = {"seconds": {"yard": [1.0, 2.0, 2.0], "fast": [0.5, 1.0, 1.0]}}
    table = summarise(times, {"yard": 2, "fast": 2}, "yard")
    assert table["yard"]["ratio_median"] == 1.0
    assert table["fast"]["median_rate"] == 2.0 and table["fast"]["best_rate"] == 4.0
    assert table["fast"]["ratio_median"] == 2.0 and table["fast"]["ratio_best"] == 2.0
    import pytest

    with pytest.raises(ValueError, match="yardstick 'cql' was not timed"):
        summarise(times, {"yard": 2, "fast": 2}, "cql")


def test_report_leads_with_the_interleaved_rounds_and_the_loop(tmp_path):
    import yaml

    rounds = {"corl_cql": [1.0, 2.0, 1.0], "corl_cvp": [1.0, 2.0, 1.0], "fused": [0.5, 1.0, 0.25],
              "cql_fused": [1.0, 2.0, 1.0], "gemm_float32": [1.0, 1.0, 1.0], "gemm_bfloat16": [0.5, 0.5, 0.5],
              "loop_fused": [9.0, 9.0, 9.0]}
    # the loop's phase seconds per round (time_s), the update phase 2, 3, 4 s: median total 6 s
    loop = [{"n_updates": 10, "updates": u, "log": 0.5, "eval": 0.0, "checkpoint": 2.0, "other": 0.5,
             "total": 3.0 + u} for u in (2.0, 3.0, 4.0)]
    data = {"datetime": "today", "machine_info": {"cpu": {"brand_raw": "CPU", "count": 2}}, "benchmarks": [
        _bench("corl_cql", 9.0, 2, flops=10e9),
        _bench("fused", 9.0, 2, flops=10e9, gemm_time_share=0.5),
        _bench("gemm_float32", 9.0, 1, flops=100e9),
        _bench("gemm_bfloat16", 9.0, 1, flops=800e9),
        {"stats": {"min": 1.0, "median": 1.0, "rounds": 1},
         "extra_info": {"bench": "sac_update_interleaved", "rounds": 3, "seconds": rounds,
                        "load_average": [1.0, 4.0, 2.0], "order": [], "gemm_flops": {"gemm_float32": 100e9,
                                                                                    "gemm_bfloat16": 400e9},
                        "steps_per_round": {k: (1 if k.startswith("gemm") else 2) for k in rounds},
                        "loop_phases": {"loop_fused": loop}}}]}
    src = tmp_path / "b.json"
    src.write_text(json.dumps(data))
    out = tmp_path / "README.md"
    assert sac_report.main([str(src), "--out", str(out)]) == 0
    text = out.read_text()
    assert "load average during the run 1.0–4.0" in text and "the median of 3 rounds" in text
    row = next(line for line in text.splitlines() if line.startswith("| fused PyTorch, float32"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    # fused rates 4, 2, 8 steps/s: median 4, best 8; within-round ratios 2, 2, 4: median 2; best 8 / best 2 = 4
    assert cells[1] == "4" and cells[2] == "8" and cells[3] == "2" and cells[4] == "4"
    # roofline from the rounds' GEMM rate (100 GFLOP / 1 s): 10 GFLOP -> 10 steps/s; 4 / 10 = 40%
    assert cells[8] == "10" and cells[9] == "40"
    assert "40% of its roofline (target ≥ 40%: **met**)" in text
    loop_row = next(line for line in text.splitlines() if line.startswith("| CVP-SAC, `fused`"))
    lc = [c.strip() for c in loop_row.strip("|").split("|")]
    # train(): median total 6 s for 10 updates -> 1.67 steps/s; / bare 4 -> 0.417
    assert lc[1] == "10" and lc[2] == "4" and lc[3] == "1.67" and lc[4] == "0.417"
    cad = yaml.safe_load((Path(__file__).resolve().parents[1] / "impls/experiments/configs/d4rl/quick.yaml").read_text())
    per_update = 3.0 / 10 + (0.5 + 0.5) / cad["log_every"] + 2.0 / cad["checkpoint_every"]
    assert lc[-2] == f"{1 / per_update:.3g}" and lc[-1] == f"{1 / per_update / 4:.3g}"


def test_a_path_above_its_roofline_is_called_out(tmp_path):
    """A bf16 product slower than the path that uses it (no bfloat16 units) puts the path above 100%."""
    data = {"datetime": "today", "machine_info": {"cpu": {"brand_raw": "CPU", "count": 2}}, "benchmarks": [
        _bench("corl_cql", 1.0, 1, flops=10e9),
        _bench("fused", 1.0, 2, flops=10e9),
        _bench("bf16", 1.0, 1, flops=10e9, flops_bf16=9e9),     # 9 GFLOP at 1 GFLOP/s: roofline 1/9.01 steps/s
        _bench("gemm_float32", 1.0, 1, flops=1000e9),
        _bench("gemm_bfloat16", 1.0, 1, flops=1e9),
    ]}
    src = tmp_path / "b.json"
    src.write_text(json.dumps(data))
    out = tmp_path / "README.md"
    assert sac_report.main([str(src), "--out", str(out)]) == 0
    text = out.read_text()
    assert "Above 100% of the roofline (`bf16`)" in text
    data["benchmarks"][-1] = _bench("gemm_bfloat16", 1.0, 1, flops=1000e9)
    src.write_text(json.dumps(data))
    assert sac_report.main([str(src), "--out", str(out)]) == 0
    assert "Above 100% of the roofline" not in out.read_text()
