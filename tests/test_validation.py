"""Sequential validation (toolkit.validation): anchors first, then the rule, then bisection."""

from __future__ import annotations

import numpy as np
import pytest

from tests.toy import sweep_table
from toolkit.brackets import anchors, bracket
from toolkit.certify import FreshBounds
from toolkit.condition import lhs_bounds
from toolkit.validation import (
    KNEE_REPEATS,
    clearly_met,
    first_stage,
    next_pulses,
    validation_plan,
)


def test_the_first_stage_is_half_the_repeats() -> None:
    assert (first_stage(20), first_stage(7), first_stage(1)) == (10, 3, 1)


@pytest.mark.parametrize(
    ("lower", "upper", "d", "met"),
    [
        (95.0, 105.0, 100, True),  # widened to 90..110: lhs 0.1
        (2.0, 4.0, 3, False),  # widened by one count to 1..5: lhs 0.67
        (60.0, 140.0, 100, False),  # widened by half the spread to 40..160: lhs 0.6
    ],
)
def test_clearly_met_widens_by_half_the_spread_and_one_count_at_least(lower, upper, d, met):
    assert clearly_met(lower, upper, d, 0.5) is met


def _fresh(table, measured: dict[int, tuple[float, float, int]]) -> FreshBounds:
    """Fresh bounds of ``measured`` d -> (lower, upper, n), bracketed like certify's."""
    d = np.arange(-table.range, table.range + 1)
    lo, hi, med = (np.full(d.size, np.nan) for _ in range(3))
    n = np.zeros(d.size, dtype=np.int64)
    for x, (a, b, k) in measured.items():
        i = x + table.range
        lo[i], hi[i], med[i], n[i] = a, b, 0.5 * (a + b), k
    br = bracket(table, d, lo, hi, med)
    for i in np.flatnonzero(br.bracketed):
        n[i] = min(n[br.weak[i] + table.range], n[br.strong[i] + table.range])
    lhs = np.full(d.size, np.nan)
    ok = ~np.isnan(br.lower)
    lhs[ok] = lhs_bounds(br.lower[ok], br.upper[ok], d[ok])
    return FreshBounds(
        d, lhs, br.lower, br.upper, med, n, [None] * d.size, br.bracketed, br.weak, br.strong
    )


def test_a_first_pass_measures_the_anchors_only() -> None:
    table = sweep_table().table
    chosen = set(anchors(table))
    want = next_pulses(table, _fresh(table, {}), set(chosen), 20)
    assert set(want) == chosen and set(want.values()) == {10}


def _on_target(ds, n: int = 10) -> dict[int, tuple[float, float, int]]:
    """Every repeat exactly on target; the d within two counts with their full 20 repeats
    (widened by a count, their margin is never clear early)."""
    return {x: (float(x), float(x), 20 if abs(x) <= 2 else n) for x in ds}


def test_anchors_with_clear_margins_leave_nothing_to_measure() -> None:
    table = sweep_table().table
    chosen = set(anchors(table))
    fresh = _fresh(table, _on_target(chosen))
    assert fresh.bracketed.sum() > 0  # the other d are bracketed
    assert next_pulses(table, fresh, set(chosen), 20) == {}


def test_an_unclear_margin_gets_the_rest_of_its_repeats() -> None:
    table = sweep_table().table
    chosen = set(anchors(table))
    measured = _on_target(chosen)
    measured[3] = (2.0, 4.0, 10)  # d = 3: holds (lhs 1/3) but not clearly (widened: 0.67)
    want = next_pulses(table, _fresh(table, measured), set(chosen), 20)
    assert want == {3: 10}
    measured[3] = (2.0, 4.0, 20)
    assert 3 not in next_pulses(table, _fresh(table, measured), set(chosen), 20)


def test_a_broken_pulse_is_final_and_raises_the_floor_below_it() -> None:
    table = sweep_table().table
    chosen = set(anchors(table))
    measured = {x: v for x, v in _on_target(chosen).items() if abs(x) > 5}
    measured[5] = (0.0, 5.0, 10)  # one stand-still: (10) broken at d = 5, whatever follows
    want = next_pulses(table, _fresh(table, measured), set(chosen), 20)
    assert all(abs(d) > 5 for d in want), want  # |d| <= 5 lie inside the deadzone it forces


def test_a_failing_bracket_is_bisected() -> None:
    table = sweep_table().table
    chosen = set(anchors(table))
    measured = _on_target(chosen, 20)
    a, b = sorted(x for x in chosen if x > 10)[:2]
    measured[b] = (float(b), 1.45 * b, 20)  # the stronger end scatters wide: the bracket fails
    found = set(chosen)
    want = next_pulses(table, _fresh(table, measured), found, 20)
    after = min(x for x in chosen if x > b)
    # the bracket a..b fails (10); b..after shows no order (b's maximum above after's)
    middles = {(a + b) // 2, (b + after) // 2}
    assert found - chosen == middles and want == dict.fromkeys(middles, 10)


def test_knee_pulses_get_a_first_stage_then_their_thorough_repeats_and_no_bracket() -> None:
    table = sweep_table().table
    chosen = set(anchors(table))
    measured = _on_target(chosen)
    inner = next(x for x in range(1, table.range) if x not in chosen)
    knees = frozenset({inner, 2})
    want = next_pulses(table, _fresh(table, measured), set(chosen), 20, knees)
    assert want[inner] == 10  # bracketed before: measured now, a first stage
    assert want[2] == KNEE_REPEATS - 20  # past its first stage and on target: in full
    measured[inner] = (float(inner), float(inner), 10)
    want = next_pulses(table, _fresh(table, measured), set(chosen), 20, knees)
    assert want[inner] == KNEE_REPEATS - 10  # not clearly met early: a knee gets them all
    measured[2] = (*measured[2][:2], KNEE_REPEATS)
    measured[inner] = (float(inner), float(inner), KNEE_REPEATS)
    want = next_pulses(table, _fresh(table, measured), set(chosen), 20, knees)
    assert inner not in want and 2 not in want


def test_a_knee_pulse_broken_in_its_first_stage_is_measured_no_more() -> None:
    table = sweep_table().table
    chosen = set(anchors(table))
    measured = _on_target(chosen)
    inner = next(x for x in range(1, table.range) if x not in chosen and x > 2 * table.deadzone)
    measured[inner] = (0.0, float(inner), 10)  # stood still once in ten: (10) breaks, final
    want = next_pulses(table, _fresh(table, measured), set(chosen), 20, frozenset({inner}))
    assert inner not in want and all(abs(d) > inner for d in want)


def test_the_plan_of_a_pass_gives_each_pulse_its_repeats() -> None:
    table = sweep_table().table
    plan = validation_plan(table, {3: 10, 7: 5, -3: 60})
    assert plan.metadata["pass"] == "sequential" and plan.metadata["kind"] == "validation"
    reps = {tuple(ds): r for ds, r in zip(plan.metadata["desired"], plan.frame["repeats"],
                                           strict=True)}  # fmt: skip
    assert reps == {(3,): 10, (7,): 5, (-3,): 60}
