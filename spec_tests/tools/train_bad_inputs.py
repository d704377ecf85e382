"""Bad inputs fed to ``cvp-train``: one malformed setting, dataset or checkpoint per
case, and what the command does with it (the cvp-train rows of ``python -m spec_tests.tools.bad_inputs``).

    from spec_tests.tools.train_bad_inputs import cases, run_case
    for case in cases():
        print(case["name"], "|", case["before"], "|", run_case(case))

Each case is a dict:

``name``    what is wrong, e.g. ``"alpha=inf"``;
``argv``    the ``cvp-train`` arguments (``{data}`` / ``{bad_actions}`` stand for the tiny datasets
            :func:`run_case` writes: 200 maze-shaped transitions evaluated in ``cvp/ContinuousMaze-v0``,
            actions in [-1, 1], resp. every action 5.0; ``--out`` is added by :func:`run_case`);
``damage``  for the checkpoint cases: how the run's checkpoint files are damaged after a first,
            successful run of ``argv`` with ``steps=20``, before the same command is rerun with
            ``steps=40`` (a resume): ``empty``, ``cut`` (first half kept), ``random`` (overwritten
            with as many random bytes), ``bitflip`` (one byte in the middle inverted), ``both``
            (``checkpoint.pt`` and ``checkpoint.prev.pt`` emptied);
``before``  the outcome measured at commit b6d73ab, before this issue's changes, by running
            :func:`run_case` against ``git archive b6d73ab`` (``run_case(case, root=DIR)``).

:func:`run_case` runs the case in a fresh subprocess (``python -m impls.train``) against the
repository at ``root`` (default: this checkout) and returns one line: ``exit N: <what it said>``.
Every case runs a few seconds: the bad settings fail before training, the others train tiny
networks for 20-40 updates. The module imports nothing from the project, so it runs against any
version of it.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]

#: tiny, fast settings every case starts from (a valid run of about a second)
TINY = ["steps=20", "log_every=10", "eval_every=20", "eval_episodes=0", "checkpoint_every=10", "progress=false",
        "num_threads=1", "batch_size=16"]
_SAC_NETS = ["actor_hidden=[8,8]", "critic_hidden=[8,8]"]
_NETS = {"cvp_sac": _SAC_NETS, "sac": _SAC_NETS, "cql": _SAC_NETS, "cvp_td3": _SAC_NETS, "td3": _SAC_NETS,
         "td3_bc": _SAC_NETS, "iql": ["hidden=[8,8]"], "bc": ["hidden=[8,8]"]}


def _argv(settings: list[str], algorithm: str = "cvp_sac", data: str = "{data}") -> list[str]:
    return [algorithm, "--dataset", data, "--set", *TINY, *_NETS[algorithm], *settings]


# (name, argv, damage); the outcomes before are in BEFORE
_CASES: list[tuple[str, list[str], str | None]] = [
    # --- malformed settings
    ("alpha=inf", _argv(["alpha=inf"]), None),
    ("mu_q=nan", _argv(["mu_q=nan"]), None),
    ("mu_q=-inf", _argv(["mu_q=-inf"]), None),
    ("tau=2", _argv(["tau=2"]), None),
    ("divergence_q_factor=-1", _argv(["divergence_q_factor=-1"]), None),
    ("log_std_min=5 log_std_max=-5", _argv(["log_std_min=5", "log_std_max=-5"]), None),
    ("dataset actions 5.0, action space [-1, 1]", _argv([], data="{bad_actions}"), None),
    # --- the other numeric settings validate() now checks (one per rule)
    ("actor_lr=inf", _argv(["actor_lr=inf"]), None),
    ("critic_lr=0", _argv(["critic_lr=0"]), None),
    ("batch_size=0", _argv(["batch_size=0"]), None),
    ("gamma=1.5", _argv(["gamma=1.5"]), None),
    ("n_samples=0", _argv(["n_samples=0"]), None),
    ("max_action=-1", _argv(["max_action=-1"]), None),
    ("max_action=2 (beyond the action space [-1, 1])", _argv(["max_action=2"]), None),
    ("state_norm_eps=0", _argv(["state_norm_eps=0"]), None),
    ("target_entropy=nan", _argv(["target_entropy=nan"]), None),
    ("alpha_multiplier=-1", _argv(["alpha_multiplier=-1"]), None),
    ("cql_alpha=-1 (cql)", _argv(["cql_alpha=-1"], "cql"), None),
    ("cql_temp=0 (cql)", _argv(["cql_temp=0"], "cql"), None),
    ("cql_clip_diff_min=1 cql_clip_diff_max=-1 (cql)", _argv(["cql_clip_diff_min=1", "cql_clip_diff_max=-1"], "cql"),
     None),
    ("policy_noise=-0.2 (cvp_td3)", _argv(["policy_noise=-0.2"], "cvp_td3"), None),
    ("sigma_a=nan (cvp_td3)", _argv(["sigma_a=nan"], "cvp_td3"), None),
    ("bc_alpha=-1 (cvp_td3)", _argv(["bc_alpha=-1"], "cvp_td3"), None),
    ("temperature=-3 (iql)", _argv(["temperature=-3"], "iql"), None),
    ("exp_adv_max=0 (iql)", _argv(["exp_adv_max=0"], "iql"), None),
    ("seed=-1", _argv(["seed=-1"]), None),
    ("divergence_q_factor=nan", _argv(["divergence_q_factor=nan"]), None),
    # --- damaged checkpoints (a finished 20-update run, damaged, resumed to 40 updates)
    ("checkpoint.pt emptied", _argv([]), "empty"),
    ("checkpoint.pt cut in half", _argv([]), "cut"),
    ("checkpoint.pt overwritten with random bytes", _argv([]), "random"),
    ("checkpoint.pt with one byte flipped", _argv([]), "bitflip"),
    ("checkpoint.pt and checkpoint.prev.pt emptied", _argv([]), "both"),
]

#: outcomes at b6d73ab (see the module docstring), by case name
BEFORE: dict[str, str] = {
    'alpha=inf':
        "exit 3: cvp-train: cvp_sac diverged at step 10: non-finite diagnostics ['q_pseudo_mean', 'qf1_loss', 'qf2_loss', 'reg1_loss', 'reg2_loss', 'q1_mean', 'q1_max', 'q2_mean', 'q2_max', 'q_abs_max', 'target_q_mean', 'target_q_max', 'entropy_coef', 'alpha_loss', 'log_pi', 'policy_loss']. Last diagnostics in <t...",
    'mu_q=nan':
        "exit 3: cvp-train: cvp_sac diverged at step 10: non-finite diagnostics ['q_pseudo_mean', 'qf1_loss', 'qf2_loss', 'reg1_loss', 'reg2_loss', 'q1_mean', 'q1_max', 'q2_mean', 'q2_max', 'q_abs_max', 'target_q_mean', 'target_q_max', 'entropy_coef', 'alpha_loss', 'log_pi', 'policy_loss']. Last diagnostics in <t...",
    'mu_q=-inf':
        "exit 3: cvp-train: cvp_sac diverged at step 10: non-finite diagnostics ['q_pseudo_mean', 'qf1_loss', 'qf2_loss', 'reg1_loss', 'reg2_loss', 'q1_mean', 'q1_max', 'q2_mean', 'q2_max', 'q_abs_max', 'target_q_mean', 'target_q_max', 'entropy_coef', 'alpha_loss', 'log_pi', 'policy_loss']. Last diagnostics in <t...",
    'tau=2':
        'exit 0: cvp-train: cvp_sac on <tmp>/tiny.npz: 20 updates; results in <tmp>/run',
    'divergence_q_factor=-1':
        'exit 3: cvp-train: cvp_sac diverged at step 10: |Q| = 0.01621 exceeds the bound -100 (divergence_q_factor x max|r| / (1 - gamma)). Last diagnostics in <tmp>/run/divergence.json; the run stopped (raise alpha, or --set divergence_stop=false to train on regardless)',
    'log_std_min=5 log_std_max=-5':
        'exit 0: cvp-train: cvp_sac on <tmp>/tiny.npz: 20 updates; results in <tmp>/run',
    'dataset actions 5.0, action space [-1, 1]':
        'exit 0: cvp-train: cvp_sac on <tmp>/actions5.npz: 20 updates; results in <tmp>/run',
    'actor_lr=inf':
        "exit 3: cvp-train: cvp_sac diverged at step 10: non-finite diagnostics ['q_pseudo_mean', 'qf1_loss', 'qf2_loss', 'reg1_loss', 'reg2_loss', 'q1_mean', 'q1_max', 'q2_mean', 'q2_max', 'q_abs_max', 'target_q_mean', 'target_q_max', 'entropy_coef', 'alpha_loss', 'log_pi', 'policy_loss']. Last diagnostics in <t...",
    'critic_lr=0':
        'exit 2: cvp-train: error: critic_lr must be > 0, got 0.0',
    'batch_size=0':
        'exit 2: cvp-train: error: batch_size must be >= 1, got 0',
    'gamma=1.5':
        'exit 2: cvp-train: error: gamma must lie in [0, 1), got 1.5',
    'n_samples=0':
        'exit 2: cvp-train: error: n_samples must be >= 1, got 0',
    'max_action=-1':
        'exit 0: cvp-train: cvp_sac on <tmp>/tiny.npz: 20 updates; results in <tmp>/run',
    'max_action=2 (beyond the action space [-1, 1])':
        'exit 0: cvp-train: cvp_sac on <tmp>/tiny.npz: 20 updates; results in <tmp>/run',
    'state_norm_eps=0':
        'exit 0: cvp-train: cvp_sac on <tmp>/tiny.npz: 20 updates; results in <tmp>/run',
    'target_entropy=nan':
        "exit 3: cvp-train: cvp_sac diverged at step 10: non-finite diagnostics ['q_pseudo_mean', 'qf1_loss', 'qf2_loss', 'reg1_loss', 'reg2_loss', 'q1_mean', 'q1_max', 'q2_mean', 'q2_max', 'q_abs_max', 'target_q_mean', 'target_q_max', 'entropy_coef', 'alpha_loss', 'log_pi', 'policy_loss']. Last diagnostics in <t...",
    'alpha_multiplier=-1':
        'exit 0: cvp-train: cvp_sac on <tmp>/tiny.npz: 20 updates; results in <tmp>/run',
    'cql_alpha=-1 (cql)':
        'exit 0: cvp-train: cql on <tmp>/tiny.npz: 20 updates; results in <tmp>/run',
    'cql_temp=0 (cql)':
        "exit 3: cvp-train: cql diverged at step 10: non-finite diagnostics ['cql_std_q1', 'q_rand_mean', 'qf1_loss', 'qf2_loss', 'reg1_loss', 'reg2_loss', 'q1_mean', 'q1_max', 'q2_mean', 'q2_max', 'q_abs_max', 'target_q_mean', 'target_q_max', 'entropy_coef', 'alpha_loss', 'log_pi', 'policy_loss']. Last diagnosti...",
    'cql_clip_diff_min=1 cql_clip_diff_max=-1 (cql)':
        'exit 0: cvp-train: cql on <tmp>/tiny.npz: 20 updates; results in <tmp>/run',
    'policy_noise=-0.2 (cvp_td3)':
        'exit 0: cvp-train: cvp_td3 on <tmp>/tiny.npz: 20 updates; results in <tmp>/run',
    'sigma_a=nan (cvp_td3)':
        "exit 3: cvp-train: cvp_td3 diverged at step 10: non-finite diagnostics ['q_pseudo_mean', 'qf1_loss', 'qf2_loss', 'reg1_loss', 'reg2_loss', 'q1_mean', 'q1_max', 'q2_mean', 'q2_max', 'q_abs_max', 'target_q_mean', 'target_q_max', 'actor_loss']. Last diagnostics in <tmp>/run/divergence.json; the run stopped ...",
    'bc_alpha=-1 (cvp_td3)':
        'exit 0: cvp-train: cvp_td3 on <tmp>/tiny.npz: 20 updates; results in <tmp>/run',
    'temperature=-3 (iql)':
        'exit 0: cvp-train: iql on <tmp>/tiny.npz: 20 updates; results in <tmp>/run',
    'exp_adv_max=0 (iql)':
        'exit 0: cvp-train: iql on <tmp>/tiny.npz: 20 updates; results in <tmp>/run',
    'seed=-1':
        'exit 0: cvp-train: cvp_sac on <tmp>/tiny.npz: 20 updates; results in <tmp>/run',
    'divergence_q_factor=nan':
        'exit 3: cvp-train: cvp_sac diverged at step 10: |Q| = 0.01621 exceeds the bound nan (divergence_q_factor x max|r| / (1 - gamma)). Last diagnostics in <tmp>/run/divergence.json; the run stopped (raise alpha, or --set divergence_stop=false to train on regardless)',
    'checkpoint.pt emptied':
        'exit 1: EOFError: Ran out of input',
    'checkpoint.pt cut in half':
        'exit 1: OSError: [Errno 22] Invalid argument',
    'checkpoint.pt overwritten with random bytes':
        "exit 1: _pickle.UnpicklingError: invalid load key, '_'.",
    'checkpoint.pt with one byte flipped':
        "exit 3: cvp-train: cvp_sac diverged at step 30: non-finite diagnostics ['qf1_loss', 'qf2_loss']. Last diagnostics in <tmp>/run/divergence.json; the run stopped (raise alpha, or --set divergence_stop=false to train on regardless)",
    'checkpoint.pt and checkpoint.prev.pt emptied':
        'exit 1: EOFError: Ran out of input',
}


def cases() -> list[dict]:
    """Every case (see the module docstring); fresh dicts, safe to modify."""
    return [{"name": name, "argv": list(argv), "before": BEFORE[name], "damage": damage}
            for name, argv, damage in _CASES]


def tiny_maze_transitions(n: int = 200, seed: int = 0) -> dict[str, np.ndarray]:
    """``n`` random maze-shaped transitions (states in [0, 3]², actions in [-1, 1]², reward 1 and
    terminal inside the goal square [2, 3] x [0, 1]), as D4RL-style arrays."""
    rng = np.random.default_rng(seed)
    s = rng.uniform(0, 3, (n, 2))
    a = rng.uniform(-1, 1, (n, 2))
    s2 = s + a
    r = ((s2[:, 0] > 2) & (s2[:, 0] < 3) & (s2[:, 1] > 0) & (s2[:, 1] < 1)).astype(float)
    return dict(observations=s, actions=a, rewards=r, next_observations=s2, terminals=r.copy(), timeouts=np.zeros(n))


def _write_datasets(d: Path) -> dict[str, str]:
    """The tiny datasets of the cases (:func:`tiny_maze_transitions`, evaluated in the maze)."""
    common = tiny_maze_transitions()
    a = common.pop("actions")
    common["env_id"] = np.array("cvp/ContinuousMaze-v0")
    paths = {"data": d / "tiny.npz", "bad_actions": d / "actions5.npz"}
    np.savez(paths["data"], actions=a, **common)
    np.savez(paths["bad_actions"], actions=np.full_like(a, 5.0), **common)
    return {k: str(v) for k, v in paths.items()}


def _damage(run: Path, how: str, rng: np.random.Generator) -> None:
    ck = run / "checkpoint.pt"
    raw = ck.read_bytes() if ck.exists() else b""
    if how == "empty":
        ck.write_bytes(b"")
    elif how == "cut":
        ck.write_bytes(raw[: len(raw) // 2])
    elif how == "random":
        ck.write_bytes(rng.integers(0, 256, len(raw), dtype=np.uint8).tobytes())
    elif how == "bitflip":
        b = bytearray(raw)
        b[len(b) // 2] ^= 0xFF
        ck.write_bytes(bytes(b))
    elif how == "both":
        ck.write_bytes(b"")
        (run / "checkpoint.prev.pt").write_bytes(b"")
    else:
        raise ValueError(f"unknown damage {how!r}")


def _summary(proc: subprocess.CompletedProcess, tmp: Path) -> str:
    """``exit N: <line>``: cvp-train's error line, or its result line (stdout) after any warning."""
    def lines(text):
        out = [ln.strip() for ln in text.replace("\r", "\n").splitlines() if ln.strip()]
        return [ln.replace(str(tmp), "<tmp>") for ln in out if not ln.startswith("[") or "resuming" in ln]

    err, std = lines(proc.stderr), lines(proc.stdout)
    errors = [ln for ln in err if ln.startswith("cvp-train:")]
    warned = [ln for ln in err if "warning" in ln.lower()]
    if proc.returncode == 0:
        said = (std or errors or [""])[-1]
        if warned:
            said = f"{warned[0]} -> {said}"
    else:
        said = (errors or err or ["(no output)"])[-1]
    said = re.sub(r" \(\d+(\.\d+)? upd/s this call\)", "", " ".join(said.split()))   # timings vary
    return f"exit {proc.returncode}: {said if len(said) <= 500 else said[:497] + '...'}"


def run_case(case: dict, *, root: str | os.PathLike | None = None, python: str = sys.executable,
             timeout: float = 300.0) -> str:
    """Run ``case`` in a subprocess against the checkout at ``root``; its outcome in one line."""
    root = Path(root) if root is not None else ROOT
    env = {**os.environ, "PYTHONPATH": str(root), "OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "default"}
    with tempfile.TemporaryDirectory(prefix="cvp_bad_input_") as tmp:
        tmp = Path(tmp)
        data = _write_datasets(tmp)
        argv = [a.format(**data) for a in case["argv"]]
        out = tmp / "run"

        def cvp_train(args):
            return subprocess.run([python, "-m", "impls.train", *args, "--out", str(out)], check=False, cwd=root, env=env,
                                  capture_output=True, text=True, timeout=timeout)

        if case.get("damage"):
            first = cvp_train(argv)
            if first.returncode != 0:
                return f"(the undamaged run failed) {_summary(first, tmp)}"
            _damage(out, case["damage"], np.random.default_rng(0))
            argv = [a.replace("steps=20", "steps=40") if a == "steps=20" else a for a in argv]
        return _summary(cvp_train(argv), tmp)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="cvp-train's bad inputs: before (b6d73ab) and now")
    parser.add_argument("--root", help="run against this checkout (default: this one)")
    parser.add_argument("-k", help="only cases whose name contains this")
    args = parser.parse_args(argv)
    for case in cases():
        if args.k and args.k not in case["name"]:
            continue
        print(f"| {case['name']} | {case['before']} | {run_case(case, root=args.root)} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
