"""Brackets: the bounds of an emitted pulse from two measured pulses on either side of it.

Within a direction the runtime's pulse grows with |d|: between two nodes it blends their torque
samples with a weight that grows with d (eq. 13), and the next segment starts from the stronger
node. If the joint's displacement is **monotone along the emitted pulses** (the pulse of a larger
|d| moves the joint at least as far, in distribution), the displacement of a pulse between two
measured ones lies between theirs: its lower bound is at least the weaker pulse's, its upper bound
at most the stronger one's. A validation then measures a few pulses (the *anchors*,
:func:`anchors`) and brackets the others, where that suffices for (10) (section 2.3:
``max(upper − d, d − lower)/|d| < alpha``).

Where the pulses between two anchors are ordered sample by sample (one duration, amplitudes
growing) monotonicity is the physics of a body under friction; within one segment blending two
durations it is an assumption about a one-parameter family of pulses. A bracket never spans a
node where the order breaks (a segment of short strong pulses followed by one of long weak
ones): there the two anchors are pulses of different kinds and nothing orders what lies
between. And monotonicity is tested on the log, never taken for granted: a bracket is used only
when the fresh displacements of its two anchors show the order (the stronger pulse's minimum,
median and maximum at least the weaker one's, in the direction of motion). Anywhere else a d
keeps no bounds until its own pulse is measured.
"""

from __future__ import annotations

import itertools

import numpy as np

from toolkit.controller import ControllerTable, strip_trailing_zeros

__all__ = ["ANCHOR_RESERVE", "Bracketed", "anchors", "bracket"]

ANCHOR_RESERVE = 0.25
"""Fraction of alpha an anchor spacing keeps free on the design's own bounds [-]: the fresh
bounds of the anchors differ from the design's, and a bracket is only as tight as its anchors."""


def _ordered(weak: np.ndarray, strong: np.ndarray) -> bool:
    """Whether ``strong`` is at least ``weak`` at every sample, in magnitude, and both push the
    same way (the shorter padded with zeros)."""
    n = max(len(weak), len(strong))
    w = np.zeros(n)
    s = np.zeros(n)
    w[: len(weak)] = weak
    s[: len(strong)] = strong
    both = np.concatenate([w, s])
    if (both > 0).any() and (both < 0).any():
        return False
    return bool(np.all(np.abs(s) >= np.abs(w)))


class _Runs:
    """Which runs of d one direction may bracket: within one segment between two nodes (a blend
    of the same two pulses, its weight growing with |d|), or across nodes only where every
    pulse of the run is at least the one before it, sample by sample."""

    def __init__(self, table: ControllerTable, sign: int) -> None:
        mags = np.arange(table.deadzone, table.range + 2)
        pulses = [strip_trailing_zeros(np.asarray(table.pulse(int(sign * m)), np.float64))
                  for m in mags]  # fmt: skip
        ok = [_ordered(a, b) for a, b in itertools.pairwise(pulses)]
        # unordered[m]: pulses of |d| = m - 1 and m are not ordered; cumulative for range sums
        self._start = int(mags[0])
        self._bad = np.concatenate([[0], np.cumsum(~np.asarray(ok, dtype=bool))])
        self._nodes = sorted(
            abs(int(n["displacement"]))
            for n in table.to_dict()["nodes"]
            if int(n["displacement"]) * sign > 0
        )

    def allowed(self, a: int, b: int) -> bool:
        """Whether |d| in (a, b) may be bracketed by |d| = a and b [counts]."""
        if not any(a < n < b for n in self._nodes):
            return True
        i, j = a - self._start, b - self._start
        return bool(self._bad[j] - self._bad[i] == 0)


class Bracketed:
    """Fresh bounds per d with the unmeasured d bracketed by measured neighbours.

    Parameters
    ----------
    table : ControllerTable
        The table whose emitted pulses were measured.
    d : ndarray of int
        Desired displacements, -range..range [counts].
    lower, upper, median : ndarray
        Fresh bounds and median of each d's emitted pulse, NaN where unmeasured [counts].

    Attributes
    ----------
    lower, upper : ndarray
        The bounds, measured or bracketed [counts]; NaN where neither.
    bracketed : ndarray of bool
        The d whose bounds come from a bracket.
    weak, strong : ndarray of int
        The measured d a bracketed d's lower and upper bounds come from (0 elsewhere) [counts].
    """

    def __init__(
        self,
        table: ControllerTable,
        d: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
        median: np.ndarray,
    ) -> None:
        self.lower = lower.astype(np.float64).copy()
        self.upper = upper.astype(np.float64).copy()
        self.bracketed = np.zeros(d.size, dtype=bool)
        self.weak = np.zeros(d.size, dtype=np.int64)
        self.strong = np.zeros(d.size, dtype=np.int64)
        for sign in (-1, 1):
            idx = np.flatnonzero((np.sign(d) == sign) & (np.abs(d) > table.deadzone))
            idx = idx[np.argsort(np.abs(d[idx]))]
            known = [i for i in idx if not np.isnan(lower[i])]
            runs = _Runs(table, sign) if len(known) > 1 else None
            for a, b in itertools.pairwise(known):
                inner = [int(i) for i in idx if abs(d[a]) < abs(d[i]) < abs(d[b])]
                if not inner or not self._monotone(sign, a, b, lower, upper, median):
                    continue
                if runs is not None and not runs.allowed(abs(int(d[a])), abs(int(d[b]))):
                    continue
                for i in inner:  # lower of the weaker, upper of the stronger, in direction sign
                    lo_from, hi_from = (a, b) if sign > 0 else (b, a)
                    self.lower[i] = lower[lo_from]
                    self.upper[i] = upper[hi_from]
                    self.bracketed[i] = True
                    self.weak[i], self.strong[i] = int(d[a]), int(d[b])

    @staticmethod
    def _monotone(
        sign: int, a: int, b: int, lower: np.ndarray, upper: np.ndarray, median: np.ndarray
    ) -> bool:
        """The fresh data of the stronger pulse ``b`` at least that of ``a``, along ``sign``."""
        if sign > 0:
            pairs = ((lower[a], lower[b]), (median[a], median[b]), (upper[a], upper[b]))
        else:
            pairs = ((-upper[a], -upper[b]), (-median[a], -median[b]), (-lower[a], -lower[b]))
        return all(x <= y for x, y in pairs)


def bracket(
    table: ControllerTable,
    d: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    median: np.ndarray,
) -> Bracketed:
    """Bracket the unmeasured d between measured ones (see the module docstring).

    Parameters
    ----------
    table : ControllerTable
        The table whose emitted pulses were measured.
    d : ndarray of int
        Desired displacements [counts].
    lower, upper, median : ndarray
        Fresh bounds and median per d, NaN where unmeasured [counts].

    Returns
    -------
    Bracketed
    """
    return Bracketed(table, np.asarray(d, dtype=np.int64), lower, upper, median)


def anchors(table: ControllerTable, alpha: float | None = None) -> list[int]:
    """The d whose emitted pulses a validation measures so that brackets can cover the rest.

    Per direction, from the first d beyond the deadzone, the next anchor is the farthest d such
    that every d in between is bracketed, on the design's own bounds (the table's
    ``certificate``), within ``(1 - ANCHOR_RESERVE) alpha``; where no d can be skipped, the next
    d is an anchor. The range ends are anchors.

    Parameters
    ----------
    table : ControllerTable
        The designed table.
    alpha : float, optional
        The alpha of (10) [-]; the table's by default.

    Returns
    -------
    list of int
        Anchors, sorted [counts].
    """
    a = table.alpha if alpha is None else float(alpha)
    goal = (1.0 - ANCHOR_RESERVE) * a
    cert = table.certificate
    where = {int(x): i for i, x in enumerate(cert["displacement"])}
    lo_all = np.asarray([np.nan if v is None else v for v in cert["lower"]], dtype=np.float64)
    hi_all = np.asarray([np.nan if v is None else v for v in cert["upper"]], dtype=np.float64)
    chosen: list[int] = []
    for sign in (-1, 1):
        mags = np.arange(table.deadzone + 1, table.range + 1)
        if mags.size == 0:
            continue
        idx = np.asarray([where.get(int(sign * m), -1) for m in mags])
        ok = idx >= 0
        # bounds along the direction of motion: |d| grows with the pulse
        lo = np.where(ok, sign * lo_all[idx], np.nan) if sign > 0 else -hi_all[idx]
        hi = np.where(ok, sign * hi_all[idx], np.nan) if sign > 0 else -lo_all[idx]
        lo = np.where(ok, lo, np.nan)
        hi = np.where(ok, hi, np.nan)
        runs = _Runs(table, sign)
        k = 0
        chosen.append(int(sign * mags[0]))
        while k < mags.size - 1:
            best = k + 1
            for m in range(k + 2, mags.size):
                if not runs.allowed(int(mags[k]), int(mags[m])):
                    break
                # the worst interior d: (upper - d)/d falls with d, (d - lower)/d grows
                first, last = mags[k + 1], mags[m - 1]
                worst = max((hi[m] - first) / first, (last - lo[k]) / last)
                if not worst < goal:
                    break
                best = m
            chosen.append(int(sign * mags[best]))
            k = best
    return sorted(set(chosen))
