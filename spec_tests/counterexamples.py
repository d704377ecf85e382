"""Counter-examples as runnable Python: the inputs of a failing check as literals, and the
snippet an audit report prints (imports, the variant by its import path, the call).

    render_arguments({"problem": TabularProblem(...), "mu_q": 0.0})
        -> {"arguments": [["problem", "TabularProblem(mdp=...)"], ["mu_q", "0.0"]],
            "imports": ["from reference.mdp import TabularDataset, TabularMDP", ...]}
    snippet("examples.variants.gp_drops_gamma:IMPL", record) -> "from ... import ...\\n..."

Values are printed exactly (floats by ``repr``, which round-trips), so the snippet replays the
very example Hypothesis found. Supported values: None, bool, int, float, str, NumPy scalars
and arrays, tuples, lists, dicts, and dataclasses whose fields are all of these.
"""

from __future__ import annotations

import collections
import dataclasses
import math

import numpy as np

from reference.contract import BUILTIN

LINE = 88  # the snippet's line length: shorter containers stay on one line


def _float(v: float) -> str:
    if math.isnan(v):
        return 'float("nan")'
    if math.isinf(v):
        return 'float("inf")' if v > 0 else '-float("inf")'
    return repr(float(v))


class _Printer:
    def __init__(self):
        self.imports: dict[str, set[str]] = collections.defaultdict(set)

    def items(self, value) -> tuple[str, str, list[tuple[str, object]]] | None:
        """(opening, closing, [(prefix, item)]) for a container, None for an atom."""
        if isinstance(value, np.ndarray):
            return None
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            cls = type(value)
            self.imports[cls.__module__].add(cls.__qualname__)
            fields = [f for f in dataclasses.fields(value) if f.init]
            return f"{cls.__qualname__}(", ")", [(f"{f.name}=", getattr(value, f.name)) for f in fields]
        if isinstance(value, tuple):
            return "(", ",)" if len(value) == 1 else ")", [("", v) for v in value]
        if isinstance(value, list):
            return "[", "]", [("", v) for v in value]
        if isinstance(value, dict):
            return "{", "}", [(f"{self.atom(k)}: ", v) for k, v in value.items()]
        return None

    def atom(self, value) -> str:
        if value is None or isinstance(value, (bool, np.bool_)):
            return repr(None if value is None else bool(value))
        if isinstance(value, (int, np.integer)):
            return repr(int(value))
        if isinstance(value, (float, np.floating)):
            return _float(float(value))
        if isinstance(value, str):
            return repr(value)
        if isinstance(value, np.ndarray):
            self.imports["numpy"].add("np")
            body = self.render(value.tolist(), 0)
            return f"np.array({body}, dtype=np.{value.dtype.name})"
        raise TypeError(f"cannot print a {type(value).__name__} as a Python literal")

    def render(self, value, indent: int) -> str:
        parts = self.items(value)
        if parts is None:
            return self.atom(value)
        opening, closing, items = parts
        inner = [prefix + self.render(v, indent + 4) for prefix, v in items]
        one_line = opening + ", ".join(inner) + closing
        if len(one_line) + indent <= LINE and "\n" not in one_line:
            return one_line
        pad = " " * (indent + 4)
        body = "".join(f"{pad}{prefix}{self.render(v, indent + 4)},\n" for prefix, v in items)
        return f"{opening}\n{body}{' ' * indent}{closing.lstrip(',')}"

    def import_lines(self) -> list[str]:
        lines = []
        for module in sorted(self.imports):
            if module == "numpy":
                lines.append("import numpy as np")
            else:
                lines.append(f"from {module} import {', '.join(sorted(self.imports[module]))}")
        return lines


def render_arguments(arguments: dict) -> dict:
    """Each argument as Python source, and the imports that source needs (raises TypeError
    for a value that has no literal form)."""
    printer = _Printer()
    rendered = [[name, printer.render(value, 4)] for name, value in arguments.items()]
    return {"arguments": rendered, "imports": printer.import_lines()}


def variant_import(target: str) -> str:
    """``from pkg.mod import ATTR as impl`` for an implementation name or import path (for a deep
    critic loss, ``critic-loss=pkg.mod:fn``: the lines that wrap it, spec_tests.deep_variants)."""
    if target.startswith("critic-loss="):
        from spec_tests.deep_variants import import_lines

        return import_lines(target)
    module, attr = BUILTIN.get(target, target).split(":", 1)
    if "." in attr:
        raise ValueError(f"{target!r}: the attribute must be a plain name")
    return f"from {module} import {attr} as impl"


REFERENCE_IMPORT = variant_import("reference")


def snippet(target: str, record: dict) -> str:
    """The runnable counter-example: raises the recorded failure on ``target``; with the
    import line replaced by ``REFERENCE_IMPORT`` it checks the reference on the same inputs."""
    module, function = record["check"].split(":")
    lines = [*record["imports"], f"from {module} import {function}", "", variant_import(target), "",
             f"{function}("]
    lines.append("    impl,")
    lines += [f"    {name}={source}," for name, source in record["arguments"]]
    lines.append(")")
    return "\n".join(lines)
