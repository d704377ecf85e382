"""Figure helpers shared by the experiment reports (matplotlib, headless).

A report's figure must read alone (issue 38): axis labels, a legend for every line and marker
style, text of at least :data:`MIN_FONT_PT` points at the saved size, and a caption written into
the markdown beside it (:func:`markdown`) -- what is plotted, from how many runs and updates,
what the markers mean, and "paper: X | ours: Y" (:func:`paper_vs_ours`) where a panel shows one of
the paper's claims.
"""

from __future__ import annotations

import contextlib
import textwrap
from pathlib import Path

#: the smallest text in a report's figures, in points at the saved size (readable when the
#: figure is shown at its own width)
MIN_FONT_PT = 9
#: panel titles and legends (matplotlib's default text is 10 pt, its tick labels too)
TITLE_PT = 10
LEGEND_PT = 9

_capturing: list[list] = []   # one list per open :func:`capture`: the (path, Figure) saved inside it


def pyplot():
    """matplotlib.pyplot on the Agg backend (reports are written without a screen)."""
    import matplotlib  # here, not at the top: matplotlib is the optional `reports` extra, loaded by a figure

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # after the backend is chosen

    return plt


def save(fig, path: Path, dpi: int, rect=None) -> Path:
    """Lay out (inside ``rect``, (left, bottom, right, top) in figure fractions: room for a legend
    below the panels), write and close ``fig``; returns ``path``. Inside :func:`capture` the figure
    is kept open (and handed to the caller) instead of closed."""
    fig.tight_layout(rect=rect)
    fig.savefig(path, dpi=dpi)
    if _capturing:
        _capturing[-1].append((Path(path), fig))
    else:
        pyplot().close(fig)
    return path


@contextlib.contextmanager
def capture():
    """Collect the figures :func:`save` writes inside the block, as a list of (path, Figure), left
    open so that a test can inspect their axes, legends and text; closed when the block ends."""
    figures: list = []
    _capturing.append(figures)
    try:
        yield figures
    finally:
        _capturing.remove(figures)
        for _, fig in figures:
            pyplot().close(fig)


def paper_vs_ours(paper, ours) -> str:
    """The words a panel showing one of the paper's claims carries: "paper: X | ours: Y"."""
    return f"paper: {paper} | ours: {ours}"


def wrap(text: str, width: int) -> str:
    """``text`` broken into lines of at most ``width`` characters (a panel title that fits its panel)."""
    return "\n".join(textwrap.fill(part, width) for part in text.split("\n"))


def proxy(label: str, **style):
    """A legend entry for something drawn without a legend handle of its own (arrows, annotations)."""
    from matplotlib.lines import Line2D  # matplotlib (optional, heavy) loads only when a figure is drawn

    return Line2D([], [], label=label, **style)


def arrow_proxy(label: str, color: str):
    """A legend entry for arrows (a quiver's, or an annotation's): a right-pointing arrow marker."""
    return proxy(label, color=color, marker=r"$\rightarrow$", markersize=14, linestyle="none")


def markdown(path: Path, alt: str, caption: str) -> list[str]:
    """A figure's lines in a report: the image, then its caption beside it."""
    return [f"![{alt}]({Path(path).name})", "", f"*Figure `{Path(path).name}`.* {caption}"]
