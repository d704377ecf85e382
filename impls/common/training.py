"""The one training loop of the deep agents (framework-free): progress, metrics, evaluation,
checkpoints, exact resume, divergence stop.

    result = train(algorithm, algo_cfg, run_cfg, dataset, out_dir)
    results = train_seed_batch(algorithm, algo_cfg, [run_cfg per seed], dataset, [out_dir per seed])
                                       # jax only: the seeds vmapped in one process, same files per seed

A run directory holds

    config.json      algorithm, both configs, dataset name/fingerprint/provenance, framework, commit
    metrics.jsonl    one JSON object per line: {"step", "kind": "train"|"eval", "train/<name>" ...}
                     (flat, namespaced keys; Appendix H diagnostics every ``log_every`` updates and
                     after the last one, evaluation every ``eval_every`` updates and at the end)
    checkpoint.pt    the full training state (networks, targets, optimisers, RNG, step) with a
                     SHA-256 digest of it, written every ``checkpoint_every`` updates and at the end:
                     to a temporary file in the same directory, fsynced, then renamed over the old one
    checkpoint.prev.pt  the checkpoint before it (the fallback when checkpoint.pt is damaged)
    result.json      final scores, wall time, updates/s with and without the evaluation, and the
                     seconds per phase of the loop (``time_s``: updates, log, eval, checkpoint,
                     other; written when the run finishes)
    divergence.json  the last diagnostics, when the divergence stop fired

Resume: rerunning with the same settings and directory continues from the checkpoint; metrics
lines past the checkpoint's step (written before a crash) are dropped, so the resumed run ends
with exactly the parameters and metrics of an uninterrupted one (same thread count). A directory
written with other settings is refused, never silently reused.

Damaged checkpoints: a checkpoint.pt that cannot be read (cut short, emptied, overwritten) or whose
contents do not match its digest is reported by name, moved aside to checkpoint.pt.damaged, and
the run resumes from checkpoint.prev.pt with a warning (the resumed run still ends exactly where an
uninterrupted one does: the metrics past the previous checkpoint's step are dropped and redone).
When the previous checkpoint is damaged or missing too the run is not restarted silently, since that
would throw away its metrics without a word: :class:`CheckpointDamaged` says what is wrong with each
file and how to start over (delete the run directory), and nothing in the directory is changed.

One loop: a run is a batch of one or more seeds (``train`` one, ``train_seed_batch`` several
vmapped by a framework that can), and the divergence policy is a flag of it (one seed raises
:class:`TrainingDiverged`; a batch records the seed and goes on with the others).

No framework is imported here. A framework plugs in through its entry point, a module named in
``impls.common.frameworks.FRAMEWORKS`` (``register_framework`` adds one): ``make_agent`` (an agent
with ``train_steps``, ``act``, ``state_dict``/``load_state_dict``), ``num_threads`` and the
checkpoint container (``save_checkpoint``/``load_checkpoint``/``digest_leaf``).

This module is the loop; what it writes and reads lives beside it:

    impls/common/run_files.py    the run directory's files, the run fingerprint, RunDirectoryMismatch
    impls/common/checkpoints.py  crash-safe checkpoint files (read_checkpoint, write_checkpoint,
                                 CheckpointDamaged; a trainer with a loop of its own uses them too)
    impls/common/progress.py     the progress line and the phase clock (PHASES, PhaseClock)
    impls/common/frameworks.py   the framework registry (FRAMEWORKS, framework, register_framework)
"""

from __future__ import annotations

import contextlib
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from impls.common import deep_configs, live_log
from impls.common.checkpoints import CheckpointDamaged, read_checkpoint, write_checkpoint  # noqa: F401  (handed on)
from impls.common.frameworks import FRAMEWORKS, framework, register_framework  # noqa: F401  (handed on)
from impls.common.preprocess import prepare
from impls.common.progress import PHASES, PhaseClock, ProgressLine  # noqa: F401  (PHASES handed on)
from impls.common.provenance import git_commit
from impls.common.run_files import (
    RunDirectoryMismatch,
    atomic_write_text,
    checkpoint_train_wall_s,
    read_run_checkpoint,
    run_fingerprint,
    save_run_checkpoint,
    write_config,
    write_result,
)

# Handed on by their old import path (``impls.common.training.X``), for the tests, benchmarks and outside
# code that name them there: CheckpointDamaged, read_checkpoint, write_checkpoint, FRAMEWORKS, framework,
# register_framework, PHASES, PhaseClock, RunDirectoryMismatch, run_fingerprint. The project's own
# modules import them from where they live.


class TrainingDiverged(RuntimeError):
    """A run's critic values became non-finite or exceeded the |Q| bound."""


@dataclass
class TrainResult:
    out_dir: Path
    steps: int
    resumed_from: int
    wall_s: float
    updates_per_s: float
    final: dict
    evals: list
    diverged: bool = False
    agent: object = None            # the trained agent (not serialised)
    time_s: dict | None = None      # where this call's wall time went (:class:`PhaseClock`)
    updates_per_s_excluding_eval: float = float("nan")   # updates / (wall - evaluation), this call
    # wall time of every call that trained this run, resumed ones included (None: a checkpoint from
    # before checkpoints recorded it), and all its updates over it
    wall_s_all_calls: float | None = None
    updates_per_s_all_calls: float | None = None


def evaluate(agent, dataset, episodes: int, seed: int) -> dict:
    """Deterministic-policy episodes in the dataset's environment (CORL eval_actor): returns and,
    where the dataset has reference returns, D4RL-normalised scores."""
    # here, not at the top: gymnasium is the optional `envs` extra, and impls.envs (which registers the
    # cvp/ environments) imports it; a run without evaluation needs neither
    import gymnasium as gym

    import impls.envs  # noqa: F401  (registers the cvp/ environments)

    if dataset.env_id is None:
        return {}
    env = gym.make(dataset.env_id)
    returns, lengths = [], []
    try:
        for ep in range(episodes):
            obs, _ = env.reset(seed=seed * 1000 + ep)
            done, total, length = False, 0.0, 0
            while not done:
                action = agent.act(np.asarray(obs, dtype=np.float32))[0]
                obs, reward, terminated, truncated, _ = env.step(action)
                total += float(reward)
                length += 1
                done = terminated or truncated
            returns.append(total)
            lengths.append(length)
    finally:
        env.close()
    out = {"return_mean": float(np.mean(returns)), "return_std": float(np.std(returns)),
           "length_mean": float(np.mean(lengths)), "returns": [float(r) for r in returns]}
    if dataset.ref_min_score is not None:
        scores = dataset.normalized_score(returns)
        out.update(normalized_score=float(np.mean(scores)), normalized_score_std=float(np.std(scores)),
                   ref_source=dataset.ref_source)
    return out


# ------------------------------------------------------------------------------- the loop

def _open_run(algorithm: str, algo_cfg, run_cfg, dataset, out: Path, data=None):
    """Validate, fingerprint and prepare a run; write its config.json (or refuse a directory that
    holds another run). Returns (fingerprint, prepared data)."""
    family = deep_configs.family_of(algorithm)
    deep_configs.validate(algo_cfg, family)
    deep_configs.validate(run_cfg)
    if algo_cfg.max_action != 1.0 and dataset.env_id is None:
        raise ValueError("max_action other than 1 needs an evaluation environment to check against")
    dataset.check_env_compatible(max_action=algo_cfg.max_action)   # actions inside the env's action space
    out.mkdir(parents=True, exist_ok=True)
    fingerprint = run_fingerprint(algorithm, algo_cfg, run_cfg, dataset)
    if data is None:
        data = prepare(dataset, algo_cfg, divergence_q_factor=run_cfg.divergence_q_factor)
    config_record = {"algorithm": algorithm, "family": family, "fingerprint": fingerprint,
                     "config": deep_configs.to_dict(algo_cfg), "run": deep_configs.to_dict(run_cfg),
                     "framework": run_cfg.framework, "commit": git_commit(),
                     "dataset": {"name": dataset.name, "fingerprint": dataset.fingerprint(),
                                 "n_transitions": len(dataset), "env_id": dataset.env_id,
                                 "ref_source": dataset.ref_source, "provenance": dataset.provenance},
                     "preprocessing": data.info()}
    write_config(out, config_record)
    return fingerprint, data


def _next_stop(step: int, run_cfg) -> int:
    """The next step at which the loop logs, evaluates or checkpoints."""
    return min(run_cfg.steps, *(((step // every) + 1) * every
                                for every in (run_cfg.log_every, run_cfg.eval_every, run_cfg.checkpoint_every)))


def _log_interval(stop: int, run_cfg) -> int:
    """The logging interval of the updates that end at ``stop``: ``log_every``, except in a run's last
    window when ``steps`` is no multiple of it, where it is ``steps`` so that the final update is logged
    too. That window holds no multiple of ``log_every`` (every one is a stop, :func:`_next_stop`), and
    ``steps`` is the only multiple of ``steps`` in it; the updates themselves are the same either way.
    A run whose ``steps`` is a multiple of ``log_every`` logs exactly what it logged before."""
    if stop == run_cfg.steps and run_cfg.steps % run_cfg.log_every:
        return run_cfg.steps
    return run_cfg.log_every


def _checkpoint_due(step: int, run_cfg) -> bool:
    return step % run_cfg.checkpoint_every == 0 or step == run_cfg.steps


def _eval_due(step: int, run_cfg, dataset) -> bool:
    return ((step % run_cfg.eval_every == 0 or step == run_cfg.steps) and run_cfg.eval_episodes > 0
            and dataset.env_id is not None)


class _OneAgent:
    """One agent driven as a batch of one seed (what a seed-batch trainer provides)."""

    def __init__(self, agent):
        self._agent = agent

    def agent(self, i: int):
        return self._agent

    def load(self, states: list) -> None:
        self._agent.load_state_dict(states[0])

    def train_logged(self, n_steps: int, log_every: int):
        for s, diag in self._agent.train_steps(n_steps, log_every):
            yield s, [diag]


def _run(algorithm: str, algo_cfg, run_cfgs: list, dataset, outs: list[Path], fw, make_trainer, *,
         stop_on_divergence: bool, evaluator, echo, progress_label: str, live_names: list[str], loggers: list,
         resumed, prepared=None) -> list[TrainResult]:
    """The loop: train (or resume) the seeds ``run_cfgs[i]`` into ``outs[i]`` together, with the
    trainer ``make_trainer(prepared_data)`` (``agent(i)``, ``load(states)``, ``train_logged``).

    Every ``log_every`` updates, and after the last one, each seed's diagnostics go to its metrics.jsonl
    (and live logger; :func:`_log_interval`);
    at each stop (:func:`_next_stop`) the divergence check, the evaluation and the checkpoint, seed
    by seed. A seed that diverges is recorded (divergence.json); then ``stop_on_divergence`` raises
    :class:`TrainingDiverged`, else the seed is checkpointed and leaves the batch while the others
    go on. ``resumed(start)`` is the line echoed when the runs continue from a checkpoint. ``prepared``:
    the dataset already through :func:`~impls.common.preprocess.prepare` for these configs (None: prepared
    here, once for every seed)."""
    fingerprints, data = [], prepared
    for rc, out in zip(run_cfgs, outs):
        fingerprint, data = _open_run(algorithm, algo_cfg, rc, dataset, out, data)
        fingerprints.append(fingerprint)
    rc0 = run_cfgs[0]
    seeds = [int(rc.seed) for rc in run_cfgs]
    with fw.num_threads(rc0.num_threads):
        trainer = make_trainer(data)
        checkpoints = [read_run_checkpoint(out, fp, rc0.steps, echo, fw) for out, fp in zip(outs, fingerprints)]
        evals: list[list[dict]] = [[] for _ in seeds]
        wall_before = [checkpoint_train_wall_s(ck) for ck in checkpoints]   # earlier calls' training time
        start = 0
        if any(ck is not None for ck in checkpoints):
            steps_at = {None if ck is None else int(ck["step"]) for ck in checkpoints}
            if len(steps_at) != 1:
                raise RunDirectoryMismatch(
                    f"the seed batch's checkpoints are at different steps ({sorted(map(str, steps_at))}); "
                    "finish these runs one seed at a time (train(), or a profile without vmap_seeds)")
            trainer.load([ck["agent"] for ck in checkpoints])
            evals = [list(ck["evals"]) for ck in checkpoints]
            start = int(checkpoints[0]["step"])
            echo(resumed(start))

        progress = ProgressLine(rc0.steps, start, rc0.progress, progress_label)
        active = list(range(len(seeds)))
        diverged: dict[int, str] = {}
        last_diag: list[dict] = [{} for _ in seeds]
        lives = [live_log.open_logger(spec, out, name, start_step=start,
                                      config={"algorithm": algorithm, **deep_configs.to_dict(algo_cfg),
                                              **deep_configs.to_dict(rc)})
                 for spec, out, name, rc in zip(loggers, outs, live_names, run_cfgs)]
        clock = PhaseClock()
        t0 = time.perf_counter()
        step = start

        def wall_so_far(i: int) -> float | None:
            return None if wall_before[i] is None else wall_before[i] + time.perf_counter() - t0
        with contextlib.ExitStack() as stack:
            files = [stack.enter_context((out / "metrics.jsonl").open("a")) for out in outs]
            for live in lives:
                stack.enter_context(contextlib.closing(live))

            def log(i: int, rec: dict) -> None:
                with clock("log"):
                    files[i].write(json.dumps(rec) + "\n")
                    files[i].flush()
                    lives[i].log(rec)   # the live logger (live_log: TensorBoard, W&B) sees what metrics.jsonl gets

            while step < rc0.steps and active:
                nxt = _next_stop(step, rc0)
                for mark, diags in clock.timed("updates", trainer.train_logged(nxt - step, _log_interval(nxt, rc0))):
                    for i in active:
                        last_diag[i] = {"step": mark, **diags[i]}
                        log(i, {"step": mark, "kind": "train", **{f"train/{k}": v for k, v in diags[i].items()}})
                step = nxt
                for i in list(active):
                    def log_i(rec: dict, i: int = i) -> None:
                        log(i, rec)

                    if rc0.divergence_stop and last_diag[i]:
                        if stop_on_divergence:
                            _check_divergence(last_diag[i], data.q_bound, outs[i], algorithm, log_i)
                        elif why := _divergence_reason(last_diag[i], data.q_bound):
                            _record_divergence(last_diag[i], why, data.q_bound, outs[i], algorithm, log_i)
                            diverged[i] = why
                            active.remove(i)
                            with clock("checkpoint"):
                                save_run_checkpoint(outs[i], fingerprints[i], step, trainer.agent(i).state_dict(),
                                                    evals[i], fw, train_wall_s=wall_so_far(i))
                            continue
                    ev = None
                    with clock("eval"):
                        if evaluator is not None and (step % rc0.eval_every == 0 or step == rc0.steps):
                            ev = {**evaluator(trainer.agent(i)), "step": step}
                        elif evaluator is None and _eval_due(step, rc0, dataset):
                            ev = {**evaluate(trainer.agent(i), dataset, rc0.eval_episodes, seeds[i]), "step": step}
                            progress.score = ev.get("normalized_score", ev.get("return_mean"))
                    if ev is not None:
                        evals[i].append(ev)
                        log(i, {"step": step, "kind": "eval", **{f"eval/{k}": v for k, v in ev.items() if k != "step"}})
                    if _checkpoint_due(step, rc0):
                        with clock("checkpoint"):
                            save_run_checkpoint(outs[i], fingerprints[i], step, trainer.agent(i).state_dict(), evals[i],
                                                fw, train_wall_s=wall_so_far(i))
                progress.update(step, force=step == rc0.steps)
        progress.close()
        wall = time.perf_counter() - t0
        time_s = clock.summary(wall)
        results = []
        for i, (out, rc) in enumerate(zip(outs, run_cfgs)):
            end = int(last_diag[i]["step"]) if i in diverged else step
            wall_all = None if wall_before[i] is None else wall_before[i] + wall
            rate, rate_no_eval, final, rate_all = write_result(out, algorithm, fingerprints[i], rc, start, end, wall,
                                                                last_diag[i], evals[i], diverged.get(i), time_s,
                                                                wall_all_calls=wall_all)
            results.append(TrainResult(out, rc.steps, start, wall, rate, final, evals[i], diverged=i in diverged,
                                       agent=trainer.agent(i), time_s=time_s,
                                       updates_per_s_excluding_eval=rate_no_eval, wall_s_all_calls=wall_all,
                                       updates_per_s_all_calls=rate_all))
        return results


def train(algorithm: str, algo_cfg, run_cfg, dataset, out_dir, *, echo=print, label: str | None = None,
          evaluator=None, logger=None, prepared=None) -> TrainResult:
    """Train (or resume) one run; see the module docstring. Raises TrainingDiverged on divergence.
    ``label`` names the run in progress lines (default: algorithm and seed). ``evaluator(agent) -> dict``
    (JSON numbers), when given, is the evaluation at every ``eval_every`` updates and at the end instead
    of the environment episodes (e.g. the maze's rollouts from every data state); it must not draw from
    the agent's generator, so the training is the same with or without it. ``logger``: a live logger that
    gets every metrics record too (``"tensorboard"``, ``"wandb"`` or an :class:`impls.common.live_log.LoggerSpec`;
    None: none), with ``label`` (default: the run directory's name) as the run name. ``prepared``: the
    dataset already prepared for ``algo_cfg`` (``prepare(dataset, algo_cfg, divergence_q_factor=...)``), for a
    caller that needs it too; None prepares it here."""
    fw = framework(run_cfg.framework)
    out = Path(out_dir)

    def make_trainer(data):
        return _OneAgent(fw.make_agent(algorithm, algo_cfg, data, run_cfg.seed, run_cfg.steps))

    return _run(algorithm, algo_cfg, [run_cfg], dataset, [out], fw, make_trainer, stop_on_divergence=True,
                evaluator=evaluator, echo=echo, progress_label=label or f"{algorithm} seed {run_cfg.seed}",
                live_names=[label or out.name], loggers=[logger],
                resumed=lambda start: f"[train] resuming {algorithm} from step {start} in {out}",
                prepared=prepared)[0]


def train_seed_batch(algorithm: str, algo_cfg, run_cfgs: list, dataset, out_dirs: list, *, echo=print,
                     label: str | None = None, logger=None, prepared=None) -> list[TrainResult]:
    """Several seeds of one run trained in one process by a framework that vmaps over the seed axis
    (the jax trainer's :class:`~impls.jax_impl.deep.sac.SeedBatch`: on a GPU, seeds for the price of
    about one). ``run_cfgs[i]`` (equal but for the seed) trains into ``out_dirs[i]``, which ends up
    holding exactly what :func:`train` writes for that seed -- config, metrics, evaluations,
    checkpoints -- so either trainer resumes the other's runs. A seed that diverges is recorded
    (divergence.json, ``TrainResult.diverged``) and leaves the batch's logs; the others go on.
    ``logger``: one live-logger spec for every seed, or a list of them (one per seed)."""
    if not run_cfgs or len(run_cfgs) != len(out_dirs):
        raise ValueError("train_seed_batch needs one run config per output directory")
    base = {**deep_configs.to_dict(run_cfgs[0]), "seed": None}
    if any({**deep_configs.to_dict(rc), "seed": None} != base for rc in run_cfgs):
        raise ValueError("train_seed_batch: the run configs must differ only in their seed")
    fw = framework(run_cfgs[0].framework)
    if not hasattr(fw, "make_seed_batch"):
        raise ValueError("seed batches are the jax trainer's (vmap); use framework 'jax' or train() per seed")
    fw.check_supported(algorithm, algo_cfg)
    outs = [Path(o) for o in out_dirs]
    seeds = [int(rc.seed) for rc in run_cfgs]
    loggers = list(logger) if isinstance(logger, (list, tuple)) else [logger] * len(outs)
    return _run(algorithm, algo_cfg, run_cfgs, dataset, outs, fw,
                lambda data: fw.make_seed_batch(algorithm, algo_cfg, data, seeds), stop_on_divergence=False,
                evaluator=None, echo=echo, progress_label=label or f"{algorithm} seeds {seeds}",
                live_names=[out.name for out in outs], loggers=loggers,
                resumed=lambda start: f"[train] resuming {algorithm} seeds {seeds} from step {start}",
                prepared=prepared)


def _divergence_reason(diag: dict, q_bound: float) -> str | None:
    bad = [k for k, v in diag.items() if k != "step" and not math.isfinite(v)]
    q_abs = max((abs(v) for k, v in diag.items() if k.startswith(("q1_", "q2_", "q_abs", "target_q"))
                 and math.isfinite(v)), default=0.0)
    if not bad and q_abs <= q_bound:
        return None
    return (f"non-finite diagnostics {bad}" if bad else
            f"|Q| = {q_abs:.4g} exceeds the bound {q_bound:.4g} (divergence_q_factor x max|r| / (1 - gamma))")


def _record_divergence(diag: dict, why: str, q_bound: float, out: Path, algorithm: str, log) -> None:
    record = {"step": diag["step"], "algorithm": algorithm, "reason": why, "q_bound": q_bound,
              "last_diagnostics": diag}
    atomic_write_text(out / "divergence.json", json.dumps(record, indent=1, default=str))
    log({"step": diag["step"], "kind": "divergence", "reason": why})


def _check_divergence(diag: dict, q_bound: float, out: Path, algorithm: str, log) -> None:
    why = _divergence_reason(diag, q_bound)
    if why is None:
        return
    _record_divergence(diag, why, q_bound, out, algorithm, log)
    raise TrainingDiverged(f"{algorithm} diverged at step {diag['step']}: {why}. Last diagnostics in "
                           f"{out / 'divergence.json'}; the run stopped (raise alpha, or --set divergence_stop=false "
                           "to train on regardless)")
