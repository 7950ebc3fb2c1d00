"""Tests that kill surviving mutants (``make mutate``) of modules whose test files others own.

Each test names the module and the mutant it was written against; docs/mutants.md lists the
mutants that no test can kill (equivalent: no observable change).
"""

from __future__ import annotations

import numpy as np
import pytest

from toolkit.errors import UsageError

# --- toolkit/response/statistics.py ----------------------------------------------------------


def test_shape_statistics_settling_time_is_the_largest_per_shape() -> None:
    """x_shape_statistics__mutmut_21, _22: the settling times reach the statistics."""
    from toolkit.response.statistics import shape_statistics

    codes = np.array([0, 0, 1, 1, 1, 2])
    disp = np.array([5, 7, -3, -3, -1, 0])
    settle = np.array([0.02, 0.05, np.nan, 0.03, 0.01, np.nan])
    out = shape_statistics(codes, disp, 4, settling_time=settle)
    np.testing.assert_array_equal(out["settling_time"], [0.05, 0.03, np.nan, np.nan])
    assert out["n"].tolist() == [2, 3, 1, 0]
    assert out["min"].tolist()[:3] == [5, -3, 0] and out["max"].tolist()[:3] == [7, -1, 0]
    assert np.isnan(shape_statistics(codes, disp, 4)["settling_time"]).all()


def test_shape_statistics_names_the_centre_rules() -> None:
    """x_shape_statistics__mutmut_4, _5, _6: the message lists the rules."""
    from toolkit.response.statistics import CENTRE_RULES, shape_statistics

    with pytest.raises(UsageError) as err:
        shape_statistics(np.array([0]), np.array([1]), 1, centre="mode")
    assert str(err.value).startswith(f"centre must be one of {', '.join(CENTRE_RULES)}, not 'mode'")


# --- toolkit/verify/episodes.py --------------------------------------------------------------


def _table(deadzone: int = 1, range_: int = 12, alpha: float = 0.5):
    from tests.test_controller import HAND, make_doc
    from toolkit.controller import ControllerTable

    return ControllerTable(make_doc(HAND, deadzone=deadzone, range_=range_, alpha=alpha))


# Error sequences (before the first pulse, after each pulse) for deadzone 1, range 12, alpha 0.5,
# max_pulses 4, with the figures worked out by hand below; each sits on a boundary of the rule.
EPISODES = [
    [12, 6, 3, 1],  # |e1| = range: counted; reach 3 <= its bound 4; one cycle contracts (1 < 1.5)
    [1, 0],  # starts inside: reach 0, its cycle from |e| = deadzone is not counted
    [5, -3, 2, -1],  # reach 3 = its bound 3 (not exceeded); final |e| = deadzone
    [20, 9, 4, 2, 1],  # |e1| > range: neither cycle 20 -> 9 nor the corollary counts it
    [10, 7, 6, 5, 4, 3],  # never reaches the deadzone: exceeded, over max_pulses
    [8, 4, 2, 2, 1],  # reach 4 = max_pulses: a success; 4 = 0.5 * 8 does not contract
    [3, 2, 2, 1],  # reach 3 > its bound 2: exceeded, yet within max_pulses
]


def test_episode_figures_by_hand() -> None:
    """x_episode_figures__mutmut_42, _43, _44, _51, _55, _68, _130, _131, _132, _145: the success
    rule, Corollary 2.1 per episode and the contraction of Theorem 2.1 on their boundaries."""
    from toolkit.verify.episodes import episode_figures

    table = _table()
    assert table.max_pulses == 4
    out = episode_figures(EPISODES, table, 0.1)
    assert out["episodes"] == 7
    assert out["initial_inside"] == 1
    assert out["success"] == 6
    assert out["success_rate"] == pytest.approx(6 / 7)
    assert out["reached_rate"] == pytest.approx(6 / 7)
    assert out["max_pulses"] == 4
    assert out["over_max_pulses"] == 1
    assert out["corollary_exceeded"] == 2
    assert out["contraction"] == {
        "cycles": 21,
        "contracting": 2,
        "fraction": pytest.approx(2 / 21),
        "alpha": 0.5,
    }
    assert out["pulses"] == {"mean": pytest.approx(17 / 6), "p95": 4.0, "max": 4.0}
    assert out["time_to_position"] == {
        "mean": pytest.approx(1.7 / 6),
        "p95": pytest.approx(0.4),
        "max": pytest.approx(0.4),
    }
    final = out["final_error"]
    assert final["mean"] == pytest.approx(8 / 7) and final["p95"] == 3.0 and final["max"] == 3.0
    assert final["within_deadzone"] == pytest.approx(6 / 7)
    assert final["histogram"] == {"-1": 1, "0": 1, "1": 4, "3": 1}


def test_corollary_is_held_against_an_initial_error_at_the_range() -> None:
    """x_episode_figures__mutmut_55: |e1| = range is inside the guarantee."""
    from toolkit.verify.episodes import episode_figures

    table = _table()
    assert episode_figures([[12, 11, 10, 9, 8, 1]], table, 0.1)["corollary_exceeded"] == 1
    assert episode_figures([[13, 11, 10, 9, 8, 1]], table, 0.1)["corollary_exceeded"] == 0
    assert episode_figures([[11, 10, 9, 8, 7, 1]], table, 0.1)["corollary_exceeded"] == 1


def test_episode_figures_of_no_episodes() -> None:
    """x_episode_figures__mutmut_99, _104, _143: no episodes give None rates, not NaN."""
    from toolkit.verify.episodes import episode_figures

    out = episode_figures([], _table(), 0.1)
    assert out["episodes"] == 0 and out["success"] == 0 and out["over_max_pulses"] == 0
    assert out["success_rate"] is None and out["reached_rate"] is None
    assert out["final_error"]["within_deadzone"] is None
    assert out["contraction"]["fraction"] is None
    assert out["pulses"] == {"mean": None, "p95": None, "max": None}
    assert out["final_error"]["histogram"] == {}


def test_percentile_and_stats() -> None:
    """x_percentile__mutmut_2, x_stats__mutmut_19."""
    from toolkit.verify.episodes import percentile, stats

    assert percentile(np.array([3.0]), 95) == 3.0
    assert percentile(np.array([]), 95) is None
    values = np.arange(1.0, 101.0)
    assert stats(values) == {"mean": 50.5, "p95": 95.0, "max": 100.0}
    assert stats(np.array([])) == {"mean": None, "p95": None, "max": None}


GOLDEN_STARTS = [675396, 414506, 916296]
GOLDEN_OFFSETS = [-49, 72, -9]
"""draw_episodes(1024000 counts per revolution, 3 episodes, targets 100, seed 1): a change of
the draw changes every report published for a seed."""


def test_draw_episodes_is_uniform_and_reproducible() -> None:
    """x_draw_episodes__mutmut_4, _14, _25, _26, _27: starts over [0, counts_per_rev), targets
    within ±targets inclusive, and the same episodes for a seed as every earlier report."""
    from types import SimpleNamespace

    from toolkit.verify.episodes import draw_episodes

    rig = SimpleNamespace(counts_per_rev=4)
    starts, goals = draw_episodes(rig, 4000, 2, seed=3)
    assert starts.dtype == np.int64 and goals.dtype == np.int64
    assert set(starts.tolist()) == {0, 1, 2, 3}
    assert set((goals - starts).tolist()) == {-2, -1, 0, 1, 2}
    starts, goals = draw_episodes(SimpleNamespace(counts_per_rev=1024000), 3, 100, seed=1)
    assert starts.tolist() == GOLDEN_STARTS
    assert (goals - starts).tolist() == GOLDEN_OFFSETS


def test_trace_episodes_picks_the_first_closest() -> None:
    """x_trace_episodes__mutmut_2, _5, _6, _8, _10, _14, _15: the episodes closest to Fig. 8 and
    Fig. 9's displacements, the first of equally close ones, each once."""
    from toolkit.verify.episodes import trace_episodes

    starts = np.array([100, 200, 300, 400, 500, 600], dtype=np.int64)
    offsets = np.array([9, 8, 30, -29, 8, -30], dtype=np.int64)
    assert trace_episodes(starts, starts + offsets) == [1, 5]
    assert trace_episodes(starts[:1], starts[:1] + 8) == [0]  # fewer episodes than figures
    # many equally close episodes: the first of them (a stable order), then the next one
    rng = np.random.default_rng(4)
    offsets = rng.choice([7, 8, 9], size=400)
    starts = rng.integers(0, 10_000, size=400)
    first_8, first_7 = (int(np.flatnonzero(offsets == v)[0]) for v in (8, 7))
    assert trace_episodes(starts, starts + offsets) == [first_8, first_7]


def test_pulse_traces_carry_the_episode() -> None:
    """x_pulse_traces__mutmut_11 .. _15: each trace holds its episode's start, target, period,
    torque and readings, in the order asked for."""
    from types import SimpleNamespace

    from toolkit.verify.episodes import pulse_traces

    eps = [
        SimpleNamespace(
            start=10 * k, target=10 * k + 3, torque=np.full(2, k), position=np.arange(k)
        )
        for k in range(3)
    ]
    group = SimpleNamespace(episodes=np.array([5, 2, 9], dtype=np.int64))
    out = pulse_traces(SimpleNamespace(episodes=eps), group, [9, 5], 0.001)
    assert [t.episode for t in out] == [9, 5]
    for trace, ep in zip(out, (eps[2], eps[0]), strict=True):
        assert (trace.start, trace.target, trace.sample_period) == (ep.start, ep.target, 0.001)
        assert trace.pulse_torque is ep.torque and trace.pulse_position is ep.position
        assert trace.pid_torque is None and trace.pid_position is None


# --- toolkit/certify.py ----------------------------------------------------------------------


def test_plan_validation_metadata_and_repeats() -> None:
    """x_plan_validation__mutmut_1, _11, _13, _32 .. _50: the plan's provenance and repeats."""
    import toolkit
    from toolkit.certify import plan_validation
    from toolkit.controller import table_sha256
    from toolkit.schemas import PLAN_VERSION

    table = _table()
    plan = plan_validation(table)
    meta = plan.metadata
    assert set(meta) == {
        "schema_version",
        "kind",
        "repeats",
        "range",
        "deadzone",
        "desired",
        "controller_sha256",
        "toolkit_version",
    }
    assert meta["schema_version"] == PLAN_VERSION and meta["kind"] == "validation"
    assert meta["repeats"] == 20 and set(plan.frame["repeats"]) == {20}
    assert meta["controller_sha256"] == table_sha256(table)
    assert meta["toolkit_version"] == toolkit.__version__
    assert (meta["range"], meta["deadzone"]) == (12, 1)
    assert plan_validation(table, repeats=1).metadata["repeats"] == 1
    with pytest.raises(UsageError, match=r"^repeats must be at least 1 counts, got 0$"):
        plan_validation(table, repeats=0)


def test_why_not_names_the_largest_deadzone_allowed() -> None:
    """x__why_not__mutmut_11 .. _22: the limit is min(max_deadzone, range - 1)."""
    from toolkit.certify import _why_not

    choice = {"keep": "deadzone", "deadzone": 14, "range": 12}
    assert _why_not(choice, None) == (
        "covering them needs a deadzone of 14 counts, beyond the largest allowed (11)"
    )
    assert _why_not(choice, 5).endswith("beyond the largest allowed (5)")
    assert _why_not(choice, 11).endswith("beyond the largest allowed (11)")
    assert _why_not(choice, 30).endswith("beyond the largest allowed (11)")


def test_certified_summary_names_a_shrunk_range() -> None:
    """xǁCertifiedǁsummary__mutmut_11: the range's change is added to the paragraph."""
    import pandas as pd

    from toolkit.certify import Certified

    table = _table()
    d = np.arange(-12, 13)
    inside = np.abs(d) <= 1
    frame = pd.DataFrame(
        {
            "displacement": d,
            "lhs_design": np.where(inside, np.nan, 0.25),
            "lhs": np.where(inside, np.nan, 0.3),
        }
    )
    text = Certified(table, frame, 1, [], design_range=20).summary()
    assert text == (
        "out-of-sample certificate: worst left-hand side of (10) 0.3000 on fresh data "
        "(design-time 0.2500) at alpha 0.5; deadzone 1 -> 1 counts, range 20 -> 12 counts, "
        f"max_pulses {table.max_pulses}"
    )
    assert ", range" not in Certified(table, frame, 1, []).summary()


# --- toolkit/ingest/experiments.py -----------------------------------------------------------


def test_trajectory_rest_window_by_hand() -> None:
    """x__trajectory_rest__mutmut_13 .. _91: at rest when the samples of the last ``window``
    (ceil(window / period) periods, so that many + 1 samples) span at most ``band`` counts;
    the rest position is the last sample, the settling time the first sample after the last
    movement."""
    import pyarrow as pa

    from toolkit.ingest.experiments import _trajectory_rest

    rows = [
        ([7], 0.001),  # one sample (and first: its index is 0): rest 7, too short
        ([0, 5, 9, 10, 10, 10, 11], 0.001),  # last 4 samples [10 10 10 11]: spread 1, at rest
        ([0, 8, 10, 10, 11], 0.001),  # last 4 [8 10 10 11]: spread 3, moving
        ([10, 10, 11, 10], 0.001),  # exactly 4 samples: long enough, at rest
        ([10, 10, 10], 0.001),  # 3 samples: shorter than the window
        ([], 0.001),  # no samples
        ([20, 10, 10, 10, 10], 0.001),  # the 5th sample from the end lies outside the window
        ([5, 9, 10], 0.003),  # window = 1 period: the last 2 samples [9 10]
        ([3, 12, 10, 10], 0.003),  # the last 2 [10 10], the 3rd from the end is outside
        ([10, 10, 10, 12, 10], 0.001),  # the window's one outlier: next to last, above the rest
    ]
    positions = pa.array([r for r, _ in rows], type=pa.list_(pa.int64()))
    period = np.array([p for _, p in rows])
    rest, at_rest, settling = _trajectory_rest(positions, period, 0.003, 1)
    assert rest.dtype == np.int64
    assert rest.tolist() == [7, 11, 11, 10, 10, 0, 10, 10, 10, 10]
    assert at_rest.tolist() == [False, True, False, True, False, False, True, True, True, False]
    # first sample after the last one that differs from the rest position, times the period
    np.testing.assert_allclose(
        settling, np.array([0, 6, 4, 3, 0, 0, 1, 2, 2, 4]) * period, rtol=0, atol=1e-15
    )
    # a slice of a longer list array (its offsets start inside the parent's values) gives the
    # same answer for its rows as the rows on their own
    sliced = _trajectory_rest(positions[3:8], period[3:8], 0.003, 1)
    alone = _trajectory_rest(
        pa.array([r for r, _ in rows[3:8]], type=pa.list_(pa.int64())), period[3:8], 0.003, 1
    )
    for got, want in zip(sliced, alone, strict=True):
        np.testing.assert_array_equal(got, want)
    assert sliced[0].tolist() == [10, 10, 0, 10, 10]
