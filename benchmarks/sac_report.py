"""Write reports/bench/README.md from the bench's results JSON (benchmarks/bench.py): the machine and
its load, every row's core and CPU/wall (refused rows shown and left out of every verdict), update
rates, ratios to the CORL-style yardsticks, each path's share of its core's matrix-product limit,
that limit per product and library, parallel efficiency, the targets' verdicts, train()'s rate
beside the bare update's, projected wall time of Table 1's CVP-SAC column, peak memory and the
reduced-precision paths' training-unchanged checks.

    python -m benchmarks.sac_report RESULTS.json [--memory MEM.json] [--precision PREC.json ...] [--out FILE]

Every number in the report is computed here from those files (:func:`analyse`, then :func:`render`).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

from benchmarks import pinned

SCHEMA = "cvp-bench/2"
TABLE1_UPDATES = 75 * 1_000_000          # Table 1's CVP-SAC column: 15 tasks x 5 seeds x 1M updates
#: the targets (issue 35): shares of the core's limit in %, the bf16 speed-up, train() against the bare update
TARGET_F32_SHARE, MOONSHOT_F32_SHARE = 80.0, 90.0
TARGET_BF16_SHARE = 40.0
TARGET_CVP_X_CQL = 6.0
TARGET_LOOP_PCT = 90.0
#: a path whose process got less than this share of its core (CPU/wall, median over rounds) shared it with other work
HAD_ITS_CORE = 0.9
REDUCED = ("fused_bf16", "bf16")
LIBRARY_NAMES = {"torch": "torch", "numpy": "numpy", "jax": "XLA"}
ALGORITHM_NAMES = {"cvp_sac": "CVP-SAC", "cql": "CQL"}


def fmt(x, digits=3):
    if x is None:
        return "–"
    return f"{x:.{digits}g}"


def pct(x):
    """A percentage: whole numbers from 10% up, two significant digits below."""
    if x is None:
        return "–"
    return f"{x:.0f}%" if abs(x) >= 10 else f"{x:.2g}%"


def median(xs):
    xs = [x for x in xs if x is not None]
    return statistics.median(xs) if xs else None


# ---------------------------------------------------------------------------------------- analysis

def product_flops(p) -> float:
    return 2.0 * p[1] * p[2] * p[3] * p[4]


def _rounds_of(rounds: list[dict], name: str, i: int = 0) -> list[dict]:
    return [r["entries"][name]["workers"][i] for r in rounds if name in r["entries"]]


def _row(rounds, name, spec) -> dict:
    wr = _rounds_of(rounds, name)
    status = pinned.row_status(wr, spec["workers"][0]["cores"])
    steps = [w["extra"].get("steps", 1) for w in wr]
    rates = [s / w["wall"] for s, w in zip(steps, wr)]
    info = spec["workers"][0]["ready"]["info"]
    return {**status, "name": name, "label": spec["label"], "role": spec["role"], "algorithm": spec["algorithm"],
            "info": info, "rates": rates, "rate": median(rates), "best": max(rates) if rates else None,
            "threads_seen": max((w["n_threads"] for w in wr), default=None), "rounds": len(wr),
            "wall_s": sum(w["wall"] for w in wr), "cpu_s": sum(w["cpu"] for w in wr)}


def gemm_rates(rounds, name, info) -> list[dict]:
    """Per round: {product key: FLOP/s} of one library's worker."""
    out = []
    for w in _rounds_of(rounds, name):
        out.append({tuple(p): product_flops(p) * reps / s
                    for p, reps, s in zip(info["products"], info["reps"], w["extra"]["seconds"])})
    return out


def analyse(res: dict) -> dict:
    """Every figure of the report, from the results JSON."""
    if res.get("schema") != SCHEMA:
        raise SystemExit(f"not a results file of benchmarks/bench.py (schema {res.get('schema')!r}, expected "
                         f"{SCHEMA!r}); run nox -s bench")
    rounds = res["rounds"]
    rows = {name: _row(rounds, name, spec) for name, spec in res["entries"].items()}
    n_rounds = len(rounds)
    # the core's limit: per round and product, the best accepted library
    gemm = {n: r for n, r in rows.items() if r["role"] == "gemm"}
    per_lib = {n: gemm_rates(rounds, n, r["info"]) for n, r in gemm.items()}
    best = [{} for _ in range(n_rounds)]
    for n, per_round in per_lib.items():
        if not rows[n]["accepted"]:
            continue
        for i, rates in enumerate(per_round):
            for key, rate in rates.items():
                if rate > best[i].get(key, 0.0):
                    best[i][key] = rate
    products = {}
    for n, per_round in per_lib.items():
        lib = rows[n]["info"]["library"]
        for key in per_round[0] if per_round else []:
            d = products.setdefault(key, {"flops": product_flops(key), "libraries": {}})
            d["libraries"][lib] = {"rate": median([pr[key] for pr in per_round]), "accepted": rows[n]["accepted"]}
    for key, d in products.items():
        d["best"] = median([b.get(key) for b in best])
    # every update path: FLOPs, the limit and its share of it, the ratios to the yardsticks
    yard = {y: rows[y]["rates"] for y in ("corl_cql", "corl_cvp") if y in rows and rows[y]["accepted"]}
    for row in rows.values():
        info = row["info"]
        if row["role"] in ("gemm", "loop") or "products" not in info:
            continue
        per = info.get("products_steps", 1)
        row["flops"] = sum(product_flops(p) * p[7] for p in info["products"]) / per
        row["flops_bf16"] = sum(product_flops(p) * p[7] for p in info["products"] if p[0] == "bfloat16") / per
        floors = []
        for i in range(n_rounds):
            rates = [best[i].get(tuple(p[:7])) for p in info["products"]]
            floors.append(None if any(r is None for r in rates) else
                          sum(product_flops(p) * p[7] / r for p, r in zip(info["products"], rates)) / per)
        shares = [100 * rate * f if f else None for rate, f in zip(row["rates"], floors)]
        row["share"] = median(shares)
        floor = median(floors)
        row["limit_gflops"] = row["flops"] / floor / 1e9 if floor else None
        row["achieved_gflops"] = row["flops"] * row["rate"] / 1e9 if row["rate"] else None
        for y, yr in yard.items():
            row[f"x_{y}"] = median([a / b for a, b in zip(row["rates"], yr)])
        if "corl_cql" in yard:
            row["x_corl_cql_best"] = row["best"] / max(yard["corl_cql"])
    load = _load(res, rows)
    return {"rows": rows, "products": products, "load": load, "parallel": _parallel(res),
            "loops": _loops(res, rows)}


def _load(res, rows) -> dict:
    """Other work during the measurement: /proc/stat's per-core busy share beyond our workers', and the
    rows that did not get their whole core."""
    hz = res["load"].get("clock_ticks_per_s", 100)
    main = pinned.load_summary(res["rounds"], hz)
    par = res.get("parallel", {})
    par_sum = pinned.load_summary(par["rounds"], hz) if par.get("rounds") else None
    warnings = []
    for label, summ in (("the rounds", main), ("the parallel rounds", par_sum)):
        if summ and not summ["quiet"]:
            busy = ", ".join(f"core {c} {100 * v['others']:.0f}%" for c, v in summ["per_core"].items())
            warnings.append(f"other work took up to {100 * summ['others_max']:.0f}% of a core during {label} "
                            f"(above {100 * pinned.QUIET_OTHERS:.0f}%: {busy})")
    starved = [n for n, r in rows.items() if r["role"] != "loop" and r["accepted"]
               and r["cpu_over_wall_median"] is not None and r["cpu_over_wall_median"] < HAD_ITS_CORE]
    if starved:
        warnings.append(f"{len(starved)} rows got less than {100 * HAD_ITS_CORE:.0f}% of their core (CPU/wall, median "
                        f"over rounds): {', '.join(f'`{n}`' for n in starved)}")
    if res.get("mode") == "smoke":
        warnings.append("a smoke run (tiny networks, short rounds): it checks the machinery, its numbers mean nothing")
    return {"main": main, "parallel": par_sum, "warnings": warnings, "quiet": not warnings,
            "loadavg_rounds": [r["loadavg"][0] for r in res["rounds"]]}


def _parallel(res) -> dict | None:
    par = res.get("parallel") or {}
    if not par.get("rounds"):
        return {"skipped": par.get("skipped", "not measured")} if par else None
    out = {}
    for path in par["paths"]:
        ones = _rounds_of(par["rounds"], f"{path}:one")
        one = [w["extra"]["steps"] / w["wall"] for w in ones]
        pair = [[r["entries"][f"{path}:two_pinned"]["workers"][i] for i in range(2)] for r in par["rounds"]]
        two = [sum(w["extra"]["steps"] for w in p) / max(w["wall"] for w in p) for p in pair]
        thr_r = _rounds_of(par["rounds"], f"{path}:two_threads")
        thr = [w["extra"]["steps"] / w["wall"] for w in thr_r]
        statuses = [pinned.row_status(ones, [par["cores"][0]]),
                    pinned.row_status([p[0] for p in pair], [par["cores"][0]]),
                    pinned.row_status([p[1] for p in pair], [par["cores"][1]]),
                    pinned.row_status(thr_r, par["cores"])]
        out[path] = {"one": median(one), "two_pinned": median(two), "two_threads": median(thr),
                     "x_two_pinned": median([a / b for a, b in zip(two, one)]),
                     "x_two_threads": median([a / b for a, b in zip(thr, one)]),
                     "accepted": all(s["accepted"] for s in statuses),
                     "reasons": [r for s in statuses for r in s["reasons"]],
                     "cpu_over_wall_threads": statuses[3]["cpu_over_wall_median"]}
    return {"cores": par["cores"], "paths": out}


def _quick_cadence() -> dict:
    """The quick D4RL profile's log and checkpoint cadence (what train()'s overheads are amortised over)."""
    from impls.experiments.d4rl import load_profile

    prof = load_profile("quick")
    return {"log_every": int(prof["log_every"]), "checkpoint_every": int(prof["checkpoint_every"])}


def _loops(res, rows) -> dict:
    """train()'s own rate per loop row, its phases, and the rate projected to the quick profile's cadence:
    per update, the update phase's seconds / n, plus the log and the loop's bookkeeping ("other": once
    per stop) / log_every, plus a checkpoint / checkpoint_every."""
    from benchmarks.bench import LOOP_BARE
    from impls.common.training import PHASES

    out = {}
    cadence = None
    for name, row in rows.items():
        if row["role"] != "loop":
            continue
        cadence = cadence or _quick_cadence()
        records = [w["extra"]["phases"] for w in _rounds_of(res["rounds"], name)]
        n = records[0]["n_updates"]
        med = {k: median([r[k] for r in records]) for k in (*PHASES, "total")}
        per_update = (med["updates"] / n + (med["log"] + med["other"]) / cadence["log_every"]
                      + med["checkpoint"] / cadence["checkpoint_every"])
        bare = rows.get(LOOP_BARE.get(name, ""), {})
        bare_rate = bare.get("rate") if bare.get("accepted") else None
        out[name] = {"n": n, "phases": med, "rate": n / med["total"], "cadence_rate": 1 / per_update,
                     "bare": LOOP_BARE.get(name), "bare_rate": bare_rate, "accepted": row["accepted"],
                     "x_bare": (n / med["total"]) / bare_rate if bare_rate else None,
                     "cadence_x_bare": (1 / per_update) / bare_rate if bare_rate else None, "cadence": cadence}
    return out


# ---------------------------------------------------------------------------------------- verdicts

def precision_verdicts(checks: list[dict]) -> dict:
    """(algorithm, reduced path) -> every check's verdict."""
    verdicts: dict = {}
    for pc in checks:
        key = (pc.get("algorithm", "cvp_sac"), pc.get("paths", ["fused", "fused_bf16"])[1])
        verdicts.setdefault(key, []).append(pc["comparison"]["verdict"])
    return verdicts


def _evidenced(verdicts, algorithm, name) -> bool:
    path = name.removeprefix("cql_")
    v = verdicts.get((algorithm, path))
    return bool(v) and all(x == "unchanged" for x in v)


def acceptance(res: dict, an: dict, checks: list[dict]) -> list[str]:
    """The targets' lines: the fastest faithful paths' share of the core's limit, the bf16 targets
    where the CPU has bfloat16 units, train() against the bare update. No verdict when loaded."""
    rows, quiet = an["rows"], an["load"]["quiet"]
    verdicts = precision_verdicts(checks)

    def verdict(ok: bool | None, moon: bool | None = None) -> str:
        if ok is None:
            return "**not measured**"
        if not quiet:
            return f"**no verdict** (loaded; measured: {'met' if ok else 'not met'})"
        return "**moonshot met**" if moon else "**met**" if ok else "**not met**"

    def accepted(algorithm, roles):
        return [r for r in rows.values() if r["algorithm"] == algorithm and r["role"] in roles and r["accepted"]
                and r.get("rate")]

    out = ["## Acceptance", ""]
    if not quiet:
        out += [("**No acceptance verdict**: the measurement shows other work (see *Load*); the lines below say "
                 "what this run measured, not whether the targets hold."), ""]
    refused = [n for n, r in rows.items() if not r["accepted"]]
    if refused:
        out += [f"Refused rows, left out of every verdict: {', '.join(f'`{n}`' for n in refused)}.", ""]
    for algorithm in ("cvp_sac", "cql"):
        name = ALGORITHM_NAMES[algorithm]
        pool = accepted(algorithm, ("float32",))
        if not pool:
            out.append(f"- {name}: no accepted float32 path.")
            continue
        best = max(pool, key=lambda r: r["rate"])
        share = best.get("share")
        ok = None if share is None else share >= TARGET_F32_SHARE
        out.append(f"- {name}'s fastest faithful float32 path, **{best['label']}** (`{best['name']}`): "
                   f"{pct(share)} of the core's float32 limit on its products (target ≥ {TARGET_F32_SHARE:g}%, "
                   f"moonshot ≥ {MOONSHOT_F32_SHARE:g}%): "
                   f"{verdict(ok, share is not None and share >= MOONSHOT_F32_SHARE)}; "
                   f"{fmt(best.get('x_corl_cql'))}× the CORL-style CQL yardstick.")
    bf16_units = res["machine"].get("bf16_units")
    if bf16_units:
        for algorithm in ("cvp_sac", "cql"):
            name = ALGORITHM_NAMES[algorithm]
            cands = [r for r in accepted(algorithm, ("bf16",)) if _evidenced(verdicts, algorithm, r["name"])]
            if not cands:
                out.append(f"- {name}, bfloat16: no accepted bf16 path with an *unchanged* precision check "
                           f"(target ≥ {TARGET_BF16_SHARE:g}% of the bf16 limit): {verdict(False)}.")
                continue
            best = max(cands, key=lambda r: r["rate"])
            share = best.get("share")
            out.append(f"- {name}'s fastest bf16 path with an unchanged precision check, `{best['name']}`: "
                       f"{pct(share)} of the core's limit on its products (bfloat16 ones at the bfloat16 rate; "
                       f"target ≥ {TARGET_BF16_SHARE:g}%): {verdict(None if share is None else share >= TARGET_BF16_SHARE)}.")
        pool = accepted("cvp_sac", ("float32",)) + [r for r in accepted("cvp_sac", ("bf16",))
                                                    if _evidenced(verdicts, "cvp_sac", r["name"])]
        best = max(pool, key=lambda r: r["rate"]) if pool else None
        x = best.get("x_corl_cql") if best else None
        out.append(f"- CVP-SAC's fastest faithful path (bf16 ones with unchanged checks included), "
                   f"`{best['name'] if best else '–'}`: {fmt(x)}× the CORL-style CQL yardstick (target ≥ "
                   f"{TARGET_CVP_X_CQL:g}×): {verdict(None if x is None else x >= TARGET_CVP_X_CQL)}.")
    else:
        yard, best = rows.get("corl_cql"), None
        pool = accepted("cvp_sac", ("float32",))
        best = max(pool, key=lambda r: r["rate"]) if pool else None
        bound = yard["flops"] / best["flops"] if yard and best and best.get("flops") else None
        out.append(f"- bfloat16 targets (≥ {TARGET_BF16_SHARE:g}% of the bf16 limit, CVP-SAC ≥ {TARGET_CVP_X_CQL:g}× the "
                   "yardstick): **not targets on this CPU**, which has no bfloat16 matrix units (no amx_bf16 or "
                   "avx512_bf16 flag). At equal shares of the core's limit a float32 path's ratio to the yardstick is "
                   f"the ratio of their FLOPs: the yardstick's {fmt(yard['flops'] / 1e9 if yard else None)} GFLOP per "
                   f"update over `{best['name'] if best else '–'}`'s {fmt(best['flops'] / 1e9 if best else None)} = "
                   f"{fmt(bound)}×.")
    for lp in an["loops"].values():
        x = lp["cadence_x_bare"]
        ok = None if x is None or not lp["accepted"] else 100 * x >= TARGET_LOOP_PCT
        out.append(f"- train() on `{lp['bare']}`: {pct(100 * x if x else None)} of the bare update's rate at the quick "
                   f"profile's cadence (target ≥ {TARGET_LOOP_PCT:g}%): {verdict(ok)}.")
    return out


# ---------------------------------------------------------------------------------------- rendering

def render(res: dict, an: dict, source: str, memory: dict | None = None, checks: list[dict] | None = None) -> str:
    checks = checks or []
    m, load, rows = res["machine"], an["load"], an["rows"]
    settings, shapes = res["settings"], res["shapes"]
    gemm_rows = [r for r in rows.values() if r["role"] == "gemm"]
    blas = "; ".join(r["info"]["blas"] for r in gemm_rows if r["info"]["dtype"] == "float32")
    out = ["# CVP-SAC and CQL update speed", ""]
    if res.get("mode") == "smoke":
        out += [("**Smoke run**: tiny networks and short rounds, to check the bench's machinery; no number below "
                 "means anything."), ""]
    out += [(f"Generated by `benchmarks/sac_report.py` from `{source}` (`python -m benchmarks.bench`, "
             f"{res['created']}). Every path ran in a process of its own **pinned to core {res['cores']['measure']}** "
             f"(`os.sched_setaffinity`, for every framework: XLA ignores `XLA_FLAGS`' thread settings), one "
             f"thread; {settings['rounds']} rounds after {settings['warmup']} warm-up, every path once per round, the "
             "order rotated each round; rate = updates per round / the round's wall time, median over rounds "
             "(best = the fastest round); ratios and shares are taken within a round, then their median over rounds. "
             f"Shapes: observation {shapes['obs']}, action {shapes['act']}, {shapes['layers']} × {shapes['hidden']} "
             f"actor and twin critics, batch {shapes['batch']}, n = {shapes['n']} sampled actions per state, "
             f"{shapes['data']:,} transitions."), "",
            "## Machine", "",
            (f"{m.get('cpu', 'unknown CPU')}: {m.get('logical_cores', '?')} logical cores"
             + (f" ({m['physical_cores']} physical)" if m.get("physical_cores") else "")
             + f", flags {', '.join(m.get('flags', [])) or 'none of ' + ', '.join(pinned.FLAGS_SHOWN)}; "
             + ("**bfloat16 matrix units** (" + ", ".join(f for f in m.get("flags", []) if f in pinned.BF16_UNIT_FLAGS)
                + ")" if m.get("bf16_units") else "no bfloat16 matrix units (no amx_bf16 or avx512_bf16)")
             + f". This process's affinity mask {res['cores']['mask']}; the paths ran on core {res['cores']['measure']}"
             + (f", the parallel rounds on cores {res['parallel']['cores']}" if res.get("parallel", {}).get("cores") else "")
             + f". Libraries: {blas or 'not recorded'}; "
             + ", ".join(f"{k} {v}" for k, v in m.get("versions", {}).items() if v != "not installed") + "."), ""]
    out += _load_lines(res, load)
    out += _pinning_lines(res, rows)
    out += _rate_lines(res, rows)
    out += _limit_lines(an)
    out += _parallel_lines(an)
    out += [""] + acceptance(res, an, checks)
    out += _loop_lines(an)
    out += _projection_lines(an)
    if memory:
        out += _memory_lines(memory, rows)
    for pc in checks:
        out += _precision_lines(pc)
    return "\n".join(out) + "\n"


def _load_lines(res, load) -> list[str]:
    lb, la = res["load"]["loadavg_before"], res["load"]["loadavg_after"]
    lr = load["loadavg_rounds"]
    out = ["## Load", "",
           (f"Load average (1, 5, 15 min) {', '.join(f'{x:.2f}' for x in lb)} before the bench, "
            f"{', '.join(f'{x:.2f}' for x in la)} after"
            + (f"; 1-minute average after each round {min(lr):.2f}–{max(lr):.2f}" if lr else "")
            + ". Per core, from /proc/stat's busy ticks around every entry of every round: the busy share of the "
              "core, the share our workers' CPU time accounts for, and the rest, other work "
              f"(quiet: at most {100 * pinned.QUIET_OTHERS:.0f}% of a core on every core)."), "",
           "| rounds | core | busy | ours | other work |", "|---|---|---|---|---|"]
    for label, summ in (("paths", load["main"]), ("parallel", load["parallel"])):
        for core, v in (summ or {}).get("per_core", {}).items():
            out.append(f"| {label} | {core} | {100 * v['busy']:.0f}% | {100 * v['ours']:.0f}% | {100 * v['others']:.0f}% |")
    out.append("")
    if load["warnings"]:
        out += ["**Warning: the load shows other work, so this report gives no acceptance verdict.**", ""]
        out += [f"- {w}" for w in load["warnings"]] + [""]
    else:
        out += ["Quiet: no other work showed on any core, and every row had its core.", ""]
    return out


def _pinning_lines(res, rows) -> list[str]:
    limit = res["settings"]["cpu_over_wall_limit"]
    out = ["## One core per path", "",
           (f"Every row's process: the cores it was pinned to, the most threads it had, and its CPU time (every "
            f"thread: `time.process_time`) over its wall time per round. A row whose CPU time exceeds {limit:g} × "
            "its cores × its wall time in any round, or whose affinity or threads left its cores, is **refused**: "
            "shown, and left out of every ratio's verdict and every target. CPU/wall well below 1 means the "
            "core was shared with other work."), "",
           ("| row | cores | threads | rounds | wall, all rounds (s) | CPU, all rounds (s) | CPU/wall (median) | "
            "CPU/wall (max) | status |"), "|---|---|---|---|---|---|---|---|---|"]
    for name, r in rows.items():
        status = "accepted" if r["accepted"] else "**refused**: " + "; ".join(r["reasons"])
        out.append(f"| `{name}` | {','.join(map(str, r['cores']))} | {r['threads_seen']} | {r['rounds']} | "
                   f"{fmt(r['wall_s'])} | {fmt(r['cpu_s'])} | {fmt(r['cpu_over_wall_median'])} | "
                   f"{fmt(r['cpu_over_wall_max'])} | {status} |")
    left = res.get("left_out") or {}
    by_reason: dict[str, list[str]] = {}
    for n, why in left.items():
        by_reason.setdefault(why, []).append(f"`{n}`")
    if by_reason:
        out += ["", "Not timed: " + "; ".join(f"{', '.join(ns)}: {why}" for why, ns in by_reason.items()) + "."]
    return out + [""]


def _rate_lines(res, rows) -> list[str]:
    out = ["## Update steps per second", "",
           ("| path | steps/s | best round | × CORL CQL | × CORL CVP | GFLOP / update | achieved GFLOP/s | the core's "
            "limit on its products (GFLOP/s) | share of the limit | time in matrix products |"),
           "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows.values():
        if r["role"] in ("gemm", "loop"):
            continue
        mark = "" if r["accepted"] else " (**refused**)"
        share = r.get("gemm_time_share", r["info"].get("gemm_time_share"))
        out.append(f"| {r['label']}{mark} | {fmt(r['rate'])} | {fmt(r['best'])} | {fmt(r.get('x_corl_cql'))} | "
                   f"{fmt(r.get('x_corl_cvp'))} | {fmt(r['flops'] / 1e9 if r.get('flops') else None)} | "
                   f"{fmt(r.get('achieved_gflops'))} | {fmt(r.get('limit_gflops'))} | {pct(r.get('share'))} | "
                   f"{pct(100 * share if share is not None else None)} |")
    out += ["", ("GFLOP per update: the update's matrix products, counted in the path's own process (torch: every "
                 "mm/addmm/bmm/baddbmm of one update, backward included, 2·b·m·k·n each; jax: the `dot_general` "
                 "equations of the update's jaxpr, gradients included). The core's limit on its products: the time "
                 "those products take, each at the best rate any library reached on that product (shape and layout) "
                 "on the same core in the same round; the share is the path's rate over the rate that time allows "
                 "(the figure that carries across machines). The last column: the share of one update's self CPU "
                 "time (torch.profiler) in matrix-product kernels; the rest is elementwise work, copies, optimisers "
                 "and dispatch.")]
    return out + [""]


def _limit_lines(an) -> list[str]:
    prods = an["products"]
    if not prods:
        return []
    libs = sorted({lib for d in prods.values() for lib in d["libraries"]}, key=list(LIBRARY_NAMES).index)
    out = ["## The core's limit per product", "",
           ("Every matrix product the timed updates run (C = A·B, A (b, m, k), B (b, k, n); layout N: as stored, T: "
            "the transpose of a stored matrix), each library's rate on it (median over rounds, same core, same "
            "rounds as the paths; torch and numpy write into a preallocated output), and the best, which the limits "
            "above use. Largest first."), "",
           "| dtype | b × m × k × n | layout | MFLOP | " + " | ".join(f"{LIBRARY_NAMES[lb]} (GFLOP/s)" for lb in libs)
           + " | best (GFLOP/s) |", "|---|---|---|---|" + "---|" * len(libs) + "---|"]
    for key, d in sorted(prods.items(), key=lambda kv: -kv[1]["flops"]):
        cells = []
        for lb in libs:
            e = d["libraries"].get(lb)
            cells.append("–" if e is None else fmt(e["rate"] / 1e9) + ("" if e["accepted"] else " (refused)"))
        out.append(f"| {key[0]} | {key[1]} × {key[2]} × {key[3]} × {key[4]} | {key[5]}{key[6]} | "
                   f"{fmt(d['flops'] / 1e6)} | " + " | ".join(cells) + f" | {fmt(d['best'] / 1e9 if d['best'] else None)} |")
    return out + [""]


def _parallel_lines(an) -> list[str]:
    par = an["parallel"]
    out = ["## Parallel efficiency", ""]
    if not par or "skipped" in par:
        return out + [f"Not measured: {(par or {}).get('skipped', 'no parallel rounds in this file')}.", ""]
    a, b = par["cores"]
    out += [(f"Per path, in rounds of their own: one run pinned to core {a}; two runs at once, pinned to cores {a} and "
             f"{b} (steps of both / the slower one's wall time); one run with two threads on both cores. × one: "
             "within a round, over the one pinned run; efficiency = × one / 2. Each run does the same updates per "
             "round."), "",
            ("| path | one pinned (steps/s) | two pinned at once (steps/s) | × one | efficiency | two threads "
             "(steps/s) | × one | efficiency | status |"), "|---|---|---|---|---|---|---|---|---|"]
    for path, p in par["paths"].items():
        status = "accepted" if p["accepted"] else "**refused**: " + "; ".join(dict.fromkeys(p["reasons"]))
        out.append(f"| `{path}` | {fmt(p['one'])} | {fmt(p['two_pinned'])} | {fmt(p['x_two_pinned'])} | "
                   f"{pct(50 * p['x_two_pinned'] if p['x_two_pinned'] else None)} | {fmt(p['two_threads'])} | "
                   f"{fmt(p['x_two_threads'])} | {pct(50 * p['x_two_threads'] if p['x_two_threads'] else None)} | "
                   f"{status} |")
    out += ["", ("Every wall-time projection of two runs at a time on two cores should use the × one of two pinned "
                 "runs, not 2.")]
    return out + [""]


def _loop_lines(an) -> list[str]:
    from impls.common.training import PHASES

    if not an["loops"]:
        return []
    cad = next(iter(an["loops"].values()))["cadence"]
    out = ["", "## The training loop beside the bench", "",
           ("`train()` itself (`impls/common/training.py`), evaluation off, timed by its own phase clock from after "
            "its set-up, pinned like every row, in the same rounds as the bare update of its path. Each round "
            "extends one run by n updates (resuming from the previous round's checkpoint), with one log record and "
            "one checkpoint, the loop's overheads at their most frequent; the last columns project the rate to the "
            f"quick profile's cadence (a log record every {cad['log_every']} updates, a checkpoint every "
            f"{cad['checkpoint_every']}) from the phases' seconds."), "",
           ("| path | n | bare update (steps/s) | train() (steps/s) | train() / bare | "
            + " | ".join(f"{p} (%)" for p in PHASES) + " | train() at the profile's cadence (steps/s) | that / bare |"),
           "|---|---|---|---|---|" + "---|" * len(PHASES) + "---|---|"]
    for lp in an["loops"].values():
        med = lp["phases"]
        shares = " | ".join(fmt(100 * med[p] / med["total"], 2) for p in PHASES)
        out.append(f"| `{lp['bare']}`{'' if lp['accepted'] else ' (**refused**)'} | {lp['n']} | {fmt(lp['bare_rate'])} | "
                   f"{fmt(lp['rate'])} | {fmt(lp['x_bare'])} | {shares} | {fmt(lp['cadence_rate'])} | "
                   f"{fmt(lp['cadence_x_bare'])} |")
    out += ["", ("Phases: `updates` is the agent's `train_steps` (sampling, the update, the diagnostics at each log "
                 "step); `log` the metrics line; `eval` the evaluation episodes (off here); `checkpoint` the atomic "
                 "checkpoint write; `other` the loop's own work between them (divergence check, progress line).")]
    return out


def _projection_lines(an) -> list[str]:
    rows, par = an["rows"], (an["parallel"] or {}).get("paths", {})
    out = ["", "## Projected wall time of Table 1's CVP-SAC column", "",
           ("75 runs (15 tasks × 5 seeds) × 1M updates at this run's rates, one core per run, evaluation not "
            "included; two at a time at the measured × one of two pinned runs where this file has it for the path."),
           "", "| path | one run (h) | 75 runs, one at a time (days) | 75 runs, two pinned at a time (days) |",
           "|---|---|---|---|"]
    for name, r in rows.items():
        if r["role"] in ("gemm", "loop") or not r.get("rate") or not r["accepted"]:
            continue
        days = TABLE1_UPDATES / r["rate"] / 86400
        x2 = par.get(name, {}).get("x_two_pinned")
        out.append(f"| {r['label']} | {1e6 / r['rate'] / 3600:.1f} | {days:.0f} | "
                   f"{f'{days / x2:.0f}' if x2 else '–'} |")
    return out


def _memory_lines(mem: dict, rows) -> list[str]:
    from benchmarks.bench import PATHS

    res = mem["results"]
    labels = {**{n: spec[0] for n, spec in PATHS.items()}, **{n: r["label"] for n, r in rows.items()}}
    out = ["", f"## Peak memory with {res[0]['transitions']:,} transitions", "",
           ("Each path in its own process (`benchmarks/memory.py`): peak resident set after building the dataset and "
            "agent and running 3 updates; the baseline is the process after importing the framework."), "",
           "| path | dataset arrays (MB) | baseline (MB) | peak (MB) | peak − baseline (MB) |", "|---|---|---|---|---|"]
    for m in res:
        out.append(f"| {labels.get(m['path'], m['path'])} | {m['dataset_arrays_mb']:.0f} | {m['baseline_mb']:.0f} | "
                   f"{m['peak_mb']:.0f} | {m['peak_minus_baseline_mb']:.0f} |")
    return out


def _precision_lines(pc: dict) -> list[str]:
    comp = pc["comparison"]
    ref, reduced = pc.get("paths", ["fused", "fused_bf16"])
    term = "the prior term" if pc.get("algorithm", "cvp_sac") == "cvp_sac" else "the CQL term"
    rounded = (f"{term} (the only one computed in bfloat16)" if reduced == "fused_bf16" else
               f"{term} (every hidden layer, the Bellman term's included, is bfloat16 in this path)")
    out = ["", f"## bfloat16: is training unchanged? (`{reduced}`, {pc['config'].split(' with ')[-1]})", "",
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
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results", type=Path, help="benchmarks/bench.py's results JSON")
    parser.add_argument("--memory", type=Path)
    parser.add_argument("--precision", type=Path, nargs="*", default=[], help="precision_check JSON files")
    parser.add_argument("--out", type=Path, default=Path("reports/bench/README.md"))
    args = parser.parse_args(argv)
    res = json.loads(args.results.read_text())
    an = analyse(res)
    memory = json.loads(args.memory.read_text()) if args.memory and args.memory.exists() else None
    checks = [json.loads(p.read_text()) for p in args.precision if p.exists()]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(render(res, an, args.results.name, memory, checks))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
