"""Refit the ``paper`` rig preset against the paper's figures; write ``tools/paper_candidate.toml``.

Usage::

    nice -n 5 .venv/bin/python tools/fit_paper_rig.py            # fit, write, check
    nice -n 5 .venv/bin/python tools/fit_paper_rig.py --check    # only check the written file
    nice -n 5 .venv/bin/python tools/fit_paper_rig.py --maxfev 400 --out other.toml

Deterministic: every campaign uses seed 1 (10 repeats, random initial positions and drifts from
the seed, the surface from ``surface_seed`` 1996), the closed loop uses verify's draw with seed 1,
and the search (Nelder-Mead from a fixed start, then a fixed coordinate polish) has no random
element; the same command writes the same file.

Objective (minimised; every term is zero where its target is met, so the value is a weighted
count of how far the preset misses, not a likelihood):

* Table 2 (``toolkit.sim.calibration.TABLE_2``): for each node pulse (10 repeats, seed 1), the
  distance of the paper's displacement outside the repeats' [min, max], relative to
  ``1 + 0.1 |paper|``, squared; plus 0.05 x (log ratio of |centre| + 1 to |paper| + 1)^2 so that
  the centres stay near the paper's within the scatter.
* Reach (paper grid, 451 shapes x 10, seed 1): the largest centre displacement counting up (the
  negative-torque direction) outside [112, 168] counts, squared, in units of 10 counts. The
  direction counting down is reported but carries only weight 0.01: with node 1 at 135 counts
  for 20 N·m, 5 ms it cannot come below about 250 counts at 10 ms in a joint whose displacement
  grows at least linearly with the pulse duration (see the report).
* ξ (as ``toolkit ingest`` estimates it: largest half-range / |centre| over the grid's shapes with
  |centre| >= 10 counts): 20 x max(0, ξ - 0.8).
* Scatter at a few counts: median half-range / |centre| of the grid's shapes at 2..6 counts below
  0.30: 10 x the shortfall.
* Condition (10) of Table 2 used as a controller (deadzone 4, range 128): the pulses it emits for
  every 4 < |d| <= 100, 10 repeats each (seed 1), raw extremes; 4 x the mean of max(0, lhs -
  0.45) plus 0.05 per d at which lhs >= 0.5.
* Closed loop of that table (200 episodes, targets within ±100 counts, verify's draw, seed 1):
  20 x max(0, 0.99 - success within 6 pulses) + max(0, 1.8 - mean pulses) (more pulses than
  today's 1.3, as in the paper's Figs 8 and 9).
* Constraints (each 10 + distance): Coulomb friction higher along negative torque, Coulomb <=
  static, and every benchtop distinction of tests/test_sim_rig.py (inertia outside 0.5..2x the
  benchtop's, every friction level more than 10 % from the benchtop's); settling < 0.1 s is
  checked at the end.

The parameters are searched in logarithmic coordinates within box bounds (``PARAMETERS``); the
encoder, control, saturation, surface seed and integration step are kept.
"""

from __future__ import annotations

import argparse
import builtins
import dataclasses
import math
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from toolkit.controller import ControllerTable  # noqa: E402
from toolkit.sim import calibration as cal  # noqa: E402
from toolkit.sim import grid_shapes, load_rig, simulate_campaign  # noqa: E402
from toolkit.sim.closed_loop import run_episodes  # noqa: E402
from toolkit.sim.rig import Rig  # noqa: E402
from toolkit.sim.shapes import PulseShape  # noqa: E402

COUNT = 2.0 * math.pi / 1024000  # one count of the paper's encoder [rad]

# (field, lower, upper): searched in log coordinates within [lower, upper].
PARAMETERS: tuple[tuple[str, float, float], ...] = (
    ("amplifier_time_constant", 1e-4, 1.4e-3),
    ("inertia", 0.02, 0.19),
    ("bristle_stiffness", 5e5, 2e7),
    ("bristle_damping", 50.0, 5000.0),
    ("stribeck_velocity", 1e-3, 0.1),
    ("stribeck_exponent", 0.7, 3.0),
    ("breakaway_fraction", 0.3, 0.97),
    ("static_friction_positive", 5.6, 8.05),
    ("coulomb_friction_positive", 1.0, 8.0),
    ("viscous_friction_positive", 24.0, 400.0),
    ("static_friction_negative", 5.6, 9.5),
    ("coulomb_friction_negative", 1.0, 9.5),
    ("viscous_friction_negative", 26.0, 400.0),
    ("roughness", 0.005, 0.3),
    ("correlation_length", 0.25 * COUNT, 16 * COUNT),
    ("drift", 0.002, 0.08),
)

# The start of the search: today's preset (toolkit/sim/rigs/paper.toml before the refit), written
# out so that the fit does not depend on the file it is meant to replace.
START: dict[str, float] = {
    "amplifier_time_constant": 0.00049,
    "inertia": 0.105,
    "bristle_stiffness": 3.81e6,
    "bristle_damping": 907.0,
    "stribeck_velocity": 0.0023,
    "stribeck_exponent": 2.0,
    "breakaway_fraction": 0.867,
    "static_friction_positive": 7.68,
    "coulomb_friction_positive": 2.84,
    "viscous_friction_positive": 89.5,
    "static_friction_negative": 7.68,
    "coulomb_friction_negative": 6.04,
    "viscous_friction_negative": 131.3,
    "roughness": 0.1,
    "correlation_length": 6.1359e-6,
    "drift": 0.03,
}

# Where the search starts from today's preset, by the argument of the report: a narrow
# breakaway band (static levels 7.5 N·m, surface and drift together within ±4.5 %, the presliding
# overdamped so that its overshoot does not widen the band) puts no integer amplitude of the grid
# at breakaway, so no long pulse sticks in some repeats and slides far in others (ξ < 1).
FIRST_STEP: dict[str, float] = {
    "static_friction_positive": 7.5,
    "static_friction_negative": 7.5,
    "roughness": 0.035,
    "drift": 0.01,
    "bristle_damping": 1300.0,
}

# The parameters the search moves (the others stay at the start).
FREE: tuple[str, ...] = (
    "amplifier_time_constant",
    "inertia",
    "stribeck_velocity",
    "static_friction_positive",
    "coulomb_friction_positive",
    "viscous_friction_positive",
    "static_friction_negative",
    "coulomb_friction_negative",
    "viscous_friction_negative",
    "roughness",
    "drift",
)

# Targets beside which the figures are printed.
REACH = (112.0, 168.0)
XI_MAX = 1.0
SMALL_SCATTER = 0.30
ALPHA = 0.5
SUCCESS = 0.99


# --- figures of a rig against the paper (need the stages: kept out of toolkit.sim) ---


def xi_figure(
    table: pa.Table, *, min_centre: float = 10.0
) -> tuple[float, tuple[float, float] | None]:
    """The paper's ξ on a campaign of rectangular pulses, as ``toolkit ingest`` estimates it.

    ξ is the largest scatter / |centre| (midrange centre, scatter max(max − centre, centre −
    min) of the repeats) over the shapes whose |centre| is at least ``min_centre``
    (``toolkit.response.statistics.estimate_xi``, which ingest warns about when ξ ≥ 1).

    Parameters
    ----------
    table : pyarrow.Table
        Experiments of rectangular pulses (``simulate_campaign``).
    min_centre : float
        Smallest |centre| of the shapes that count [counts].

    Returns
    -------
    (float, (float, float) or None)
        ξ [-] (NaN when no shape counts) and the (amplitude [N·m], duration [s]) where it is
        reached.
    """
    best, where = float("nan"), None
    for key, x in cal._stats(table).items():
        c = (x.max() + x.min()) / 2.0
        if abs(c) < min_centre:
            continue
        rel = max(x.max() - c, c - x.min()) / abs(c)
        if where is None or rel > best:
            best, where = float(rel), key
    return best, where


def scatter_figures(table: pa.Table) -> dict[str, float]:
    """Median relative scatter of a campaign at a few counts and at 100 counts or more.

    Parameters
    ----------
    table : pyarrow.Table
        Experiments of rectangular pulses (``simulate_campaign``).

    Returns
    -------
    dict
        ``small``: median half-range / |centre| over shapes with 2 <= |centre| <= 6 [-];
        ``small_shapes``: how many; ``large``: the same over |centre| >= 100 [-];
        ``large_shapes``.
    """
    small, large = [], []
    for x in cal._stats(table).values():
        c = abs(x.max() + x.min()) / 2.0
        rel = (x.max() - x.min()) / 2.0 / c if c else 0.0
        if 2 <= c <= 6:
            small.append(rel)
        elif c >= 100:
            large.append(rel)
    return {
        "small": float(np.median(small)) if small else float("nan"),
        "small_shapes": float(len(small)),
        "large": float(np.median(large)) if large else float("nan"),
        "large_shapes": float(len(large)),
    }


def table2_controller(
    rig: Rig,
    *,
    deadzone: int = 4,
    range: int = 128,
    alpha: float = 0.5,
    pulse_period: float | None = None,
) -> dict[str, Any]:
    """The paper's Table 2 as a controller document (``controller.json``), uncertified.

    The eleven nodes of Table 2 (the zero pulse included) as rectangular pulses at the rig's
    sample period; the design-time certificate is a placeholder (every left-hand side null), so
    the table is valid for ``toolkit verify`` and :func:`condition_10` but certifies nothing.

    Parameters
    ----------
    rig : Rig
        The rig: its sample period and, by default, its record length as the pulse period.
    deadzone : int
        Δo: no pulse for |error| <= deadzone [counts]; the paper's is 4.
    range : int
        Θ*, the largest error covered [counts]; the paper's is 128.
    alpha : float
        Convergence rate of condition (10) [-].
    pulse_period : float, optional
        Time between pulses, by default ``rig.record_length`` (the paper's 0.1 s) [s].

    Returns
    -------
    dict
        The controller document; ``max_pulses`` from Corollary 2.1 (6 for the defaults).
    """
    from toolkit._version import __version__
    from toolkit.condition import max_pulses
    from toolkit.controller import float32_list

    period = rig.sample_period
    rows = sorted([*cal.TABLE_2, (0.0, 0.0, 0)], key=lambda r: r[2])
    nodes = []
    for a, d, disp in rows:
        samples = round(d / period)
        nodes.append(
            {
                "displacement": int(disp),
                "torque": float32_list(np.full(samples, a)),
                "amplitude": float(a),
                "duration": float(d),
                "shape_id": None,
                "lower": None,
                "upper": None,
            }
        )
    n = 2 * range + 1
    return {
        "schema_version": 1,
        "alpha": float(alpha),
        "range": int(range),
        "deadzone": int(deadzone),
        "max_pulses": max_pulses(float(alpha), int(deadzone), int(range)),
        "sample_period": float(period),
        "pulse_period": float(rig.record_length if pulse_period is None else pulse_period),
        "pulse_period_rule": {"source": "given"},
        "statistics": "raw",
        "nodes": nodes,
        "certificate": {
            "statistics": "raw",
            "between": "linear",
            "alpha": float(alpha),
            "deadzone": int(deadzone),
            "displacement": list(builtins.range(-range, range + 1)),
            "lhs": [None] * n,
            "lower": [None] * n,
            "upper": [None] * n,
            "amplitude": [None] * n,
            "duration": [None] * n,
            "evidence": [None] * n,
            "worst": None,
            "worst_displacement": None,
        },
        "provenance": {
            "input_sha256": "0" * 64,
            "input": "paper Table 2",
            "toolkit_version": __version__,
            "options": {"source": "toolkit.sim.calibration.table2_controller"},
        },
    }


def condition_10(
    rig: Rig,
    controller: Any,
    *,
    reps: int = 10,
    seed: int = 1,
    low: int | None = None,
    high: int = 100,
) -> dict[str, Any]:
    """Condition (10) of a controller table on fresh experiments of the pulses it emits.

    For every integer d with ``low`` < |d| <= ``high`` the pulse the table emits for the error d
    (eq. 13) is applied ``reps`` times from random initial positions; the raw extremes give the
    left-hand side max(max − d, d − min) / |d| of (10) with the midrange centre
    (``toolkit.condition.lhs_bounds``), as the paper's Fig. 7b plots it.

    Parameters
    ----------
    rig : Rig
        The rig.
    controller : ControllerTable, mapping or path
        The controller table (e.g. :func:`table2_controller`).
    reps : int
        Experiments per emitted pulse [-].
    seed : int
        Seed of the initial positions and drifts (:func:`simulate_campaign`).
    low : int, optional
        The deadzone: d with |d| <= low are skipped; by default the table's [counts].
    high : int
        Largest |d| [counts].

    Returns
    -------
    dict
        ``d`` (int64 array [counts]), ``lower``, ``upper`` (raw extremes [counts]), ``lhs``
        [-], ``worst`` and ``worst_d``, ``broken`` (the d where lhs >= table alpha).
    """
    from toolkit.condition import lhs_bounds
    from toolkit.controller import as_controller

    table = as_controller(controller)
    dz = table.deadzone if low is None else int(low)
    d = np.array([k for k in builtins.range(-high, high + 1) if abs(k) > dz], dtype=np.int64)
    shapes = [
        PulseShape(
            torque=tuple(float(v) for v in table.pulse(int(k))), sample_period=rig.sample_period
        )
        for k in d
    ]
    exp = simulate_campaign(rig, shapes, reps=reps, seed=seed)
    disp = (
        exp.column("final_position").to_numpy() - exp.column("initial_position").to_numpy()
    ).reshape(d.size, reps)
    lower, upper = disp.min(axis=1).astype(float), disp.max(axis=1).astype(float)
    lhs = lhs_bounds(lower, upper, d)
    i = int(np.argmax(lhs))
    return {
        "d": d,
        "lower": lower,
        "upper": upper,
        "lhs": lhs,
        "worst": float(lhs[i]),
        "worst_d": int(d[i]),
        "broken": [int(k) for k in d[lhs >= table.alpha]],
    }


def _pulse_callback(table: Any) -> Any:
    def controller(errors: np.ndarray) -> list[np.ndarray]:
        return [table.pulse(int(e)).astype(np.float64) for e in errors]

    return controller


def closed_loop_figures(
    rig: Rig,
    controller: Any,
    *,
    episodes: int = 1000,
    seed: int = 1,
    targets: int = 100,
    cap: int = 20,
) -> dict[str, Any]:
    """Closed-loop episodes of a controller table on the rig, as ``toolkit verify`` draws them.

    Starts uniform over one revolution and targets within ±``targets`` counts
    (``toolkit.verify.episodes.draw_episodes``), one pulse per pulse period of the table until
    the error is within its deadzone or after ``cap`` pulses.

    Parameters
    ----------
    rig : Rig
        The rig.
    controller : ControllerTable, mapping or path
        The controller table.
    episodes : int
        Number of episodes [-].
    seed : int
        Seed of the starts, targets, sub-count positions and drifts.
    targets : int
        Largest |target − start| [counts].
    cap : int
        Pulses after which an episode stops [-].

    Returns
    -------
    dict
        ``pulses`` (int array: pulses until within the deadzone, ``cap + 1`` if never),
        ``initial`` (initial errors [counts]), ``success_rate`` (within the deadzone after at
        most the table's ``max_pulses`` pulses) [-], ``mean``, ``p95``, ``max`` pulses over the
        episodes that reached the deadzone and started outside it [-], ``single`` (fraction of
        those that needed one pulse) [-], ``contraction`` (fraction of cycles from outside the
        deadzone with |e(n+1)| < α|e(n)|) [-].
    """
    from toolkit.controller import as_controller
    from toolkit.verify.episodes import draw_episodes

    table = as_controller(controller)
    starts, goals = draw_episodes(rig, episodes, targets, seed)
    result = run_episodes(
        rig,
        starts,
        goals,
        _pulse_callback(table),
        max_pulses=cap,
        pulse_period=table.pulse_period,
        seed=seed,
    )
    dz, alpha = table.deadzone, table.alpha
    reach = np.full(episodes, cap + 1, dtype=np.int64)
    cycles = contracting = 0
    for i, ep in enumerate(result.episodes):
        a = np.abs(np.asarray(ep.errors, dtype=np.int64))
        inside = np.flatnonzero(a <= dz)
        if inside.size:
            reach[i] = int(inside[0])
        before, after = a[:-1], a[1:]
        counted = before > dz
        cycles += int(counted.sum())
        contracting += int((after[counted] < alpha * before[counted]).sum())
    initial = goals - starts
    outside = np.abs(initial) > dz
    ok = outside & (reach <= cap)
    p = reach[ok].astype(float)
    return {
        "pulses": reach,
        "initial": initial,
        "success_rate": float((reach <= table.max_pulses).mean()),
        "mean": float(p.mean()) if p.size else float("nan"),
        "p95": float(np.percentile(p, 95, method="inverted_cdf")) if p.size else float("nan"),
        "max": float(p.max()) if p.size else float("nan"),
        "single": float((p == 1).mean()) if p.size else float("nan"),
        "contraction": contracting / cycles if cycles else float("nan"),
    }


def engagements(
    rig: Rig, controller: Any, displacement: int, *, episodes: int = 200, seed: int = 1
) -> dict[str, float]:
    """Pulses a controller needs for one desired displacement (the paper's Figs 8 and 9).

    Parameters
    ----------
    rig : Rig
        The rig.
    controller : ControllerTable, mapping or path
        The controller table.
    displacement : int
        Desired displacement, target − start [counts] (8 in Fig. 8, −30 in Fig. 9).
    episodes : int
        Episodes from random starts [-].
    seed : int
        Seed of the starts, sub-count positions and drifts.

    Returns
    -------
    dict
        ``mean``, ``median``, ``max`` pulses until within the deadzone (20 pulses at most; an
        episode that never gets there counts 21) [-], ``one`` (fraction that needed one pulse),
        ``three_or_more`` (fraction that needed three or more) [-].
    """
    from toolkit.controller import as_controller

    table = as_controller(controller)
    rng = np.random.default_rng([int(seed), 0xF189])
    starts = rng.integers(0, rig.counts_per_rev, size=episodes, dtype=np.int64)
    result = run_episodes(
        rig,
        starts,
        starts + int(displacement),
        _pulse_callback(table),
        max_pulses=20,
        pulse_period=table.pulse_period,
        seed=seed,
    )
    n = np.array(
        [
            next((k for k, e in enumerate(ep.errors) if abs(e) <= table.deadzone), 21)
            for ep in result.episodes
        ],
        dtype=float,
    )
    return {
        "mean": float(n.mean()),
        "median": float(np.median(n)),
        "max": float(n.max()),
        "one": float((n == 1).mean()),
        "three_or_more": float((n >= 3).mean()),
    }


def rig_from(values: dict[str, float], base: Rig | None = None) -> Rig:
    """The paper preset with ``values`` replacing its parameters."""
    base = load_rig("paper") if base is None else base
    return dataclasses.replace(base, **values)


_BOUNDS = {name: (lo, hi) for name, lo, hi in PARAMETERS}


def to_x(values: dict[str, float]) -> np.ndarray:
    """Search coordinates: the logarithms of the free parameters."""
    return np.array([math.log(values[name]) for name in FREE])


def from_x(x: np.ndarray, base: dict[str, float]) -> dict[str, float]:
    """Parameter values of search coordinates ``x`` (clipped to the box), the rest from ``base``."""
    out = dict(base)
    for name, v in zip(FREE, x, strict=True):
        lo, hi = _BOUNDS[name]
        out[name] = float(min(max(math.exp(v), lo), hi))
    return out


def _outside(x: float, lo: float, hi: float) -> float:
    return max(0.0, lo - x, x - hi)


def constraint_penalty(values: dict[str, float]) -> float:
    """Distance beyond the model's and the benchtop test's constraints (0 when all hold)."""
    bench = load_rig("benchtop")
    pen = 0.0
    for d in ("positive", "negative"):
        s, c = values[f"static_friction_{d}"], values[f"coulomb_friction_{d}"]
        if c > s:
            pen += 10.0 + (c - s)
        for name in ("static", "coulomb", "viscous"):
            key = f"{name}_friction_{d}"
            ref = getattr(bench, key)
            if abs(values[key] - ref) <= 0.1 * ref * 1.02:  # a 2 % margin on the test's 10 %
                pen += 10.0 + (0.102 * ref - abs(values[key] - ref))
    if values["coulomb_friction_negative"] <= values["coulomb_friction_positive"] * 1.02:
        pen += 10.0 + values["coulomb_friction_positive"] - values["coulomb_friction_negative"]
    ratio = bench.inertia / values["inertia"]
    if 0.5 < ratio < 2.0 * 1.02:
        pen += 10.0
    return pen


def figures(rig: Rig, *, episodes: int = 200, loop: bool = True) -> dict[str, Any]:
    """All figures of the objective on ``rig`` (seed 1 everywhere)."""
    grid = simulate_campaign(rig, grid_shapes("paper"), reps=10, seed=1)
    stats = cal._stats(grid)
    centres = np.array([(v.max() + v.min()) / 2.0 for v in stats.values()])
    xi, xi_at = xi_figure(grid)
    # repeats that did not move in shapes whose centre is >= 10 counts (stick-or-slip pulses)
    stuck = sum(float((v == 0).mean()) for v in stats.values() if abs(v.max() + v.min()) >= 20)
    scatter = scatter_figures(grid)
    nodes = cal.node_figures(rig)
    table = ControllerTable(table2_controller(rig))
    c10 = condition_10(rig, table)
    out: dict[str, Any] = {
        # counting up = negative torque on the paper's encoder (direction -1)
        "reach_up": float(centres.max()),
        "reach_down": float(-centres.min()),
        "xi": xi,
        "xi_at": xi_at,
        "stuck": stuck,
        "small": scatter["small"],
        "large": scatter["large"],
        "nodes": nodes,
        "c10": c10,
    }
    if loop:
        out["loop"] = closed_loop_figures(rig, table, episodes=episodes)
    return out


def objective_terms(values: dict[str, float], fig: dict[str, Any]) -> dict[str, float]:
    terms: dict[str, float] = {}
    t2 = 0.0
    for n in fig["nodes"]:
        miss = _outside(n.paper, n.low, n.high) / (1.0 + 0.1 * abs(n.paper))
        t2 += miss**2 + 0.05 * math.log((abs(n.centre) + 1.0) / (abs(n.paper) + 1.0)) ** 2
    terms["table2"] = t2
    terms["reach_up"] = (_outside(fig["reach_up"], *REACH) / 10.0) ** 2
    terms["reach_down"] = 0.01 * (_outside(fig["reach_down"], *REACH) / 10.0) ** 2
    xi = fig["xi"] if math.isfinite(fig["xi"]) else 1.0
    # graded: how far above 0.8, plus the share of repeats that stuck in shapes that moved
    terms["xi"] = 20.0 * max(0.0, xi - 0.8) + fig["stuck"]
    small = fig["small"] if math.isfinite(fig["small"]) else 0.0
    terms["scatter"] = 10.0 * max(0.0, SMALL_SCATTER - small)
    lhs = fig["c10"]["lhs"]
    lhs = np.where(np.isfinite(lhs), lhs, 5.0)
    terms["c10"] = 4.0 * float(np.maximum(lhs - 0.45, 0.0).mean()) + 0.05 * float(
        (lhs >= ALPHA).sum()
    )
    if "loop" in fig:
        loop = fig["loop"]
        mean = loop["mean"] if math.isfinite(loop["mean"]) else 0.0
        terms["loop"] = 20.0 * max(0.0, SUCCESS - loop["success_rate"]) + max(0.0, 1.8 - mean)
    terms["constraints"] = constraint_penalty(values)
    return terms


class Search:
    """The objective with a log of every evaluation (the best so far printed as it improves)."""

    def __init__(self, log: Path | None, base: dict[str, float]) -> None:
        self.base = base
        self.best = (math.inf, None, None)
        self.evaluations = 0
        self.seconds = 0.0
        self.log = log.open("w", encoding="utf-8") if log else None

    def __call__(self, x: np.ndarray) -> float:
        values = from_x(np.asarray(x), self.base)
        # the clip to the box: a point outside costs its distance, so the simplex comes back
        box = float(np.abs(np.asarray(x) - to_x(values)).sum())
        pen = constraint_penalty(values)
        t0 = time.perf_counter()
        if pen > 0:
            total, terms = 100.0 + pen + box, {"constraints": pen}
        else:
            try:
                fig = figures(rig_from(values))
            except Exception as err:  # a parameter set the rig refuses
                print(f"  refused: {err}", flush=True)
                return 1e3 + box
            terms = objective_terms(values, fig)
            total = sum(terms.values()) + box
        self.seconds += time.perf_counter() - t0
        self.evaluations += 1
        if self.log:
            self.log.write(repr((total, terms, values)) + "\n")
            self.log.flush()
        if total < self.best[0]:
            self.best = (total, values, terms)
            short = " ".join(f"{k}={v:.3g}" for k, v in terms.items())
            print(f"[{self.evaluations:4d}] {total:.4f}  {short}", flush=True)
        return total


def fit(start: dict[str, float], *, maxfev: int, log: Path | None) -> dict[str, float]:
    """Nelder-Mead from ``start``, then one coordinate pass of ±5 % steps."""
    from scipy.optimize import minimize

    search = Search(log, start)
    x0 = to_x(start)
    # initial simplex: 8 % of each coordinate (log), so that the first moves are visible
    simplex = np.vstack([x0] + [x0 + 0.08 * np.eye(len(x0))[i] for i in range(len(x0))])
    minimize(
        search,
        x0,
        method="Nelder-Mead",
        options={"maxfev": maxfev, "initial_simplex": simplex, "xatol": 1e-3, "fatol": 1e-4},
    )
    best_values = search.best[1]
    assert best_values is not None
    x = to_x(best_values)
    f = search.best[0]
    for i in range(len(x)):
        for step in (0.05, -0.05):
            trial = x.copy()
            trial[i] += step
            ft = search(trial)
            if ft < f:
                x, f = trial, ft
                break
    print(
        f"search: {search.evaluations} evaluations, {search.seconds:.0f} s "
        f"({search.seconds / max(search.evaluations, 1):.2f} s each)",
        flush=True,
    )
    return from_x(x, start)


# --- the preset file ----------------------------------------------------------------------------

_TOML = """\
# CANDIDATE recalibration of the bundled paper rig (tools/fit_paper_rig.py), same format as
# toolkit/sim/rigs/paper.toml. Direct-drive joint of Popovic, Gorinevsky, Goldenberg, section 4
# and Tables 1-2. Every parameter is {{ value = ..., unit = "..." }}; the unit is checked on load.
name = "paper"
description = "Direct-drive joint of the paper (Yokogawa DMA 1050 motor, 1024000 counts/rev, 1 ms control)"

[encoder]
# Incremental joint encoder of the paper: 1 count = 6.14e-6 rad.
counts_per_rev = {{ value = 1024000, unit = "counts/rev" }}
# The paper's sign convention: positive torque makes the encoder count down (Table 2).
direction = {{ value = -1, unit = "1" }}

[control]
# The paper's control program ran at 1 ms; torque commands are held for one sample.
sample_period = {{ value = 0.001, unit = "s" }}
# Every pulse of the paper settles within 0.1 s, its pulse period T.
record_length = {{ value = 0.1, unit = "s" }}

[amplifier]
# First-order lag of the current amplifier (calibrated: shapes the 1 ms pulses).
time_constant = {{ value = {amplifier_time_constant}, unit = "s" }}
# The motor's maximum torque (section 4.2).
max_torque = {{ value = 50.0, unit = "N·m" }}

[mechanism]
# Effective inertia of the joint (calibrated).
inertia = {{ value = {inertia}, unit = "kg·m²" }}

[friction]
# Presliding stiffness of the bristles, sigma0.
bristle_stiffness = {{ value = {bristle_stiffness}, unit = "N·m/rad" }}
# Bristle damping, sigma1.
bristle_damping = {{ value = {bristle_damping}, unit = "N·m·s/rad" }}
# Stribeck velocity vs of exp(-|v/vs|^delta).
stribeck_velocity = {{ value = {stribeck_velocity}, unit = "rad/s" }}
stribeck_exponent = {{ value = {stribeck_exponent}, unit = "1" }}
# Elastic presliding up to this fraction of the steady bristle deflection (elasto-plastic model).
breakaway_fraction = {{ value = {breakaway_fraction}, unit = "1" }}

# Motion in the direction of positive torque (the encoder counts down).
[friction.positive]
static = {{ value = {static_friction_positive}, unit = "N·m" }}
coulomb = {{ value = {coulomb_friction_positive}, unit = "N·m" }}
viscous = {{ value = {viscous_friction_positive}, unit = "N·m·s/rad" }}

# Motion in the direction of negative torque (the encoder counts up): stiffer, as in Table 2.
[friction.negative]
static = {{ value = {static_friction_negative}, unit = "N·m" }}
coulomb = {{ value = {coulomb_friction_negative}, unit = "N·m" }}
viscous = {{ value = {viscous_friction_negative}, unit = "N·m·s/rad" }}

[random]
# Position-dependent random friction (surface asperities): relative amplitude.
roughness = {{ value = {roughness}, unit = "1" }}
# Knot spacing of the surface field ({correlation_counts:.3g} counts of 2 pi / 1024000 rad).
correlation_length = {{ value = {correlation_length}, unit = "rad" }}
# Per-experiment drift of all friction levels (lubrication, temperature).
drift = {{ value = {drift}, unit = "1" }}
# Identity of the simulated surface; change it for another specimen of the same rig.
surface_seed = {{ value = 1996, unit = "1" }}

[integration]
# Integration step: 200 steps per control sample.
step = {{ value = 5.0e-6, unit = "s" }}
"""  # noqa: E501 (the preset's description line)


def rounded(values: dict[str, float]) -> dict[str, float]:
    """Three significant digits (four for the stiffness and the levels), as a preset states them."""
    out = {}
    for k, v in values.items():
        digits = 4 if k.endswith(("_positive", "_negative")) or k == "bristle_stiffness" else 3
        out[k] = float(f"{v:.{digits}g}")
    return out


def write_toml(values: dict[str, float], path: Path) -> None:
    text = _TOML.format(**values, correlation_counts=values["correlation_length"] / COUNT)
    path.write_text(text, encoding="utf-8")


# --- the report ---------------------------------------------------------------------------------


def report(path: Path, *, episodes: int = 1000, ingest: bool = True) -> dict[str, Any]:
    """Every figure of the candidate at ``path`` beside its target (full checks)."""
    from toolkit.verify import verify

    rig = load_rig(path)
    current = load_rig("paper")
    t0 = time.perf_counter()
    fig = figures(rig, episodes=episodes)
    seconds = time.perf_counter() - t0
    print(f"\n== {path}: figures (seed 1, 10 repeats; {seconds:.1f} s)")
    print("\nparameter                      current        candidate")
    for name, _, _ in PARAMETERS:
        print(f"{name:28s} {getattr(current, name):>12.5g} {getattr(rig, name):>14.5g}")
    print("\nTable 2 node pulses (10 repeats, seed 1), paper's sign convention:")
    print("| A [N·m] | τ [ms] | paper | centre | min..max | mean | paper within min..max |")
    print("| ---: | ---: | ---: | ---: | ---: | ---: | :---: |")
    for n in fig["nodes"]:
        ok = "yes" if n.low <= n.paper <= n.high else "no"
        print(
            f"| {n.amplitude:g} | {n.duration * 1e3:g} | {n.paper} | {n.centre:g} | "
            f"{n.low:g}..{n.high:g} | {n.mean:.1f} | {ok} |"
        )
    grid = cal.grid_figures(rig)
    print(f"\nreach counting up (negative torque): {fig['reach_up']:g}   target {REACH}")
    print(f"reach counting down (positive torque): {fig['reach_down']:g}   target {REACH}")
    print(
        f"smallest non-zero centre up/down: {grid.smallest_positive:g} / {grid.smallest_negative:g}"
    )
    print(f"settling time of any grid pulse: {grid.settle_time:.3f} s   target < 0.1 s")
    print(f"xi (grid, |centre| >= 10): {fig['xi']:.3f} at {fig['xi_at']}   target < {XI_MAX}")
    print(
        f"median half-range/centre at 2-6 counts: {fig['small']:.3f} (today "
        f"0.20; target >= {SMALL_SCATTER}); at >= 100 counts {fig['large']:.3f}"
    )
    print(f"worst 1 ms half-range/centre at 5-20 counts: {grid.worst_short_scatter:.3f}")
    c10 = fig["c10"]
    print(
        f"(10) Table 2, raw extremes of 10 repeats, 4 < |d| <= 100: worst {c10['worst']:.3f} at "
        f"d = {c10['worst_d']}; broken (lhs >= {ALPHA}) at {len(c10['broken'])} d: {c10['broken']}"
    )
    c20 = condition_10(rig, ControllerTable(table2_controller(rig)), reps=20, seed=2)
    print(
        f"(10) Table 2, 20 fresh repeats (seed 2): worst {c20['worst']:.3f} at d = "
        f"{c20['worst_d']}; broken at {len(c20['broken'])} d: {c20['broken']}"
    )
    loop = fig["loop"]
    print(
        f"closed loop, Table 2, {episodes} episodes ±100: success within 6 pulses "
        f"{loop['success_rate']:.3f} (target >= {SUCCESS}); pulses mean {loop['mean']:.2f}, p95 "
        f"{loop['p95']:g}, max {loop['max']:g}; one pulse {loop['single']:.2f}; contraction "
        f"{loop['contraction']:.3f}"
    )
    table = ControllerTable(table2_controller(rig))
    for d in (8, -30):
        e = engagements(rig, table, d, episodes=200)
        print(
            f"Fig. {8 if d == 8 else 9} (d = {d}): pulses mean {e['mean']:.2f}, median "
            f"{e['median']:g}, max {e['max']:g}; one pulse {e['one']:.2f}, three or more "
            f"{e['three_or_more']:.2f}   (paper: 3 engagements)"
        )
    t0 = time.perf_counter()
    v = verify(table.to_dict(), rig=rig, runtimes="reference", episodes=episodes, seed=1, pid=False)
    run = next(iter(v.runs.values()))
    print(
        f"toolkit verify (reference runtime, {episodes} episodes, seed 1): success "
        f"{run.figures['success_rate']:.3f}, pulses {run.figures['pulses']}, "
        f"{time.perf_counter() - t0:.1f} s"
    )
    fine = simulate_campaign(rig, grid_shapes("fine"), reps=10, seed=2)
    fxi, fat = xi_figure(fine)
    print(f"xi on the fine grid (Table 1 families, 0.25 N·m, seed 2): {fxi:.3f} at {fat}")
    if ingest:
        _ingest_check(path)
    return fig


def _ingest_check(path: Path) -> None:
    """``toolkit simulate --grid paper --reps 10 --seed 1`` then ``toolkit ingest``: warnings."""
    import tempfile

    tk = [sys.executable, "-m", "toolkit"]
    with tempfile.TemporaryDirectory() as tmp:
        exp, resp = Path(tmp) / "exp.parquet", Path(tmp) / "resp.parquet"
        t0 = time.perf_counter()
        sim = [*tk, "simulate", "--rig", str(path), "--grid", "paper", "--reps", "10"]
        subprocess.run([*sim, "--seed", "1", "--out", str(exp)], check=True, capture_output=True)
        t_sim = time.perf_counter() - t0
        res = subprocess.run(
            [*tk, "ingest", str(exp), "--out", str(resp)], capture_output=True, text=True
        )
        text = res.stdout + res.stderr
        lines = [ln for ln in text.splitlines() if "xi" in ln.lower() or "ξ" in ln]
        print(
            f"toolkit simulate (4510 experiments): {t_sim:.1f} s; "
            f"toolkit ingest exit {res.returncode}"
        )
        for ln in lines:
            print("  ingest:", ln.strip())
        warns = [ln for ln in text.splitlines() if "warn" in ln.lower()]
        for ln in warns:
            print("  ingest:", ln.strip())


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=ROOT / "tools" / "paper_candidate.toml")
    parser.add_argument("--maxfev", type=int, default=60)
    parser.add_argument("--check", action="store_true", help="Only report on --out.")
    parser.add_argument("--log", type=Path, default=None, help="Log every evaluation here.")
    args = parser.parse_args(argv)
    if not args.check:
        values = rounded(fit({**START, **FIRST_STEP}, maxfev=args.maxfev, log=args.log))
        write_toml(values, args.out)
        print(f"wrote {args.out}")
    report(args.out)


if __name__ == "__main__":
    main()
