"""What the console scripts print: nearest-match suggestions for unknown names, and docstrings as plain
text for ``--help`` (no Sphinx or reST markup).

    did_you_mean("cvp_sca", ["cvp_sac", "sac"])    ->  " Did you mean cvp_sac?"
    plain(":func:`impls.common.stability.verdict`")  ->  "impls.common.stability.verdict"
"""

from __future__ import annotations

import difflib
import re
from collections.abc import Iterable


def closest(word: str, options: Iterable[str], n: int = 1, cutoff: float = 0.6) -> list[str]:
    """The ``n`` options nearest to ``word`` (difflib's ratio, at least ``cutoff``), nearest first."""
    return difflib.get_close_matches(str(word), [str(o) for o in options], n=n, cutoff=cutoff)


def did_you_mean(word: str, options: Iterable[str], n: int = 1, cutoff: float = 0.6) -> str:
    """``" Did you mean X?"`` (a sentence to append to an error message) for the nearest option to
    ``word``, or ``""`` when none is near."""
    close = closest(word, options, n=n, cutoff=cutoff)
    return f" Did you mean {' or '.join(close)}?" if close else ""


_ROLE = re.compile(r":(?:py:)?(?:func|mod|class|meth|data|attr|obj|exc|ref|doc|const):`~?([^`<]+?)(?:\s*<[^>]*>)?`")
_LITERAL = re.compile(r"``([^`]+)``")
_EMPHASIS = re.compile(r"(?<![\w*])\*([^\s*][^*]*?)\*(?![\w*])")


def plain(text: str) -> str:
    """``text`` (a docstring) without Sphinx roles (``:func:`x``` -> ``x``), reST literals
    (````x```` -> ``x``) and ``*emphasis*``."""
    text = _ROLE.sub(lambda m: m.group(1), text)
    text = _LITERAL.sub(lambda m: m.group(1), text)
    return _EMPHASIS.sub(lambda m: m.group(1), text)
