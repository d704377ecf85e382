"""The shape of the code, read from its source (nothing is imported): no ``impls/`` module over 700
lines; no import cycle in the project (between packages or inside one, function-level imports
counted); the spec suite's tools above its library; and, in ``impls/``, an import inside a function
only where an optional dependency (or a module that loads one) is the reason, with a comment saying
so."""

from __future__ import annotations

import ast
import functools
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
IMPLS = ROOT / "impls"
MAX_LINES = 700

#: the import names of the optional extras (pyproject.toml's optional-dependencies): what may be imported
#: inside a function, directly or through a first-party module that loads one at import
OPTIONAL = {"torch", "jax", "optax", "gymnasium", "minari", "mujoco", "h5py", "matplotlib", "yaml", "rliable",
            "pandas", "ray", "tensorboard", "wandb"}
#: standard-library modules that exist on some platforms only
PLATFORM_ONLY = {"fcntl"}
#: modules whose function-level imports are about *when* a module loads, not what it needs: the calibration's
#: measuring child pins itself to a core before numpy or a framework starts its threads
IMPORT_ORDER_MATTERS = {"impls.experiments.calibration"}


#: the project's first-party packages (tests/ aside): the import graph the cycle test reads
PACKAGES = ("reference", "impls", "spec_tests", "examples", "benchmarks")


def _modules() -> dict[str, Path]:
    out = {}
    for path in sorted(p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")):
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


MODULES = _modules()
IMPLS_MODULES = [m for m in MODULES if m == "impls" or m.startswith("impls.")]
TREES = {name: ast.parse(path.read_text()) for name, path in MODULES.items()}


def _targets(module: str, node: ast.Import | ast.ImportFrom) -> list[str]:
    """The modules an import statement loads (first-party: the longest known module; else the top name)."""
    if isinstance(node, ast.Import):
        names = [a.name for a in node.names]
    else:
        if node.level:
            base = module.split(".")
            if MODULES[module].name != "__init__.py":
                base = base[:-1]
            base = base[: len(base) - (node.level - 1)]
            package = ".".join(base + ([node.module] if node.module else []))
        else:
            package = node.module or ""
        names = [f"{package}.{a.name}" if f"{package}.{a.name}" in MODULES else package for a in node.names]
    out = []
    for name in names:
        parts = name.split(".")
        while len(parts) > 1 and ".".join(parts) not in MODULES:
            parts.pop()
        out.append(".".join(parts))
    return out


@functools.cache
def _imports(module: str) -> tuple:
    """(node, in a function) for every import statement of ``module`` but ``from __future__``."""
    def walk(node, in_function):
        for child in ast.iter_child_nodes(node):
            inside = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, (ast.Import, ast.ImportFrom)) and not (
                    isinstance(child, ast.ImportFrom) and child.module == "__future__"):
                yield child, inside
            yield from walk(child, inside)
    return tuple(walk(TREES[module], False))


def _graph(function_level: bool) -> dict[str, set[str]]:
    edges: dict[str, set[str]] = {m: set() for m in MODULES}
    for m in MODULES:
        for node, inside in _imports(m):
            if inside and not function_level:
                continue
            edges[m] |= {t for t in _targets(m, node) if t in MODULES and t != m}
    return edges


def _cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10 * len(edges)))
    index, low, on_stack, stack, out = {}, {}, set(), [], []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(edges[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def _loads_optional(module: str, seen: set[str] | None = None) -> set[str]:
    """The optional packages importing ``module`` loads: its module-level imports, its packages'
    ``__init__``, and the same of every first-party module it imports at the top."""
    seen = set() if seen is None else seen
    if module in seen:
        return set()
    seen.add(module)
    out: set[str] = set()
    parents = [".".join(module.split(".")[:i]) for i in range(1, module.count(".") + 1)]
    for node, inside in _imports(module):
        if inside:
            continue
        for t in _targets(module, node):
            if t in MODULES:
                out |= _loads_optional(t, seen)
            elif t.split(".")[0] in OPTIONAL:
                out.add(t.split(".")[0])
    for p in parents:
        if p in MODULES:
            out |= _loads_optional(p, seen)
    return out


def _has_reason(lines: list[str], lineno: int) -> bool:
    """A comment on the import's line, or as the nearest line above it that is not blank, ``try:`` or
    another import (one comment may speak for a block of imports)."""
    if "#" in lines[lineno - 1]:
        return True
    for line in reversed(lines[: lineno - 1]):
        text = line.strip()
        if not text or text == "try:" or text.startswith(("import ", "from ")):
            continue
        return text.startswith("#")
    return False


def test_no_impls_module_exceeds_700_lines():
    sizes = {m: len(MODULES[m].read_text().splitlines()) for m in IMPLS_MODULES}
    assert not {m: n for m, n in sizes.items() if n > MAX_LINES}, f"modules over {MAX_LINES} lines"


def test_the_import_graph_has_no_cycle():
    """Over every first-party package (reference, impls, spec_tests, examples, benchmarks), between
    packages and inside one."""
    assert _cycles(_graph(function_level=False)) == []
    assert _cycles(_graph(function_level=True)) == [], "a cycle hidden by function-level imports"


def test_the_suite_s_tools_sit_above_its_library():
    """spec_tests/tools (the command-line tools) imports the spec suite's library; nothing outside
    tools imports a tool, and no runtime package (reference, impls) imports the spec suite."""
    edges = _graph(function_level=True)
    upward = sorted(f"{m} -> {t}" for m in MODULES for t in edges[m]
                    if t.startswith("spec_tests.tools") and not m.startswith("spec_tests.tools"))
    assert not upward, upward
    runtime = sorted(f"{m} -> {t}" for m in MODULES for t in edges[m]
                     if m.split(".")[0] in ("reference", "impls") and t.split(".")[0] == "spec_tests")
    assert not runtime, runtime


def test_function_level_imports_load_an_optional_dependency_and_say_why():
    unjustified, silent = [], []
    for m in IMPLS_MODULES:
        path = MODULES[m]
        lines = path.read_text().splitlines()
        for node, inside in _imports(m):
            if not inside:
                continue
            where = f"{path.relative_to(ROOT)}:{node.lineno}"
            if not _has_reason(lines, node.lineno):
                silent.append(where)
            if m in IMPORT_ORDER_MATTERS:
                continue
            for t in _targets(m, node):
                top = t.split(".")[0]
                needed = (_loads_optional(t) if t in MODULES else {top} & OPTIONAL) or ({top} & PLATFORM_ONLY)
                if not needed:
                    unjustified.append(f"{where} imports {t}, which loads no optional dependency: import it at the top")
    assert not silent, f"function-level imports without a comment saying why: {silent}"
    assert not unjustified, unjustified


def test_the_checks_see_what_they_check():
    # the graph reader finds the imports it should (a reader that found nothing would pass every test above)
    top = _graph(function_level=False)
    assert "impls.common.run_files" in top["impls.common.training"]
    assert "impls.common.frameworks" in top["impls.common.checkpoints"]
    assert _loads_optional("impls.torch_impl.deep.sac") >= {"torch"}
    assert _loads_optional("impls.data.builtin") >= {"gymnasium"}
    assert not _loads_optional("impls.common.training")
    assert _cycles({"a": {"b"}, "b": {"a"}, "c": set()}) == [["a", "b"]]
    assert "spec_tests.tools.conformance_report" in top["spec_tests.tools.audit"]
    assert "reference.validation" in top["impls.torch_impl"]
