"""Write reports/bench/README.md from the CVP-SAC benchmark JSON: steps/s of every path (CVP-SAC's
and CQL's), ratios to the CORL-style yardsticks, FLOPs and the roofline, train()'s own rate beside
the bare update's and where its time goes, peak memory with 2M transitions, the projected wall time
of Table 1's CVP-SAC column, and the reduced-precision paths' training-unchanged checks.

Rates come from ``test_interleaved`` (every path timed round by round in one process; median and
best round, ratios taken within a round) when the JSON has it, else from the per-path tests.

    python -m benchmarks.sac_report BENCH.json [--memory MEM.json] [--precision PREC.json ...] [--out FILE]

Every number in the report is computed here from those files.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

LABELS = {
    "corl_cql": "CORL-style CQL (eager, yardstick)",
    "corl_cvp": "CORL-style with the CVP term",
    "faithful": "faithful PyTorch CVP-SAC (`update_path=faithful`)",
    "fused": "fused PyTorch, float32 (`update_path=fused`)",
    "fused_bf16": "fused PyTorch, bf16 pseudo pass (`update_path=fused_bf16`)",
    "bf16": "fused PyTorch, every hidden layer in bf16 (`update_path=bf16`)",
    "jax_scan": "JAX jit + compiled loop, 1 seed (`--framework jax`)",
    "jax_vmap5": "JAX vmap over 5 seeds (`SeedBatch`), per seed-step",
    "cql_faithful": "faithful PyTorch CQL (`regulariser=cql`, `update_path=faithful`)",
    "cql_fused": "fused PyTorch CQL, float32 (`update_path=fused`)",
    "cql_fused_bf16": "fused PyTorch CQL, bf16 sampled-action pass (`update_path=fused_bf16`)",
    "cql_bf16": "fused PyTorch CQL, every hidden layer in bf16 (`update_path=bf16`)",
}
LOOP_LABELS = {"loop_fused": ("fused", "CVP-SAC"), "loop_cql_fused": ("cql_fused", "CQL")}
ORDER = list(LABELS)
TABLE1_UPDATES = 75 * 1_000_000          # Table 1's CVP-SAC column: 15 tasks x 5 seeds x 1M updates
#: the speed targets the report checks (the fastest faithful path of each algorithm)
TARGET_CVP_X_CQL, TARGET_ROOFLINE_PCT, TARGET_CQL_X_CQL = 6.0, 40.0, 3.0
REDUCED = ("fused_bf16", "bf16")


def load_bench(path: Path) -> dict:
    data = json.loads(path.read_text())
    rows = {}
    for b in data["benchmarks"]:
        info = b.get("extra_info", {})
        if info.get("bench") != "sac_update":
            continue
        steps = info["steps_per_round"] * info.get("seeds", 1)
        rows[info["path"]] = {"min_s": b["stats"]["min"], "median_s": b["stats"]["median"],
                              "rounds": b["stats"]["rounds"], "steps_per_round": steps,
                              "rate": steps / b["stats"]["min"], "flops": info.get("flops"),
                              "flops_bf16": info.get("flops_bf16"), "load": info.get("load_average"),
                              "gemm_share": info.get("gemm_time_share")}
    interleaved = next((b["extra_info"] for b in data["benchmarks"]
                        if b.get("extra_info", {}).get("bench") == "sac_update_interleaved"), None)
    return {"rows": rows, "machine": data.get("machine_info", {}), "datetime": data.get("datetime", ""),
            "interleaved": interleaved}


def rates_of(bench: dict) -> dict[str, dict]:
    """path -> {rate, best, x_cql, x_cql_best, x_cvp}: from the interleaved rounds when there are any
    (rate: median round; x_cql: median over rounds of the within-round ratio), else from the per-path
    tests (rate: fastest round; ratios of those rates), which also give the paths the rounds lack."""
    from benchmarks.interleaved import summarise

    rows = bench["rows"]
    cql, cvp = rows.get("corl_cql", {}).get("rate"), rows.get("corl_cvp", {}).get("rate")
    rates = {p: {"rate": r["rate"], "best": r["rate"], "x_cql": r["rate"] / cql if cql else None,
                 "x_cql_best": r["rate"] / cql if cql else None, "x_cvp": r["rate"] / cvp if cvp else None,
                 "interleaved": False} for p, r in rows.items()}
    inter = bench["interleaved"]
    if inter:
        table = summarise(inter, inter["steps_per_round"], "corl_cql")
        by_cvp = summarise(inter, inter["steps_per_round"], "corl_cvp") if "corl_cvp" in inter["seconds"] else {}
        rates.update({p: {"rate": t["median_rate"], "best": t["best_rate"], "x_cql": t["ratio_median"],
                          "x_cql_best": t["ratio_best"], "x_cvp": by_cvp.get(p, {}).get("ratio_median"),
                          "interleaved": True} for p, t in table.items()})
    return rates


def gemm_rate(bench: dict, dtype: str) -> float:
    """FLOP/s of the roofline's matrix product: the interleaved rounds' median, else the per-path test's best."""
    inter = bench["interleaved"]
    if inter and f"gemm_{dtype}" in inter["seconds"]:
        import numpy as np

        return inter["gemm_flops"][f"gemm_{dtype}"] / float(np.median(inter["seconds"][f"gemm_{dtype}"]))
    row = bench["rows"][f"gemm_{dtype}"]
    return row["flops"] / row["min_s"]


def loop_section(bench: dict, rates: dict, cadence: dict) -> list[str]:
    """train()'s own rate (after its set-up, evaluation off) beside the same path's bare update in the
    same rounds, the seconds of each loop phase, and the rate projected to a profile's cadence
    (``cadence``: log_every, checkpoint_every): per update, the update phase's seconds / n, plus the
    log and the loop's bookkeeping ("other": once per stop) / log_every, plus a checkpoint / checkpoint_every."""
    import numpy as np

    from impls.common.training import PHASES

    inter = bench["interleaved"]
    if not inter or not inter.get("loop_phases"):
        return []
    out = ["", "## The training loop beside the bench", "",
           ("`train()` itself (`impls/common/training.py`), evaluation off, timed by its own phase clock from "
            "after its set-up, in the same interleaved rounds as the bare update of the same path. Each round "
            "extends one run by n updates (resuming from the previous round's checkpoint), with one log record "
            "and one checkpoint, the loop's overheads at their most frequent; the last columns project the rate to the quick profile's cadence (a log record "
            f"every {cadence['log_every']} updates, a checkpoint every {cadence['checkpoint_every']}) from "
            "the phases' seconds."), "",
           ("| algorithm, path | n | bare update (steps/s) | train() (steps/s) | train() / bare | "
            + " | ".join(f"{p} (%)" for p in PHASES) + " | train() at the profile's cadence (steps/s) | "
            "that / bare |"), "|---|---|---|---|---|" + "---|" * len(PHASES) + "---|---|"]
    for name, records in inter["loop_phases"].items():
        if not records or name not in LOOP_LABELS:
            continue
        bare_path, algo = LOOP_LABELS[name]
        n = records[0]["n_updates"]
        med = {k: float(np.median([r[k] for r in records])) for k in (*PHASES, "total")}
        loop_rate = n / med["total"]
        per_update = (med["updates"] / n + (med["log"] + med["other"]) / cadence["log_every"]
                      + med["checkpoint"] / cadence["checkpoint_every"])
        bare = rates.get(bare_path, {}).get("rate")
        shares = " | ".join(fmt(100 * med[p] / med["total"], 2) for p in PHASES)
        out.append(f"| {algo}, `{bare_path.removeprefix('cql_')}` | {n} | {fmt(bare)} | {fmt(loop_rate)} | "
                   f"{fmt(loop_rate / bare if bare else None)} | {shares} | {fmt(1 / per_update)} | "
                   f"{fmt(1 / per_update / bare if bare else None)} |")
    out += ["", ("Phases: `updates` is the agent's `train_steps` (sampling, the update, the diagnostics at "
             "each log step); `log` the metrics line; `eval` the evaluation episodes (off here); `checkpoint` "
             "the atomic checkpoint write; `other` the loop's own work between them (divergence check, "
             "progress line). Run files of the D4RL profiles record the same phases (`loop_time_s`).")]
    return out


def _quick_cadence() -> dict:
    """The quick D4RL profile's log and checkpoint cadence (what train()'s overheads are amortised over)."""
    from impls.experiments.d4rl import load_profile

    prof = load_profile("quick")
    return {"log_every": int(prof["log_every"]), "checkpoint_every": int(prof["checkpoint_every"])}


def fmt(x, digits=3):
    if x is None:
        return "–"
    return f"{x:.{digits}g}"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("bench_json", type=Path)
    parser.add_argument("--memory", type=Path)
    parser.add_argument("--precision", type=Path, nargs="*", default=[], help="precision_check JSON files")
    parser.add_argument("--out", type=Path, default=Path("reports/bench/README.md"))
    args = parser.parse_args(argv)
    bench = load_bench(args.bench_json)
    rows = bench["rows"]
    timed = set(rows) | set((bench["interleaved"] or {}).get("seconds", {}))
    missing = [p for p in ("corl_cql", "gemm_float32", "gemm_bfloat16") if p not in timed]
    if missing:
        raise SystemExit(f"{args.bench_json} lacks the benchmarks {missing}; run nox -s bench")
    rates = rates_of(bench)
    gemm32, gemm16 = gemm_rate(bench, "float32"), gemm_rate(bench, "bfloat16")
    gemm_jax = (rows["gemm_jax_float32"]["flops"] / rows["gemm_jax_float32"]["min_s"]
                if "gemm_jax_float32" in rows else gemm32)
    cpu = bench["machine"].get("cpu", {})
    inter = bench["interleaved"]
    loads = inter["load_average"] if inter else [r["load"][0] for r in rows.values() if r.get("load")]
    how = (f"rate = updates per round / the median of {inter['rounds']} rounds in which every path ran once, "
           "the order rotated each round (`test_interleaved`); the ratios are the median over rounds of the "
           "ratio within a round, so a change of load between rounds hits both sides of it; best = the "
           "fastest round" if inter else "rate = updates per round / fastest round, each path timed on its "
           "own one after another (no interleaved rounds in this file: the ratios move with the load)")
    out = ["# CVP-SAC and CQL update speed", "",
           (f"Generated by `benchmarks/sac_report.py` from `{args.bench_json.name}` ({bench['datetime']}; "
            f"{cpu.get('brand_raw', 'unknown CPU')}, {cpu.get('count', '?')} logical cores, **one thread per path**; "
            f"1-minute load average during the run {min(loads):.1f}–{max(loads):.1f}: the machine is shared, so absolute "
            "rates are lower than on an idle machine and only the ratios, measured side by side in one pytest "
            "run, carry over). Halfcheetah shapes (observation 17, action 6), the paper's networks (3 × 256 "
            f"actor and twin critics), batch 256, n = 10 pseudo actions per state; {how}."), "",
           "## Update steps per second", "",
           ("| path | steps/s | best round (steps/s) | × CORL CQL | × CORL CQL, best rounds | × CORL CVP | "
            "GFLOP / update | achieved GFLOP/s | roofline steps/s | % of roofline | time in matrix products (%) |"),
           "|---|---|---|---|---|---|---|---|---|---|---|"]
    roofline = {}
    for p in ORDER:
        if p not in rates:
            continue
        r, row = rates[p], rows.get(p, {})
        flops = row.get("flops") if p != "jax_vmap5" else rows.get("jax_scan", {}).get("flops")
        achieved = flops * r["rate"] / 1e9 if flops else None
        if flops and row.get("flops_bf16"):
            floor_s = (flops - row["flops_bf16"]) / gemm32 + row["flops_bf16"] / gemm16
        elif flops:
            floor_s = flops / (gemm_jax if p.startswith("jax") else gemm32)
        else:
            floor_s = None
        roof = 1 / floor_s if floor_s else None
        roofline[p] = 100 * r["rate"] / roof if roof else None
        mark = "" if r["interleaved"] or not inter else " (own test, not interleaved)"
        out.append(f"| {LABELS[p]}{mark} | {fmt(r['rate'])} | {fmt(r['best'])} | {fmt(r['x_cql'])} | {fmt(r['x_cql_best'])} | "
                   f"{fmt(r['x_cvp'])} | {fmt(flops / 1e9 if flops else None)} | "
                   f"{fmt(achieved)} | {fmt(roof)} | {fmt(roofline[p], 2)} | "
                   f"{fmt(100 * row['gemm_share'] if row.get('gemm_share') is not None else None, 2)} |")
    out += ["", (f"Measured matrix-product rate (one (2, 5120, 256) × (2, 256, 256) batched product, the "
             f"pseudo pass's hidden layer): float32 **{gemm32 / 1e9:.1f} GFLOP/s**, bfloat16 "
             f"**{gemm16 / 1e9:.1f} GFLOP/s** ({gemm16 / gemm32:.1f}× float32: above 1 only where the CPU has bfloat16 matrix units, e.g. AMX); the same product in XLA, float32: "
             f"**{gemm_jax / 1e9:.1f} GFLOP/s** (the jax rows' roofline)."), "",
            ("FLOPs are counted, not guessed: torch paths with `torch.utils.flop_counter`'s formulas over one "
             "update, per dtype (matrix products: 2·m·n·k each, forward and backward); the JAX path by XLA's cost analysis "
             "of the compiled update (which also counts elementwise operations, hence slightly more). "
             "The roofline is the time the update's matrix products would take at the measured rates "
             "(the bf16 paths: the products that run in bfloat16, counted by dtype, at the bfloat16 rate, the rest at "
             "float32's). "
             "The last column is the share of one update's self CPU time (torch.profiler) spent in matrix-product "
             "kernels (mm, bmm, addmm, baddbmm, oneDNN linear): the rest is what bounds a path beyond the "
             "roofline (elementwise kernels such as ReLU and its backward, dtype conversions, copies, the "
             "optimisers, dispatch).")]
    over = [p for p, pct in roofline.items() if pct is not None and pct > 100]
    if over:
        out += ["", (f"Above 100% of the roofline ({', '.join(f'`{p}`' for p in over)}): the path ran its products "
                 "faster than the benchmark's batched product runs in that dtype, so that product's rate is not "
                 "what bounds it here (on a CPU without bfloat16 units the bfloat16 products go through "
                 "conversion kernels whose speed depends on the shapes), and the percentage says nothing "
                 "about its headroom.")]
    if "fused_bf16" in rows and rows["fused_bf16"].get("flops_bf16"):
        r = rows["fused_bf16"]
        share = r["flops_bf16"] / r["flops"]
        out += ["", (f"The pseudo-data pass's hidden layers are {100 * share:.0f}% of an update's FLOPs "
                 f"({r['flops_bf16'] / 1e9:.2f} of {r['flops'] / 1e9:.2f} GFLOP).")]
    checks = [json.loads(p.read_text()) for p in args.precision if p.exists()]
    verdicts = {}                                  # (algorithm, reduced path) -> every check's verdict
    for pc in checks:
        key = (pc.get("algorithm", "cvp_sac"), pc.get("paths", ["fused", "fused_bf16"])[1])
        verdicts.setdefault(key, []).append(pc["comparison"]["verdict"])

    def fastest(algorithm: str, prefix: str) -> tuple[str | None, list[str]]:
        """The fastest faithful path of an algorithm: a reduced-precision one counts only where every
        precision check of it says unchanged. Also the reduced paths left out for want of that."""
        evidenced = [p for p in REDUCED if verdicts.get((algorithm, p))
                     and all(v == "unchanged" for v in verdicts[(algorithm, p)])]
        pool = [prefix + p for p in ("faithful", "fused", *evidenced)] + (["jax_scan"] if not prefix else [])
        pool = [p for p in pool if p in rates]
        unproven = [prefix + p for p in REDUCED if prefix + p in rates and p not in evidenced]
        return (max(pool, key=lambda p: rates[p]["rate"]) if pool else None), unproven

    def verdict(ok: bool) -> str:
        return "met" if ok else "not met"

    best, unproven = fastest("cvp_sac", "")
    cql_best, cql_unproven = fastest("cql", "cql_")
    x, roof = rates[best]["x_cql"], roofline.get(best)
    out += ["", "## Acceptance", "",
            (f"Fastest faithful CVP-SAC path in this run: **{LABELS[best]}** at {x:.2f}× the CORL-style CQL "
             f"yardstick (target ≥ {TARGET_CVP_X_CQL:g}×: **{verdict(x >= TARGET_CVP_X_CQL)}**; best rounds "
             f"{rates[best]['x_cql_best']:.2f}×) and {fmt(roof, 2)}% of its roofline (target ≥ "
             f"{TARGET_ROOFLINE_PCT:g}%: **{verdict(roof is not None and roof >= TARGET_ROOFLINE_PCT)}**)"
             + (f"; {rates[best]['x_cvp']:.2f}× the CORL-style CVP update." if rates[best].get("x_cvp") else "."))]
    if cql_best:
        xc = rates[cql_best]["x_cql"]
        out += ["", (f"Fastest faithful CQL path: **{LABELS[cql_best]}** at {xc:.2f}× the yardstick (target ≥ "
                     f"{TARGET_CQL_X_CQL:g}×: **{verdict(xc >= TARGET_CQL_X_CQL)}**).")]
    left_out = unproven + cql_unproven
    out += ["", ("A reduced-precision path is a candidate only where every precision check of it below (for its "
                 "algorithm) says *unchanged*"
                 + (f"; left out for want of that evidence: {', '.join(f'`{p}`' for p in left_out)}." if left_out
                    else "."))]
    cadence = _quick_cadence()
    out += loop_section(bench, rates, cadence)

    out += ["", "## Projected wall time of Table 1's CVP-SAC column", "",
            ("75 runs (15 tasks × 5 seeds) × 1M updates, at this run's rates, one thread per run (evaluation "
             "episodes not included):"), "", ("| path | one run (h) | 75 runs, one at a time (days) | 75 runs, 2 at a "
             "time on 2 cores (days) |"), "|---|---|---|---|"]
    for p in ORDER:
        if p not in rates:
            continue
        rate = rates[p]["rate"]
        run_h = 1e6 / rate / 3600
        total_d = TABLE1_UPDATES / rate / 86400
        out.append(f"| {LABELS[p]} | {run_h:.1f} | {total_d:.0f} | {total_d / 2:.0f} |")
    out += ["", ("No GPU was lent to the session that generated this file, so there are no GPU rows "
             "(the bench runs without one; `SeedBatch` is the path meant for a GPU).")]

    if args.memory and args.memory.exists():
        mem = json.loads(args.memory.read_text())["results"]
        n = mem[0]["transitions"]
        out += ["", f"## Peak memory with {n:,} transitions", "",
                ("Each path in its own process (`benchmarks/memory.py`): peak resident set after building the "
                 "dataset and agent and running 3 updates; the baseline is the process after importing the "
                 "framework."), "", "| path | dataset arrays (MB) | baseline (MB) | peak (MB) | peak − baseline (MB) |",
                "|---|---|---|---|---|"]
        for m in mem:
            out.append(f"| {LABELS.get(m['path'], m['path'])} | {m['dataset_arrays_mb']:.0f} | {m['baseline_mb']:.0f} | "
                       f"{m['peak_mb']:.0f} | {m['peak_minus_baseline_mb']:.0f} |")

    for pc in checks:
        comp = pc["comparison"]
        ref, reduced = pc.get("paths", ["fused", "fused_bf16"])
        term = "the prior term" if pc.get("algorithm", "cvp_sac") == "cvp_sac" else "the CQL term"
        rounded = (f"{term} (the only one computed in bfloat16)" if reduced == "fused_bf16" else
                   f"{term} (every hidden layer, the Bellman term's included, is bfloat16 in this path)")
        out += ["", f"## bfloat16: is training unchanged? (`{reduced}`, {pc['config'].split(' with ')[-1]})", "",
                (f"`benchmarks/precision_check.py`: dataset `{pc['dataset']['name']}` ({pc['dataset']['n_transitions']:,} "
                 f"transitions from uniform-random episodes in MuJoCo {pc['dataset']['env_id']}, made on the fly), "
                 f"{pc['config']}, {pc['seeds']} seeds × {pc['steps']} updates for each of `{ref}` (float32) and "
                 f"`{reduced}`, Appendix H diagnostics every {pc['log_every']} updates. Test per diagnostic, at "
                 "every logged step after the first: |mean_fp32 − mean_bf16| over seeds ≤ 4 standard errors of the "
                 "difference + 2% of the diagnostic's scale. Same seed = same batches and noise, so the paired "
                 "difference is rounding alone; it is shown next to the seed-to-seed spread."), "",
                "| diagnostic | passes | max gap / bound | paired max abs diff | seed-to-seed std | scale |",
                "|---|---|---|---|---|---|"]
        for k, v in comp["per_diagnostic"].items():
            out.append(f"| {k} | {'yes' if v['passes'] else '**no**'} | {v['max_gap_over_bound']:.3f} | "
                       f"{v['paired_max_abs_diff']:.3g} | {v['seed_std_mean']:.3g} | {v['scale']:.3g} |")
        fp32_runs = pc["runs"][ref].values()
        share = [r / (b + r) for run in fp32_runs
                 for b, r in zip(run["diagnostics"]["qf1_loss"], run["diagnostics"]["reg1_loss"])]
        out += ["", (f"Reach of this check: with the config's α {rounded} "
                 f"is {100 * min(share):.2g}–{100 * max(share):.2g}% of critic 1's loss over these runs"
                 + (" (Table 4's α range from 1e-5 to 0.1; `--alpha` sets it)." if term == "the prior term" else "."))]
        fr = comp["final_returns"]
        out += ["", "Final deterministic-policy return, one episode per seed: " +
                "; ".join(f"{p}: " + ", ".join(f"{x:.1f}" for x in v) for p, v in fr.items()) + ".", "",
                (f"Verdict: **{comp['verdict']}** (load average {pc['load_average'][0]:.1f} during the check; "
                 f"seconds per update {', '.join(f'{p} {s:.2f}' for p, s in pc['seconds_per_update'].items())}).")]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(out) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
