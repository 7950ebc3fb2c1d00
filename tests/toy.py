"""A toy rig for the design tests (not the bundled simulator): response tables with known truth."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

PERIOD = 1e-3


def toy_mean(torque: np.ndarray) -> float:
    """Mean displacement [counts] of a pulse: grows like (|A| − breakaway)^1.5 · τ, the breakaway
    falling with duration; positive torque moves in negative counts (as in the paper's Table 2).
    A general pulse acts as a rectangle of its mean level and length."""
    t = np.asarray(torque, dtype=np.float64)
    if t.size == 0:
        return 0.0
    a = float(t.mean())
    breakaway = 7.5 - 0.35 * (t.size - 1)
    excess = max(abs(a) - breakaway, 0.0)
    return -math.copysign(1.0, a) * 0.515 * excess**1.5 * t.size if excess else 0.0


def toy_measure(torque: np.ndarray, reps: int, rng: np.random.Generator) -> np.ndarray:
    """Integer displacements of ``reps`` repeats: scatter 12 % of the displacement plus 0.8."""
    mu = toy_mean(torque)
    half = 0.12 * abs(mu) + 0.8 if mu else 0.3
    return np.rint(mu + half * rng.uniform(-1, 1, reps)).astype(np.int64)


def stats_row(shape_id: str, torque: np.ndarray, x: np.ndarray, inflate: float = 1.3) -> dict:
    """A response row (RESPONSE columns) from repeats; the inflated bounds widen the half-ranges
    by ``inflate`` and half a count (a stand-in for the ingest stage's rule)."""
    t = np.asarray(torque, dtype=np.float64)
    rect = bool(np.all(t == t[0]))
    mn, mx = int(x.min()), int(x.max())
    c = (mn + mx) / 2
    return {
        "shape_id": shape_id,
        "kind": "rectangular" if rect else "general",
        "amplitude": float(t[0]) if rect else None,
        "duration": t.size * PERIOD,
        "sample_period": PERIOD,
        "torque": None if rect else [float(v) for v in t],
        "direction": int(np.sign(t.sum())),
        "n": int(x.size),
        "centre": c,
        "min": mn,
        "max": mx,
        "scatter": (mx - mn) / 2,
        "relative_scatter": (mx - mn) / 2 / abs(c) if c else None,
        "lower": c - inflate * (c - mn) - 0.5,
        "upper": c + inflate * (mx - c) + 0.5,
        "fit_centre": None,
        "fit_lower": None,
        "fit_upper": None,
        "settling_time": 0.04 + 4 * t.size * PERIOD,
    }


def synthetic_response(
    amplitudes: np.ndarray | None = None,
    durations_ms: range | list[int] = range(1, 11),
    reps: int = 10,
    seed: int = 0,
) -> pd.DataFrame:
    """A rectangular campaign on the toy rig: durations 1..10 ms, amplitudes −20..20 N·m."""
    rng = np.random.default_rng(seed)
    amps = np.arange(-20.0, 20.001, 0.25) if amplitudes is None else np.asarray(amplitudes)
    rows = []
    for tau in durations_ms:
        for a in amps:
            t = np.full(tau, float(a))
            rows.append(
                stats_row(f"rect:A={a:g}:tau={tau * PERIOD:g}", t, toy_measure(t, reps, rng))
            )
    return pd.DataFrame(rows)


def measure_pulses(torques: list[np.ndarray], reps: int, seed: int) -> pd.DataFrame:
    """Response rows of the toy rig for given pulses (one row per pulse)."""
    rng = np.random.default_rng(seed)
    rows = []
    for i, t in enumerate(torques):
        t = np.asarray(t, dtype=np.float64)
        sid = f"rect:A={t[0]!r}:tau={t.size * PERIOD:g}" if np.all(t == t[0]) else f"torque:{i}"
        rows.append(stats_row(sid, t, toy_measure(t, reps, rng)))
    return pd.DataFrame(rows)


def exact_response(points: dict[int, dict[float, tuple[float, float]]]) -> pd.DataFrame:
    """A response table from {samples: {amplitude: (lower, upper)}}, the same bounds for every
    statistic (raw, inflated, fitted)."""
    rows = []
    for n, table in points.items():
        for a, (lo, hi) in sorted(table.items()):
            c = (lo + hi) / 2
            rows.append(
                {
                    "shape_id": f"rect:A={a:g}:tau={n * PERIOD:g}",
                    "kind": "rectangular",
                    "amplitude": float(a),
                    "duration": n * PERIOD,
                    "sample_period": PERIOD,
                    "torque": None,
                    "direction": int(np.sign(a)),
                    "n": 10,
                    "centre": c,
                    "min": math.floor(lo),
                    "max": math.ceil(hi),
                    "scatter": (hi - lo) / 2,
                    "relative_scatter": None,
                    "lower": lo,
                    "upper": hi,
                    "fit_centre": c,
                    "fit_lower": lo,
                    "fit_upper": hi,
                    "settling_time": 0.05,
                }
            )
    return pd.DataFrame(rows)
