"""A toy rig for the design tests (not the bundled simulator): response tables with known truth."""

from __future__ import annotations

import copy
import math
import struct

import numpy as np
import pandas as pd

from toolkit.evidence import nodes_sha256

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


def f32(x: float) -> float:
    return struct.unpack("f", struct.pack("f", x))[0]


def reference_pulse(nodes: list[tuple[int, list[float]]], deadzone: int, e: int) -> list[float]:
    """The pulse of the runtime semantics (docs/architecture.md), plain Python, float32 rounding."""
    if -deadzone <= e <= deadzone:
        return []
    if e < nodes[0][0]:
        return list(nodes[0][1])
    if e >= nodes[-1][0]:
        return list(nodes[-1][1])
    j = max(i for i, (d, _) in enumerate(nodes) if d <= e)
    (d0, q0), (d1, q1) = nodes[j], nodes[j + 1]
    w = f32(f32(e - d0) / f32(d1 - d0))
    n = max(len(q0), len(q1))
    q0 = list(q0) + [0.0] * (n - len(q0))
    q1 = list(q1) + [0.0] * (n - len(q1))
    return [f32(a + f32(w * f32(b - a))) for a, b in zip(q0, q1, strict=True)]


def bounds_from_table(resp: pd.DataFrame, torque: list[float], lo_col: str, hi_col: str):
    """Straight from the definitions: a constant pulse of n samples at amplitude A has the bounds
    of the measured rectangle, or the linear interpolation of the two measured amplitudes around
    it (the zero pulse moving nothing when no zero amplitude was measured)."""
    while torque and torque[-1] == 0.0:
        torque = torque[:-1]
    assert torque and all(t == torque[0] for t in torque), "a rectangular pulse"
    amp, n = torque[0], len(torque)
    rect = resp[(resp["kind"] == "rectangular") & np.isclose(resp["duration"], n * PERIOD)]
    pts = {
        float(a): (float(lo), float(hi))
        for a, lo, hi in zip(rect["amplitude"], rect[lo_col], rect[hi_col], strict=True)
    }
    pts.setdefault(0.0, (0.0, 0.0))
    for a, b in pts.items():
        if abs(a - amp) <= 1e-6 * max(1.0, abs(amp)):
            return b
    below = max(a for a in pts if a < amp)
    above = min(a for a in pts if a > amp)
    t = (amp - below) / (above - below)
    lo = pts[below][0] + t * (pts[above][0] - pts[below][0])
    hi = pts[below][1] + t * (pts[above][1] - pts[below][1])
    return lo, hi


def general_rows(pulses: dict[int, list[float]], half: float = 0.5) -> pd.DataFrame:
    """Measured general pulses: {desired d: torque samples}, moving d ± half."""
    rows = []
    for d, torque in sorted(pulses.items()):
        rows.append(
            {
                "shape_id": f"torque:d={d}",
                "kind": "general",
                "amplitude": None,
                "duration": len(torque) * PERIOD,
                "sample_period": PERIOD,
                "torque": [float(t) for t in torque],
                "direction": int(np.sign(-sum(torque))),
                "n": 10,
                "centre": float(d),
                "min": math.floor(d - half),
                "max": math.ceil(d + half),
                "scatter": half,
                "relative_scatter": half / abs(d),
                "lower": d - half,
                "upper": d + half,
                "fit_centre": None,
                "fit_lower": None,
                "fit_upper": None,
                "settling_time": 0.05,
            }
        )
    return pd.DataFrame(rows)


def sealed(doc: dict) -> dict:
    """A hand-edited controller document with its evidence rewritten to match its nodes.

    The tests that edit nodes (awkward float32 pulses, a weakened table) are about the runtimes
    or the closed loop, not the evidence: this forges what :func:`toolkit.evidence.check_evidence`
    checks (the nodes' digest, the strongest and longest pulse measured), as only a test should.
    """
    doc = copy.deepcopy(doc)
    torques = [np.abs(np.asarray(n["torque"], dtype=np.float64)) for n in doc["nodes"]]
    cert = doc["certificate"]
    cert["nodes_sha256"] = nodes_sha256(doc["nodes"])
    cert["measured"] = {
        "torque": max([cert["measured"]["torque"], *(float(t.max()) for t in torques if t.size)]),
        "duration": max(
            [cert["measured"]["duration"], *(t.size * doc["sample_period"] for t in torques)]
        ),
    }
    if doc.get("out_of_sample") is not None:
        doc["out_of_sample"]["nodes_sha256"] = cert["nodes_sha256"]
    return doc


def sweep_table(samples: int = 5, alpha: float = 0.5, range_: int = 40):
    """A design on an exact rectangular sweep at one duration (both directions): displacement
    1.5·(|A| − 4)^1.5 counts, ±0.2·sqrt of it, for |A| = 5..20 N·m; positive torque moves in
    negative counts."""
    from toolkit.design import design

    points = {}
    for a in np.arange(5.0, 20.5, 1.0):
        mu = 1.5 * (a - 4.0) ** 1.5
        half = 0.2 * math.sqrt(mu)
        points[float(a)] = (-mu - half, -mu + half)
        points[float(-a)] = (mu - half, mu + half)
    response = exact_response({samples: points})
    return design(response, alpha=alpha, range=range_, objective="fewest", allow_few_repeats=True)
