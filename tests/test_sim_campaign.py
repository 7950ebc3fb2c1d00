"""Campaigns on the bundled rig: grids, plans, the experiments table, seeding, and the calibration
of the paper preset against the paper's figures (section 4, Tables 1 and 2)."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from toolkit.errors import DataError, MissingFileError, UsageError
from toolkit.io import write_parquet
from toolkit.schemas import EXPERIMENTS, EXPERIMENTS_COLUMNS, conform
from toolkit.sim.calibration import TABLE_2, figures_from_campaign
from toolkit.sim.campaign import simulate_campaign
from toolkit.sim.rig import load_rig
from toolkit.sim.shapes import PulseShape, grid_shapes, read_plan, rectangular


@pytest.fixture(scope="module")
def paper_campaign() -> pa.Table:
    """The paper's identification campaign: 451 shapes x 10 repeats, with trajectories."""
    return simulate_campaign(
        load_rig("paper"), grid_shapes("paper"), reps=10, seed=1, trajectories=True
    )


def _stats(table: pa.Table) -> dict[tuple[float, int], np.ndarray]:
    """Displacements of each rectangular shape, keyed by (amplitude [N·m], duration [ms])."""
    amp = table.column("amplitude").to_numpy()
    ms = np.rint(table.column("duration").to_numpy() * 1000).astype(int)
    disp = table.column("final_position").to_numpy() - table.column("initial_position").to_numpy()
    out: dict[tuple[float, int], list[int]] = {}
    for a, d, x in zip(amp, ms, disp, strict=True):
        out.setdefault((float(a), int(d)), []).append(int(x))
    return {k: np.array(v) for k, v in out.items()}


def _centre(x: np.ndarray) -> float:
    return float(x.max() + x.min()) / 2.0


# --- grids and plans ---------------------------------------------------------------------------


def test_paper_grid_is_451_shapes_and_fine_grid_follows_table_1() -> None:
    paper = grid_shapes("paper")
    assert len(paper) == 451
    assert {s.amplitude for s in paper} == {float(a) for a in range(-20, 21)}
    assert {round(s.duration * 1000) for s in paper} == set(range(11))
    fine = grid_shapes("fine")
    # Table 1: 5 ms at 7..20, 1 ms at 8..13, 3 ms at -11..-8, 9 ms at -20..-8, in 0.25 N·m steps.
    assert len(fine) == 53 + 21 + 13 + 49
    one_ms = sorted(s.amplitude for s in fine if abs(s.duration - 0.001) < 1e-12)
    assert one_ms[0] == 8.0 and one_ms[-1] == 13.0 and one_ms[1] == 8.25
    chosen = grid_shapes("fine", durations=[0.002, 0.004])
    assert len(chosen) == 2 * 161
    with pytest.raises(UsageError, match="unknown grid"):
        grid_shapes("coarse")


def test_duration_not_a_multiple_of_the_sample_period_is_refused() -> None:
    rig = load_rig("paper")
    with pytest.raises(UsageError, match="not a whole number of sample periods"):
        simulate_campaign(rig, grid_shapes("fine", durations=[0.0015]), reps=1)
    # The benchtop's 0.5 ms period takes it.
    assert simulate_campaign(load_rig("benchtop"), rectangular([10.0], [0.0015]), reps=1).num_rows


def test_torque_above_saturation_is_refused() -> None:
    rig = load_rig("benchtop")
    with pytest.raises(UsageError, match=r"exceeds the saturation.*30 N·m"):
        simulate_campaign(rig, rectangular([35.0], [0.002]), reps=1)


def test_a_pulse_longer_than_the_record_is_refused_before_any_integration() -> None:
    # 100 s (meant as 100 ms?) on the paper rig, whose record is 0.1 s: refused, not integrated
    # for 20 million steps per experiment; a pulse of the whole record is still applied
    rig = load_rig("paper")
    with pytest.raises(UsageError, match=r"a pulse of 100 s is longer than the record.*0\.1 s"):
        simulate_campaign(rig, grid_shapes("fine", durations=[100.0]), reps=1)
    assert simulate_campaign(rig, rectangular([10.0], [rig.record_length]), reps=1).num_rows == 1


def _write_plan(tmp_path: Path, columns: dict[str, pa.Array]) -> Path:
    path = tmp_path / "plan.parquet"
    pq.write_table(pa.table(columns), path)
    return path


def test_plan_of_general_and_rectangular_shapes(tmp_path: Path) -> None:
    rig = load_rig("paper")
    path = _write_plan(
        tmp_path,
        {
            "torque": pa.array([[-12.0, -6.0], None, [10.0]], type=pa.list_(pa.float64())),
            "sample_period": pa.array([0.001, None, 0.002]),
            "amplitude": pa.array([None, 15.0, None], type=pa.float64()),
            "duration": pa.array([None, 0.002, None], type=pa.float64()),
            "repeats": pa.array([3, 2, None], type=pa.int64()),
        },
    )
    shapes = read_plan(path)
    assert [s.rectangular for s in shapes] == [False, True, False]
    table = simulate_campaign(rig, shapes, reps=4, seed=3)
    assert table.num_rows == 3 + 2 + 4
    torque = table.column("torque").to_pylist()
    assert torque[0] == [-12.0, -6.0]
    # A plan at twice the rig's sample period is held for two control samples each.
    assert torque[-1] == [10.0, 10.0]
    assert table.column("sample_period").to_pylist()[-1] == pytest.approx(0.001)
    assert table.column("amplitude").to_pylist()[3:5] == [15.0, 15.0]
    assert table.column("torque").to_pylist()[3] is None
    assert table.column("amplitude").null_count == 7
    disp = table.column("final_position").to_numpy() - table.column("initial_position").to_numpy()
    assert (disp[:3] > 0).all()  # negative torque counts up on the paper's encoder
    assert (disp[3:5] < 0).all()


def test_plan_rows_may_give_both_forms_of_one_rectangular_pulse(tmp_path: Path) -> None:
    columns = {
        "torque": pa.array([[5.0, 5.0], [1.0], [2.0, 2.0]], type=pa.list_(pa.float64())),
        "sample_period": pa.array([0.001, 0.001, 0.001]),
        "amplitude": pa.array([5.0, float("nan"), 2.0]),
        "duration": pa.array([0.002, None, 0.002]),
    }
    shapes = read_plan(_write_plan(tmp_path, columns))
    assert [s.rectangular for s in shapes] == [True, False, True]
    assert shapes[0].amplitude == 5.0 and shapes[0].duration == 0.002
    columns["duration"] = pa.array([0.002, None, 0.003])
    with pytest.raises(DataError, match="different pulses") as err:
        read_plan(_write_plan(tmp_path, columns))
    assert err.value.row == 2


def test_bad_plans_name_file_column_and_row(tmp_path: Path) -> None:
    rig = load_rig("paper")
    over = _write_plan(
        tmp_path,
        {
            "torque": pa.array([[5.0], [5.0, 60.0]], type=pa.list_(pa.float64())),
            "sample_period": pa.array([0.001, 0.001]),
        },
    )
    with pytest.raises(DataError) as err:
        simulate_campaign(rig, read_plan(over), reps=1)
    assert err.value.file == str(over) and err.value.column == "torque" and err.value.row == 1
    assert "saturation" in str(err.value)

    odd = _write_plan(
        tmp_path,
        {"amplitude": pa.array([10.0, 12.0]), "duration": pa.array([0.002, 0.0025])},
    )
    with pytest.raises(DataError) as err:
        simulate_campaign(rig, read_plan(odd), reps=1)
    assert err.value.column == "duration" and err.value.row == 1

    cases = [
        ({"amplitude": pa.array([1.0])}, "duration", None),
        ({"torque": pa.array([[1.0]], type=pa.list_(pa.float64()))}, "sample_period", None),
        ({"repeats": pa.array([1])}, None, None),
        (
            {"amplitude": pa.array([1.0]), "duration": pa.array([0.001]), "repeats": pa.array([0])},
            "repeats",
            0,
        ),
        ({"amplitude": pa.array([1.0]), "duration": pa.array([-0.001])}, "duration", 0),
        (
            {
                "torque": pa.array([[1.0], None], type=pa.list_(pa.float64())),
                "sample_period": pa.array([0.001, 0.001]),
            },
            "torque",
            1,
        ),
        (
            {
                "torque": pa.array([[]], type=pa.list_(pa.float64())),
                "sample_period": pa.array([0.001]),
            },
            "torque",
            0,
        ),
    ]
    for columns, column, row in cases:
        with pytest.raises(DataError) as err:
            read_plan(_write_plan(tmp_path, columns))
        assert err.value.column == column and err.value.row == row, columns
    with pytest.raises(MissingFileError, match="no such file"):
        read_plan(tmp_path / "nope.parquet")
    (tmp_path / "junk.parquet").write_text("not parquet")
    with pytest.raises(DataError, match="Parquet"):
        read_plan(tmp_path / "junk.parquet")


# --- the experiments table ---------------------------------------------------------------------


def test_table_conforms_to_the_experiments_schema(tmp_path: Path) -> None:
    rig = load_rig("paper")
    shapes = [
        *rectangular([-9.0, 13.0], [0.0, 0.001]),
        PulseShape(torque=(8.0, 12.0), sample_period=0.001),
    ]
    table = simulate_campaign(rig, shapes, reps=2, seed=4, trajectories=True)
    assert table.schema.equals(EXPERIMENTS)
    assert conform(table, EXPERIMENTS_COLUMNS, file="x").equals(table)
    ids = table.column("experiment_id").to_pylist()
    assert ids[0] == "paper-s4-000001" and len(set(ids)) == len(ids) == 10
    assert set(table.column("rig").to_pylist()) == {"paper"}
    position = table.column("position").to_pylist()
    assert all(len(p) == rig.record_samples + 1 for p in position)
    assert [p[0] for p in position] == table.column("initial_position").to_pylist()
    assert [p[-1] for p in position] == table.column("final_position").to_pylist()
    # Initial positions are random and within one revolution.
    initial = table.column("initial_position").to_numpy()
    assert len(set(initial.tolist())) == 10 and (initial >= 0).all()
    assert (initial < rig.counts_per_rev).all()
    path = tmp_path / "e.parquet"
    write_parquet(table, path)
    assert pq.read_table(path).schema.equals(EXPERIMENTS)


def test_same_seed_gives_a_byte_identical_file(tmp_path: Path) -> None:
    rig = load_rig("paper")
    shapes = grid_shapes("fine")[::6]
    files = []
    for i, seed in enumerate((7, 7, 8)):
        table = simulate_campaign(rig, shapes, reps=3, seed=seed, trajectories=True)
        files.append(tmp_path / f"run{i}.parquet")
        write_parquet(table, files[-1])
    first, again, other = (f.read_bytes() for f in files)
    assert first == again
    assert first != other
    a, b = (pq.read_table(f) for f in (files[0], files[2]))
    assert a.column("initial_position") != b.column("initial_position")


def test_progress_reports_up_to_the_total() -> None:
    calls: list[tuple[int, int]] = []
    simulate_campaign(
        load_rig("paper"),
        rectangular([10.0, 20.0], [0.001, 0.009]),
        reps=5,
        progress=lambda done, total: calls.append((done, total)),
    )
    assert calls[-1] == (20, 20)
    assert [d for d, _ in calls] == sorted(d for d, _ in calls)


def test_bad_reps_and_seed_are_usage_errors() -> None:
    rig = load_rig("paper")
    for kwargs in ({"reps": 0}, {"reps": 2.5}, {"seed": -1}):
        with pytest.raises(UsageError):
            simulate_campaign(rig, rectangular([10.0], [0.001]), **kwargs)
    with pytest.raises(UsageError):
        simulate_campaign(rig, [], reps=1)


def test_the_campaign_file_ingests_cleanly(tmp_path: Path, paper_campaign: pa.Table) -> None:
    from tests.conftest import import_or_skip  # under CI=true an import error fails, not skips

    ingest = import_or_skip("toolkit.ingest", "toolkit.ingest needs cvxpy (pip install -e .)")
    path = tmp_path / "experiments.parquet"
    write_parquet(paper_campaign, path)
    experiments = ingest.read_experiments([path])
    assert experiments.table.num_rows == 4510
    assert experiments.settled.all()
    expected = (
        paper_campaign.column("final_position").to_numpy()
        - paper_campaign.column("initial_position").to_numpy()
    )
    assert np.array_equal(experiments.displacement, expected)


# --- calibration of the paper preset (section 4 of the paper) ----------------------------------


def test_calibration_node_points(paper_campaign: pa.Table) -> None:
    stats = _stats(paper_campaign)
    # About one count for 8 N·m, 1 ms (presliding), about 135 for 20 N·m, 5 ms; the paper's sign.
    assert -2.0 <= _centre(stats[(8.0, 1)]) <= -0.5
    assert -155.0 <= _centre(stats[(20.0, 5)]) <= -115.0
    # Every Table 2 node within a factor of two of the paper's figure, with the paper's sign.
    for amplitude, duration, paper in TABLE_2:
        centre = _centre(stats[(amplitude, round(duration * 1000))])
        assert np.sign(centre) == np.sign(paper)
        assert 0.5 <= centre / paper <= 2.0, (amplitude, duration, paper, centre)


def test_calibration_displacement_ranges(paper_campaign: pa.Table) -> None:
    stats = _stats(paper_campaign)
    centres = {k: _centre(v) for k, v in stats.items()}
    for sign in (1, -1):
        moved = [sign * c for c in centres.values() if sign * c > 0]
        # From about one count ...
        assert min(moved) <= 1.5
        # ... to beyond the paper's design range of 128 counts, in each direction.
        assert max(moved) >= 128
        assert max(moved) <= 350
    # No torque, no motion; small pulses stay within a count (presliding).
    assert all(abs(centres[(a, 0)]) == 0 for a in range(-20, 21))
    assert all(abs(centres[(float(a), d)]) <= 1.0 for a in range(-4, 5) for d in range(11))


def test_calibration_monotone_growth_and_asymmetry(paper_campaign: pa.Table) -> None:
    stats = _stats(paper_campaign)
    for duration in (1, 3, 5, 9):
        up = [-_centre(stats[(float(a), duration)]) for a in range(10, 21)]
        down = [_centre(stats[(float(-a), duration)]) for a in range(10, 21)]
        for curve in (up, down):
            assert all(b >= a - 2 for a, b in itertools.pairwise(curve)), (duration, curve)
            assert curve[-1] > curve[0]
    # Direction asymmetry: at 1 ms and 5 ms positive torque moves the joint much further.
    for a, d in ((13.0, 1), (20.0, 5), (11.0, 3)):
        assert abs(_centre(stats[(a, d)])) > 1.3 * abs(_centre(stats[(-a, d)]))


def test_calibration_settles_within_a_tenth_of_a_second(paper_campaign: pa.Table) -> None:
    figures = figures_from_campaign(load_rig("paper"), paper_campaign)
    assert figures.settle_time < 0.1


def test_calibration_scatter(paper_campaign: pa.Table) -> None:
    stats = _stats(paper_campaign)
    # Condition (10) at alpha = 0.5 needs short pulses whose half-range of 10 repeats is at most
    # about a third of the displacement at 5-20 counts.
    short = [(k, v) for k, v in stats.items() if k[1] == 1 and 5 <= abs(_centre(v)) <= 20]
    assert len(short) >= 6
    for k, v in short:
        assert (v.max() - v.min()) / 2 <= abs(_centre(v)) / 3, (k, v)
    # The scatter is real: repeats differ, and relatively more at a few counts than at 100+.
    relative_small, relative_large = [], []
    for v in stats.values():
        c = abs(_centre(v))
        if 2 <= c <= 6:
            relative_small.append((v.max() - v.min()) / 2 / c)
        elif c >= 100:
            relative_large.append((v.max() - v.min()) / 2 / c)
            assert v.max() > v.min()
    assert np.median(relative_small) > 2 * np.median(relative_large) > 0
    # ... and bounded well above breakaway (|A| >= 10 N·m): every repeat moves the same way, by
    # at most twice the centre. (Just above breakaway friction is erratic, stick or slip, as on a
    # real rig; docs/rig.md shows it.)
    for (a, _d), v in stats.items():
        c = _centre(v)
        if abs(a) >= 10 and abs(c) >= 5:
            assert (np.sign(v) == np.sign(c)).all() and (np.abs(v) <= 2 * abs(c)).all()


def test_condition_10_is_satisfiable_from_four_counts_with_short_pulses() -> None:
    # The paper: (10) at alpha = 0.5 holds for |d| >= 4 with its nodes. With 0.25 N·m steps at
    # 1-3 ms, every desired displacement from 4 to 20 counts has a measured pulse whose scatter
    # plus distance to d stays below half of |d|.
    rig = load_rig("paper")
    table = simulate_campaign(
        rig, grid_shapes("fine", durations=[0.001, 0.002, 0.003]), reps=10, seed=2
    )
    stats = _stats(table)
    rows = [(_centre(v), (v.max() - v.min()) / 2) for v in stats.values()]
    for d in [*range(-20, -3), *range(4, 21)]:
        best = min((s + abs(c - d)) / abs(d) for c, s in rows)
        assert best < 0.5, (d, best)


@pytest.mark.parametrize(
    "shape",
    [
        PulseShape(torque=(1.0, 2.0), sample_period=1e308),  # 1e308 / 0.001 overflows to inf
        PulseShape(amplitude=5.0, duration=1e308),
    ],
)
def test_a_pulse_of_infinitely_many_samples_is_refused(shape: PulseShape) -> None:
    """Found by fuzzing (fuzz/corpus/plan/regress-sample-period-beyond-any-pulse.parquet):
    round(inf) raised OverflowError from ``toolkit simulate --plan``."""
    with pytest.raises(UsageError, match="is not a whole number of sample periods"):
        shape.samples(0.001)
