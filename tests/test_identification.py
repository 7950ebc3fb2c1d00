"""Identification plans (toolkit.identification): the coarse pass, the focused pass, the knee."""

from __future__ import annotations

import math

import numpy as np
import pyarrow.parquet as pq
import pytest

from tests.toy import exact_response, sweep_table
from toolkit.identification import (
    COARSE_DURATIONS,
    KNEE_WIDTH,
    coarse_plan,
    focused_plan,
    knee_pulses,
    knee_shapes,
    ladder,
)
from toolkit.ingest import ingest
from toolkit.sim import simulate


def test_coarse_plan_is_every_second_amplitude_at_six_durations() -> None:
    plan = coarse_plan()
    f = plan.frame
    assert len(f) == len(COARSE_DURATIONS) * 20
    assert sorted(set(f["duration"])) == list(COARSE_DURATIONS)
    assert sorted(set(f["amplitude"])) == [float(a) for a in range(-20, 21, 2) if a]
    assert set(f["repeats"]) == {3}
    assert plan.metadata["pass"] == "coarse" and plan.metadata["kind"] == "identification"
    assert f["sample_period"].isna().all()
    assert coarse_plan(sample_period=0.001).frame["sample_period"].eq(0.001).all()


@pytest.mark.parametrize("alpha", [0.3, 0.5, 0.8])
def test_ladder_climbs_from_one_count_to_beyond_the_range(alpha: float) -> None:
    steps = ladder(alpha, 128)
    assert steps[0] == 1.0
    np.testing.assert_allclose(steps[1:] / steps[:-1], 1 + 0.75 * alpha)
    assert steps[-1] >= 1.3 * 128 > steps[-2]


@pytest.fixture(scope="module")
def coarse(tmp_path_factory: pytest.TempPathFactory):
    """The coarse pass measured on the bundled paper rig, and its response."""
    folder = tmp_path_factory.mktemp("coarse")
    plan_path = folder / "coarse_plan.parquet"
    coarse_plan(sample_period=0.001).write(plan_path)
    log = folder / "coarse.parquet"
    pq.write_table(simulate("paper", plan_path, seed=3), log)
    return folder, log, ingest([log])


def test_focused_plan_lands_near_every_target_the_joint_reaches(coarse) -> None:
    """Measured on the rig, the focused pass has, per direction, a shape within a ladder step of
    every target up to what the strongest coarse pulse reached: the displacements a design
    needs, from one count to beyond the range."""
    folder, log, response = coarse
    alpha = 0.5
    plan = focused_plan(response, alpha=alpha, range=128, sample_period=0.001)
    f = plan.frame
    assert plan.metadata["pass"] == "focused" and len(f) > 20
    assert set(f["repeats"]) == {10}
    assert np.all(np.abs(f["amplitude"]) <= 20) and np.all(f["amplitude"] % 1.0 == 0)
    assert len(f) < 451 / 2  # far fewer shapes than the paper's grid
    plan_path = folder / "focused_plan.parquet"
    plan.write(plan_path)
    measured = folder / "focused.parquet"
    pq.write_table(simulate("paper", plan_path, seed=4), measured)
    both = ingest([log, measured]).table
    rect = both[(both["kind"] == "rectangular") & (both["n"] >= 10)]
    ratio = 1 + 0.75 * alpha
    for sign in (-1, 1):
        centres = np.abs(rect["centre"][np.sign(rect["centre"]) == sign].to_numpy())
        reach = np.abs(response.table["centre"][np.sign(response.table["centre"]) == sign]).max()
        for target in ladder(alpha, 128):
            if target > reach:
                break
            near = centres[(centres >= target / ratio) & (centres <= target * ratio)]
            assert near.size, (sign, target)


def test_focused_plan_measures_the_knee_of_every_duration(coarse) -> None:
    """Between the strongest coarse pulse that did not move and the weakest that did, every
    amplitude on the 1 N·m step is planned (that one included)."""
    _, _, response = coarse
    t = response.table
    shapes = set(zip(*(focused_plan(response, alpha=0.5, range=128).frame[c] for c in
                       ("amplitude", "duration")), strict=True))  # fmt: skip
    for tau in COARSE_DURATIONS:
        for sign in (-1.0, 1.0):
            sweep = t[(t["duration"] == tau) & (np.sign(t["amplitude"]) == sign)]
            sweep = sweep.iloc[np.argsort(np.abs(sweep["amplitude"].to_numpy()))]
            moved = np.flatnonzero(np.abs(sweep["centre"].to_numpy()) >= 1)
            if not moved.size:
                continue
            first = abs(float(sweep["amplitude"].iloc[moved[0]]))
            below = 0.0 if moved[0] == 0 else abs(float(sweep["amplitude"].iloc[moved[0] - 1]))
            for a in range(math.floor(below) + 1, math.floor(first) + 1):
                if (sign * a, tau) not in shapes:  # measured before with 10 repeats
                    assert int(t.loc[(t["amplitude"] == sign * a) & (t["duration"] == tau),
                                     "n"].max()) >= 10  # fmt: skip


def test_a_repair_pass_aims_at_the_targets_given_only(coarse) -> None:
    _, _, response = coarse
    plan = focused_plan(response, alpha=0.5, range=128, targets={1: [20.0]}, durations_per_target=3)
    assert plan.metadata["pass"] == "repair"
    assert 0 < len(plan) <= 3 * 2  # three durations, the amplitudes on either side
    signs = {float(np.sign(a)) for a in plan.frame["amplitude"]}
    assert len(signs) == 1  # one direction of motion
    assert focused_plan(response, alpha=0.5, range=128, targets={}).frame.empty


def _sweep(points: dict[float, tuple[float, float]], samples: int = 5):
    return exact_response({samples: points})


def test_a_knee_shape_jumps_where_a_weaker_pulse_did_not_move() -> None:
    jump = _sweep({-5.0: (0, 0), -6.0: (8, 11), -7.0: (13, 16), 5.0: (0, 0), 6.0: (-3, -1)})
    knees = knee_shapes(jump)
    assert knees == ["rect:A=-6:tau=0.005"]  # +6 moves only 2 counts: no jump to fear
    smooth = _sweep({-5.0: (1, 2), -6.0: (8, 11)})
    assert knee_shapes(smooth) == []


def test_knee_pulses_are_the_rectangular_pulses_just_above_a_pulse_that_stood_still() -> None:
    table = sweep_table().table  # nodes at 5 ms, amplitudes 5..20 N·m
    # at 5 ms, -6 N·m stood still in some repeat (min 0): pulses of -6..-8 N·m are near the knee
    response = exact_response({5: {-6.0: (0, 6), -12.0: (20, 24), -20.0: (150, 160)}})
    knees = knee_pulses(table, response)
    assert knees
    for d in range(-table.range, table.range + 1):
        p = table.pulse(d)
        if abs(d) <= table.deadzone or not len(p):
            continue
        a = float(p[0])
        near = -6.0 - KNEE_WIDTH - 1e-6 <= a < -6.0
        assert (d in knees) == near, (d, a)
