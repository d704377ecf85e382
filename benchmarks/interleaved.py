"""Paths timed round by round in one process, so that a change of load hits every path alike.

Timing the paths one after another (pytest-benchmark's own rounds) lets the machine's load drift
between them: on a shared 2-core machine at load 4-6 the bf16 path's ratio to the yardstick read
3.39x against 4.56x on a quiet one. Here every round runs each path once (the order rotated each
round, so that no path always follows the same one), the 1-minute load average is read after each
round, and the ratios are taken within a round before their median is taken over rounds.

    times = interleave({"corl_cql": step_cql, "fused": step_fused}, rounds=7)
    table = summarise(times, steps={"corl_cql": 3, "fused": 3}, yardstick="corl_cql")
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable

import numpy as np


def interleave(entries: dict[str, Callable[[], object]], rounds: int, warmup_rounds: int = 1,
               clock: Callable[[], float] = time.perf_counter,
               load: Callable[[], tuple] = os.getloadavg) -> dict:
    """Run each of ``entries`` (name -> a callable doing one round's work) once per round for
    ``rounds`` rounds after ``warmup_rounds`` untimed ones. Round r runs the entries in their order
    rotated by r. Returns {"seconds": {name: [one per round]}, "load_average": [after each round],
    "order": [each round's order], "rounds": rounds}."""
    if rounds < 1:
        raise ValueError(f"rounds must be at least 1, got {rounds}")
    if not entries:
        raise ValueError("nothing to time: no entries")
    names = list(entries)
    for _ in range(warmup_rounds):
        for name in names:
            entries[name]()
    seconds: dict[str, list[float]] = {name: [] for name in names}
    loads, orders = [], []
    for r in range(rounds):
        order = names[r % len(names):] + names[:r % len(names)]
        for name in order:
            t0 = clock()
            entries[name]()
            seconds[name].append(clock() - t0)
        loads.append(float(load()[0]))
        orders.append(order)
    return {"seconds": seconds, "load_average": loads, "order": orders, "rounds": rounds}


def summarise(times: dict, steps: dict[str, float], yardstick: str) -> dict[str, dict]:
    """Per entry: ``median_rate`` and ``best_rate`` (steps / the median and the fastest round's
    seconds), ``ratio_median`` (the median over rounds of this entry's rate over the yardstick's in
    the same round) and ``ratio_best`` (best rate over the yardstick's best rate), plus the rounds.
    ``steps[name]``: the work one round of the entry does (updates, or seed-updates)."""
    seconds = times["seconds"]
    if yardstick not in seconds:
        raise ValueError(f"the yardstick {yardstick!r} was not timed (timed: {sorted(seconds)})")
    yard_rates = steps[yardstick] / np.asarray(seconds[yardstick], dtype=float)
    out = {}
    for name, secs in seconds.items():
        secs = np.asarray(secs, dtype=float)
        rates = steps[name] / secs
        out[name] = {"median_rate": float(np.median(rates)), "best_rate": float(rates.max()),
                     "ratio_median": float(np.median(rates / yard_rates)),
                     "ratio_best": float(rates.max() / yard_rates.max()),
                     "rounds": len(secs), "steps_per_round": steps[name]}
    return out
