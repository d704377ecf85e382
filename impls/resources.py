"""The data the suite ships, found through :mod:`importlib.resources` -- one place for every lookup.

The wheel carries, next to the code (``[tool.setuptools.package-data]`` in ``pyproject.toml``):

- ``impls/paper/``: the paper's numbers (Tables 1, 3-6 as CSV, extracted by
  ``reports/paper/extract_tables.py``; ``gp_claims.json``). ``reports/paper/`` links to them in a
  checkout;
- ``impls/experiments/configs/``: the experiments' YAML files (``gp_*.yaml``, the D4RL profiles
  ``d4rl/*.yaml``, the per-task files ``deep/<algorithm>/<task>.yaml``);
- ``impls/data/behaviour_policies/``: the shipped behaviour policies (``<task>-<kind>.npz``), their
  JSON sidecars and replay buffers (``<task>-medium.replay.npz``).

Every function returns a :class:`pathlib.Path`, so callers can glob and open files the usual way,
whether the suite runs from a checkout, an editable install or an installed wheel (a package
imported from a zip is extracted to a temporary directory that lives as long as the process).
"""

from __future__ import annotations

import atexit
import contextlib
from importlib import resources
from pathlib import Path

from impls.common.cli_text import closest

PAPER_PACKAGE = "impls.paper"
CONFIG_PACKAGE = "impls.experiments.configs"
DATA_PACKAGE = "impls.data"
POLICY_DIR = "behaviour_policies"
#: how a checkout-relative config path starts (README commands name files this way)
CONFIG_PREFIX = "impls/experiments/configs/"

_extracted = contextlib.ExitStack()
atexit.register(_extracted.close)
_cache: dict[tuple[str, tuple[str, ...]], Path] = {}


def package_path(package: str, *parts: str) -> Path:
    """The file or directory ``parts`` inside ``package`` as a real filesystem path."""
    key = (package, parts)
    if key not in _cache:
        ref = resources.files(package).joinpath(*parts)
        _cache[key] = ref if isinstance(ref, Path) else _extracted.enter_context(resources.as_file(ref))
    return _cache[key]


def paper_dir() -> Path:
    """The directory of the paper's numbers (``table*.csv``, ``gp_claims.json``)."""
    return package_path(PAPER_PACKAGE)


def paper_file(name: str) -> Path:
    """One of the paper's data files, e.g. ``paper_file("table1_d4rl.csv")``."""
    path = package_path(PAPER_PACKAGE, name)
    if not path.is_file():
        raise FileNotFoundError(f"the paper's data file {name!r} is not shipped in {PAPER_PACKAGE} ({path})")
    return path


def config_dir(*parts: str) -> Path:
    """The experiments' configuration directory, or a directory or file inside it."""
    return package_path(CONFIG_PACKAGE, *parts)


def task_config(algorithm: str, task: str) -> Path:
    """The per-task YAML of one algorithm (``deep/<algorithm>/<task>.yaml``; may not exist)."""
    return config_dir("deep", algorithm, f"{task}.yaml")


def behaviour_policies_dir() -> Path:
    """The shipped behaviour policies, their sidecars and replay buffers."""
    return package_path(DATA_PACKAGE, POLICY_DIR)


def shipped_configs() -> list[str]:
    """Every shipped config file, relative to :func:`config_dir` (``deep/cvp_sac/hopper-medium.yaml``,
    ``d4rl/quick.yaml``, ``gp_maze.yaml``, ...), sorted."""
    root = config_dir()
    return sorted(p.relative_to(root).as_posix() for p in root.rglob("*.yaml"))


def _deep_config_names() -> list[str]:
    """The names :func:`resolve_config` accepts for the per-task files (cvp-train's settings), without
    ``.yaml``: ``deep/cvp_sac/hopper-medium`` and ``cvp_sac/hopper-medium``."""
    stems = [r[: -len(".yaml")] for r in shipped_configs() if r.startswith("deep/")]
    return [*stems, *(s[len("deep/"):] for s in stems)]


def shipped_configs_summary() -> str:
    """cvp-train's shipped configs (the per-task files ``deep/ALGORITHM/TASK.yaml``) in a sentence."""
    deep = [r[len("deep/"):-len(".yaml")].split("/", 1) for r in shipped_configs() if r.startswith("deep/")]
    return (f"The shipped configs are ALGORITHM/TASK (the files {config_dir('deep')}/ALGORITHM/TASK.yaml) with "
            f"ALGORITHM in {', '.join(sorted({a for a, _ in deep}))} and TASK in "
            f"{', '.join(sorted({t for _, t in deep}))}")


def _shipped_relative(text: str) -> str:
    """A ``--config`` value as a path inside the config directory: what follows its last ``configs``
    directory (``impls/experiments/configs/deep/x.yaml``, ``configs/deep/x.yaml`` -> ``deep/x.yaml``),
    else the value itself."""
    parts = Path(text).parts
    if "configs" in parts[:-1]:
        last = len(parts) - 1 - parts[::-1].index("configs")
        return Path(*parts[last + 1:]).as_posix()
    return Path(text).as_posix()


def resolve_config(name: str | Path) -> Path:
    """A ``--config`` argument as a file: the path itself when it exists; else the shipped file it
    names -- ``impls/experiments/configs/deep/cvp_sac/hopper-medium.yaml`` (the checkout path, so the
    README's commands work from an installed wheel too; any path ending in ``configs/<file>``),
    ``deep/cvp_sac/hopper-medium.yaml`` or ``cvp_sac/hopper-medium`` (an algorithm's per-task file).
    Raises FileNotFoundError naming what was tried, the nearest shipped name and the shipped ones."""
    path = Path(name)
    if path.is_file():
        return path
    rel = _shipped_relative(path.as_posix())
    if not rel.endswith((".yaml", ".yml")):
        rel += ".yaml"
    tried = [config_dir(*Path(rel).parts)]
    if not rel.startswith(("deep/", "d4rl/")):
        tried.append(config_dir("deep", *Path(rel).parts))
    for candidate in tried:
        if candidate.is_file():
            return candidate
    asked = Path(_shipped_relative(path.as_posix()))
    ext = asked.suffix if asked.suffix in (".yaml", ".yml") else ""
    near = closest(asked.with_suffix("").as_posix() if ext else asked.as_posix(), _deep_config_names())
    raise FileNotFoundError(f"config file {name} does not exist (nor does the shipped "
                            + " or ".join(str(c) for c in tried) + ")."
                            + (f" Did you mean --config {near[0]}{ext}?" if near else "")
                            + f" {shipped_configs_summary()}")
