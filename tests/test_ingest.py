"""Reading, validating and matching experiments; the `toolkit ingest` command end to end."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from tests.conftest import synthetic_experiments
from toolkit.cli import app
from toolkit.errors import DataError, UsageError
from toolkit.ingest import ingest, match_shapes, parse_mapping, read_experiments

runner = CliRunner()


def _write(table: pa.Table, path: Path) -> Path:
    pq.write_table(table, path)
    return path


def _small(**kwargs) -> pa.Table:
    return synthetic_experiments(np.array([-9.0, 0.0, 9.0]), np.array([0.001, 0.002]), 4, **kwargs)


def _replace(table: pa.Table, name: str, values) -> pa.Table:
    i = table.schema.get_field_index(name)
    array = values if isinstance(values, pa.Array) else pa.array(values)
    return table.set_column(i, pa.field(name, array.type), array)


# --- reading and validation ---------------------------------------------------------------


def test_one_file_many_files_and_a_directory_read_the_same(tmp_path):
    table = synthetic_experiments(seed=1)
    _write(table, tmp_path / "all.parquet")
    parts = tmp_path / "parts"
    parts.mkdir()
    half = table.num_rows // 2
    _write(table.slice(0, half), parts / "a.parquet")
    _write(table.slice(half), parts / "b.parquet")
    whole = read_experiments(tmp_path / "all.parquet")
    many = read_experiments([parts / "a.parquet", parts / "b.parquet"])
    directory = read_experiments(parts)
    for exp in (many, directory):
        assert np.array_equal(exp.displacement, whole.displacement)
        assert [Path(f.path).name for f in exp.files] == ["a.parquet", "b.parquet"]
    assert directory.where(half + 3) == (str(parts / "b.parquet"), 3)


def test_row_groups_and_files_are_joined_into_one_chunk_per_column(tmp_path):
    table = synthetic_experiments(seed=2)
    whole = read_experiments(_write(table, tmp_path / "one.parquet"))
    path = tmp_path / "groups.parquet"
    pq.write_table(table, path, row_group_size=7)  # many row groups: many chunks as read
    assert pq.ParquetFile(path).num_row_groups > 1
    other = _write(synthetic_experiments(seed=3), tmp_path / "other.parquet")
    for exp in (read_experiments(path), read_experiments([path, other])):
        assert all(col.num_chunks == 1 for col in exp.table.columns)
        n = whole.table.num_rows
        assert exp.table.slice(0, n).equals(whole.table)
        assert np.array_equal(exp.displacement[:n], whole.displacement)


def test_an_error_in_the_ids_comes_first_as_their_column_does(tmp_path):
    good = _small()
    bad_ids = _replace(good, "experiment_id", pa.array(np.arange(good.num_rows) + 0.5))
    both = _replace(bad_ids, "amplitude", ["x"] * good.num_rows)  # a later column, also bad
    later = _replace(good, "amplitude", ["x"] * good.num_rows)
    one_file = [_write(both, tmp_path / "both.parquet")]
    two_files = [_write(bad_ids, tmp_path / "ids.parquet"), _write(later, tmp_path / "amp.parquet")]
    for paths in (one_file, two_files):
        with pytest.raises(DataError) as err:
            read_experiments(paths)
        assert (err.value.file, err.value.column) == (str(paths[0]), "experiment_id")
        assert "is not a string" in str(err.value)


def test_dictionary_encoded_ids_are_checked_for_duplicates(tmp_path):
    table = _small()
    ids = table.column("experiment_id").to_pylist()
    ids[5] = ids[2]
    table = _replace(table, "experiment_id", pa.array(ids).dictionary_encode())
    with pytest.raises(DataError) as err:
        read_experiments(_write(table, tmp_path / "dict.parquet"))
    assert (err.value.column, err.value.row) == ("experiment_id", 5)


def test_column_mapping_renames_rig_columns(tmp_path):
    table = _small().rename_columns(
        [
            "id",
            "amplitude",
            "duration",
            "theta_start",
            "theta_end",
            "torque",
            "position",
            "sample_period",
            "rig",
        ]
    )
    path = _write(table, tmp_path / "rig.parquet")
    mapping = parse_mapping(
        ["experiment_id=id", "initial_position=theta_start", "final_position=theta_end"]
    )
    exp = read_experiments(path, mapping=mapping)
    expected = _small()
    assert np.array_equal(
        exp.displacement,
        expected.column("final_position").to_numpy()
        - expected.column("initial_position").to_numpy(),
    )
    with pytest.raises(DataError, match="mapped column not found"):
        read_experiments(path, mapping={"final_position": "nope"})
    with pytest.raises(UsageError):
        parse_mapping(["not_a_column=x"])


def test_steady_state_from_trajectories_and_unsettled_excluded(tmp_path):
    table = _small(trajectories=True)
    positions = table.column("position").to_pylist()
    positions[5] = [*positions[5][:-1], positions[5][-1] + 1]  # still moving at the end
    table = _replace(table, "position", pa.array(positions, pa.list_(pa.int64())))
    exp = read_experiments(_write(table, tmp_path / "t.parquet"))
    assert exp.settled.sum() == table.num_rows - 1 and not exp.settled[5]
    reference = _small()
    truth = (
        reference.column("final_position").to_numpy()
        - reference.column("initial_position").to_numpy()
    )
    assert np.array_equal(exp.displacement[exp.settled], truth[exp.settled])
    moving = truth != 0
    assert np.all(exp.settling_time[exp.settled & moving] <= 0.031 + 1e-12)
    excluded = exp.excluded()
    assert excluded["experiment_id"].tolist() == [table.column("experiment_id")[5].as_py()]


def test_shapes_match_within_tolerance_and_general_constant_is_rectangular(tmp_path):
    table = _small()
    amplitude = table.column("amplitude").to_numpy().copy()
    amplitude[1] += 4e-7  # within the 1e-6 N·m tolerance
    table = _replace(table, "amplitude", amplitude)
    torque = [None] * table.num_rows
    torque[2] = [-9.0, -9.0, 0.0]  # a 2 ms rectangular pulse written as samples
    torque[3] = [-9.0, -4.5]  # a general shape
    amp, dur = table.column("amplitude").to_pylist(), table.column("duration").to_pylist()
    amp[2] = dur[2] = amp[3] = dur[3] = None
    table = _replace(table, "torque", pa.array(torque, pa.list_(pa.float64())))
    table = _replace(table, "amplitude", pa.array(amp, pa.float64()))
    table = _replace(table, "duration", pa.array(dur, pa.float64()))
    shapes = match_shapes(read_experiments(_write(table, tmp_path / "s.parquet")))
    ids = shapes.table["shape_id"].to_numpy()[shapes.codes]
    assert ids[0] == ids[1] == "rect:A=-9.000000:tau=0.0010000"
    assert ids[2] == "rect:A=-9.000000:tau=0.0020000"
    general = shapes.table.loc[shapes.codes[3]]
    assert general["kind"] == "general" and general["torque"] == (-9.0, -4.5)
    assert general["duration"] == pytest.approx(0.002)
    assert general["direction"] == -1


@pytest.mark.parametrize("magnitude", [20.0, 1e12])  # 1e12 N·m: keys too wide for one int64
def test_rectangular_shapes_group_as_naive_rounding_does(tmp_path, magnitude):
    table = synthetic_experiments(np.array([1.0]), np.array([0.001]), 3000)
    rng = np.random.default_rng(7)
    grid_a = rng.uniform(-magnitude, magnitude, 37)
    grid_d = rng.integers(0, 10_000, 13) * 1e-6
    a = grid_a[rng.integers(0, 37, table.num_rows)] + rng.uniform(-4e-7, 4e-7, table.num_rows)
    d = grid_d[rng.integers(0, 13, table.num_rows)]
    table = _replace(_replace(table, "amplitude", a), "duration", d)
    table = _replace(table, "sample_period", pa.nulls(table.num_rows, pa.float64()))  # any tau
    shapes = match_shapes(read_experiments(_write(table, tmp_path / "wide.parquet")))
    pairs = list(zip(np.rint(d * 1e7).astype(int).tolist(), np.rint(a * 1e6).tolist(), strict=True))
    naive = sorted(set(pairs))
    expected = [naive.index(p) for p in pairs]
    assert shapes.codes.tolist() == expected  # the same groups, numbered in (duration, A) order
    assert len(shapes.table) == len(naive)


# --- the command end to end -----------------------------------------------------------------


def test_cli_ingest_writes_a_valid_deterministic_response(experiments_file, tmp_path):
    out1, out2 = tmp_path / "r1.parquet", tmp_path / "r2.parquet"
    result = runner.invoke(app, ["ingest", str(experiments_file), "--out", str(out1)])
    assert result.exit_code == 0, result.output
    assert "wrote" in result.output
    runner.invoke(app, ["ingest", str(experiments_file), "--out", str(out2)])
    assert out1.read_bytes() == out2.read_bytes()
    from toolkit.response import read_response

    response = read_response(out1)
    frame = response.to_frame()
    assert len(frame) == 25 * 6
    assert (frame["n"] == 10).all()
    result = runner.invoke(app, ["ingest", str(experiments_file), "--out", str(out1), "--json"])
    assert result.exit_code == 0
    summary = json.loads(result.output)
    assert isinstance(summary, dict) and summary


def test_library_ingest_reports_exclusions(tmp_path):
    table = _small(trajectories=True)
    positions = table.column("position").to_pylist()
    positions[0] = [*positions[0][:-1], positions[0][-1] + 2]
    table = _replace(table, "position", pa.array(positions, pa.list_(pa.int64())))
    response = ingest(_write(table, tmp_path / "t.parquet"), fit=False)
    assert response.metadata["excluded"]["count"] == 1
    assert int(response.to_frame()["n"].sum()) == table.num_rows - 1


# --- bad input: one clear line naming file, column, row; exit 2; nothing written ----------------


def _bad_cases(tmp_path: Path) -> dict[str, tuple[Path, str]]:
    good = _small()
    cases: dict[str, tuple[Path, str]] = {}

    def case(name: str, table: pa.Table, expect: str) -> None:
        cases[name] = (_write(table, tmp_path / f"{name}.parquet"), expect)

    not_parquet = tmp_path / "not_parquet.parquet"
    not_parquet.write_text("experiment_id,amplitude\n")
    cases["not_parquet"] = (not_parquet, "not a Parquet or CSV file")
    truncated = tmp_path / "truncated.parquet"
    _write(good, tmp_path / "whole.parquet")
    truncated.write_bytes((tmp_path / "whole.parquet").read_bytes()[:200])
    cases["truncated_parquet"] = (truncated, "not a readable Parquet file")
    empty = tmp_path / "empty.parquet"
    empty.write_bytes(b"")
    cases["empty"] = (empty, "file is empty")
    case("no_rows", good.slice(0, 0), "0 rows")
    case(
        "missing_column",
        good.drop_columns(["initial_position"]),
        "missing column: initial_position; the file has: experiment_id, amplitude, duration, "
        "final_position, torque, position, sample_period, rig; "
        "map it with --map initial_position=<column>",
    )
    fractional = good.column("final_position").to_numpy().astype(float)
    fractional[3] += 0.5
    case(
        "fractional_position",
        _replace(good, "final_position", fractional),
        "column 'final_position', row 3: value",
    )
    strings = [str(v) for v in good.column("amplitude").to_pylist()]
    case(
        "string_amplitude",
        _replace(good, "amplitude", strings),
        "column 'amplitude': type string is not a number",
    )
    nan = good.column("duration").to_numpy().copy()
    nan[4] = np.nan
    case("nan_duration", _replace(good, "duration", nan), "column 'duration', row 4: value nan")
    inf = good.column("amplitude").to_numpy().copy()
    inf[2] = np.inf
    case("inf_amplitude", _replace(good, "amplitude", inf), "column 'amplitude', row 2: value inf")
    ids = good.column("experiment_id").to_pylist()
    ids[7] = ids[1]
    case(
        "duplicate_id",
        _replace(good, "experiment_id", ids),
        "column 'experiment_id', row 7: duplicate experiment_id",
    )
    torque = [None] * good.num_rows
    torque[6] = [9.0, 9.0]  # row 6 is A = 0: disagrees
    case(
        "torque_disagrees",
        _replace(good, "torque", pa.array(torque, pa.list_(pa.float64()))),
        "column 'torque', row 6: torque samples disagree",
    )
    no_period = _replace(good, "sample_period", pa.nulls(good.num_rows, pa.float64()))
    torque = [None] * good.num_rows
    torque[0] = [-9.0]
    amp = good.column("amplitude").to_pylist()
    dur = good.column("duration").to_pylist()
    amp[0] = dur[0] = None
    no_period = _replace(no_period, "torque", pa.array(torque, pa.list_(pa.float64())))
    no_period = _replace(no_period, "amplitude", pa.array(amp, pa.float64()))
    no_period = _replace(no_period, "duration", pa.array(dur, pa.float64()))
    case(
        "torque_without_period",
        no_period,
        "column 'sample_period', row 0: torque samples need a sample_period",
    )
    positions = _small(trajectories=True)
    positions = _replace(positions, "sample_period", pa.nulls(good.num_rows, pa.float64()))
    case(
        "position_without_period",
        positions,
        "column 'sample_period', row 0: a position record needs a sample_period",
    )
    negative = good.column("duration").to_numpy().copy()
    negative[9] = -0.001
    case(
        "negative_duration",
        _replace(good, "duration", negative),
        "column 'duration', row 9: negative duration",
    )
    return cases


CASES = [
    "not_parquet",
    "truncated_parquet",
    "empty",
    "no_rows",
    "missing_column",
    "fractional_position",
    "string_amplitude",
    "nan_duration",
    "inf_amplitude",
    "duplicate_id",
    "torque_disagrees",
    "torque_without_period",
    "position_without_period",
    "negative_duration",
]


@pytest.mark.parametrize("name", CASES)
def test_bad_input_is_one_clear_line_exit_2_and_nothing_written(tmp_path, name):
    path, expected = _bad_cases(tmp_path)[name]
    out = tmp_path / "out" / "response.parquet"
    result = runner.invoke(app, ["ingest", str(path), "--out", str(out)])
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith(f"error: {path}")
    assert expected in lines[0]
    assert not out.exists()
    assert not any(out.parent.glob("*")) if out.parent.exists() else True


def test_duplicate_id_is_reported_before_a_later_row_error(tmp_path):
    table = _small()
    ids = table.column("experiment_id").to_pylist()
    ids[7] = ids[1]
    negative = table.column("duration").to_numpy().copy()
    negative[3] = -0.001  # an earlier row, another error: the duplicate check still comes first
    table = _replace(_replace(table, "experiment_id", ids), "duration", negative)
    path = _write(table, tmp_path / "both.parquet")
    for run in (read_experiments, lambda p: ingest(p, fit=False)):
        with pytest.raises(DataError) as err:
            run(path)
        assert (err.value.column, err.value.row) == ("experiment_id", 7)
