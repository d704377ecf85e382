"""A newcomer's short runs and mistakes (issue 38, items 3-5): cvp-train finds a small forged dataset by
id and ``--data-size``; the final step is always in metrics.jsonl (a run whose ``steps`` is a multiple
of ``log_every`` logs what it always did, and a resumed run still ends exactly like an uninterrupted
one); a run that cannot evaluate says why, once, and how to fix it; the last line says where the
metrics are and the last score; misspelt algorithm, config and dataset names get the nearest one;
every option of the console scripts has help with its default, and ``--help`` has no markup."""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import random
from pathlib import Path

import numpy as np
import pytest

from impls.common import deep_configs as dc
from impls.common import training
from impls.common.stability import Verdict
from impls.common.training import train
from impls.data.offline import OfflineDataset
from impls.train import main
from spec_tests.tools.train_bad_inputs import tiny_maze_transitions

MAZE = "cvp/ContinuousMaze-v0"
TINY = ["progress=false", "num_threads=1", "batch_size=16", "actor_hidden=[8,8]", "critic_hidden=[8,8]"]


def metric_steps(out: Path, kind: str = "train") -> list[int]:
    return [rec["step"] for rec in map(json.loads, (out / "metrics.jsonl").read_text().splitlines())
            if rec["kind"] == kind]


def npz(tmp_path: Path, env: str | None = MAZE) -> Path:
    path = tmp_path / ("maze.npz" if env else "noenv.npz")
    arrays = tiny_maze_transitions()
    if env is not None:
        arrays["env_id"] = np.array(env)
    np.savez(path, **arrays)
    return path


# ---------------------------------------------------------------- the final step is always logged

def _logged(steps: int, log_every: int, eval_every: int, checkpoint_every: int, start: int = 0) -> list[int]:
    """The steps the loop logs from ``start`` (a stop) to ``steps``: its windows (training._next_stop) with
    the trainers' rule (an update is logged when its number is a multiple of the window's interval)."""
    rc = dataclasses.replace(dc.RunConfig(), steps=steps, log_every=log_every, eval_every=eval_every,
                             checkpoint_every=checkpoint_every)
    logged, step = [], start
    while step < steps:
        nxt = training._next_stop(step, rc)
        every = training._log_interval(nxt, rc)
        logged += [s for s in range(step + 1, nxt + 1) if s % every == 0]
        step = nxt
    return logged


def test_the_loop_logs_every_log_every_and_the_final_step():
    for steps, log_every, eval_every, checkpoint_every in itertools.product(
            (1, 7, 10, 20, 23, 200), (1, 3, 5, 10, 1000), (4, 10, 5000), (5, 10_000)):
        case = (steps, log_every, eval_every, checkpoint_every)
        multiples = list(range(log_every, steps + 1, log_every))
        logged = _logged(*case)
        # a run whose steps are a multiple of log_every: exactly the lines of before; else the final step too
        assert logged == (multiples if steps % log_every == 0 else [*multiples, steps]), case
        # resumed from any checkpoint (a stop the loop checkpoints at): the rest of the same lines
        rc = dataclasses.replace(dc.RunConfig(), steps=steps, log_every=log_every, eval_every=eval_every,
                                 checkpoint_every=checkpoint_every)
        for ck in range(checkpoint_every, steps, checkpoint_every):
            assert training._checkpoint_due(ck, rc)
            assert _logged(*case, start=ck) == [s for s in logged if s > ck], (case, ck)


def _dataset(env: str | None = MAZE) -> OfflineDataset:
    t = tiny_maze_transitions()
    return OfflineDataset(t["observations"], t["actions"], t["rewards"], t["next_observations"], t["terminals"],
                          t["timeouts"], env_id=env, name="tiny")


def _train(out: Path, steps: int, log_every: int = 5, **run):
    algo = dataclasses.replace(dc.algorithm_config("cvp_sac"), actor_hidden=(8, 8), critic_hidden=(8, 8),
                               batch_size=16)
    rc = dataclasses.replace(dc.RunConfig(), steps=steps, log_every=log_every, eval_every=run.pop("eval_every", 5),
                             eval_episodes=run.pop("eval_episodes", 0), checkpoint_every=run.pop("checkpoint_every", 5),
                             progress=False, num_threads=1, **run)
    return train("cvp_sac", algo, rc, _dataset(), out, echo=lambda m: None)


def test_a_7_update_run_logs_steps_5_and_7_and_resumes_exactly(tmp_path):
    whole = _train(tmp_path / "whole", 7)
    assert metric_steps(tmp_path / "whole") == [5, 7]
    assert whole.final["last_diagnostics"]["step"] == 7
    # the same run stopped at its checkpoint at 5 and resumed: the same lines, the same parameters
    _train(tmp_path / "resumed", 5)
    assert metric_steps(tmp_path / "resumed") == [5]
    resumed = _train(tmp_path / "resumed", 7)
    assert resumed.resumed_from == 5
    assert (tmp_path / "resumed" / "metrics.jsonl").read_text() == (tmp_path / "whole" / "metrics.jsonl").read_text()
    a, b = whole.agent.parameters_numpy(), resumed.agent.parameters_numpy()
    assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


def test_a_run_whose_steps_are_a_multiple_of_log_every_logs_only_the_multiples(tmp_path):
    _train(tmp_path, 10)
    assert metric_steps(tmp_path) == [5, 10]


def test_the_jax_trainer_runs_the_same_compiled_windows_and_logs_the_last():
    """The jax trainers' windows (log_windows) of a last window logged at ``steps`` are those of before,
    with the last one logged: the same updates, one more host transfer."""
    log_windows = pytest.importorskip("impls.jax_impl.deep.sac").log_windows
    rc = dataclasses.replace(dc.RunConfig(), steps=7, log_every=5, eval_every=5, checkpoint_every=5)
    assert training._log_interval(7, rc) == 7 and training._log_interval(5, rc) == 5
    assert log_windows(5, 2, 5) == [(7, 2, False)]               # before: the last two updates unlogged
    assert log_windows(5, 2, 7) == [(7, 2, True)]                # now: the same call, logged
    assert log_windows(0, 5, 5) == [(5, 5, True)]


# ---------------------------------------------------------------- cvp-train: short runs that say what happened

def test_a_small_forged_dataset_is_found_by_id_and_data_size(tmp_path, monkeypatch, capsys):
    from impls.data import forge

    monkeypatch.setenv("CVP_DATASETS_DIR", str(tmp_path / "datasets"))
    forge.forge("hopper", "random", size=300, progress=False, write_minari_copy=False)   # cvp-datasets hopper random --size 300
    out = tmp_path / "run"
    args = ["cvp_sac", "--dataset", "forged/hopper-random-v0", "--set", "steps=7", "log_every=5", "eval_every=5",
            "eval_episodes=1", "checkpoint_every=5", *TINY, "--out", str(out)]
    # without the size: the 1M-transition dataset is looked up, and the error says how to pick the small one
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "size=1000000" in err and "size=300" in err and "--data-size" in err
    assert main([*args, "--data-size", "300"]) == 0
    captured = capsys.readouterr()
    config = json.loads((out / "config.json").read_text())
    assert config["dataset"]["n_transitions"] == 300 and config["dataset"]["env_id"] == "Hopper-v5"
    assert metric_steps(out) == [5, 7] and metric_steps(out, "eval") == [5, 7]
    last = captured.out.strip().splitlines()[-1]
    score = json.loads((out / "result.json").read_text())["last_eval"]["normalized_score"]
    assert f"metrics in {out / 'metrics.jsonl'}" in last and f"normalized score {score:.2f}" in last
    assert "(step 7)" in last and "not evaluated" not in captured.err


def test_data_size_is_refused_for_a_dataset_that_is_not_forged(tmp_path, capsys):
    assert main(["cvp_sac", "--dataset", "maze/goal_directed", "--data-size", "100", "--out", str(tmp_path)]) == 2
    assert "--data-size" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["cvp_sac", "--dataset", "maze/goal_directed", "--data-size", "0"])
    assert "at least 1" in capsys.readouterr().err


def test_an_npz_run_without_an_environment_says_so_once_and_logs_its_final_step(tmp_path, capsys):
    out = tmp_path / "run"
    # the case: log_every's default (1000) is beyond the run's 20 updates
    assert main(["cvp_sac", "--dataset", str(npz(tmp_path, env=None)), "--set", "steps=20", *TINY, "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert captured.err.count("not evaluated") == 1, captured.err
    note = next(line for line in captured.err.splitlines() if "not evaluated" in line)
    assert "no env_id" in note and "--env" in note and "forged/hopper-medium-v0" in note     # why, and two fixes
    assert metric_steps(out) == [20] and metric_steps(out, "eval") == []
    last = captured.out.strip().splitlines()[-1]
    assert "no evaluation" in last and f"metrics in {out / 'metrics.jsonl'}" in last


def test_env_names_the_environment_of_an_npz_dataset(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["cvp_sac", "--dataset", str(npz(tmp_path, env=None)), "--env", MAZE, "--set", "steps=7",
                 "log_every=5", "eval_every=5", "eval_episodes=1", *TINY, "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert "not evaluated" not in captured.err
    assert json.loads((out / "config.json").read_text())["dataset"]["env_id"] == MAZE
    assert metric_steps(out, "eval") == [5, 7]
    assert "last evaluation (step 7): return" in captured.out.strip().splitlines()[-1]
    # a dataset that names its own environment keeps it
    assert main(["cvp_sac", "--dataset", "maze/goal_directed", "--env", "Hopper-v5", "--out", str(tmp_path / "x")]) == 2
    assert "drop --env" in capsys.readouterr().err


def test_eval_episodes_0_is_no_missing_environment(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["cvp_sac", "--dataset", str(npz(tmp_path)), "--set", "steps=3", "eval_episodes=0", *TINY,
                 "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert "not evaluated" not in captured.err
    assert "no evaluation (eval_episodes=0)" in captured.out.strip().splitlines()[-1]


# ---------------------------------------------------------------- errors that suggest

def _exit_message(argv, capsys) -> tuple[int, str]:
    try:
        code = main(argv)
    except SystemExit as exc:         # argparse
        code = exc.code
    return code, capsys.readouterr().err


def test_a_misspelt_algorithm_gets_the_nearest_and_the_list(capsys):
    code, err = _exit_message(["cvp_sca", "--dataset", "maze/goal_directed"], capsys)
    assert code == 2
    assert "unknown algorithm 'cvp_sca'" in err and "Did you mean cvp_sac?" in err
    assert all(a in err for a in dc.ALGORITHMS)


@pytest.mark.parametrize("config,near", [("cvp_sac/hoper-medium", "cvp_sac/hopper-medium"),
                                         ("configs/deep/cvp_sac/hopper-medum.yaml", "deep/cvp_sac/hopper-medium.yaml"),
                                         ("impls/experiments/configs/deep/cvp_sac/walker2d-medum.yaml",
                                          "deep/cvp_sac/walker2d-medium.yaml")])
def test_a_misspelt_config_gets_the_nearest_shipped_one_and_the_list(config, near, tmp_path, capsys):
    code, err = _exit_message(["cvp_sac", "--dataset", "maze/goal_directed", "--config", config,
                               "--out", str(tmp_path)], capsys)
    assert code == 2
    assert f"Did you mean --config {near}?" in err
    assert "configs/configs" not in err
    assert "ALGORITHM in bc, cql, cvp_sac" in err and "hopper-medium-replay" in err   # the shipped ones


def test_a_config_named_from_configs_resolves_to_the_shipped_file():
    from impls.resources import config_dir, resolve_config

    shipped = config_dir("deep", "cvp_sac", "hopper-medium.yaml")
    for name in ("configs/deep/cvp_sac/hopper-medium.yaml", "impls/experiments/configs/deep/cvp_sac/hopper-medium.yaml",
                 "experiments/configs/deep/cvp_sac/hopper-medium.yaml", "deep/cvp_sac/hopper-medium",
                 "cvp_sac/hopper-medium"):
        assert Path(resolve_config(name)).resolve() == shipped.resolve(), name
    with pytest.raises(FileNotFoundError) as err:
        resolve_config("configs/deep/cvp_sac/nowhere.yaml")
    assert "configs/configs" not in str(err.value) and str(shipped.parent / "nowhere.yaml") in str(err.value)


@pytest.mark.parametrize("dataset,near", [("hoper-medium-v2", "hopper-medium-v2"),
                                          ("forged/hoper-medium-v0", "forged/hopper-medium-v0"),
                                          ("maze/goal_direct", "maze/goal_directed"),
                                          ("forge/hopper-medium-v0", "forged/hopper-medium-v0")])
def test_a_misspelt_dataset_gets_the_nearest_known_id(dataset, near, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    code, err = _exit_message(["cvp_sac", "--dataset", dataset, "--out", str(tmp_path / "run")], capsys)
    assert code == 2 and f"Did you mean {near}?" in err, err
    assert not (tmp_path / "run").exists()


def test_a_correct_id_gets_no_suggestion():
    from impls.data.sources import known_ids, suggest

    assert all(suggest(i) == "" for i in known_ids())
    assert suggest("something-else-entirely") == ""


# ---------------------------------------------------------------- help texts

def _parsers() -> dict[str, argparse.ArgumentParser]:
    from impls.data import behaviour
    from impls.data import cli as datasets_cli
    from impls.experiments import reproduce, tune_alpha
    from impls.train import build_parser
    from spec_tests.tools import audit, conformance_report

    return {"cvp-train": build_parser(), "cvp-tune-alpha": tune_alpha.build_parser(),
            "cvp-datasets": datasets_cli.build_parser(), "cvp-audit": audit._parser(),
            "cvp-train-behaviour": behaviour.build_parser(), "cvp-spec-report": conformance_report.build_parser(),
            "reproduce": reproduce.build_parser()}


#: every console script (pyproject.toml's [project.scripts]) and the README's reproduce command
SCRIPTS = ["cvp-train", "cvp-tune-alpha", "cvp-datasets", "cvp-audit", "cvp-train-behaviour", "cvp-spec-report",
           "reproduce"]


def test_every_console_script_is_checked():
    import tomllib

    declared = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())["project"]["scripts"]
    assert set(declared) <= set(SCRIPTS), f"console scripts whose help is not checked: {set(declared) - set(SCRIPTS)}"


@pytest.mark.parametrize("script", SCRIPTS)
def test_help_has_no_markup(script):
    text = _parsers()[script].format_help()
    for markup in (":func:", ":mod:", ":class:", ":meth:", "``"):
        assert markup not in text, f"{script} --help shows {markup!r}"


def _rendered(parser: argparse.ArgumentParser, action: argparse.Action) -> str:
    return parser._get_formatter()._expand_help(action)


@pytest.mark.parametrize("script", SCRIPTS)
def test_every_option_has_help_with_its_default(script):
    parser = _parsers()[script]
    for action in parser._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        name = "/".join(action.option_strings) or action.dest
        assert action.help and action.help != argparse.SUPPRESS, f"{script} {name} has no help text"
        text = _rendered(parser, action)
        if action.required:
            continue
        if action.nargs == 0:                                 # a flag: its default is off
            assert "default" in text or "no " in text, f"{script} {name}: {text}"
            continue
        assert "default" in text, f"{script} {name} does not say its default: {text!r}"
        if isinstance(action.default, (int, float, str, Path)) and not isinstance(action.default, bool):
            assert str(action.default) in text, f"{script} {name}: default {action.default!r} not in {text!r}"


def test_tune_alpha_help_has_no_markup_and_says_what_it_costs():
    from impls.experiments import tune_alpha

    text = tune_alpha.build_parser().format_help()
    for markup in (":func:", ":mod:", ":class:", "``"):
        assert markup not in text
    cost = tune_alpha.plan_cost(len(tune_alpha.DEFAULT_ALPHAS))
    assert cost["updates"] == 6 * 1 * 5000 + 3 * 2 * 10_000 + 3 * 2 * 20_000
    assert f"{cost['updates']:,} updates" in text.replace("\n", " ")


def test_the_plan_cost_bounds_what_successive_halving_trains():
    from impls.experiments import tune_alpha

    rng = random.Random(0)
    for _ in range(300):
        ladder = sorted(rng.sample([10.0 ** -k for k in range(1, 12)], rng.randint(1, 9)))
        rounds, eta = rng.randint(1, 4), rng.randint(2, 3)
        seeds = [rng.randint(1, 3) for _ in range(rng.randint(1, rounds))]
        stable = {(a, r): rng.random() < 0.5 for a in ladder for r in range(rounds)}
        calls = []

        def evaluate(alphas, seed_list, steps, calls=calls, stable=stable):
            r = len(calls)
            calls.append(steps * len(alphas) * len(seed_list))
            return {a: [(s, Verdict(stable[a, r]), None) for s in seed_list] for a in alphas}

        result = tune_alpha.successive_halving(ladder, evaluate, rounds=rounds, eta=eta, first_steps=10, seeds=seeds)
        cost = tune_alpha.plan_cost(len(ladder), rounds=rounds, eta=eta, first_steps=10, seeds=seeds)
        assert sum(r.updates() for r in result.rounds) == sum(calls) <= cost["updates"]
        assert sum(len(r.alphas) * len(r.seeds) for r in result.rounds) <= cost["runs"]


def test_tune_alpha_prints_its_plan_before_training(tmp_path, monkeypatch, capsys):
    from impls.experiments import tune_alpha

    seen = []

    def fake_evaluator(*args, **kwargs):
        def evaluate(alphas, seeds, steps, adaptive=False):
            seen.append(capsys.readouterr().err)            # what was printed before the first run trained
            return {a: [(s, Verdict(a >= 1e-3), None) for s in seeds] for a in alphas}
        return evaluate

    monkeypatch.setattr(tune_alpha, "maze_evaluator", fake_evaluator)
    assert tune_alpha.main(["maze/goal_directed", "--first-steps", "10", "--out", str(tmp_path)]) == 0
    cost = tune_alpha.plan_cost(6, first_steps=10)
    assert f"the plan trains at most {cost['runs']} runs, {cost['updates']:,} updates" in seen[0]


def test_reproduce_help_lists_every_d4rl_profile(capsys):
    from impls.experiments import reproduce
    from impls.experiments.d4rl import PROFILES

    with pytest.raises(SystemExit):
        reproduce.main(["--help"])
    text = " ".join(capsys.readouterr().out.split())
    start = text.index("--profile PROFILE", text.index("options:"))
    profile_help = text[start:text.index("--executor", start)]
    for name in PROFILES:
        assert f" {name} " in profile_help or f" {name}:" in profile_help, (name, profile_help)


def test_plain_strips_sphinx_and_rest_markup():
    from impls.common.cli_text import plain

    assert plain(":func:`impls.common.stability.verdict` and :mod:`impls.experiments.d4rl`") == \
        "impls.common.stability.verdict and impls.experiments.d4rl"
    assert plain("``--eval-episodes 0`` is *stable*; 2 * 3 * 4") == "--eval-episodes 0 is stable; 2 * 3 * 4"

