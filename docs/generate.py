"""Regenerate the generated blocks of README.md and docs/*.md from committed files (never typed).

    python docs/generate.py            # rewrite every block that is out of date
    python docs/generate.py --check    # exit 1, naming them, if a block is out of date (tests/test_readme.py)

A block sits between ``<!-- generated: NAME -->`` and ``<!-- end generated: NAME -->``:

- ``timings`` (README.md): what each command costs, from the measurements committed beside the
  reports -- run files' wall times, the campaign's calibration, the forge's records, the
  benchmarks' files -- with the machine each figure was measured on, as the file records it
  ("not recorded" where it does not).
- ``errata`` (docs/errata.md): the paper's errata (``reference/errata.py``) and the deep half's
  open choices (``impls/common/deep_errata.py``).
"""

from __future__ import annotations

import argparse
import collections
import json
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:          # `python docs/generate.py` from a checkout
    sys.path.insert(0, str(ROOT))

REPORTS = ROOT / "reports"


def _records(directory: Path) -> dict[str, dict]:
    """run id -> run file, for the JSON run files of a directory."""
    return {p.stem: json.loads(p.read_text()) for p in sorted(directory.glob("*.json"))}


def _machines(records: list[dict]) -> str:
    """'AMD EPYC (2 logical cores, avx2): 23 runs; not recorded: 16 runs' from run files."""
    from impls.common.provenance import machine_line

    counts = collections.Counter(machine_line(r.get("machine")) for r in records)
    return "; ".join(f"{m}: {n} run{'s' if n != 1 else ''}" for m, n in sorted(counts.items()))


def _hours(seconds: float) -> str:
    if seconds < 90:
        return f"{seconds:.0f} s"
    return f"{seconds / 60:.0f} min" if seconds < 5400 else f"{seconds / 3600:.1f} h"


def _spec_row() -> list[str]:
    text = (REPORTS / "spec" / "conformance.md").read_text()
    found = re.search(r"test time ((?:[\w-]+ [\d.]+ s(?:, )?)+)(?: on ([^;]+))?;", text)
    if not found:
        return ["the spec suite (`ci` profile)", "not recorded", "not recorded", "`reports/spec/conformance.md`"]
    per = re.findall(r"([\w-]+) ([\d.]+) s", found.group(1))
    total = sum(float(s) for _, s in per)
    return ["`nox -s reproduce` with the runs committed: the spec suite (`ci` profile), then the reports",
            f"{total / 60:.1f} min of test time ({found.group(1)}), plus installing and writing the reports",
            found.group(2) or "not recorded", "`reports/spec/conformance.md` (its first line)"]


def _gp_rows() -> list[list[str]]:
    from impls.experiments import gp

    records = _records(REPORTS / "gp" / "runs")
    mc, maze = gp.load_config("mountain_car", False), gp.load_config("maze", False)
    rows = []
    for profile, command in (("default", "`nox -s reproduce -- gp`"), ("full", "`nox -s reproduce -- gp --profile full`")):
        ids = [spec.run_id for spec, _ in gp.plan(mc, maze, profile)]
        have = [records[i] for i in ids if i in records]
        total = sum(r["wall_s"] for r in have)
        rows.append([f"{command} from scratch ({len(ids)} runs)",
                     f"{_hours(total)} of one worker ({len(have)} of {len(ids)} runs measured; 2 workers: about half)",
                     _machines(have), "`reports/gp/runs/*.json` (`wall_s`)"])
    return rows


def _d4rl_rows() -> list[list[str]]:
    from impls.common.provenance import machine_line
    from impls.experiments import calibration, d4rl

    records = _records(REPORTS / "d4rl" / "runs")
    rows = []
    for profile in ("quick", "sensitivity"):
        ids = [r.run_id for r in d4rl.plan(d4rl.load_profile(profile), resolve_data=False)]
        have = [records[i] for i in ids if i in records]
        total = sum(r["wall_s"] for r in have)
        rows.append([f"`nox -s reproduce -- d4rl --profile {profile}` from scratch ({len(ids)} runs)",
                     (f"{_hours(total)} of one worker ({len(have)} of {len(ids)} runs measured), plus "
                      "forging its datasets (below)"), _machines(have), "`reports/d4rl/runs/*.json` (`wall_s`)"])
    calib = calibration.load(REPORTS / "d4rl_long")
    if calib:
        planned = d4rl.plan(d4rl.load_profile("long"), resolve_data=False)
        p = calibration.projection(calib, planned, {r.run_id: int(r.settings["steps"]) for r in planned}, {})
        where = f"{machine_line(calib.get('machine'))}, measured {calib['measured'][:10]}"
        rows.append([f"`nox -s reproduce -- d4rl --profile long` from scratch ({len(planned)} runs)",
                     (f"{p['one_worker_wall_h']:.1f} h with one worker, {p['two_workers_wall_h']:.1f} h with "
                      "two pinned workers (updates only: evaluation not included)"), where,
                     "`reports/d4rl_long/calibration.json`"])
        shape = calib["shapes"].get("cvp_sac/hopper/256x256x256")
        if shape:
            rows.append(["`cvp-train cvp_sac` on hopper-medium, the paper's 3 × 256 networks and 1M updates",
                         (f"{shape['one_worker']:.1f} updates/s on one core: "
                          f"{1e6 / shape['one_worker'] / 3600:.0f} h (`--set steps=500`: "
                          f"{_hours(500 / shape['one_worker'])} of updates)"),
                         where, "`reports/d4rl_long/calibration.json`"])
    quick = (REPORTS / "d4rl" / "quick.md").read_text()
    total = re.search(r"\| \*\*total\*\* \| (\d+) \|[^|]*\| \| \*\*([\d.]+)\*\* \(([\d.]+) days\)", quick)
    measured = re.search(r"^Measured on: ([^.]+)\.", quick, re.MULTILINE)
    if total:
        rows.append([f"`nox -s reproduce -- d4rl --profile full` ({total.group(1)} runs)",
                     (f"{float(total.group(2)):,.0f} h of one core ({total.group(3)} days; updates only): a "
                      "GPU or a cluster"), measured.group(1) if measured else "not recorded",
                     "`reports/d4rl/quick.md`, \"Projected wall time of the full profile\""])
    return rows


def _forge_rows() -> list[list[str]]:
    rows = []
    for path in sorted((REPORTS / "data" / "forged").glob("*.json")):
        rec = json.loads(path.read_text())
        if not rec.get("command") or "wall_time_s" not in rec:
            continue
        rows.append([f"`{rec['command']}`", _hours(rec["wall_time_s"]), "not recorded",
                     f"`reports/data/forged/{path.name}`"])
    return rows


def _tune_rows() -> list[list[str]]:
    rows = []
    for task_dir in sorted(p for p in (REPORTS / "tune_alpha").iterdir() if (p / "runs").is_dir()):
        have = list(_records(task_dir / "runs").values())
        if have:
            task = task_dir.name.replace("_", "/", 1) if task_dir.name.startswith("maze") else task_dir.name
            rows.append([f"`cvp-tune-alpha {task}` with validation (the committed table, {len(have)} runs)",
                         f"{_hours(sum(r['wall_s'] for r in have))} of one worker", _machines(have),
                         f"`reports/tune_alpha/{task_dir.name}/runs/*.json`"])
    return rows


def _bench_rows() -> list[list[str]]:
    """The update bench's whole run (``reports/bench/results.json``, written by ``nox -s bench``); a smoke
    run's file is no measurement and gives no row."""
    from impls.common.provenance import machine_line

    path = REPORTS / "bench" / "results.json"
    if not path.exists():
        return []
    bench = json.loads(path.read_text())
    if bench.get("mode") != "full":
        return []
    parallel = bench.get("parallel", {})
    return [["`nox -s bench`: the CVP-SAC and CQL update bench, every path pinned to one core",
             (f"{_hours(bench['load']['whole_run_s'])} ({len(bench['entries'])} entries in "
              f"{bench['settings']['rounds']} interleaved rounds"
              f"{', then the two-core rounds' if 'rounds' in parallel else ''}; the Alg. 1 step and memory "
              "benchmarks come on top)"),
             f"{machine_line(bench['machine'])}, {bench['created'][:10]}", f"`{path.relative_to(ROOT)}`"]]


def timing_lines() -> list[str]:
    rows = [_spec_row(), *_gp_rows(), *_d4rl_rows(), *_forge_rows(), *_tune_rows(), *_bench_rows()]
    return (["| what | cost | measured on | from |", "|---|---|---|---|"]
            + ["| " + " | ".join(cell.replace("|", "\\|") for cell in row) + " |" for row in rows])


def errata_lines() -> list[str]:
    from impls.common.deep_errata import DEEP_ERRATA
    from reference.errata import ERRATA

    def cell(text: str) -> str:
        return " ".join(str(text).split()).replace("|", "\\|")

    lines = ["### The paper's equations (`reference/errata.py`)", "",
             "| id | clause | where | the paper says | the reference uses | test |", "|---|---|---|---|---|---|"]
    lines += [f"| `{e.id}` | `{e.clause}` | {cell(e.where)} | {cell(e.text_says)} | {cell(e.correct)} | `{e.test}` |"
              for e in ERRATA]
    lines += ["", "### The deep runs (`impls/common/deep_errata.py`)", "",
              "| id | where | the paper says | we do | setting | decided by |", "|---|---|---|---|---|---|"]
    lines += [f"| `{e.id}` | {cell(e.where)} | {cell(e.text_says)} | {cell(e.we_do)} | `{cell(e.setting)}` | "
              f"{cell(e.decided_by)} |" for e in DEEP_ERRATA]
    return lines


BLOCKS = {"README.md": {"timings": timing_lines}, "docs/errata.md": {"errata": errata_lines}}


def render(text: str, name: str, lines: list[str]) -> str:
    """``text`` with block ``name`` replaced by ``lines`` (the markers stay)."""
    begin, end = f"<!-- generated: {name} -->", f"<!-- end generated: {name} -->"
    pattern = re.compile(re.escape(begin) + r".*?" + re.escape(end), re.DOTALL)
    if not pattern.search(text):
        raise SystemExit(f"no block {begin} ... {end} to fill")
    return pattern.sub(lambda _: "\n".join([begin, *lines, end]), text, count=1)


def stale() -> dict[Path, str]:
    """{file: its regenerated text} for every file whose blocks are out of date."""
    out = {}
    for rel, blocks in BLOCKS.items():
        path = ROOT / rel
        text = new = path.read_text()
        for name, make in blocks.items():
            new = render(new, name, make())
        if new != text:
            out[path] = new
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true",
                        help="exit 1 if a generated block is out of date, writing nothing (default: rewrite them)")
    args = parser.parse_args(argv)
    todo = stale()
    for path, text in todo.items():
        if args.check:
            print(f"out of date: {path.relative_to(ROOT)} (run python docs/generate.py)")
        else:
            path.write_text(text)
            print(f"wrote {path.relative_to(ROOT)}")
    if not todo:
        print("every generated block is up to date")
    return 1 if (todo and args.check) else 0


if __name__ == "__main__":
    sys.exit(main())
