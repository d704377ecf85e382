"""benchmarks/sac_report.py computes the bench table from the JSON (ratios, FLOP rates, roofline,
projected wall time), checked on a synthetic benchmark file against hand computations."""

from __future__ import annotations

import json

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
    assert cells[1] == "12" and cells[2] == "6" and cells[3] == "4"          # steps/s, x CQL, x CVP
    assert cells[4] == "10" and cells[5] == "120"                          # GFLOP/update, achieved GFLOP/s
    # roofline: 2 GFLOP at 100 GFLOP/s + 8 GFLOP at 800 GFLOP/s = 0.03 s -> 33.3 steps/s; 12 / 33.3 = 36%
    assert cells[6] == "33.3" and cells[7] == "36" and cells[8] == "25"
    assert "at 6.00× the CORL-style CQL yardstick (target ≥ 5×: **met**)" in text
    assert "4.00× the CORL-style CVP update (target ≥ 4×: **met**)" in text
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
    assert "Fastest faithful path in this run: **fused PyTorch, bf16 pseudo pass" in text and "4.00× the CORL" in text
    assert "left out for want of that evidence: `bf16`" in text
    assert "## bfloat16: is training unchanged? (`bf16`" in text and "every hidden layer" in text
    # with no precision file at all, only the float32 paths compete
    assert sac_report.main([str(src), "--out", str(out)]) == 0
    assert "**fused PyTorch, float32 (`update_path=fused`)** at 2.00×" in out.read_text()
