"""Tests that kill surviving mutants (``make mutate``) of modules whose test files others own.

Each test names the module and the mutant it was written against; docs/mutants.md lists the
mutants that no test can kill (equivalent: no observable change).
"""

from __future__ import annotations

import itertools

import numpy as np
import pyarrow as pa
import pytest

from toolkit.errors import DataError, UsageError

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
    """x__trajectory_rest__mutmut_13 .. _91 (but for the equivalent _21, _58, _59, _71, in
    docs/mutants.md): at rest when the samples of the last ``window``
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


def _log(ids: list[str]) -> pa.Table:
    """A log of rectangular pulses, one per id: A = 9 N·m for 1 ms at a 1 ms sample period, from
    rest at 0 counts to rest at 3 counts."""
    n = len(ids)
    return pa.table(
        {
            "experiment_id": pa.array(ids, pa.string()),
            "amplitude": np.full(n, 9.0),
            "duration": np.full(n, 0.001),
            "initial_position": np.zeros(n, np.int64),
            "final_position": np.full(n, 3, np.int64),
            "sample_period": np.full(n, 0.001),
        }
    )


def _campaign(**kwargs) -> pa.Table:
    """tests/test_ingest.py's good log: 24 rows, A = -9, 0, 9 N·m x tau = 1, 2 ms x 4."""
    from tests.conftest import synthetic_experiments

    return synthetic_experiments(np.array([-9.0, 0.0, 9.0]), np.array([0.001, 0.002]), 4, **kwargs)


def _with(table: pa.Table, name: str, cells: dict[int, object]) -> pa.Table:
    """The table with some cells of one column replaced."""
    values = table.column(name).to_pylist()
    for row, value in cells.items():
        values[row] = value
    i = table.schema.get_field_index(name)
    return table.set_column(i, table.schema.field(i), pa.array(values, table.schema.field(i).type))


def _refusal(given: object, **kwargs) -> DataError:
    from toolkit.ingest import read_experiments

    with pytest.raises(DataError) as err:
        read_experiments(given, **kwargs)
    return err.value


def test_pulse_shapes_are_checked_in_every_block_of_a_large_log() -> None:
    """x__check_pulse_shape__mutmut_15, _19, _21, _26, _70, _80: the shapes are
    checked 65536 rows at a time; a duration off the sample clock in the third block is found
    and named with its own number of periods, also after a block without any sample period."""
    block = 1 << 16
    n = 3 * block + 8
    bad = 2 * block + 5
    table = _log([f"e{i}" for i in range(n)])
    period = np.full(n, 0.001)
    period[block : 2 * block] = np.nan  # the second block: rectangular pulses, no sample clock
    duration = np.full(n, 0.001)
    duration[bad] = 0.0015
    table = table.set_column(5, "sample_period", pa.array(period, from_pandas=True))
    table = table.set_column(2, "duration", pa.array(duration))
    err = _refusal(table)
    assert (err.file, err.column, err.row) == ("<Arrow table>", "duration", bad)
    assert err.message == (
        "duration 0.0015 s is no whole number of sample periods (0.001 s: 1.5 periods); if "
        "'duration' is not in seconds, give its unit: --map duration=duration:ms"
    )


@pytest.mark.parametrize(
    ("ids", "row", "first"),
    [
        (["dup", "x" * 40, "dup"], 2, 0),  # a long id between the two
        (["a", "bb", "xyz", "cc", "xyz"], 4, 2),  # ids of several lengths
        (["same", "same", "same"], 1, 0),  # every id the same
        (["", "", ""], 1, 0),  # empty ids: no bytes at all
        (["run-00001", "run-00002", "run-00001"], 2, 0),  # 9 bytes: two 8-byte words
    ],
)
def test_duplicate_ids_by_hand(ids: list[str], row: int, first: int) -> None:
    """x__first_duplicate__mutmut_5, x__hash_block__mutmut_9, _19, _38,
    x__string_hashes__mutmut_19, _21, _34: the first id equal to an earlier one is named, with
    the row it was first seen in, whatever the lengths of the ids."""
    err = _refusal(_log(ids))
    assert (err.column, err.row) == ("experiment_id", row)
    assert err.message == (
        f"duplicate experiment_id {ids[row]!r} (first seen in <Arrow table> row {first})"
    )


def test_duplicate_ids_across_hash_blocks() -> None:
    """x__hash_block__mutmut_39, _54, x__string_hashes__mutmut_38, _40, _42: the ids are hashed
    65536 at a time; a duplicate in another block is found, whether a block's ids are all of
    one length or not, and at the last rows of a block."""
    block = 1 << 16
    # ids of 2 to 6 characters, then of 6 only; row 65540 repeats row 12345
    ids = [f"r{i}" for i in range(block)] + [f"s{i}" for i in range(block, block + 4464)]
    ids[block + 4] = "r12345"
    err = _refusal(_log(ids))
    assert err.row == block + 4
    assert err.message == "duplicate experiment_id 'r12345' (first seen in <Arrow table> row 12345)"
    # ids of 8 characters; the last row of the first block repeats row 7
    ids = [f"r{i:07d}" for i in range(block + 4464)]
    ids[block - 1] = ids[7]
    err = _refusal(_log(ids))
    assert err.row == block - 1
    assert err.message == "duplicate experiment_id 'r0000007' (first seen in <Arrow table> row 7)"
    # three blocks: the first row of the second one is long; the third block repeats row 3
    ids = [f"r{i}" for i in range(2 * block + 10)]
    ids[block] = "x" * 20
    ids[2 * block + 5] = "r3"
    err = _refusal(_log(ids))
    assert err.row == 2 * block + 5
    assert err.message == "duplicate experiment_id 'r3' (first seen in <Arrow table> row 3)"


def test_a_slice_or_chunks_of_a_table_in_memory_read_as_their_rows() -> None:
    """x__string_hashes__mutmut_9, x__one_array__mutmut_2, _5, _6: a table in memory that is a
    slice of a larger one, or made of two or three chunks, is read as the rows it holds."""
    from toolkit.ingest import read_experiments

    good = _campaign()
    ids = good.column("experiment_id").to_pylist()
    err = _refusal(_with(good, "experiment_id", {7: ids[3]}).slice(2, 10))
    assert (err.row, err.message) == (
        5,
        f"duplicate experiment_id {ids[3]!r} (first seen in <Arrow table> row 1)",
    )
    truth = good.column("final_position").to_numpy() - good.column("initial_position").to_numpy()
    exp = read_experiments(good.slice(2, 10))
    assert exp.table.column("experiment_id").to_pylist() == ids[2:12]
    assert exp.displacement.tolist() == truth[2:12].tolist()
    for cuts in ((0, 10, 24), (0, 5, 17, 24)):
        chunked = pa.concat_tables([good.slice(a, b - a) for a, b in itertools.pairwise(cuts)])
        assert chunked.column("experiment_id").num_chunks == len(cuts) - 1
        exp = read_experiments(chunked)
        assert exp.table.column("experiment_id").to_pylist() == ids
        assert exp.displacement.tolist() == truth.tolist()


def _csv_text(table: pa.Table, header: list[str] | None = None, sep: str = ",") -> list[str]:
    """The lines of a table as CSV (lists as numbers separated by spaces), its header replaced."""
    frame = table.to_pandas()
    for f in table.schema:
        if pa.types.is_list(f.type):
            frame[f.name] = [None if v is None else " ".join(map(str, v)) for v in frame[f.name]]
    lines = frame.to_csv(index=False, sep=sep).splitlines()
    return [sep.join(header) if header else lines[0], *lines[1:]]


def test_csv_header_lines(tmp_path) -> None:
    """x__read_csv__mutmut_2, _12, _14 .. _21, _23, _75, _79: the header names the columns (spaces
    around a name dropped, the last name whole, an unnamed last column kept), also when the
    header line is longer than the 4096 bytes read first."""
    from toolkit.ingest import read_experiments

    good = _campaign()
    names = good.column_names
    truth = good.column("final_position").to_numpy() - good.column("initial_position").to_numpy()
    long_name = "n" * 5000
    wide = good.add_column(0, long_name, pa.array(np.zeros(24)))

    def write(name: str, lines: list[str]) -> object:
        path = tmp_path / name
        path.write_text("".join(f"{line}\n" for line in lines), encoding="utf-8")
        return path

    as_rig_x = [*names[:-1], "rigX"]  # the last name ends in a letter the line end does not
    files = {
        "spaces.csv": (write("spaces.csv", _csv_text(good, [f" {n} " for n in names])), None),
        "x.csv": (write("x.csv", _csv_text(good, as_rig_x)), {"rig": "rigX"}),
        "tab.tsv": (write("tab.tsv", [f"{line}\t" for line in _csv_text(good, sep="\t")]), None),
        "long.csv": (write("long.csv", _csv_text(wide, [long_name, *as_rig_x])), {"rig": "rigX"}),
        "long.tsv": (write("long.tsv", [f"{x}\t" for x in _csv_text(wide, sep="\t")]), None),
    }
    for name, (path, mapping) in files.items():
        exp = read_experiments(path, mapping=mapping)
        assert exp.displacement.tolist() == truth.tolist(), name
        assert exp.table.column("rig").to_pylist() == ["synthetic"] * 24, name


def test_csv_cells(tmp_path) -> None:
    """x__read_csv__mutmut_90, _93, _98, x__typed__mutmut_8, _23, x__parse_lists__mutmut_26,
    _41, _49: the words for a missing value (also in a list column) are null, so is a cell of
    spaces; ``[]`` is an empty list; a string column may come first; list elements are read as
    the integers they are, beyond 2**53 too."""
    from toolkit.ingest import read_experiments

    big = 2**53 + 1  # no float64
    good = _with(_with(_campaign(), "initial_position", {23: big}), "final_position", {23: big})
    order = ["experiment_id", "rig", "amplitude", "duration", "initial_position",
             "final_position", "torque", "position", "sample_period"]  # fmt: skip
    lines = _csv_text(good.select(order))
    words = ["NA", "N/A", "null", "NULL", "None", ""]
    rows = []
    for i, line in enumerate(lines[1:]):
        cells = line.split(",")
        cells[6] = "[]" if i == 8 else words[i % len(words)]  # torque; row 8: A = 0 N·m
        cells[7] = " ".join([str(big)] * 30) if i == 23 else words[(i + 1) % len(words)]
        cells[8] = "   " if i == 5 else cells[8]  # sample_period: spaces only
        rows.append(",".join(cells))
    path = tmp_path / "cells.csv"
    path.write_text("\n".join([lines[0], *rows]) + "\n", encoding="utf-8")
    exp = read_experiments(path)
    assert exp.table.column("torque").to_pylist() == [None] * 8 + [[]] + [None] * 15
    assert exp.table.column("position").to_pylist() == [None] * 23 + [[big] * 30]
    assert exp.table.column("sample_period").to_pylist() == [0.001] * 5 + [None] + [0.001] * 18
    assert exp.table.column("initial_position")[23].as_py() == big
    assert exp.displacement[23] == 0 and exp.settled.all()


def test_column_suggestions(tmp_path) -> None:
    """x__guesses__mutmut_22, _27, _31, _34, _35, _43, _44, _57, _72 .. _76,
    x__listing__mutmut_1, _6, _8, _9, x__renames__mutmut_67, _77, _78: the ``--map`` options of
    a missing-column error, the guesses worked out by hand from the aliases and unit suffixes,
    and the file's columns listed up to 30."""
    import pyarrow.parquet as pq

    def missing(columns: list[str], mapping: dict[str, str] | None = None) -> str:
        path = tmp_path / "log.parquet"
        pq.write_table(pa.table({c: [1.0] for c in columns}), path)
        err = _refusal(path, mapping=mapping)
        assert (err.file, err.column, err.row) == (str(path), None, None)
        return err.message

    # a unit the column does not take skips that name (t_ms is no torque); the unit of a name of
    # three parts is its last part, the rest is the key; the canonical name without separators
    assert missing(["t_ms", "amp", "pulse_width_ms", "theta_start_counts", "Final-Position"]) == (
        "missing columns: experiment_id, amplitude, duration, initial_position, final_position; "
        "the file has: t_ms, amp, pulse_width_ms, theta_start_counts, Final-Position; map them "
        "with --map experiment_id=<column> --map amplitude=amp --map duration=pulse_width_ms:ms "
        "--map initial_position=theta_start_counts --map final_position=Final-Position "
        "(amplitude, duration, initial_position, final_position guessed from the column names: "
        "check them)"
    )
    # two names for one column: no guess; a suffix in the schema's unit is not carried
    base = ["experiment_id", "initial_position", "final_position"]
    assert missing([*base, "amplitude", "dur", "tau"]) == (
        "missing column: duration; the file has: experiment_id, initial_position, "
        "final_position, amplitude, dur, tau; map it with --map duration=<column>"
    )
    assert missing([*base, "amp_nm", "dur_sec"]) == (
        "missing columns: amplitude, duration; the file has: experiment_id, initial_position, "
        "final_position, amp_nm, dur_sec; map them with --map amplitude=amp_nm "
        "--map duration=dur_sec (guessed from the column names: check them)"
    )
    # a column mapped already is not offered for another one
    mapped = ["experiment_id", "amplitude", "duration", "start"]
    assert missing(mapped, {"final_position": "start"}) == (
        "missing column: initial_position; the file has: experiment_id, amplitude, duration, "
        "start; map it with --map initial_position=<column>"
    )
    # 35 columns: the first 30 and how many more; 30 columns: all of them
    extra = [f"c{i:02d}" for i in range(31)]
    assert missing([*base[:2], *extra, "amplitude", "duration"]) == (
        "missing column: final_position; the file has: experiment_id, initial_position, "
        + ", ".join(extra[:28])
        + ", ... (5 more); map it with --map final_position=<column>"
    )
    assert missing([*base[:2], *extra[:26], "amplitude", "duration"]) == (
        "missing column: final_position; the file has: experiment_id, initial_position, "
        + ", ".join(extra[:26])
        + ", amplitude, duration; map it with --map final_position=<column>"
    )
    # in memory: the mapping to pass, guesses and placeholders in the order of the columns
    table = pa.table({c: [1.0] for c in ["run", "amplitude", "duration", "initial_position"]})
    err = _refusal(table)
    assert err.message == (
        "missing columns: experiment_id, final_position; the table has: run, amplitude, "
        "duration, initial_position; map them with mapping={'experiment_id': 'run', "
        "'final_position': '<column>'} (experiment_id guessed from the column names: check them)"
    )


def test_parse_mapping_refuses_an_item_without_a_column_or_a_source() -> None:
    """x_parse_mapping__mutmut_4, _7, _8, _12: ``CANONICAL=SOURCE`` splits at the first ``=``;
    an item without one, without a canonical name or without a source is refused, with the
    form to write."""
    from toolkit.ingest import parse_mapping

    assert parse_mapping(["rig=lab=A"]) == {"rig": "lab=A"}
    for item in ("duration", "duration=", "=theta", " = "):
        with pytest.raises(UsageError) as err:
            parse_mapping([item])
        assert str(err.value) == (
            f"--map {item!r}: expected CANONICAL=SOURCE, e.g. final_position=theta"
        )


def test_exclusions_notes_and_settling_times() -> None:
    """x__steady_state__mutmut_54, _92, _94 .. _97, _153, _156 (the record's rest, the note and
    the displacement 0 of an experiment not at rest), xǁExperimentsǁexcluded__mutmut_17 .. _28
    (the frame of the excluded, also when empty)."""
    from toolkit.ingest import read_experiments

    table = _campaign(trajectories=True)
    positions = table.column("position").to_pylist()
    start = table.column("initial_position").to_pylist()
    table = _with(table, "position", {0: None, 5: [*positions[5][:-1], positions[5][-1] + 1]})
    table = _with(table, "final_position", {0: start[0] + 7})  # row 0: no record, its end given
    exp = read_experiments(table)
    assert exp.settled.tolist() == [i != 5 for i in range(24)]
    assert exp.displacement[0] == 7 and exp.displacement[5] == 0
    assert exp.notes == [
        "1 experiment(s) not at rest by the end of their position record were excluded"
    ]
    assert exp.settling_time.dtype == np.float64
    assert np.isnan(exp.settling_time).tolist() == [i == 0 for i in range(24)]
    excluded = exp.excluded()
    assert list(excluded.columns) == ["experiment_id", "file", "row", "reason"]
    assert excluded["row"].dtype == np.int64
    assert excluded.to_dict("list") == {
        "experiment_id": [table.column("experiment_id")[5].as_py()],
        "file": ["<Arrow table>"],
        "row": [5],
        "reason": ["not at rest by the end of its position record"],
    }
    none = read_experiments(_campaign()).excluded()
    assert list(none.columns) == ["experiment_id", "file", "row", "reason"]
    assert len(none) == 0 and none["row"].dtype == np.int64


def test_units_are_converted_and_noted_only_where_they_change_the_values() -> None:
    """x__to_schema_units__mutmut_3, _4, _17, x__reading_notes__mutmut_11: a unit that is the
    schema's (``Nm``, ``counts``) leaves its column as it is and is not noted; the columns after
    it are converted (a list column from its first row on)."""
    import pyarrow.compute as pc

    from toolkit.ingest import read_experiments

    good = _campaign()
    table = _with(_with(good, "amplitude", {0: None}), "duration", {0: None})
    table = _with(table, "torque", {0: [-9000.0, -4500.0]})  # row 0: a general pulse, mN·m
    table = table.rename_columns(["tau_ms" if n == "duration" else n for n in good.column_names])
    table = table.rename_columns(["q_mNm" if n == "torque" else n for n in table.column_names])
    table = table.set_column(2, "tau_ms", pc.multiply(table.column("tau_ms"), 1000.0))
    mapping = {
        "amplitude": "amplitude:Nm",
        "initial_position": "initial_position:counts",
        "duration": "tau_ms:ms",
        "torque": "q_mNm:mNm",
    }
    exp = read_experiments(table, mapping=mapping)
    durations = good.column("duration").to_pylist()
    assert exp.table.column("duration").to_pylist() == [None, *durations[1:]]
    assert exp.table.column("torque").to_pylist() == [[-9.0, -4.5]] + [None] * 23
    assert exp.table.column("initial_position").equals(good.column("initial_position"))
    assert exp.notes == [
        "duration read in ms from 'tau_ms', converted to s",
        "torque read in mNm from 'q_mNm', converted to N·m",
        "no trajectories (position): design will need --pulse-period",
    ]


def test_parquet_columns_are_read_by_name_and_labels_dictionary_encoded(tmp_path) -> None:
    """x__read_ids__mutmut_3, x__read_parquet__mutmut_44 .. _48, _55, _57: the ids are read from
    their column wherever it is; the rig column of a Parquet file comes dictionary-encoded (as
    ``conform`` keeps it), also when mapped from another name."""
    import pyarrow.parquet as pq

    from toolkit.ingest import read_experiments

    good = _campaign()
    ids = good.column("experiment_id").to_pylist()
    last = good.select([*good.column_names[1:], "experiment_id"])
    setup = good.rename_columns([*good.column_names[:-1], "setup"])
    for table, mapping in ((last, None), (setup, {"rig": "setup"})):
        path = tmp_path / "log.parquet"
        pq.write_table(table, path)
        exp = read_experiments(path, mapping=mapping)
        assert exp.table.column("experiment_id").to_pylist() == ids
        assert pa.types.is_dictionary(exp.table.schema.field("rig").type)
        assert exp.table.column("rig").to_pylist() == ["synthetic"] * 24


def test_an_unreadable_parquet_file_says_what_arrow_says(tmp_path) -> None:
    """x__read_parquet__mutmut_8, _62, x__read_ids__mutmut_10: the reason in parentheses is
    Arrow's own, on one line: for a file whose footer does not read, a data page of the ids,
    a data page of another column."""
    import pyarrow.parquet as pq

    from tests.test_ingest import _corrupt_page, _truncated

    def arrow_says(read) -> str:
        with pytest.raises((pa.ArrowInvalid, OSError)) as err:
            read()
        return " ".join(str(err.value).split())

    for folder, make, read in (
        ("footer", _truncated, lambda p: pq.ParquetFile(p)),
        ("ids", _corrupt_page("experiment_id"),
         lambda p: pq.ParquetFile(p).read(columns=["experiment_id"])),
        ("amplitude", _corrupt_page("amplitude"),
         lambda p: pq.ParquetFile(p).read(columns=["amplitude"])),
    ):  # fmt: skip
        (tmp_path / folder).mkdir()
        path = make(tmp_path / folder)
        reason = arrow_says(lambda: read(path))  # noqa: B023 (called at once)
        assert _refusal(path).message == f"not a readable Parquet file ({reason})", folder


def test_a_file_of_text_is_told_by_its_first_4096_bytes(tmp_path) -> None:
    """x__read_one__mutmut_22, _23: a file that is neither Parquet nor named *.csv is said to
    hold text when its first 4096 bytes are UTF-8, whatever follows."""
    path = tmp_path / "log.txt"
    path.write_bytes(b"experiment_id,amplitude\n" + b"a" * (4096 - 24) + b"\xff\xfe\n")
    assert _refusal(path).message == (
        "not a Parquet or CSV file (it holds text: a CSV file is read by its name, *.csv)"
    )


def test_the_inputs_read_experiments_takes_and_refuses(tmp_path) -> None:
    """x__as_sources__mutmut_30, _32, _33, _38, _44, _50, _53 .. _55, _88 .. _93, _95 .. _97,
    x_read_experiments__mutmut_3, _5, _8, _58, _63, _66: tables in memory one after the other (the
    ids first among the columns, each input's first row in ``starts``, int64); the index of a
    DataFrame is no column; the exact refusals of an input that is no table, of none at all, of a
    path that does not exist and of a settle window or band out of range."""
    import pandas as pd

    from toolkit.errors import MissingFileError
    from toolkit.ingest import read_experiments

    good = _campaign()
    ids = good.column("experiment_id").to_pylist()
    for given, names in (
        ([good.slice(0, 10).to_pandas(), good.slice(10)], ["<DataFrame>", "<Arrow table>"]),
        ([good.slice(0, 10), good.slice(10).to_pandas()], ["<Arrow table>", "<DataFrame>"]),
    ):
        exp = read_experiments(given)
        assert [(f.path, f.rows) for f in exp.files] == list(zip(names, [10, 14], strict=True))
        assert exp.starts.dtype == np.int64 and exp.starts.tolist() == [0, 10]
        assert exp.table.column_names == good.column_names  # the schema's order, ids first
        assert exp.table.column("experiment_id").to_pylist() == ids
    exp = read_experiments([good.slice(0, 10), good.slice(10, 7), good.slice(17)])
    assert exp.starts.tolist() == [0, 10, 17] and exp.where(20) == ("<Arrow table>", 3)
    err = _refusal(good.to_pandas().set_index("experiment_id"))
    assert err.message == (
        "missing column: experiment_id; the table has: amplitude, duration, initial_position, "
        "final_position, torque, position, sample_period, rig; map it with "
        "mapping={'experiment_id': '<column>'}"
    )
    mixed = pd.DataFrame({"experiment_id": [1, "a"], "amplitude": [9.0, 9.0]})
    with pytest.raises(pa.ArrowException) as arrow:
        pa.Table.from_pandas(mixed, preserve_index=False)
    reason = " ".join(str(arrow.value).split())
    assert _refusal(mixed).message == f"not a table of experiments ({reason})"
    missing = tmp_path / "nowhere.parquet"
    for given, error, message in (
        ([42], UsageError, "experiments are Parquet or CSV files, directories of them, a pandas "
         "DataFrame or a pyarrow Table, not int"),
        ([], UsageError, "no experiment files given"),
        (missing, MissingFileError, f"{missing}: no such file or directory"),
    ):  # fmt: skip
        with pytest.raises(error) as err:
            read_experiments(given)
        assert str(err.value) == message
    for kwargs, message in (
        ({"settle_window": 0.0}, "settle window must be positive, got 0.0 s"),
        ({"settle_band": -1}, "settle band must be >= 0 counts, got -1"),
    ):
        with pytest.raises(UsageError) as err:
            read_experiments(good, **kwargs)
        assert str(err.value) == message


def test_a_bag_among_the_inputs(monkeypatch, tmp_path) -> None:
    """x__as_sources__mutmut_11 .. _27, x_read_experiments__mutmut_15, _16: an input that is a
    ROS bag is read by ``read_bag`` (here a stand-in) with the bag options given, is named by
    its path, and its left-out pulses are noted first, each with the bag's name; without the
    options it is refused; the inputs after it are read too."""
    from pathlib import Path

    import toolkit.ingest.experiments as experiments
    from toolkit.ingest import BagOptions, read_experiments
    from toolkit.ingest.bags import BagLog

    good = _campaign()
    bag = tmp_path / "run.bag"
    bag.write_bytes(b"a bag")
    calls = []

    def read_bag(path, options):
        calls.append((path, options))
        return BagLog("run.bag", good.slice(0, 10), 0.001, ["pulse at 12.5 s: cut off"])

    monkeypatch.setattr(experiments, "is_bag", lambda p: Path(p) == bag)
    monkeypatch.setattr(experiments, "read_bag", read_bag)
    with pytest.raises(UsageError) as err:
        read_experiments(bag)
    assert str(err.value) == (
        f"{bag}: a ROS bag needs the encoder's resolution to convert joint positions: give "
        "--counts-per-rev"
    )
    assert calls == []
    options = BagOptions(counts_per_rev=4096)
    exp = read_experiments([bag, good.slice(10)], bag=options)
    assert calls == [(bag, options)]
    assert [(f.path, f.rows) for f in exp.files] == [(str(bag), 10), ("<Arrow table>", 14)]
    assert exp.notes[0] == "run.bag: pulse at 12.5 s: cut off"
    assert exp.table.column("experiment_id").to_pylist() == good.column("experiment_id").to_pylist()


def test_a_mapping_refused_and_the_hashes_left_to_finish() -> None:
    """x__resolve__mutmut_6, _8, _11, x_read_experiments__mutmut_84, _88: the exact refusals of
    a mapping to no column of the schema and of a column name that is no string; with
    ``defer=True`` the files' hashes are empty until ``finish`` has run."""
    from toolkit.ingest import read_experiments

    good = _campaign()
    for mapping, message in (
        ({"nope": "x"}, "--map 'nope=x': 'nope' is not a column of the experiments schema "
         "(amplitude, duration, experiment_id, final_position, initial_position, position, rig, "
         "sample_period, torque)"),
        ({"duration": 5}, "--map duration: the column name must be a string, not 5"),
    ):  # fmt: skip
        with pytest.raises(UsageError) as err:
            read_experiments(good, mapping=mapping)
        assert str(err.value) == message
    exp = read_experiments([good.slice(0, 10), good.slice(10)], defer=True)
    assert [f.sha256 for f in exp.files] == ["", ""]
    exp.finish()
    assert [len(f.sha256) for f in exp.files] == [64, 64]
    assert set(exp.files[0].sha256 + exp.files[1].sha256) <= set("0123456789abcdef")
