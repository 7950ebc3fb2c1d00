"""Benchmark: the PID gain search (``toolkit.sim.pid.search``) against one run per candidate.

Measured in one run, on the ``paper`` rig, for the budget of the demo's certified table
(max_pulses 7 × pulse period 0.02 s = 0.14 s) and targets within ±100 counts:

* ``seconds``: ``search(rig, 0.14, targets=100, deadzone=2)``: the 28 candidates (7 bandwidths ×
  4 integral scales) on 48 tuning episodes each, all 1,344 joints in one lockstep run of
  ``run_pid`` with a set of gains per episode.
* ``baseline_seconds``: the same 28 candidates, the same tuning episodes and initial states, one
  ``run_pid`` call per candidate (48 joints in lockstep each), as a search written without
  per-episode gains would run them. ``speedup`` is the baseline's time over the search's.
* ``same_choice``: the baseline's figures give the same candidate and the same figures.

The last line is one JSON object with the figures.
"""

from __future__ import annotations

import json
import math
import time

import numpy as np

from toolkit.sim import PlantState, load_rig
from toolkit.sim.pid import (
    SEARCH_BANDWIDTHS,
    SEARCH_EPISODES,
    SEARCH_INTEGRAL_SCALES,
    SEARCH_SEED,
    run_pid,
    search,
    tune,
)

BUDGET = 0.14
TARGETS = 100
DEADZONE = 2


def baseline(rig, found) -> tuple[float, list[tuple[float, float]]]:
    """One run_pid call per candidate on the search's tuning episodes: (seconds, p95 and max)."""
    rng = np.random.default_rng([SEARCH_SEED, 0x9D])
    n = SEARCH_EPISODES
    starts = rng.integers(0, rig.counts_per_rev, size=n, dtype=np.int64)
    goals = starts + rng.integers(-TARGETS, TARGETS + 1, size=n, dtype=np.int64)
    draws = np.random.default_rng([SEARCH_SEED, 0xC1])
    fraction = draws.uniform(0.0, 1.0, size=n)
    scale = 1.0 + rig.drift * draws.uniform(-1.0, 1.0, size=n)
    figures = []
    t0 = time.perf_counter()
    for f in SEARCH_BANDWIDTHS:
        for m in SEARCH_INTEGRAL_SCALES:
            g = tune(rig, bandwidth=2 * math.pi * f / rig.sample_period, integral_scale=m)
            state = PlantState.at_rest(rig, starts, fraction, scale)
            r = run_pid(rig, starts, goals, g, duration=BUDGET, deadzone=DEADZONE, state=state)
            e = np.abs(r.final_errors).astype(float)
            figures.append((float(np.percentile(e, 95, method="inverted_cdf")), float(e.max())))
    return time.perf_counter() - t0, figures


def main() -> None:
    rig = load_rig("paper")
    t0 = time.perf_counter()
    found = search(rig, BUDGET, targets=TARGETS, deadzone=DEADZONE)
    seconds = time.perf_counter() - t0
    base_seconds, base_figures = baseline(rig, found)
    same = base_figures == [(c["p95"], c["max"]) for c in found.candidates]
    speedup = base_seconds / seconds
    print(f"search, 28 candidates x 48 episodes in lockstep: {seconds:.2f} s")
    print(f"baseline, one run_pid per candidate:            {base_seconds:.2f} s")
    print(f"speedup {speedup:.1f}x; same figures per candidate: {same}")
    print(
        json.dumps(
            {
                "benchmark": "pid_search",
                "seconds": round(seconds, 3),
                "baseline_seconds": round(base_seconds, 3),
                "speedup": round(speedup, 2),
                "same_choice": same,
                "target_speedup": 3.0,
            }
        )
    )


if __name__ == "__main__":
    main()
