"""Sequential validation: the fresh experiments a certificate needs, and no more.

``toolkit plan --validate`` lists the pulse the table emits for every d in range, and
``toolkit certify`` wants each measured ``repeats`` times: about 250 pulses × 20 = 5,000
experiments for a range of 128 counts. :func:`next_pulses` plans the same certificate in passes,
each an ordinary plan measured through the runner, with every earlier pass's (and earlier
round's) fresh data carried forward:

* **anchors** (:func:`toolkit.brackets.anchors`) are measured, the others bracketed between them
  where the log shows the response monotone; where a bracket does not satisfy (10), or the log
  shows no order, the middle of that gap becomes an anchor of the next pass (bisection), down to
  measuring every d;
* **a sequential rule** per measured pulse: a first stage of ``repeats // 2`` experiments, then
  the rest of ``repeats`` unless the margin is already clearly met or broken. *Broken*: the raw
  extremes already break (10); more repeats can only widen them, so the verdict is final (error
  rate 0). *Clearly met*: (10) still holds with both bounds moved outwards by half their spread
  and at least one count (:func:`clearly_met`), a margin the remaining repeats would have to
  exceed. That rule is not distribution-free: its error rate, the fraction of the verdicts it
  stops that a full ``repeats`` would have broken, is measured in
  ``benchmarks/bench_sequential.py`` (and the certificates' 100-repeat holdout in
  ``benchmarks/bench_robust.py``), and stated in docs/validation.md.

A d inside the deadzone the fresh data already forces (the largest |d| that breaks) needs no
bounds and is not measured.
"""

from __future__ import annotations

import math

import numpy as np

from toolkit.certify import FreshBounds, plan_validation
from toolkit.condition import lhs_bounds
from toolkit.controller import ControllerTable
from toolkit.plans import Plan

__all__ = ["KNEE_REPEATS", "clearly_met", "first_stage", "next_pulses", "validation_plan"]

KNEE_REPEATS = 60
"""Repeats of a pulse near the breakaway knee (:func:`toolkit.identification.knee_pulses`) [-]:
a pulse that stands still one time in twenty shows it in 60 repeats with probability 95 %."""


def first_stage(repeats: int) -> int:
    """Experiments of a pulse's first stage: half its repeats, at least one [-].

    Parameters
    ----------
    repeats : int
        The repeats a pulse gets when its margin is not clear [-].
    """
    return max(1, repeats // 2)


def clearly_met(lower: float, upper: float, d: int, alpha: float) -> bool:
    """Whether (10) holds at ``alpha`` with the bounds widened by half their spread (one count at
    least) on each side: the sequential rule's early stop.

    Parameters
    ----------
    lower, upper : float
        Fresh bounds of d's pulse [counts].
    d : int
        The desired displacement [counts].
    alpha : float
        Convergence rate of (10) [-].
    """
    widen = _widening(lower, upper)
    return bool(lhs_bounds(lower - widen, upper + widen, d) < alpha)


def _widening(lower: float, upper: float) -> float:
    """How far the sequential rule moves a pulse's bounds outwards: half their spread, one
    count at least [counts]."""
    return max(1.0, 0.5 * (upper - lower))


def next_pulses(
    table: ControllerTable,
    fresh: FreshBounds,
    anchor_set: set[int],
    repeats: int,
    knees: frozenset[int] = frozenset(),
) -> dict[int, int]:
    """The experiments the next pass measures: d -> repeats to add [-].

    Updates ``anchor_set`` with the middles of the gaps whose bracket does not hold.

    Parameters
    ----------
    table : ControllerTable
        The table validated.
    fresh : FreshBounds
        Its fresh bounds so far, bracketed (:func:`toolkit.certify.fresh_bounds`).
    anchor_set : set of int
        The d to measure [counts].
    repeats : int
        Repeats of a pulse whose margin is not clear [-].
    knees : set of int
        The d whose pulse is near the breakaway knee: a first stage like any pulse, then
        ``KNEE_REPEATS`` in all unless it broke; no early stop as clearly met, never bracketed
        [counts].

    Returns
    -------
    dict
        Empty when the certificate can be computed: every d outside the deadzone the fresh data
        forces is measured to the rule, or bracketed with its margin clear.
    """
    alpha = table.alpha
    first = first_stage(repeats)
    index = {int(x): i for i, x in enumerate(fresh.d)}
    broken = [abs(int(x)) for x, v, b in zip(fresh.d, fresh.lhs, fresh.bracketed, strict=True)
              if not b and not math.isnan(v) and v >= alpha]  # fmt: skip
    floor = max([table.deadzone, *broken])
    want: dict[int, int] = {}

    def done(i: int) -> bool:
        k, lo, hi, d = int(fresh.n[i]), fresh.lower[i], fresh.upper[i], int(fresh.d[i])
        if math.isnan(lo):
            return False
        if fresh.lhs[i] >= alpha and not fresh.bracketed[i]:
            return True  # broken: final
        if d in knees:
            return not fresh.bracketed[i] and k >= KNEE_REPEATS
        if k >= repeats and fresh.lhs[i] < alpha:
            return True
        if k < first:
            return False
        if fresh.bracketed[i]:  # each bound widened by its own anchor's margin
            w, s = index[int(fresh.weak[i])], index[int(fresh.strong[i])]
            low, high = (w, s) if d > 0 else (s, w)
            lo -= _widening(fresh.lower[low], fresh.upper[low])
            hi += _widening(fresh.lower[high], fresh.upper[high])
            return bool(lhs_bounds(lo, hi, d) < alpha)
        return clearly_met(lo, hi, d, alpha)

    gaps: list[int] = []
    for i, x in enumerate(fresh.d):
        d = int(x)
        if abs(d) <= floor or done(i):
            continue
        if d in knees:  # a first stage too: a break in it is final
            k = 0 if fresh.bracketed[i] else int(fresh.n[i])
            want[d] = (first if k < first else KNEE_REPEATS) - k
        elif fresh.n[i] > 0 and not fresh.bracketed[i]:  # measured, margin not clear yet
            want[d] = (first if fresh.n[i] < first else repeats) - int(fresh.n[i])
        elif d in anchor_set:
            want[d] = first
        else:
            gaps.append(d)
    for d in gaps:  # bisect a gap once both its ends are measured to the rule
        ends = _ends(d, fresh)
        if ends is not None and all(done(index[e]) for e in ends):
            anchor_set.add(_middle(d, ends))
    for d in sorted(anchor_set):
        i = index.get(d)
        if i is not None and abs(d) > floor and (fresh.n[i] == 0 or fresh.bracketed[i]):
            want.setdefault(d, first)  # an anchor not yet measured as emitted
    return {d: k for d, k in sorted(want.items()) if k > 0}


def _ends(d: int, fresh: FreshBounds) -> tuple[int, int] | None:
    """The measured d nearest on either side of ``d``, in its direction (None: a side has
    none yet) [counts]."""
    sign = 1 if d > 0 else -1
    mags = [abs(int(x)) for x, k, b in zip(fresh.d, fresh.n, fresh.bracketed, strict=True)
            if int(x) * sign > 0 and k > 0 and not b]  # fmt: skip
    below = max([m for m in mags if m < abs(d)], default=None)
    above = min([m for m in mags if m > abs(d)], default=None)
    if below is None or above is None:
        return None
    return sign * below, sign * above


def _middle(d: int, ends: tuple[int, int]) -> int:
    """The middle of the gap between ``ends`` that holds ``d`` [counts]."""
    sign = 1 if d > 0 else -1
    mid = (abs(ends[0]) + abs(ends[1])) // 2
    return sign * mid


def validation_plan(table: ControllerTable, wanted: dict[int, int]) -> Plan:
    """The plan of one validation pass: the pulses of the wanted d, their repeats each.

    Parameters
    ----------
    table : ControllerTable
        The table validated.
    wanted : dict
        d [counts] -> experiments to add [-] (of :func:`next_pulses`).

    Returns
    -------
    Plan
        One row per distinct pulse, with the most repeats any of its d wants.
    """
    plan = plan_validation(table, repeats=1, only=list(wanted))
    reps = [max(wanted.get(int(d), 0) for d in ds) for ds in plan.metadata["desired"]]
    plan.frame["repeats"] = np.asarray(reps, dtype=np.int64)
    plan.metadata["repeats"] = int(max(reps)) if reps else 0
    plan.metadata["pass"] = "sequential"
    return plan
