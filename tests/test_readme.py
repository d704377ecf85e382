"""The README is a landing page whose commands work as pasted, and docs/ is reachable from it.

- the README stays short (at most 200 lines) and links every page of docs/;
- no "issue N" in the README or docs/: such numbers mean nothing to a reader;
- every relative link of the README and docs/ names a file that exists (and, into a markdown file,
  a heading that exists);
- every command in the shell blocks of the README and docs/ starts with an entry point of this project
  (or pip / git / nox with a session the noxfile defines), and that entry point's --help exits 0;
- the README states CI's commands (.ci/run) and the main command;
- the generated blocks (the timing table, the errata) are what `python docs/generate.py` writes;
- the README's goals walked on tiny data: the variant skeleton written and audited, a 5,000-transition
  forged dataset trained on by its id, leaving a metrics file with the final step and its evaluation.
"""

from __future__ import annotations

import ast
import functools
import importlib.util
import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = sorted((ROOT / "docs").glob("*.md"))
PAGES = [README, *DOCS]
MAX_LINES = 200
#: commands that are not this project's: allowed in the README without a --help check
FOREIGN = {"pip", "git", "tensorboard", "wandb", "minari", "cd", "export"}


def _text(path: Path) -> str:
    return path.read_text(encoding="utf-8")


def _rel(path: Path) -> str:
    return str(path.relative_to(ROOT))


def _code_blocks(text: str, languages=("bash", "sh", "shell", "console")) -> list[str]:
    return [m.group(2) for m in re.finditer(r"^```(\w*)\n(.*?)^```", text, re.DOTALL | re.MULTILINE) if m.group(1) in languages]


def _commands(block: str) -> list[list[str]]:
    """The commands of a shell block: continuation lines joined, comments dropped, split at && and ;."""
    out = []
    for line in block.replace("\\\n", " ").splitlines():
        tokens = shlex.split(line, comments=True)
        command: list[str] = []
        for tok in [*tokens, "&&"]:
            if tok in ("&&", ";", "||"):
                while command and re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*=.*", command[0]):
                    command.pop(0)                       # FOO=bar cmd: an environment assignment
                if command:
                    out.append(command)
                command = []
            else:
                command.append(tok)
    return out


def _without_code(text: str) -> str:
    return re.sub(r"^```.*?^```", "", text, flags=re.DOTALL | re.MULTILINE)


def _slug(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation dropped, spaces to hyphens."""
    heading = re.sub(r"[`*]|\[([^\]]*)\]\([^)]*\)", lambda m: m.group(1) or "", heading.strip()).lower()
    return re.sub(r"[^\w\- ]", "", heading).replace(" ", "-")


def _anchors(path: Path) -> set[str]:
    return {_slug(m.group(1)) for m in re.finditer(r"^#{1,6} (.+)$", _without_code(_text(path)), re.MULTILINE)}


def _links(path: Path) -> list[str]:
    text = _without_code(_text(path))
    return [m.group(1) for m in re.finditer(r"\]\(([^)\s]+)\)", text)]


def test_readme_is_a_landing_page():
    lines = _text(README).splitlines()
    assert len(lines) <= MAX_LINES, f"README.md has {len(lines)} lines (at most {MAX_LINES}): move text to docs/"


def test_every_docs_page_is_linked_from_the_readme():
    assert DOCS, "docs/ has no pages"
    linked = {(README.parent / link.split("#")[0]).resolve() for link in _links(README) if not link.startswith("#")}
    missing = [_rel(p) for p in DOCS if p.resolve() not in linked]
    assert not missing, f"docs pages not linked from README.md: {missing}"


def test_no_issue_numbers_in_readme_or_docs():
    found = [f"{_rel(p)}:{i}: {line.strip()}" for p in [*PAGES, *sorted((ROOT / "docs").glob("*.py"))]
             for i, line in enumerate(_text(p).splitlines(), 1) if re.search(r"\bissues? #?\d+", line, re.IGNORECASE)]
    assert not found, "issue numbers mean nothing to a reader:\n" + "\n".join(found)


def test_every_relative_link_resolves():
    broken = []
    for page in PAGES:
        for link in _links(page):
            if re.match(r"[a-z][a-z0-9+.-]*:", link):          # http:, https:, mailto:
                continue
            target, _, anchor = link.partition("#")
            path = (page.parent / target).resolve() if target else page
            if not path.exists():
                broken.append(f"{_rel(page)}: {link} (no file {target})")
            elif anchor and path.suffix == ".md" and anchor not in _anchors(path):
                broken.append(f"{_rel(page)}: {link} (no heading #{anchor} in {_rel(path)})")
    assert not broken, "broken links:\n" + "\n".join(broken)


def _scripts() -> dict[str, str]:
    """[project.scripts] of pyproject.toml: console script -> "module:function" (no tomllib before 3.11)."""
    section = re.search(r"^\[project\.scripts\]\n(.*?)(?=^\[|\Z)", _text(ROOT / "pyproject.toml"), re.DOTALL | re.MULTILINE)
    assert section, "pyproject.toml has no [project.scripts]"
    return dict(re.findall(r'^([\w-]+)\s*=\s*"([\w.]+:\w+)"', section.group(1), re.MULTILINE))


def _nox_sessions() -> set[str]:
    tree = ast.parse(_text(ROOT / "noxfile.py"))
    return {node.name for node in tree.body if isinstance(node, ast.FunctionDef)
            and any("session" in ast.unparse(d) for d in node.decorator_list)}


@functools.cache
def _help_status(entry: str) -> tuple[int, str]:
    """Exit status and output of `<entry> --help`; entry is a console script name or a module."""
    scripts = _scripts()
    if entry in scripts:
        module, func = scripts[entry].split(":")
        code = f"import sys; sys.argv[0] = {entry!r}; from {module} import {func} as main; sys.exit(main())"
        argv = [sys.executable, "-c", code, "--help"]
    else:
        argv = [sys.executable, "-m", entry, "--help"]
    env = {**os.environ, "MPLBACKEND": "Agg", "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, timeout=300, env=env, check=False)
    return proc.returncode, proc.stdout + proc.stderr


def _readme_commands(page: Path = README) -> list[list[str]]:
    return [cmd for block in _code_blocks(_text(page)) for cmd in _commands(block)]


@pytest.mark.parametrize("page", PAGES, ids=_rel)
def test_commands_start_with_an_entry_point_whose_help_works(page):
    scripts, sessions, problems = _scripts(), _nox_sessions(), []
    commands = _readme_commands(page)
    assert commands or page != README, "the README has no shell commands"
    for cmd in commands:
        head = cmd[0]
        if head in FOREIGN:
            continue
        if head == "nox":
            named = [cmd[i + 1] for i, tok in enumerate(cmd[:-1]) if tok == "-s"]
            problems += [f"{shlex.join(cmd)}: no nox session {s!r}" for s in named if s not in sessions]
            continue
        if head in ("python", "python3") and cmd[1:2] == ["-m"]:
            entry = cmd[2]
        elif head in scripts:
            entry = head
        else:
            problems.append(f"{shlex.join(cmd)}: {head!r} is not an entry point of this project")
            continue
        status, output = _help_status(entry)
        if status != 0:
            problems.append(f"{shlex.join(cmd)}: `{entry} --help` exited {status}:\n{output[-2000:]}")
    assert not problems, "\n".join(problems)


def test_readme_states_the_ci_commands_and_the_main_command():
    lines = [shlex.split(line, comments=True) for line in _text(ROOT / ".ci" / "run").splitlines()]
    ci = [cmd for cmd in lines if "nox" in cmd and "pip" not in cmd]
    ci_sessions = [[tok for tok in cmd[cmd.index("nox") + 1:] if not tok.startswith("--")] for cmd in ci]
    assert ci_sessions, ".ci/run runs no nox command"
    readme = [cmd[1:] for cmd in _readme_commands() if cmd[0] == "nox"]
    for session in ci_sessions:
        if session == ["-s", "lint"]:
            assert "nox -s lint" in _text(README), "the README does not name CI's lint command"
        else:
            assert session in readme, f"CI runs `nox {' '.join(session)}`; the README's commands do not"
    assert ["-s", "reproduce"] in readme, "the README does not give the main command, nox -s reproduce"


def _generate():
    spec = importlib.util.spec_from_file_location("docs_generate", ROOT / "docs" / "generate.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_generated_blocks_are_current():
    stale = _generate().stale()
    assert not stale, (f"out of date: {', '.join(_rel(p) for p in stale)}: run `python docs/generate.py` "
                       "(the committed measurements or errata changed)")


def test_timing_table_names_a_machine_or_says_not_recorded_for_every_figure():
    rows = _generate().timing_lines()[2:]
    assert rows
    for row in rows:
        cells = [c.strip() for c in row.strip("|").split(" | ")]
        assert len(cells) == 4 and cells[2], row
        sources = [s for s in re.findall(r"`([^`]+)`", cells[3]) if s.startswith("reports/")]
        assert sources and all((ROOT / s.split("*")[0]).exists() for s in sources), row


# ------------------------------------------------------------------ the README's goals, walked

def _section(title_start: str) -> str:
    text = _text(README)
    found = re.search(rf"^## {re.escape(title_start)}.*?(?=^## )", text, re.DOTALL | re.MULTILINE)
    assert found, f"no README section starting '## {title_start}'"
    return found.group(0)


def _run(cmd: list[str], cwd: Path, env: dict) -> subprocess.CompletedProcess:
    scripts = _scripts()
    if cmd[0] in scripts:
        module, func = scripts[cmd[0]].split(":")
        code = f"import sys; sys.argv[0] = {cmd[0]!r}; from {module} import {func} as main; sys.exit(main())"
        cmd = [sys.executable, "-c", code, *cmd[1:]]
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=1800, check=False)


@pytest.fixture
def walk_env(tmp_path):
    return {**os.environ, "CVP_DATASETS_DIR": str(tmp_path / "cvp_datasets"), "MPLBACKEND": "Agg",
            "MINARI_DATASETS_PATH": str(tmp_path / "minari"), "OMP_NUM_THREADS": "1",
            "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}


def test_goal_audit_a_variant_skeleton_written_and_audited(tmp_path, walk_env):
    commands = [c for block in _code_blocks(_section("Goal 1")) for c in _commands(block)]
    new, audit = commands[0], commands[1]
    assert new[:2] == ["cvp-audit", "--new"] and audit[0] == "cvp-audit"
    written = _run(new, tmp_path, walk_env)
    assert written.returncode == 0, written.stdout + written.stderr
    audited = _run(audit + ["--out-dir", str(tmp_path / "audits")], tmp_path, walk_env)
    assert audited.returncode == 0, audited.stdout + audited.stderr          # the skeleton conforms as written
    (report,) = (tmp_path / "audits").glob("*.md")
    assert "conforms" in _text(report).split("\n## ")[0]


def test_goal_train_a_small_forged_dataset_by_id(tmp_path, walk_env):
    """The first two commands of Goal 3: forge 5,000 transitions, train on them by id for a few hundred
    updates; the metrics file holds the final step, and that step's evaluation."""
    commands = [c for block in _code_blocks(_section("Goal 3")) for c in _commands(block)]
    forge, train = commands[0], commands[1]
    assert forge[0] == "cvp-datasets" and train[:2] == ["cvp-train", "cvp_sac"]
    steps = int(next(tok.split("=", 1)[1] for tok in train if tok.startswith("steps=")))
    assert steps <= 1000, "the README's first training command should be a short run"
    for cmd in (forge, train):
        done = _run(cmd, tmp_path, walk_env)
        assert done.returncode == 0, shlex.join(cmd) + "\n" + done.stdout[-3000:] + done.stderr[-3000:]
    out = tmp_path / train[train.index("--out") + 1]
    records = [json.loads(line) for line in _text(out / "metrics.jsonl").splitlines() if line.strip()]
    assert records, "empty metrics.jsonl"
    at_end = [r for r in records if r.get("step") == steps]
    assert any(k.startswith("train/") for r in at_end for k in r), "the final step's training diagnostics are missing"
    assert any("eval/normalized_score" in r for r in at_end), "the final step's evaluation is missing"
    assert "metrics in" in done.stdout + done.stderr                          # the last line says where they are
