"""Brackets (toolkit.brackets): anchors, and bounds of unmeasured pulses between measured ones."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np

from tests.toy import sweep_table
from toolkit.brackets import ANCHOR_RESERVE, anchors, bracket
from toolkit.condition import lhs_bounds
from toolkit.controller import load_controller, strip_trailing_zeros

SAMPLE = Path(__file__).resolve().parent.parent / "sample_data"


def _design_bounds(table):
    cert = table.certificate
    lo = {d: v for d, v in zip(cert["displacement"], cert["lower"], strict=True) if v is not None}
    hi = {d: v for d, v in zip(cert["displacement"], cert["upper"], strict=True) if v is not None}
    return lo, hi


def test_anchors_cover_the_range_so_that_every_bracket_meets_the_reserve() -> None:
    table = sweep_table().table
    chosen = anchors(table)
    assert chosen == sorted(chosen)
    ends = {table.deadzone + 1, table.range}
    assert ends | {-e for e in ends} <= set(chosen)
    assert len(chosen) < 2 * (table.range - table.deadzone)  # some d are bracketed, not measured
    lo, hi = _design_bounds(table)
    goal = (1 - ANCHOR_RESERVE) * table.alpha
    for sign in (-1, 1):
        mine = sorted((d for d in chosen if d * sign > 0), key=abs)
        for a, b in itertools.pairwise(mine):
            for d in range(abs(a) + 1, abs(b)):
                x = sign * d
                lower, upper = (lo[a], hi[b]) if sign > 0 else (lo[b], hi[a])
                assert lhs_bounds(lower, upper, x) < goal, (a, x, b)


def _measured_at(table, ds, shift: dict[int, float] | None = None):
    """Fresh lower, upper and median per d of the range: the design bounds at ``ds`` (medians
    shifted by ``shift``), NaN elsewhere."""
    lo, hi = _design_bounds(table)
    d = np.arange(-table.range, table.range + 1)
    lower, upper, median = (np.full(d.size, np.nan) for _ in range(3))
    for x in ds:
        i = x + table.range
        lower[i], upper[i] = lo[x], hi[x]
        median[i] = 0.5 * (lo[x] + hi[x]) + (shift or {}).get(x, 0.0)
    return d, lower, upper, median


def test_a_bracket_takes_the_weaker_pulses_lower_and_the_stronger_ones_upper_bound() -> None:
    table = sweep_table().table
    d, lower, upper, median = _measured_at(table, [5, 9, -5, -9])
    b = bracket(table, d, lower, upper, median)
    for x in (6, 7, 8):
        i = x + table.range
        assert b.bracketed[i] and b.weak[i] == 5 and b.strong[i] == 9
        assert b.lower[i] == lower[5 + table.range] and b.upper[i] == upper[9 + table.range]
    for x in (-6, -7, -8):  # negative d: the stronger pulse moves further down
        i = x + table.range
        assert b.bracketed[i]
        assert b.lower[i] == lower[-9 + table.range] and b.upper[i] == upper[-5 + table.range]
    measured = [5, 9, -5, -9]
    assert not any(b.bracketed[x + table.range] for x in measured)
    assert np.isnan(b.lower[10 + table.range])  # beyond the last measured d: no bracket


def test_no_bracket_where_the_log_shows_no_order() -> None:
    table = sweep_table().table
    # the stronger pulse's median below the weaker one's: the log shows no monotone response
    d, lower, upper, median = _measured_at(table, [5, 9], shift={5: +3.0, 9: -3.0})
    b = bracket(table, d, lower, upper, median)
    assert not b.bracketed[7 + table.range] and np.isnan(b.lower[7 + table.range])


def test_no_bracket_across_a_node_where_the_pulses_lose_their_order() -> None:
    """Paper Table 2 mixes durations: at some nodes a short strong pulse is followed by a long
    weak one, sample by sample unordered; a bracket never spans such a node."""
    table = load_controller(SAMPLE / "paper_table2.json")
    found = 0
    for n in table.to_dict()["nodes"]:
        x = int(n["displacement"])
        if abs(x) <= table.deadzone + 1 or abs(x) >= table.range:
            continue
        s = 1 if x > 0 else -1
        before, at = (strip_trailing_zeros(np.asarray(table.pulse(v), float)) for v in (x - s, x))
        m = max(before.size, at.size)
        a, b = np.zeros(m), np.zeros(m)
        a[: before.size], b[: at.size] = np.abs(before), np.abs(at)
        if np.all(b >= a):
            continue
        d = np.arange(-table.range, table.range + 1)
        lower, upper, median = (np.full(d.size, np.nan) for _ in range(3))
        for v, k in ((x - s, 0.0), (x + s, 1.0)):  # monotone fresh data on both sides
            lower[v + table.range] = upper[v + table.range] = median[v + table.range] = (
                abs(v) + k
            ) * s
        got = bracket(table, d, lower, upper, median)
        assert not got.bracketed[x + table.range], x
        found += 1
    assert found  # the table has such a node
