"""What the training loop says while it runs and where its time goes: the progress line on stderr
(:class:`ProgressLine`) and the seconds per phase of the loop (:class:`PhaseClock`, ``PHASES``),
which ``result.json`` records as ``time_s``."""

from __future__ import annotations

import contextlib
import math
import os
import sys
import time


class ProgressLine:
    """A one-line progress bar on stderr: steps, updates/s, ETA, latest score. With
    ``$CVP_PROGRESS_LINES=N`` (set by the experiment runners, whose workers share one terminal)
    it prints a whole line every N seconds instead of redrawing one."""

    def __init__(self, total: int, start: int, enabled: bool, label: str):
        self.total, self.start, self.enabled, self.label = total, start, enabled, label
        self.t0 = time.perf_counter()
        self.last_print = 0.0
        self.score = None
        lines = os.environ.get("CVP_PROGRESS_LINES")
        self.line_every = float(lines) if lines else None

    def update(self, step: int, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if not force and now - self.last_print < (self.line_every or 2.0):
            return
        self.last_print = now
        rate = (step - self.start) / max(now - self.t0, 1e-9)
        eta = (self.total - step) / rate if rate > 0 else float("inf")
        frac = step / self.total
        bar = "#" * int(30 * frac) + "-" * (30 - int(30 * frac))
        score = "" if self.score is None else f" score {self.score:.1f}"
        eta_s = f"{eta / 60:.1f} min" if math.isfinite(eta) else "?"
        if self.line_every:
            print(f"[{self.label}] {step}/{self.total} {rate:.1f} upd/s ETA {eta_s}{score}", file=sys.stderr,
                  flush=True)
            return
        print(f"\r[{self.label}] |{bar}| {step}/{self.total} {rate:.1f} upd/s ETA {eta_s}{score}   ",
              end="", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.enabled and not self.line_every:
            print(file=sys.stderr, flush=True)


#: the loop's phases, in the order result.json lists them; ``other`` is the rest of the wall time
#: (divergence checks, progress lines, Python between the phases)
PHASES = ("updates", "log", "eval", "checkpoint", "other")

_END = object()


class PhaseClock:
    """Seconds a training call spends per phase (``PHASES``): what says where the time goes when the
    loop's rate falls short of the bare update's (``nox -s bench``). ``with clock("eval"): ...``"""

    def __init__(self):
        self.seconds = dict.fromkeys(PHASES, 0.0)

    @contextlib.contextmanager
    def __call__(self, phase: str):
        t = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[phase] += time.perf_counter() - t

    def timed(self, phase: str, iterable):
        """Iterate ``iterable``, counting the time spent producing each item to ``phase``."""
        it = iter(iterable)
        while True:
            with self(phase):
                item = next(it, _END)
            if item is _END:
                return
            yield item

    def summary(self, wall: float) -> dict:
        """The phases' seconds with ``other`` = wall minus the timed phases, and ``total`` = wall."""
        timed = sum(v for k, v in self.seconds.items() if k != "other")
        return {**{k: v for k, v in self.seconds.items() if k != "other"}, "other": max(wall - timed, 0.0),
                "total": wall}
