"""Identification plans that spend experiments where the design needs them.

The paper identified its joint on a grid of 451 rectangular shapes × 10 repeats (section 4.2:
-20..20 N·m in steps of 1 N·m times 0..10 ms in steps of 1 ms). Most of those shapes never become
a node of the table or a neighbour of one: a design needs, per direction, nodes whose
displacements climb from the deadzone to beyond the range in steps that condition (10) can
bridge, and around the breakaway knee, where displacement jumps with amplitude, shapes close
together. Identification here takes two passes, each an ordinary plan measured through any
runner:

* :func:`identification_plan`: the paper's grid itself, for the loop as it was (the campaign's
  ``grid`` strategy);
* :func:`coarse_plan`: a sparse grid (every second amplitude, six durations) with few repeats,
  which finds per duration where the joint breaks away and how displacement grows with
  amplitude;
* :func:`focused_plan`: from the coarse response, the shapes whose displacement lands near a
  geometric ladder of target displacements from one count to beyond the range (the displacements
  the design needs), at the durations where the coarse repeats scattered least, on the
  amplitude step of the paper's grid, with the identification's full repeats; the ladder's ratio
  follows alpha (a larger alpha bridges longer steps).

The design then chooses its nodes among every measured shape, coarse ones included (their few
repeats widen their inflated bounds), and the campaign validates what it chose on fresh data.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pandas as pd

from toolkit._checks import check_alpha, check_count
from toolkit._version import __version__
from toolkit.controller import ControllerTable, strip_trailing_zeros
from toolkit.plans import Plan
from toolkit.response import Response, as_response
from toolkit.sim.shapes import grid_shapes

__all__ = [
    "COARSE_AMPLITUDE_STEP",
    "COARSE_DURATIONS",
    "COARSE_REPEATS",
    "FOCUSED_REPEATS",
    "KNEE_JUMP",
    "KNEE_MARGIN",
    "KNEE_WIDTH",
    "LADDER_END",
    "coarse_plan",
    "focused_plan",
    "identification_plan",
    "knee_pulses",
    "knee_shapes",
    "ladder",
]

COARSE_DURATIONS = (0.001, 0.002, 0.003, 0.005, 0.007, 0.010)
"""Pulse durations of the coarse pass [s]: the paper grid's span, denser at the short end,
where the breakaway knee sits."""

COARSE_AMPLITUDE_STEP = 2.0
"""Amplitude step of the coarse pass [N·m]: every second amplitude of the paper's grid."""

COARSE_REPEATS = 3
"""Experiments per coarse shape [-]: enough for a median and a first look at the scatter."""

FOCUSED_REPEATS = 10
"""Experiments per focused shape [-], the paper's repeats."""

LADDER_END = 1.3
"""The ladder of target displacements ends beyond ``LADDER_END`` times the range [-]: a design
wants a node at or beyond each end of the range."""

KNEE_MARGIN = 2.0
"""A duration serves a target only beyond ``KNEE_MARGIN`` times its breakaway jump (the
displacement of its weakest pulse that moves) unless no other duration reaches it [-]: on the
knee a pulse breaks away or not from one experiment to the next."""

KNEE_JUMP = 3.0
"""A knee shape is left out of a design when its median displacement exceeds this [counts]: a
pulse of a few counts that sometimes stands still errs by those few counts, one that jumps by
ten errs by ten."""

KNEE_WIDTH = 2.0
"""How far below an emitted rectangular pulse's amplitude a measured pulse of its duration that
once stood still puts it near the knee [N·m] (:func:`knee_pulses`)."""

_MAX_AMPLITUDE = 20.0  # the paper grid's largest |A| [N·m]
_AMPLITUDE_STEP = 1.0  # the paper grid's amplitude step [N·m]


def _rectangular_plan(
    shapes: Sequence[tuple[float, float, int]],
    sample_period: float | None,
    meta: dict[str, object],
) -> Plan:
    """A plan of rectangular shapes: (amplitude [N·m], duration [s], repeats [-]) each."""
    n = len(shapes)
    frame = pd.DataFrame(
        {
            "amplitude": [float(a) for a, _, _ in shapes],
            "duration": [float(t) for _, t, _ in shapes],
            "torque": [None] * n,
            "sample_period": pd.Series(
                [np.nan if sample_period is None else float(sample_period)] * n,
                dtype=np.float64,
            ),
            "repeats": pd.Series([int(k) for _, _, k in shapes], dtype=np.int64),
        }
    )
    return Plan(frame, {**meta, "toolkit_version": __version__})


def identification_plan(*, repeats: int = 10, sample_period: float | None = None) -> Plan:
    """The paper's identification grid (section 4.2) as a plan for any runner.

    Parameters
    ----------
    repeats : int
        Experiments per pulse shape [-].
    sample_period : float, optional
        The rig's control sample period [s], written into the plan: a runner given the plan as
        JSON (``{plan_json}``) gets each pulse's samples from it. Unknown (NaN) by default.

    Returns
    -------
    Plan
        Rectangular pulses, -20..20 N·m in steps of 1 N·m times 0..10 ms in steps of 1 ms.
    """
    shapes = [(float(s.amplitude), float(s.duration), repeats) for s in grid_shapes("paper")]
    return _rectangular_plan(shapes, sample_period, {"kind": "identification", "grid": "paper"})


def coarse_plan(
    *,
    max_amplitude: float = _MAX_AMPLITUDE,
    durations: Sequence[float] = COARSE_DURATIONS,
    amplitude_step: float = COARSE_AMPLITUDE_STEP,
    repeats: int = COARSE_REPEATS,
    sample_period: float | None = None,
) -> Plan:
    """The coarse pass of identification: a sparse grid with few repeats.

    Parameters
    ----------
    max_amplitude : float
        Largest |amplitude| [N·m].
    durations : sequence of float
        Pulse durations [s].
    amplitude_step : float
        Amplitude step, both signs, zero excluded [N·m].
    repeats : int
        Experiments per shape [-].
    sample_period : float, optional
        The rig's control sample period [s], written into the plan (see
        :func:`toolkit.campaign.identification_plan`).

    Returns
    -------
    Plan
        ``len(durations) × 2 × floor(max_amplitude / amplitude_step)`` rectangular shapes.
    """
    reps = check_count(repeats, "repeats", minimum=1)
    steps = math.floor(max_amplitude / amplitude_step + 1e-9)
    amplitudes = [s * k * amplitude_step for s in (-1.0, 1.0) for k in range(1, steps + 1)]
    shapes = [(a, float(t), reps) for t in durations for a in sorted(amplitudes)]
    meta = {"kind": "identification", "pass": "coarse", "repeats": reps}
    return _rectangular_plan(shapes, sample_period, meta)


def ladder(alpha: float, range: int) -> np.ndarray:
    """Target displacements of the focused pass: 1, r, r², ... up to beyond the range [counts].

    The ratio ``r = 1 + 0.75 alpha`` leaves consecutive targets close enough that a blend
    between nodes near them can satisfy (10) at the design's alpha with scatter to spare.

    Parameters
    ----------
    alpha : float
        Convergence rate of condition (10) [-].
    range : int
        Θ*, the largest error the guarantee covers [counts].

    Returns
    -------
    ndarray
        Increasing targets from 1 to the first beyond ``LADDER_END × range`` [counts].
    """
    a = check_alpha(alpha)
    ratio = 1.0 + 0.75 * a
    end = LADDER_END * check_count(range, "range", minimum=1)
    count = math.ceil(math.log(end) / math.log(ratio)) + 1
    return ratio ** np.arange(count)


def _curves(response: Response) -> dict[tuple[float, int], pd.DataFrame]:
    """Per (duration [s], direction): |amplitude| [N·m] against the median-like centre and
    the extremes of the measured displacement [counts], sorted by |amplitude|."""
    t = response.table
    rect = t[(t["kind"] == "rectangular") & (t["amplitude"] != 0)]
    out: dict[tuple[float, int], pd.DataFrame] = {}
    for (tau, _sign), g in rect.groupby([rect["duration"], np.sign(rect["amplitude"])]):
        frame = pd.DataFrame(
            {
                "amplitude": g["amplitude"].abs().to_numpy(),
                "signed": g["amplitude"].to_numpy(),
                "centre": g["centre"].to_numpy(dtype=np.float64),
                "spread": (g["max"] - g["min"]).to_numpy(dtype=np.float64),
            }
        ).sort_values("amplitude", kind="stable")
        direction = int(np.sign(frame["centre"].sum()))
        if direction == 0:
            continue
        frame["reach"] = np.maximum.accumulate(np.abs(frame["centre"].to_numpy()))
        frame = frame.reset_index(drop=True)
        frame.attrs["duration"] = float(tau)
        out[(float(tau), direction)] = frame
    return out


def _knee(frame: pd.DataFrame) -> float:
    """The breakaway jump of a duration: the smallest nonzero |centre| of its sweep [counts]."""
    reach = frame["reach"].to_numpy()
    moving = reach[reach >= 1.0]
    return float(moving[0]) if moving.size else math.inf


def _knee_shapes(
    frame: pd.DataFrame, step: float, max_amplitude: float
) -> list[tuple[float, float]]:
    """The shapes on ``step`` [N·m] between the strongest coarse pulse of a duration that did
    not move and the weakest that did, that one included: (amplitude [N·m], duration [s])."""
    reach = frame["reach"].to_numpy()
    moving = np.flatnonzero(reach >= 1.0)
    if moving.size == 0:
        return []
    k = int(moving[0])
    amp = frame["amplitude"].to_numpy()
    below = 0.0 if k == 0 else float(amp[k - 1])
    sign = float(np.sign(frame["signed"].iloc[0]))
    tau = float(frame.attrs["duration"])
    first = math.floor(below / step + 1e-9) + 1
    last = math.floor(min(float(amp[k]), max_amplitude) / step + 1e-9)
    return [(sign * round(j * step, 6), tau) for j in range(first, last + 1)]


def _hit(frame: pd.DataFrame, target: float, step: float) -> tuple[float, float] | None:
    """Where the monotone envelope of |centre| first reaches ``target`` [counts]: the
    interpolated |amplitude| [N·m] and how coarsely the duration resolves the target there [-]:
    the larger of the relative spread of its repeats and the relative change of displacement
    over one amplitude ``step`` [N·m] (a steep sweep leaves no amplitude near the target)."""
    reach = frame["reach"].to_numpy()
    amp = frame["amplitude"].to_numpy()
    above = np.flatnonzero(reach >= target)
    if above.size == 0:
        return None
    k = int(above[0])
    a0, r0 = (0.0, 0.0) if k == 0 else (float(amp[k - 1]), float(reach[k - 1]))
    a1, r1 = float(amp[k]), float(reach[k])
    a = a1 if r1 <= r0 else a0 + (target - r0) / (r1 - r0) * (a1 - a0)
    near = frame["spread"].to_numpy()[max(k - 1, 0) : k + 1]
    cen = np.abs(frame["centre"].to_numpy()[max(k - 1, 0) : k + 1])
    relative = float(np.max(near / np.maximum(cen, 1.0)))
    slope = (r1 - r0) / max(a1 - a0, 1e-9) * step / target
    return a, max(relative, slope)


def focused_plan(
    response: object,
    *,
    alpha: float,
    range: int,
    repeats: int = FOCUSED_REPEATS,
    durations_per_target: int = 2,
    max_amplitude: float = _MAX_AMPLITUDE,
    amplitude_step: float = _AMPLITUDE_STEP,
    sample_period: float | None = None,
    targets: dict[int, list[float]] | None = None,
) -> Plan:
    """The focused pass of identification: shapes that land near the displacements a design needs.

    Per duration and direction, the breakaway knee on the fine step: every amplitude between
    the strongest coarse pulse that did not move and the weakest that did, that one included
    (a node there breaks away or not from one experiment to the next; its neighbours' repeats
    show it). For each target of :func:`ladder` and each direction of motion, the durations
    whose coarse envelope reaches the target are ranked by how finely they resolve it there
    (the relative spread of their coarse repeats, and the relative change of displacement over
    one amplitude step); at the ``durations_per_target`` best, the amplitudes on
    ``amplitude_step`` on either side of where the envelope reaches the target are planned. A
    target no duration reaches
    plans the strongest shape of each duration instead (the range end).

    Parameters
    ----------
    response : Response, path or table
        The response of the coarse pass (and anything measured before).
    alpha : float
        Convergence rate of condition (10) [-].
    range : int
        Θ*, the largest error the guarantee covers [counts].
    repeats : int
        Experiments per shape [-].
    durations_per_target : int
        Durations planned per target and direction [-].
    max_amplitude : float
        Largest |amplitude| [N·m].
    amplitude_step : float
        Amplitude grid of the planned shapes [N·m].
    sample_period : float, optional
        The rig's control sample period [s], written into the plan.
    targets : dict, optional
        Direction of motion (-1 or 1) -> the target |displacements| [counts] instead of the
        ladder and the knees: a repair pass where a validation broke (10) (``pass`` "repair").

    Returns
    -------
    Plan
        Rectangular shapes, sorted by duration and amplitude, ``repeats`` each, none already
        measured with ``repeats`` or more experiments.
    """
    data = as_response(response)
    reps = check_count(repeats, "repeats", minimum=1)
    per = check_count(durations_per_target, "durations_per_target", minimum=1)
    curves = _curves(data)
    t = data.table
    measured = {
        (round(float(a), 6), round(float(d), 9)): int(n)
        for a, d, n in zip(t["amplitude"], t["duration"], t["n"], strict=True)
        if pd.notna(a) and pd.notna(d)
    }
    wanted: dict[tuple[float, float], int] = {}  # shape -> the repeats it needs

    def want(shape: tuple[float, float], k: int) -> None:
        wanted[shape] = max(wanted.get(shape, 0), k)

    if targets is None:
        for frame in curves.values():  # the breakaway knee of every duration, on the fine step
            for shape in _knee_shapes(frame, amplitude_step, max_amplitude):
                want(shape, reps)
    for direction in (-1, 1):
        mine = {tau: f for (tau, dirn), f in curves.items() if dirn == direction}
        aims = ladder(alpha, range) if targets is None else targets.get(direction, [])
        for target in aims:
            hits = []
            for tau, frame in mine.items():
                hit = _hit(frame, float(target), amplitude_step)
                if hit is not None:
                    # a target within twice the breakaway jump sits on the knee of this
                    # duration, where a pulse may or may not break away: ranked last
                    knee = float(target) < KNEE_MARGIN * _knee(frame)
                    sign = float(np.sign(frame["signed"].iloc[0]))
                    hits.append((knee, hit[1], tau, hit[0], sign))
            if not hits:  # beyond every duration's reach: the strongest shapes
                for tau, frame in mine.items():
                    want((float(frame["signed"].iloc[-1]), tau), reps)
                continue

            for _, _, tau, amp, sign in sorted(hits)[:per]:
                low = math.floor(amp / amplitude_step) * amplitude_step
                for a in (low, low + amplitude_step):
                    if 0.0 < a <= max_amplitude + 1e-9:
                        want((sign * round(a, 6), tau), reps)
    shapes = []
    for (a, tau), k in sorted(wanted.items(), key=lambda item: (item[0][1], item[0][0])):
        if measured.get((round(a, 6), round(tau, 9)), 0) < k:  # a coarse shape: afresh
            shapes.append((a, tau, k))
    meta = {
        "kind": "identification",
        "pass": "focused" if targets is None else "repair",
        "repeats": reps,
        "alpha": float(alpha),
        "range": int(range),
    }
    return _rectangular_plan(shapes, sample_period, meta)


def knee_shapes(response: object) -> list[str]:
    """The rectangular shapes on the breakaway knee that jump: they moved the joint by more than
    ``KNEE_JUMP`` (their median), and the next weaker amplitude measured at their duration did
    not (a median below one count).

    On the knee a pulse breaks away or not from one experiment to the next (the static friction
    drifts and varies along the surface), and a few repeats need not show it: ten that all
    moved leave a one-in-ten chance of standing still unseen. Such a shape is no node to trust
    (``design(exclude_nodes=...)``), but it is what a blend near it does: it stays evidence.

    Parameters
    ----------
    response : Response, path or table
        The response table.

    Returns
    -------
    list of str
        Their ``shape_id``, sorted.
    """
    t = as_response(response).table
    rect = t[(t["kind"] == "rectangular") & (t["amplitude"] != 0)]
    found: list[str] = []
    for _, g in rect.groupby([rect["duration"], np.sign(rect["amplitude"])]):
        g = g.iloc[np.argsort(g["amplitude"].abs().to_numpy(), kind="stable")]
        still = np.abs(g["centre"].to_numpy(dtype=np.float64)) < 1.0
        jump = np.abs(g["centre"].to_numpy(dtype=np.float64)) > KNEE_JUMP
        ids = g["shape_id"].tolist()
        found.extend(
            ids[k] for k in range(1, len(ids)) if still[k - 1] and not still[k] and jump[k]
        )
    return sorted(found)


def knee_pulses(table: ControllerTable, response: object) -> list[int]:
    """The d whose emitted pulse is rectangular and near the breakaway knee of its duration:
    within ``KNEE_WIDTH`` above an amplitude of which some measured repeat stood still.

    Such a pulse may stand still now and then (one time in twenty breaks the 5-95 % band of
    (10)), which twenty repeats show only two times in three: a validation measures it
    thoroughly (:data:`toolkit.validation.KNEE_REPEATS`) and never brackets it.

    Parameters
    ----------
    table : ControllerTable
        The designed table.
    response : Response, path or table
        The identification's response table.

    Returns
    -------
    list of int
        Sorted [counts].
    """
    t = as_response(response).table
    rect = t[(t["kind"] == "rectangular") & (t["amplitude"] != 0)]
    least = np.minimum(
        np.abs(rect["min"].to_numpy(np.float64)), np.abs(rect["max"].to_numpy(np.float64))
    )
    stood = rect[least < 1.0]
    by_duration: dict[int, list[float]] = {}
    for a, tau in zip(stood["amplitude"], stood["duration"], strict=True):
        samples = round(float(tau) / table.sample_period)
        by_duration.setdefault(samples, []).append(float(a))
    found = []
    for d in range(-table.range, table.range + 1):
        if abs(d) <= table.deadzone:
            continue
        p = strip_trailing_zeros(np.asarray(table.pulse(d), dtype=np.float64))
        if p.size == 0 or not np.all(p == p[0]):
            continue
        a = float(p[0])
        if any(
            b * a > 0 and abs(b) < abs(a) <= abs(b) + KNEE_WIDTH + 1e-6
            for b in by_duration.get(p.size, [])
        ):
            found.append(d)
    return found
