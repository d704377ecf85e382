"""The reports' figures read alone (issue 38, item 6), and ``reproduce`` says what it did (issue 39).

Every figure the gp and d4rl reports embed labels its axes, has a legend entry for every colour, line
style and marker it draws (the arrows and annotations included), writes no text under 9 pt, and
sits in the markdown beside a caption; a panel that shows one of the paper's claims reads
"paper: X | ours: Y" with Y from the run files (synthetic runs with another outcome change it).
``reproduce --report-only`` lists the files it wrote, changed or not; ``reproduce gp --plan-only``
lists the plan and trains nothing. The figures are inspected as matplotlib objects
(``plotting.capture``), not as pixels.
"""

from __future__ import annotations

import copy
import json
import os
import re
from pathlib import Path

import numpy as np
import pytest

matplotlib = pytest.importorskip("matplotlib")

from matplotlib.colors import to_rgb  # noqa: E402  (after the importorskip: matplotlib is the `reports` extra)
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402
from matplotlib.quiver import Quiver  # noqa: E402
from matplotlib.text import Annotation, Text  # noqa: E402

from impls.experiments import (  # noqa: E402
    d4rl,
    d4rl_report,
    d4rl_report_figures,
    d4rl_report_runs,
    gp,
    gp_report,
    gp_report_figures,
    gp_report_runs,
    plotting,
    reproduce,
    stats,
)
from impls.experiments import runs as runs_module  # noqa: E402

REPORTS = Path(__file__).resolve().parents[1] / "reports"
PAPER_CLAIMS = json.loads((REPORTS / "paper" / "gp_claims.json").read_text())["claims"]
TD3_SEED0 = "mc_td3_actor_inputnormalised_expertproportional_torch_seed0"

pytestmark = pytest.mark.filterwarnings("ignore::FutureWarning")


def _paper(cid: str):
    return next(c for c in PAPER_CLAIMS if c["id"] == cid)["paper"]


# ------------------------------------------------------------------------------ what "readable" means

def _close(a, b) -> bool:
    return np.allclose(a, b, atol=1e-3)


def _legend_styles(fig) -> tuple[list, set, set]:
    """(colours, line styles, markers) of every legend entry of the figure (its own legends and its axes')."""
    legends = list(fig.legends) + [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
    colours, styles, markers = [], set(), set()
    for legend in legends:
        for h in legend.findobj(Line2D):             # every line a legend draws (an error bar's are several)
            colours.append(to_rgb(h.get_color()))
            styles.add(h.get_linestyle())
            markers.add(h.get_marker())
        for h in legend.legend_handles:
            if isinstance(h, Patch):
                colours.append(to_rgb(h.get_edgecolor()))
                if h.get_fill():
                    colours.append(to_rgb(h.get_facecolor()))
    return colours, styles, markers


def unreadable(fig) -> list[str]:
    """What keeps ``fig`` from reading alone: unlabelled axes, marks without a legend entry, text < 9 pt."""
    problems = []
    colours, styles, markers = _legend_styles(fig)

    def explained(colour) -> bool:
        return any(_close(colour, c) for c in colours)

    for ax in fig.axes:
        if not ax.axison:
            continue                                     # a cell that only holds a legend
        name = ax.get_title() or ax.get_label()
        if ax.get_label() == "<colorbar>":               # a colour bar says what its colours are
            if not (ax.get_ylabel() or ax.get_xlabel()):
                problems.append(f"a colour bar without a label ({name})")
            continue
        if not ax.get_xlabel() or not ax.get_ylabel():
            problems.append(f"axes {name!r}: x label {ax.get_xlabel()!r}, y label {ax.get_ylabel()!r}")
        for line in ax.get_lines():
            if not line.get_visible() or len(line.get_xdata()) == 0:
                continue
            what = f"axes {name!r}: a line {line.get_color()} {line.get_linestyle()} {line.get_marker()}"
            if not explained(to_rgb(line.get_color())):
                problems.append(what + ": its colour has no legend entry")
            if line.get_linestyle() != "None" and line.get_linestyle() not in styles:
                problems.append(what + ": its line style has no legend entry")
            if line.get_marker() not in ("None", "", None) and line.get_marker() not in markers:
                problems.append(what + ": its marker has no legend entry")
        for c in ax.collections:
            if isinstance(c, Quiver) and not explained(to_rgb(c.get_facecolor()[0])):
                problems.append(f"axes {name!r}: arrows without a legend entry")
        for t in ax.texts:
            if isinstance(t, Annotation) and t.arrow_patch is not None and not explained(
                    to_rgb(t.arrow_patch.get_edgecolor())):
                problems.append(f"axes {name!r}: an annotation arrow without a legend entry")
        for p in ax.patches:
            if not p.get_fill() and not explained(to_rgb(p.get_edgecolor())):
                problems.append(f"axes {name!r}: an outline {p.get_edgecolor()} without a legend entry")
    for t in fig.findobj(Text):
        if t.get_visible() and t.get_text().strip() and t.get_fontsize() < 9:
            problems.append(f"text {t.get_text()[:40]!r} at {t.get_fontsize():g} pt")
    return problems


def test_the_checks_catch_a_figure_a_reader_cannot_read():
    """The checks themselves: a figure with an unlabelled axis, a dotted line and arrows outside its
    legend and 7-pt text fails each of them; with labels, entries and 9-pt text it passes."""
    plt = plotting.pyplot()
    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1], "r-", label="a line")
    ax.axvline(0.5, color="g", ls=":")
    ax.quiver([0], [0], [1], [1], color="b")
    ax.set_xlabel("x")
    ax.legend(fontsize=7)
    fig.canvas.draw()
    problems = " ".join(unreadable(fig))
    for expected in ("y label ''", "its colour has no legend entry", "its line style has no legend entry",
                     "arrows without a legend entry", "at 7 pt"):
        assert expected in problems, (expected, problems)
    ax.set_ylabel("y")
    ax.legend(handles=[*ax.get_legend_handles_labels()[0], Line2D([], [], color="g", ls=":", label="goal"),
                       Line2D([], [], color="b", marker=">", ls="none", label="arrows")], fontsize=9)
    fig.canvas.draw()
    assert unreadable(fig) == []
    plt.close(fig)


# ------------------------------------------------------------------------------------------ gp

def _gp_inputs():
    mc, maze = gp.load_config("mountain_car", False), gp.load_config("maze", False)
    plans = {p: gp.plan(mc, maze, p) for p in ("default", "full")}
    return mc, maze, plans


@pytest.fixture(scope="module")
def gp_runs():
    plans = _gp_inputs()[2]
    runs, _ = gp_report_runs.current_runs(gp_report_runs.load_runs(REPORTS / "gp" / "runs"), plans["full"])
    return runs


def _captions(markdown: str) -> dict[str, str]:
    """image file -> the caption beside it: the paragraph right after the image line."""
    lines = markdown.splitlines()
    out = {}
    for i, line in enumerate(lines):
        m = re.fullmatch(r"!\[[^\]]+\]\(([^)]+)\)", line)
        if m:
            after = lines[i + 1:i + 3]
            out[m.group(1)] = after[1] if len(after) == 2 and after[0] == "" else ""
    return out


def test_gp_report_figures_read_alone_and_have_captions(tmp_path):
    mc, maze, plans = _gp_inputs()
    (tmp_path / "runs").symlink_to(REPORTS / "gp" / "runs", target_is_directory=True)
    with plotting.capture() as figures:
        report = gp_report.write(tmp_path, mc, maze, plans)
        problems = {path.name: unreadable(fig) for path, fig in figures}
    names = {path.name for path, _ in figures}
    assert names == {"fig2_mountain_car.png", "fig6_lengthscale_sweep.png", "fig7_maze_goal_directed.png",
                     "fig9_maze_all_directions.png", "fig8a_action_values.png", "fig7eh_maze_deep.png",
                     "fig8bd_action_values_deep.png", "fig7eh_maze_deep_curves.png", "fig_td3_diagnostics.png"}
    assert {k: v for k, v in problems.items() if v} == {}
    captions = _captions(report.read_text())
    assert set(captions) == names                       # every figure written is embedded, and only those
    for name, caption in captions.items():
        assert caption.startswith(f"*Figure `{name}`.* "), (name, caption)
        assert re.search(r"\bseeds?\b|\bruns?\b", caption) and re.search(r"\bsteps\b|\bupdates\b", caption), caption
        assert "paper: " in caption and " | ours: " in caption, (name, caption)   # each shows a claim
    # the committed report is the one these run files give (tests/test_reports_stable.py), so it has them too
    assert _captions((REPORTS / "gp" / "README.md").read_text()) == captions


def test_gp_fig2_panel_b_says_what_the_paper_claims_and_what_the_runs_give(gp_runs, tmp_path):
    """Fig. 2 (b): the paper's naive TD3 fails; ours is the run file's count -- and another count in the
    run file gives another caption and title."""
    mc = gp.load_config("mountain_car", False)
    td3 = gp_runs[TD3_SEED0]
    expected = f"paper: {_paper('mc_td3_success')} | ours: {td3['reached_goal']}/{td3['n_starts']}"
    assert expected in gp_report_figures.caption_mountain_car(gp_runs, mc)
    changed = copy.deepcopy(gp_runs)
    changed[TD3_SEED0]["reached_goal"] = 3
    caption = gp_report_figures.caption_mountain_car(changed, mc)
    assert f"paper: {_paper('mc_td3_success')} | ours: 3/{td3['n_starts']}" in caption and expected not in caption
    with plotting.capture() as figures:
        gp_report_figures.figure_mountain_car(changed, tmp_path, mc)
        titles = [ax.get_title() for ax in figures[0][1].axes]
    assert any(t.startswith("(b) naive TD3") and f"ours: 3/{td3['n_starts']}" in t for t in titles), titles


def test_gp_deep_panels_follow_the_run_files(gp_runs, tmp_path):
    """Figs. 7e-h: each panel's "ours" is its seed-0 run's reach and share of steps in support."""
    rid = next(i for i, r in gp_runs.items() if r["kind"] == "maze_deep" and r["params"]["algorithm"] == "cvp_sac"
               and r["seed"] == 0 and not r["params"].get("variant"))
    changed = copy.deepcopy(gp_runs)
    changed[rid].update(reached_goal=12, support_fraction_mean=0.25)
    n = changed[rid]["n_starts"]
    caption = gp_report_figures.caption_maze_deep(changed)
    assert f"(7e) CVP-SAC: paper: reaches the goal | ours: 12/{n} reach it, 25% of steps in support" in caption
    with plotting.capture() as figures:
        gp_report_figures.figure_maze_deep(changed, tmp_path)
        title = figures[0][1].axes[0].get_title().replace("\n", " ")
    assert "(7e) CVP-SAC" in title and f"ours: 12/{n} reach it, 25% of steps in support" in title


# ---------------------------------------------------------------------------------------- d4rl

def _d4rl_runs(name: str, runs_dir: Path) -> tuple[dict, dict, list]:
    """A profile's runs as d4rl_report.write selects them (the plan's done runs with their groups)."""
    prof = d4rl.load_profile(name)
    summary = d4rl.plan_summary(d4rl.plan(prof), runs_dir)
    done = {p["run_id"]: p for p in summary if p["status"] == "done"}
    runs = {k: {**r, "groups": list(done[k]["groups"])} for k, r in d4rl_report_runs.load_runs(runs_dir).items()
            if k in done}
    return prof, runs, summary


@pytest.mark.parametrize("name", ["quick", "sensitivity"])
def test_d4rl_report_figures_read_alone_and_have_captions(name, tmp_path, monkeypatch):
    monkeypatch.setenv("CVP_DATASETS_DIR", str(tmp_path / "no_datasets"))   # what a fresh clone has
    out = tmp_path / "out"
    out.mkdir()
    (out / "runs").symlink_to(REPORTS / "d4rl" / "runs", target_is_directory=True)
    prof, _, summary = _d4rl_runs(name, out / "runs")
    full = [{**s, "status": "todo"} for s in d4rl.plan_summary(d4rl.plan(d4rl.load_profile("full"),
                                                                          resolve_data=False), out / "runs")]
    with plotting.capture() as figures:
        report = d4rl_report.write(out, prof, summary, full, reps=int(prof.get("bootstrap_reps", stats.REPS)),
                                   gpu_bench=d4rl_report.GPU_BENCH)
        problems = {path.name: unreadable(fig) for path, fig in figures}
    assert {f"{name}_learning_curves.png", f"{name}_rliable_intervals.png", f"{name}_fig10_fig10.png"} <= set(problems)
    assert {k: v for k, v in problems.items() if v} == {}
    captions = _captions(report.read_text())
    assert set(captions) == set(problems)
    for image, caption in captions.items():
        assert caption.startswith(f"*Figure `{image}`.* ") and re.search(r"\bseeds?\b|\bruns\b", caption), caption
    for image in (f"{name}_learning_curves.png", f"{name}_fig10_fig10.png"):
        assert "paper: " in captions[image] and " | ours: " in captions[image]
    assert _captions((REPORTS / "d4rl" / f"{name}.md").read_text()) == captions    # the committed one has them


def test_the_campaign_report_s_figures_read_alone_and_have_captions(tmp_path, monkeypatch):
    """The long profile's report (the campaign's), width-check figure included."""
    monkeypatch.setenv("CVP_DATASETS_DIR", str(tmp_path / "no_datasets"))
    out = tmp_path / "out"
    out.mkdir()
    for name in ("runs", "checkpoints"):
        if (REPORTS / "d4rl_long" / name).exists():
            (out / name).symlink_to(REPORTS / "d4rl_long" / name, target_is_directory=True)
    if (REPORTS / "d4rl_long" / "calibration.json").exists():
        (out / "calibration.json").write_bytes((REPORTS / "d4rl_long" / "calibration.json").read_bytes())
    prof, runs, summary = _d4rl_runs("long", out / "runs")
    if not any("width_check" in r.get("groups", []) for r in runs.values()):
        pytest.skip("no width-check run file committed yet")
    with plotting.capture() as figures:
        report = d4rl_report.write(out, prof, summary, None, reps=int(prof.get("bootstrap_reps", stats.REPS)),
                                   gpu_bench=d4rl_report.GPU_BENCH)
        problems = {path.name: unreadable(fig) for path, fig in figures}
    assert "long_width_check.png" in problems
    assert {k: v for k, v in problems.items() if v} == {}
    captions = _captions(report.read_text())
    assert set(captions) == set(problems)
    assert "3 × 256" in captions["long_width_check.png"] and "3 × 128" in captions["long_width_check.png"]
    assert _captions((REPORTS / "d4rl_long" / "long.md").read_text()) == captions


def test_d4rl_captions_follow_the_run_files(tmp_path, monkeypatch):
    """The learning curves' "ours" is the mean final score of the run files; Fig. 10's is what happened in
    each exemplar run -- a run that diverged says where."""
    monkeypatch.setenv("CVP_DATASETS_DIR", str(tmp_path / "no_datasets"))
    prof, runs, _ = _d4rl_runs("quick", REPORTS / "d4rl" / "runs")
    changed = copy.deepcopy(runs)
    cvp = d4rl_report_runs.table1_runs(changed, "cvp_sac", "hopper-medium")
    for r, score in zip(cvp, (80.0, 95.0)):
        changed[r["run_id"]]["final_score"] = score
    caption = d4rl_report_figures.learning_curves_caption(changed)
    task_part = caption.split("hopper-medium: ", 1)[1].split(";")[0]
    ours = task_part.split(" | ours: ")[1]
    assert f"{d4rl_report_runs.TABLE1_COLUMNS['cvp_sac']} {np.mean([80.0, 95.0]):.1f}" in ours
    assert "paper: " in task_part
    claim = next(c for c in prof["claims"] if c["rule"] == "alpha_diagnostics")
    rs = d4rl_report_runs.group_runs(changed, claim["group"], claim["task"])
    by_alpha = d4rl_report_runs.alpha_groups(rs)
    low = min(by_alpha[min(by_alpha)], key=lambda r: r["seed"])        # the lowest alpha's exemplar seed
    assert "paper: diverges | ours: not diverged" in d4rl_report_figures.fig10_caption(rs, claim)
    changed[low["run_id"]]["diverged"] = {"step": 1234, "reason": "synthetic"}
    rs = d4rl_report_runs.group_runs(changed, claim["group"], claim["task"])
    caption = d4rl_report_figures.fig10_caption(rs, claim)
    assert "paper: diverges | ours: diverged at 1234" in caption
    with plotting.capture() as figures:
        d4rl_report_figures.fig10_figure(rs, tmp_path / "fig10.png")
        assert "ours: diverged at 1234" in figures[0][1].axes[0].get_title().replace("\n", " ")


def test_fig3_reads_alone(tmp_path):
    """Fig. 3 runs only in the full profile: synthetic runs of its two groups."""
    def run(group, seed, key, value, score):
        return {"run_id": f"{group}_{value}_{seed}", "algorithm": "cvp_sac", "task": "halfcheetah-medium",
                "seed": seed, "groups": [group], "label": f"{key}={value}", "sweep": {key: value}, "updates": 1000,
                "final_score": score, "dataset": {"source": "synthetic"}, "config": {"critic_hidden": [8, 8]}}
    rs = [run("fig3_alpha", s, "alpha", a, 10 * s + i) for s in (0, 1) for i, a in enumerate((1e-6, 1e-4))]
    rs += [run("fig3_mu", s, "mu_q", m, 5 + s) for s in (0, 1) for m in (0.0, "rp")]
    runs = {r["run_id"]: r for r in rs}
    with plotting.capture() as figures:
        assert d4rl_report_figures.fig3_figure(runs, tmp_path / "fig3.png") is not None
        assert unreadable(figures[0][1]) == []
    caption = d4rl_report_figures.fig3_caption(runs)
    assert "alpha sweep 2 seeds × 1k updates" in caption and "mu_Q sweep 2 seeds × 1k updates" in caption


# ------------------------------------------------------------------ reproduce --report-only / --plan-only

def test_report_only_lists_each_file_written_marked_changed_or_unchanged(tmp_path, monkeypatch, capsys):
    out = tmp_path / "gp"
    out.mkdir()
    (out / "README.md").write_text("old report\n")
    (out / "fig.png").write_bytes(b"\x89PNG same bytes")
    (out / "untouched.md").write_text("left alone\n")
    hour_ago = (os.stat(out / "README.md").st_mtime_ns - 3600 * 10**9,) * 2
    for name in ("README.md", "fig.png", "untouched.md"):
        os.utime(out / name, ns=hour_ago)        # written long before, as a committed report is

    def fake_run(out_dir, **kwargs):
        assert kwargs["report_only"] is True
        (Path(out_dir) / "README.md").write_text("new report\n")            # changed
        (Path(out_dir) / "fig.png").write_bytes(b"\x89PNG same bytes")      # re-rendered byte-identical
        (Path(out_dir) / "fig_new.png").write_bytes(b"\x89PNG new")         # a new figure

    monkeypatch.setattr(gp, "run", fake_run)
    assert reproduce.main(["gp", "--report-only", "--out", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert f"[reproduce] gp -> {out}" in text                               # the line scripts grep stays
    assert f"[reproduce] gp wrote {out / 'README.md'} (changed)" in text
    assert f"[reproduce] gp wrote {out / 'fig.png'} (unchanged)" in text
    assert f"[reproduce] gp wrote {out / 'fig_new.png'} (new)" in text
    assert "untouched.md" not in text
    assert f"[reproduce] gp: 3 files written in {out}, 2 changed (1 new)" in text


def test_gp_plan_only_lists_each_run_and_estimates_from_similar_run_files(tmp_path, monkeypatch, capsys):
    """``reproduce gp --plan-only``: every planned run marked done, stale or missing, each estimate from its
    own file, the mean of similar runs' files, or the planner's model -- and nothing is trained or written."""
    monkeypatch.setattr(runs_module, "execute_plan", lambda *a, **k: pytest.fail("--plan-only trained"))
    monkeypatch.setattr(gp_report, "write", lambda *a, **k: pytest.fail("--plan-only wrote the report"))
    mc, maze = gp.load_config("mountain_car", True), gp.load_config("maze", True)
    planned = gp.plan(mc, maze, "default")
    # three Alg. 1 mountain-car runs of the same kind, framework and steps: one done, one stale, one missing
    same = [(s, c) for s, c in planned if s.kind == "mc_cvp" and s.framework == "torch"
            and "actor_init" not in s.params][:3]
    (done, done_cfg), (stale, stale_cfg), (missing, _) = same
    runs_dir = tmp_path / "gp_smoke" / "runs"
    runs_dir.mkdir(parents=True)

    def record(spec, cfg, fingerprint, wall):
        return {"run_id": spec.run_id, "fingerprint": fingerprint, "kind": spec.kind, "framework": spec.framework,
                "seed": spec.seed, "params": spec.params, "config": cfg, "wall_s": wall}

    (runs_dir / f"{done.run_id}.json").write_text(json.dumps(record(done, done_cfg, done.fingerprint(done_cfg), 3.0)))
    np.savez(runs_dir / f"{done.run_id}.npz", x=np.zeros(1))
    (runs_dir / f"{stale.run_id}.json").write_text(json.dumps(record(stale, stale_cfg, "another", 7.0)))
    deep = next(s for s, _ in planned if s.kind == "maze_deep")
    deep_cfg = next(c for s, c in planned if s.run_id == deep.run_id)

    assert reproduce.main(["gp", "--smoke", "--plan-only", "--out", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    rows = {m.group(2): (m.group(1), float(m.group(3)), m.group(4))
            for m in re.finditer(r"\[gp\]   (done|stale|missing) +(\S+) +~([\d.]+) s \((.*)\)", text)}
    assert set(rows) == {s.run_id for s, _ in planned}
    assert rows[done.run_id] == ("done", 3.0, "its own run file's wall time")
    assert rows[stale.run_id] == ("stale", 7.0, "its own run file's wall time")
    assert rows[missing.run_id] == ("missing", 5.0, "the mean wall time of 2 similar run files")   # (3 + 7) / 2
    assert rows[deep.run_id][0] == "missing" and rows[deep.run_id][2].startswith("the planner's cost model")
    assert rows[deep.run_id][1] == pytest.approx(gp.estimated_core_s(deep, deep_cfg), abs=0.5)
    n = len(planned)
    assert f"[gp] 1 done, 1 stale, {n - 2} missing: {n - 1} to do" in text
    todo = sum(v[1] for v in rows.values() if v[0] != "done")      # each row's estimate, rounded to 1 s
    total = float(re.search(r"estimated [\d.]+ h \((\d+) s\) of one worker's compute", text).group(1))
    assert total == pytest.approx(todo, abs=0.5 * len(rows) + 1)
    assert "[gp] --plan-only: nothing trained, no report written" in text
    assert {p.name for p in (tmp_path / "gp_smoke").iterdir()} == {"runs"}      # no report, no figure
