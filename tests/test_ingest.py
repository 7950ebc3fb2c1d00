"""Reading, validating and matching experiments; the `toolkit ingest` command end to end."""

from __future__ import annotations

import ast
import json
import math
import re
import warnings
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

import toolkit.ingest.columns as columns_module
import toolkit.ingest.duplicates as duplicates_module
import toolkit.ingest.experiments as experiments_module
import toolkit.ingest.formats as formats_module
import toolkit.ingest.log as log_module
import toolkit.ingest.rules as rules_module
import toolkit.ingest.steady as steady_module
import toolkit.schemas as schemas_module
from tests.conftest import synthetic_experiments
from toolkit.artefacts import WrongArtefactError
from toolkit.cli import app
from toolkit.errors import DataError, UsageError
from toolkit.ingest import (
    IN_MEMORY_FRAME,
    IN_MEMORY_TABLE,
    ingest,
    match_shapes,
    parse_mapping,
    read_experiments,
)
from toolkit.io import jsonable
from toolkit.schemas import RESPONSE_COLUMNS, RESPONSE_VERSION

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
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)  # nothing but the JSON on stdout
    assert out1.read_bytes() == out2.read_bytes()  # --json writes the same response
    assert (summary["schema"], summary["schema_version"]) == ("response", RESPONSE_VERSION)
    # One shape per row of the response table, in its order, with every column (NaN as null).
    assert len(summary["shapes"]) == len(frame)
    for shape, row in zip(summary["shapes"], frame.to_dict(orient="records"), strict=True):
        assert sorted(shape) == sorted(c.name for c in RESPONSE_COLUMNS)
        for name, value in row.items():
            if name == "torque":
                assert shape[name] == (None if value is None else list(value)), name
            elif isinstance(value, float) and math.isnan(value):
                assert shape[name] is None, name
            else:
                assert shape[name] == value, (name, shape["shape_id"])
    assert sum(s["n"] for s in summary["shapes"]) == 25 * 6 * 10
    # The metadata, xi, the position check and the warnings are the table's.
    meta = response.metadata
    assert summary["metadata"] == json.loads(json.dumps(meta))
    assert summary["metadata"]["experiments"] == 25 * 6 * 10
    assert summary["xi"] == meta["xi"] and summary["xi"]["value"] == pytest.approx(response.xi)
    assert summary["warnings"] == response.warnings == meta["warnings"]
    check = response.position_check.to_dict(orient="records")
    assert [c["duration"] for c in summary["position_check"]] == [c["duration"] for c in check]
    assert summary["position_check"] == json.loads(json.dumps(jsonable(check)))


def test_library_ingest_reports_exclusions(tmp_path):
    table = _small(trajectories=True)
    positions = table.column("position").to_pylist()
    positions[0] = [*positions[0][:-1], positions[0][-1] + 2]
    table = _replace(table, "position", pa.array(positions, pa.list_(pa.int64())))
    response = ingest(_write(table, tmp_path / "t.parquet"), fit=False)
    assert response.metadata["excluded"]["count"] == 1
    assert int(response.to_frame()["n"].sum()) == table.num_rows - 1


# --- the rules of the contract: one row per rule, broken just past its boundary ---------------
#
# Every rule the reader enforces (each DataError raise site of the reader's modules, READER:
# toolkit/ingest/experiments.py and the steps it calls, and of the conform step in
# toolkit/schemas.py that it calls) is a row of RULES: how a good log is
# broken just past the rule's boundary, and the column, row and exact message expected (the file
# is the input given, the last one of several). Where the rule has a boundary, `inside` builds
# the log just inside it, which is accepted. test_every_raise_site_is_a_rule fails for a raise
# site that no row of the table reaches, so a new rule needs its row.

#: In an expected message: any text (Arrow's own words about a file it cannot read).
ANY = "{*}"
_GOOD = _small()  # 24 rows: A = -9, 0, 9 N·m x tau = 1, 2 ms x 4, sample period 1 ms
_LAST = _GOOD.num_rows - 1  # row 23: A = 9 N·m, tau = 2 ms
_START = _GOOD.column("initial_position")[_LAST].as_py()
_TRAJ = _small(trajectories=True)  # the same with position records, no final_position
_OTHER = _small(seed=1)  # another file of the campaign: its ids are syn-1-...
_COLUMNS = ", ".join(_GOOD.column_names)
_TEN = _replace(_GOOD, "duration", pa.array(np.full(_GOOD.num_rows, 10.0)))  # 10000 periods
_FIVE = _replace(  # pulses of 5 s at 0.5 ms: 10000 periods each
    _replace(_GOOD, "duration", pa.array(np.full(_GOOD.num_rows, 5.0))),
    "sample_period",
    pa.array(np.full(_GOOD.num_rows, 0.0005)),
)
_UNCLOCKED = _replace(_GOOD, "sample_period", pa.nulls(_GOOD.num_rows, pa.float64()))
_INSTANT = _replace(_GOOD, "duration", pa.array(np.zeros(_GOOD.num_rows)))  # pulses of 0 s
_FUZZ_PLANS = Path(__file__).resolve().parents[1] / "fuzz" / "corpus" / "plan"
#: The largest sample period of _TRAJ's 100-sample records: 99 periods are the largest float64.
_HUGE = float(np.finfo(np.float64).max / 99)


def _edit(table: pa.Table, name: str, cells: dict[int, object], type_=None) -> pa.Table:
    """The table with some cells of a column replaced (the column cast to ``type_``)."""
    values = table.column(name).to_pylist()
    for row, value in cells.items():
        values[row] = value
    return _replace(table, name, pa.array(values, type_ or table.schema.field(name).type))


def _general(table: pa.Table, row: int, torque: list[float]) -> pa.Table:
    """Row ``row`` as a general pulse: torque samples, no amplitude or duration."""
    table = _edit(table, "torque", {row: torque})
    return _edit(_edit(table, "amplitude", {row: None}), "duration", {row: None})


def _record(table: pa.Table, row: int, samples: int, shift: int = 0) -> pa.Table:
    """Row ``row`` with a position record of ``samples`` samples at rest, from initial + shift."""
    start = table.column("initial_position")[row].as_py() + shift
    return _edit(table, "position", {row: [start] * samples})


def _scaled(table: pa.Table, rows: Iterable[int], factor: float) -> pa.Table:
    """The table with the durations of ``rows`` multiplied by ``factor`` (a unit left out)."""
    duration = table.column("duration").to_pylist()
    return _edit(table, "duration", {r: duration[r] * factor for r in rows})


def _parquet(table: pa.Table, name: str = "log.parquet") -> Callable[[Path], Path]:
    return lambda tmp: _write(table, tmp / name)


def _csv_lines(table: pa.Table) -> list[str]:
    """A table as a rig's logger writes it to CSV (lists as numbers separated by spaces)."""
    frame = table.to_pandas()
    for f in table.schema:
        if pa.types.is_list(f.type):
            frame[f.name] = [None if v is None else " ".join(map(str, v)) for v in frame[f.name]]
    return frame.to_csv(index=False).splitlines()


def _csv_cell(table: pa.Table, row: int, column: str, text: str) -> list[str]:
    lines = _csv_lines(table)
    cells = lines[row + 1].split(",")
    cells[table.column_names.index(column)] = text
    lines[row + 1] = ",".join(cells)
    return lines


def _csv_extra(name: str) -> list[str]:
    """The good log as CSV with one more column, ``name``, of 9.0 in every row."""
    header, *rows = _csv_lines(_GOOD)
    return [f"{header},{name}", *(f"{row},9.0" for row in rows)]


def _text(content: str | bytes | list[str], name: str = "log.csv") -> Callable[[Path], Path]:
    """A file of that content (lines joined, each ended by a newline)."""

    def make(tmp: Path) -> Path:
        path = tmp / name
        if isinstance(content, list):
            path.write_text("".join(f"{line}\n" for line in content), encoding="utf-8")
        elif isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content, encoding="utf-8")
        return path

    return make


def _chunks(table: pa.Table, cut: int) -> pa.Table:
    """The table in memory as two chunks, its rows cut before row ``cut``."""
    return pa.concat_tables([table.slice(0, cut), table.slice(cut)])


def _files(*tables: pa.Table) -> Callable[[Path], list[Path]]:
    return lambda tmp: [_write(t, tmp / f"part{i}.parquet") for i, t in enumerate(tables)]


def _corrupt_page(column: str) -> Callable[[Path], Path]:
    """A Parquet file whose footer reads but whose first data page of ``column`` does not."""

    def make(tmp: Path) -> Path:
        path = tmp / f"bad_{column}.parquet"
        pq.write_table(_GOOD, path, use_dictionary=False, compression="NONE")
        group = pq.ParquetFile(path).metadata.row_group(0)
        offset = group.column(_GOOD.column_names.index(column)).data_page_offset
        data = bytearray(path.read_bytes())
        data[offset : offset + 8] = b"\xff" * 8  # the page header: not a thrift struct
        path.write_bytes(bytes(data))
        return path

    return make


def _directory(*names: str) -> Callable[[Path], Path]:
    def make(tmp: Path) -> Path:
        folder = tmp / "logs"
        folder.mkdir()
        (folder / "notes.txt").write_text("not a log\n")
        for name in names:
            _write(_GOOD, folder / name)
        return folder

    return make


def _response_file(tmp: Path) -> Path:
    path = tmp / "response.parquet"
    ingest(_GOOD, fit=False).write(path)
    return path


def _duplicate_names(tmp: Path) -> Path:
    names = [*_GOOD.column_names, "amplitude"]
    table = pa.Table.from_arrays([*_GOOD.columns, _GOOD.column("amplitude")], names=names)
    return _write(table, tmp / "log.parquet")


def _truncated(tmp: Path) -> Path:
    whole = _write(_GOOD, tmp / "whole.parquet").read_bytes()
    path = tmp / "log.parquet"
    path.write_bytes(whole[:200])
    return path


class Rule(NamedTuple):
    """One rule of the experiments contract, broken just past its boundary."""

    name: str
    bad: Callable[[Path], object]  # the folder to write in -> what read_experiments is given
    column: str | None
    row: int | None
    message: str  # exact; {file}: the file named, {first}: the first file given, ANY: any text
    inside: Callable[[Path], object] | None = None  # just inside the boundary: accepted
    mapping: dict[str, str] | None = None
    error: type[Exception] = DataError
    sample_period: float | None = None  # given to the reader (ingest --sample-period)


_NON_FINITE = [
    *(
        Rule(f"{column}-{label}", _parquet(_edit(_GOOD, column, {_LAST: value})), column, _LAST,
             f"value {label} is not finite")
        for column in ("amplitude", "duration", "sample_period")
        for label, value in (("nan", math.nan), ("inf", math.inf), ("-inf", -math.inf))
    ),
    *(
        Rule(f"torque-{label}", _parquet(_edit(_GOOD, "torque", {0: [1.0], _LAST: [9.0, value]})),
             "torque", _LAST, f"value {label} is not finite")
        for label, value in (("nan", math.nan), ("inf", math.inf))
    ),
    *(
        Rule(f"{column}-{label}", _parquet(_edit(_GOOD, column, {_LAST: value}, pa.float64())),
             column, _LAST, f"value {label} is not a finite integer count")
        for column in ("initial_position", "final_position")
        for label, value in (("nan", math.nan), ("inf", math.inf))
    ),
    Rule("position-nan",
         _parquet(_edit(_record(_GOOD, 0, 3), "position", {_LAST: [_START, math.nan]},
                        pa.list_(pa.float64()))),
         "position", _LAST, "value nan is not a finite integer count"),
]  # fmt: skip

RULES: list[Rule] = [
    # --- the inputs --------------------------------------------------------------------------
    Rule("dataframe-not-a-table",
         lambda tmp: pd.DataFrame({"experiment_id": [1, "a"], "amplitude": [9.0, 9.0]}),
         None, None, f"not a table of experiments ({ANY})",
         inside=lambda tmp: _GOOD.to_pandas()),
    Rule("directory-without-logs", _directory(), None, None,
         "directory holds no *.parquet or *.csv files", inside=_directory("log.parquet")),
    Rule("file-empty", _text(b"", "log.parquet"), None, None, "file is empty"),
    Rule("file-binary", _text(bytes(range(256)), "log.dat"), None, None,
         "not a Parquet or CSV file"),
    Rule("file-text-not-named-csv", _text(_csv_lines(_GOOD), "log.txt"), None, None,
         "not a Parquet or CSV file (it holds text: a CSV file is read by its name, *.csv)",
         inside=_text(_csv_lines(_GOOD), "log.csv")),
    Rule("file-a-controller-table", _text('{"nodes": [], "certificate": {}}', "c.json"), None,
         None, "{file} is a controller table (JSON); ingest expects an experiments log (Parquet) "
         "or a CSV file: toolkit simulate (or a rig's logger) writes one",
         error=WrongArtefactError),
    Rule("parquet-truncated", _truncated, None, None, f"not a readable Parquet file ({ANY})"),
    Rule("parquet-page-unreadable", _corrupt_page("amplitude"), None, None,
         f"not a readable Parquet file ({ANY})"),
    Rule("parquet-id-page-unreadable", _corrupt_page("experiment_id"), None, None,
         f"not a readable Parquet file ({ANY})"),
    Rule("parquet-no-rows", _parquet(_GOOD.slice(0, 0)), None, None,
         "file holds no experiments (0 rows)", inside=_parquet(_GOOD.slice(_LAST))),
    Rule("csv-no-rows", _text(_csv_lines(_GOOD)[:1]), None, None,
         "file holds no experiments (0 rows)", inside=_text(_csv_lines(_GOOD)[:2])),
    Rule("csv-header-not-utf8", _text(b"experiment_id,amplitude\xff\n1,2\n"), None, None,
         "not a readable CSV file (its header is not UTF-8 text)"),
    Rule("csv-no-header-line", _text(b" \r\nsyn-0,9.0\n"), None, None,
         "file holds no experiments (no header line)"),
    Rule("csv-ragged-row",
         _text([*_csv_lines(_GOOD)[:-1], _csv_lines(_GOOD)[-1].rpartition(",")[0]]),
         None, _LAST, f"not a readable CSV file ({ANY})"),
    # --- the columns -------------------------------------------------------------------------
    Rule("columns-duplicated", _duplicate_names, "amplitude", None,
         "the file has two columns of this name"),
    Rule("csv-columns-duplicated",  # names are stripped: " amplitude" is "amplitude"
         _text(_csv_extra(" amplitude")), "amplitude", None,
         "the file has two columns of this name", inside=_text(_csv_extra(" amplitude_2"))),
    Rule("mapped-column-not-found", _parquet(_GOOD), "Final_Position", None,
         f"mapped column not found (--map final_position=Final_Position); the file has: "
         f"{_COLUMNS}", mapping={"final_position": "Final_Position"}),
    Rule("mapped-column-and-canonical-column",
         _parquet(_GOOD.append_column("theta_end", _GOOD.column("final_position"))),
         "final_position", None,
         "file has both 'final_position' and the column mapped to it, 'theta_end'",
         inside=_parquet(_GOOD.rename_columns([*_GOOD.column_names[:4], "theta_end",
                                               *_GOOD.column_names[5:]])),
         mapping={"final_position": "theta_end"}),
    Rule("column-missing", _parquet(_GOOD.drop_columns(["final_position"])), None, None,
         "missing column: final_position; the file has: experiment_id, amplitude, duration, "
         "initial_position, torque, position, sample_period, rig; map it with "
         "--map final_position=<column>",
         inside=_parquet(_GOOD.drop_columns(["torque", "position", "sample_period", "rig"]))),
    Rule("columns-missing-some-guessed",
         _parquet(_GOOD.select(["experiment_id", "amplitude", "duration", "initial_position"])
                  .rename_columns(["run", "a", "width_ms", "c4"])),
         None, None,
         "missing columns: experiment_id, amplitude, duration, initial_position, final_position; "
         "the file has: run, a, width_ms, c4; map them with --map experiment_id=run "
         "--map amplitude=a --map duration=width_ms:ms --map initial_position=<column> "
         "--map final_position=<column> (experiment_id, amplitude, duration guessed from the "
         "column names: check them)"),
    Rule("file-a-response-table", _response_file, None, None,
         "{file} is a response table (Parquet); ingest expects an experiments log (Parquet) "
         "or a CSV file: "
         "it is ingested already: give it to toolkit design",
         error=WrongArtefactError),
    # --- the types of the columns (toolkit.schemas.conform) ----------------------------------
    Rule("id-missing", _parquet(_edit(_GOOD, "experiment_id", {_LAST: None})), "experiment_id",
         _LAST, "value is missing (null)"),
    Rule("id-not-a-string", _parquet(_replace(_GOOD, "experiment_id", np.arange(24) + 0.5)),
         "experiment_id", None, "type float64 is not a string",
         inside=_parquet(_replace(_GOOD, "experiment_id", np.arange(24)))),
    Rule("rig-not-a-string", _parquet(_replace(_GOOD, "rig", np.full(24, 1.0))), "rig", None,
         "type float64 is not a string",
         inside=_parquet(_replace(_GOOD, "rig", np.full(24, 1)))),
    Rule("amplitude-not-a-number", _parquet(_replace(_GOOD, "amplitude", ["9.0"] * 24)),
         "amplitude", None, "type string is not a number"),
    Rule("initial-position-not-an-integer-type",
         _parquet(_replace(_GOOD, "initial_position", ["0"] * 24)), "initial_position", None,
         "type string is not an integer count"),
    Rule("initial-position-missing", _parquet(_edit(_GOOD, "initial_position", {_LAST: None})),
         "initial_position", _LAST, "value is missing (null)"),
    Rule("initial-position-fraction",
         _parquet(_edit(_GOOD, "initial_position", {_LAST: _START + 1e-6}, pa.float64())),
         "initial_position", _LAST,
         f"value {ANY} has a fraction; positions are integer encoder counts",
         inside=_parquet(_edit(_GOOD, "initial_position", {_LAST: float(_START)}, pa.float64()))),
    Rule("position-fraction",
         _parquet(_edit(_record(_GOOD, 0, 3), "position", {_LAST: [_START, _START + 0.5]},
                        pa.list_(pa.float64()))),
         "position", _LAST, f"value {ANY} has a fraction; positions are integer encoder counts"),
    Rule("torque-not-a-list", _parquet(_replace(_GOOD, "torque", np.full(24, 9.0))), "torque",
         None, "type float64 is not a list"),
    *_NON_FINITE,
    Rule("csv-nan-is-a-number-and-not-finite", _text(_csv_cell(_GOOD, _LAST, "amplitude", "nan")),
         "amplitude", _LAST, "value nan is not finite",
         inside=_text(_csv_cell(_GOOD, _LAST, "amplitude", " 9 "))),
    # --- the cells of a CSV file -------------------------------------------------------------
    Rule("csv-not-a-number", _text(_csv_cell(_GOOD, _LAST, "amplitude", "9 N·m")), "amplitude",
         _LAST, "value '9 N·m' is not a number",
         inside=_text(_csv_cell(_GOOD, _LAST, "amplitude", "9e0"))),
    Rule("csv-python-number-not-arrow", _text(_csv_cell(_GOOD, 0, "initial_position", "1_000")),
         "initial_position", 0, "value '1_000' is not a number",
         inside=_text(_csv_cell(_GOOD, 0, "initial_position", "1000.0"))),
    Rule("csv-not-a-list", _text(_csv_cell(_TRAJ, _LAST, "position", f"{_START} 1_000")),
         "position", _LAST, f"cell '{_START} 1_000' is not a list of numbers: write numbers "
         "separated by spaces, ',' or ';', e.g. \"0 2 5 7\" or \"[0, 2, 5, 7]\"",
         inside=_text(_csv_cell(_TRAJ, _LAST, "position", f"[{_START}; {_START};{_START}]"))),
    # --- the rows ----------------------------------------------------------------------------
    Rule("duplicate-id", _parquet(_edit(_GOOD, "experiment_id", {_LAST: "syn-0-000000"})),
         "experiment_id", _LAST,
         "duplicate experiment_id 'syn-0-000000' (first seen in {file} row 0)",
         inside=_parquet(_edit(_GOOD, "experiment_id", {_LAST: "syn-0-00000"}))),
    Rule("duplicate-id-across-files",
         _files(_GOOD, _edit(_OTHER, "experiment_id", {0: "syn-0-000023"})),
         "experiment_id", 0,
         "duplicate experiment_id 'syn-0-000023' (first seen in {first} row 23)",
         inside=_files(_GOOD, _OTHER)),
    Rule("duration-negative", _parquet(_edit(_GOOD, "duration", {_LAST: -1e-9})), "duration",
         _LAST, "negative duration", inside=_parquet(_edit(_GOOD, "duration", {_LAST: 0.0}))),
    Rule("duration-negative-subnormal", _parquet(_edit(_GOOD, "duration", {0: -5e-324})),
         "duration", 0, "negative duration",
         inside=_parquet(_edit(_GOOD, "duration", {0: -0.0}))),
    Rule("duration-negative-the-first-of-two",
         _parquet(_edit(_GOOD, "duration", {7: -1e-9, _LAST: -1.0})), "duration", 7,
         "negative duration"),
    Rule("duration-negative-in-the-second-file",
         _files(_GOOD, _edit(_OTHER, "duration", {0: -1e-9})), "duration", 0,
         "negative duration"),
    Rule("amplitude-without-duration", _parquet(_edit(_GOOD, "duration", {5: None})),
         "duration", 5, "a rectangular pulse needs both amplitude and duration",
         inside=_parquet(_general(_GOOD, 5, [-9.0, -9.0]))),
    Rule("duration-without-amplitude", _parquet(_edit(_GOOD, "amplitude", {5: None})),
         "amplitude", 5, "a rectangular pulse needs both amplitude and duration",
         inside=_parquet(_general(_GOOD, 5, [-9.0, -9.0]))),
    Rule("amplitude-without-duration-after-a-general-pulse",
         _parquet(_edit(_general(_GOOD, 0, [-9.0]), "duration", {5: None})),
         "duration", 5, "a rectangular pulse needs both amplitude and duration"),
    Rule("no-pulse", _parquet(_edit(_general(_GOOD, _LAST, [9.0]), "torque", {_LAST: None})),
         "amplitude", _LAST, "no pulse: give amplitude and duration, or torque samples",
         inside=_parquet(_general(_GOOD, _LAST, [9.0]))),
    Rule("torque-without-period",
         _parquet(_edit(_general(_GOOD, _LAST, [9.0]), "sample_period", {_LAST: None})),
         "sample_period", _LAST, "torque samples need a sample_period",
         inside=_parquet(_edit(_GOOD, "sample_period", {_LAST: None}))),
    Rule("position-without-period",
         _parquet(_edit(_record(_GOOD, _LAST, 3), "sample_period", {_LAST: None})),
         "sample_period", _LAST, "a position record needs a sample_period",
         inside=_parquet(_record(_GOOD, _LAST, 3))),
    Rule("period-zero", _parquet(_edit(_GOOD, "sample_period", {_LAST: 0.0})), "sample_period",
         _LAST, "sample_period must be positive",
         inside=_parquet(_edit(_edit(_GOOD, "sample_period", {_LAST: 1e-12}), "duration",
                               {_LAST: 0.0}))),
    Rule("period-negative", _parquet(_edit(_GOOD, "sample_period", {_LAST: -1e-12})),
         "sample_period", _LAST, "sample_period must be positive"),
    Rule("final-position-missing-and-no-record",
         _parquet(_edit(_GOOD, "final_position", {_LAST: None})), "final_position", _LAST,
         "final_position is missing and no position record to compute it from",
         inside=_parquet(_record(_edit(_GOOD, "final_position", {_LAST: None}), _LAST, 30))),
    Rule("record-starts-above-initial", _parquet(_record(_TRAJ, _LAST, 100, shift=1)),
         "position", _LAST, "position record does not start at initial_position",
         inside=_parquet(_record(_TRAJ, _LAST, 100))),
    Rule("record-starts-below-initial", _parquet(_record(_TRAJ, 0, 100, shift=-1)),
         "position", 0, "position record does not start at initial_position"),
    # a row that says its end twice: final_position and a record at rest must agree
    Rule("final-contradicts-record",
         _parquet(_edit(_record(_GOOD, _LAST, 30), "final_position", {_LAST: _START + 1})),
         "final_position", _LAST,
         f"final_position {_START + 1} counts contradicts the row's position record, at rest "
         f"at {_START} counts by its end",
         inside=_parquet(_edit(_record(_GOOD, _LAST, 30), "final_position", {_LAST: _START}))),
    Rule("final-far-from-record",
         _parquet(_edit(_record(_GOOD, 0, 30), "final_position", {0: 2**62})),
         "final_position", 0,
         f"final_position {2**62} counts contradicts the row's position record, at rest at "
         f"{_GOOD.column('initial_position')[0].as_py()} counts by its end"),
    # displacements the runtimes cannot take (int32 errors), exactly at the boundary
    Rule("displacement-above-int32",
         _parquet(_edit(_GOOD, "final_position", {_LAST: _START + 2**31})), "final_position",
         _LAST, f"displacement {2**31} counts (final_position minus initial_position) is beyond "
         "the ±2147483647 counts the runtimes take (int32)",
         inside=_parquet(_edit(_GOOD, "final_position", {_LAST: _START + 2**31 - 1}))),
    Rule("displacement-below-int32",
         _parquet(_edit(_GOOD, "final_position", {_LAST: _START - 2**31})), "final_position",
         _LAST, f"displacement {-(2**31)} counts (final_position minus initial_position) is "
         "beyond the ±2147483647 counts the runtimes take (int32)",
         inside=_parquet(_edit(_GOOD, "final_position", {_LAST: _START - 2**31 + 1}))),
    Rule("displacement-beyond-int64",
         _parquet(_edit(_edit(_GOOD, "initial_position", {_LAST: -(2**62)}), "final_position",
                        {_LAST: 2**62})), "final_position", _LAST,
         f"displacement {2**63} counts (final_position minus initial_position) is beyond the "
         "±2147483647 counts the runtimes take (int32)"),
    Rule("record-rest-above-int32",
         _parquet(_edit(_TRAJ, "position", {_LAST: [_START] + [_START + 2**31] * 29})),
         "position", _LAST, f"displacement {2**31} counts (the rest of the position record "
         "minus initial_position) is beyond the ±2147483647 counts the runtimes take (int32)",
         inside=_parquet(_edit(_TRAJ, "position", {_LAST: [_START] + [_START + 2**31 - 1] * 29}))),
    Rule("duration-not-whole-periods",
         _parquet(_edit(_GOOD, "duration", {_LAST: 0.002 * (1 + 1.1e-6)})), "duration", _LAST,
         "duration 0.0020000022 s is no whole number of sample periods (0.001 s: 2.0000022 "
         "periods); if 'duration' is not in seconds, give its unit: --map duration=duration:ms",
         inside=_parquet(_edit(_GOOD, "duration", {_LAST: 0.002 * (1 + 0.9e-6)}))),
    Rule("pulse-longer-than-record", _parquet(_record(_GOOD, _LAST, 2)), "duration", _LAST,
         "pulse of 0.002 s is longer than its own position record (2 samples every 0.001 s: "
         "0.001 s); if 'duration' is not in seconds, give its unit: --map duration=duration:ms",
         inside=_parquet(_record(_GOOD, _LAST, 3))),
    Rule("torque-off-the-amplitude",
         _parquet(_edit(_GOOD, "torque", {_LAST: [9.0, 9.0 + 1.1e-6]})), "torque", _LAST,
         "torque samples disagree with the rectangular pulse A=9.0 N·m, duration=0.002 s at "
         "sample_period=0.001 s",
         inside=_parquet(_edit(_GOOD, "torque", {_LAST: [9.0, 9.0 - 0.9e-6]}))),
    Rule("torque-a-sample-short", _parquet(_edit(_GOOD, "torque", {_LAST: [9.0]})), "torque",
         _LAST, "torque samples disagree with the rectangular pulse A=9.0 N·m, duration=0.002 s "
         "at sample_period=0.001 s",
         inside=_parquet(_edit(_GOOD, "torque", {_LAST: [9.0, 9.0, 0.0]}))),
    Rule("torque-a-sample-long",
         _parquet(_edit(_GOOD, "torque", {_LAST: [9.0, 9.0, 9.0]})), "torque", _LAST,
         "torque samples disagree with the rectangular pulse A=9.0 N·m, duration=0.002 s at "
         "sample_period=0.001 s",
         inside=_parquet(_edit(_edit(_GOOD, "duration", {_LAST: 0.002 * (1 + 9e-7)}), "torque",
                               {_LAST: [9.0, 9.0]}))),
    # --- more boundaries (the survivors of make mutate; tests/test_mutants.py has the rest) ----
    Rule("torque-a-null-sample", _parquet(_edit(_GOOD, "torque", {_LAST: [9.0, None]})),
         "torque", _LAST, "a null sample inside the torque samples",
         inside=_parquet(_edit(_GOOD, "torque", {_LAST: [9.0, 9.0]}))),
    # row 19: A = 9 N·m, tau = 1 ms; a record of one sample lasts 0 s, as long as a pulse of 0 s
    Rule("pulse-longer-than-a-one-sample-record", _parquet(_record(_GOOD, 19, 1)), "duration",
         19, "pulse of 0.001 s is longer than its own position record (1 samples every 0.001 s: "
         "0 s); if 'duration' is not in seconds, give its unit: --map duration=duration:ms",
         inside=_parquet(_edit(_record(_GOOD, 19, 1), "duration", {19: 0.0}))),
    Rule("duration-not-whole-periods-in-the-first-row",
         _parquet(_edit(_GOOD, "duration", {0: 0.0015})), "duration", 0,
         "duration 0.0015 s is no whole number of sample periods (0.001 s: 1.5 periods); if "
         "'duration' is not in seconds, give its unit: --map duration=duration:ms"),
    # below one period the tolerance is 1e-6 periods, not 1e-6 of the number of periods
    Rule("duration-a-millionth-of-a-period",  # the only pulse that lasts: no second scale
         _parquet(_edit(_edit(_INSTANT, "sample_period", {_LAST: 1.0}), "duration",
                        {_LAST: float(np.nextafter(1e-6, 1.0))})), "duration", _LAST,
         "duration 1e-06 s is no whole number of sample periods (1 s: 1e-06 periods); if "
         "'duration' is not in seconds, give its unit: --map duration=duration:ms",
         inside=_parquet(_edit(_edit(_INSTANT, "sample_period", {_LAST: 1.0}), "duration",
                               {_LAST: 1e-6}))),
    # 2**53 + 1 is no float64: the first sample is compared as the integer it is
    Rule("record-starts-one-count-above-a-large-initial",
         _parquet(_edit(_edit(_edit(_GOOD, "initial_position", {_LAST: 2**53}), "final_position",
                              {_LAST: 2**53}), "position", {_LAST: [2**53 + 1] * 30})),
         "position", _LAST, "position record does not start at initial_position",
         inside=_parquet(_edit(_edit(_edit(_GOOD, "initial_position", {_LAST: 2**53 + 1}),
                                     "final_position", {_LAST: 2**53 + 1}), "position",
                               {_LAST: [2**53 + 1] * 30}))),
    Rule("csv-id-missing", _text(_csv_cell(_GOOD, _LAST, "experiment_id", "")),
         "experiment_id", _LAST, "value is missing (null)"),
    Rule("csv-ragged-row-semicolons",
         _text([line.replace(",", ";") for line in _csv_lines(_GOOD)[:6]]
               + [_csv_lines(_GOOD)[6].replace(",", ";").rpartition(";")[0]]
               + [line.replace(",", ";") for line in _csv_lines(_GOOD)[7:]]),
         None, 5, f"not a readable CSV file ({ANY})"),
    Rule("csv-columns-duplicated-before-a-ragged-row",  # the header is checked first
         _text([*_csv_extra(" amplitude")[:3], _csv_extra(" amplitude")[3].rpartition(",")[0],
                *_csv_extra(" amplitude")[4:]]), "amplitude", None,
         "the file has two columns of this name"),
    Rule("file-a-plan",
         _parquet(pa.table({"amplitude": [9.0], "duration": [0.001], "repeats": [3]})), None,
         None, "{file} is a plan (Parquet); ingest expects an experiments log (Parquet) "
         "or a CSV file: "
         "measure it first (toolkit simulate --plan, or the rig)", error=WrongArtefactError),
    Rule("table-a-response-table", lambda tmp: pa.table({"shape_id": ["a"], "centre": [1.0]}),
         None, None,
         "the table given is a response table; ingest expects an experiments log: it is "
         "ingested already: give it to toolkit design", error=WrongArtefactError),
    # counts beyond int64 (toolkit.schemas._cast_integral): unsigned 64-bit, and float
    Rule("position-uint64-beyond-int64",
         _parquet(_edit(_GOOD, "position", {_LAST: [2**63]}, pa.list_(pa.uint64()))),
         "position", _LAST, f"value {2**63} is beyond the int64 range of counts"),
    Rule("final-position-float-beyond-int64",
         _parquet(_edit(_GOOD, "final_position", {_LAST: 2.0**63}, pa.float64())),
         "final_position", _LAST, "value 9.223372036854776e+18 is beyond the int64 range of counts",
         inside=_parquet(_edit(_GOOD, "final_position", {_LAST: float(_START)}, pa.float64()))),
    # --- found by fuzzing (fuzz/corpus/experiments/) and by review -----------------------------
    # Parquet that pyarrow opens only in part (the plan corpus keeps the fuzzer's files)
    Rule("parquet-int128-column", _text((_FUZZ_PLANS / "regress-int128-column.parquet")
                                        .read_bytes(), "log.parquet"), None, None,
         "not a readable Parquet file (Integers with more than 64 bits not implemented)"),
    Rule("parquet-column-name-not-utf8",
         _text((_FUZZ_PLANS / "regress-column-name-not-utf8.parquet").read_bytes(),
               "log.parquet"), None, None, "a column name is not UTF-8 text"),
    # a null inside a list is a sample not logged (a null list is no record, and allowed); the
    # null lists before it count no samples, and a null first sample is its own row's
    Rule("torque-a-null-sample-of-a-general-pulse",
         _parquet(_general(_general(_GOOD, 2, [9.0]), 5, [None, -9.0, -9.0])), "torque", 5,
         "a null sample inside the torque samples",
         inside=_parquet(_general(_general(_GOOD, 2, [9.0]), 5, [0.0, -9.0, -9.0]))),
    Rule("position-a-null-sample",
         _parquet(_edit(_record(_GOOD, 0, 3), "position", {_LAST: [_START, None, _START]})),
         "position", _LAST, "a null sample inside the position record",
         inside=_parquet(_edit(_record(_GOOD, 0, 3), "position", {_LAST: [_START] * 3}))),
    Rule("position-a-null-sample-in-a-later-chunk",
         lambda tmp: _chunks(_edit(_TRAJ, "position",
                                   {13: [*_TRAJ["position"][13].as_py()[:5], None]}), 10),
         "position", 13, "a null sample inside the position record",
         inside=lambda tmp: _chunks(_TRAJ, 10)),
    # sample periods at the ends of float64: no overflow, no warning (tests below)
    Rule("duration-beyond-float64-periods",
         _parquet(_edit(_GOOD, "sample_period", {_LAST: 5e-324})), "duration", _LAST,
         "duration 0.002 s is inf sample periods of 4.94066e-324 s, beyond the 10000 samples a "
         "pulse may last (MAX_PULSE_SAMPLES); if 'duration' is not in seconds, give its unit: "
         "--map duration=duration:ms",
         inside=_parquet(_edit(_edit(_GOOD, "sample_period", {_LAST: 5e-324}), "duration",
                               {_LAST: 0.0}))),
    Rule("record-span-beyond-float64",
         _parquet(_edit(_TRAJ, "sample_period", {_LAST: float(np.nextafter(_HUGE, np.inf))})),
         "sample_period", _LAST,
         "sample_period too large: the position record's span, (len(position) - 1) * "
         "sample_period, is beyond the float64 range",
         inside=_parquet(_edit(_TRAJ, "sample_period", {_LAST: _HUGE}))),
    # a pulse of 2e297 periods (beside 2 torque samples): refused by its number of samples
    Rule("a-pulse-of-2e297-periods",
         _parquet(_edit(_edit(_GOOD, "sample_period", {_LAST: 1e-300}), "torque",
                        {_LAST: [9.0, 9.0]})), "duration", _LAST,
         "duration 0.002 s is 2e+297 sample periods of 1e-300 s, beyond the 10000 samples a pulse "
         "may last (MAX_PULSE_SAMPLES); if 'duration' is not in seconds, give its unit: --map "
         "duration=duration:ms",
         inside=_parquet(_edit(_edit(_edit(_edit(_GOOD, "sample_period", {_LAST: 1e-300}),
                                             "torque", {_LAST: [0.0, 0.0]}), "amplitude",
                                       {_LAST: 0.0}), "duration", {_LAST: 0.0}))),
    # torque samples short of the pulse: zero within 1e-6 N·m is no pulse, 1.1e-6 N·m is one
    Rule("torque-a-sample-short-of-a-pulse-at-1.1e-6-N·m",
         _parquet(_edit(_edit(_GOOD, "torque", {_LAST: [1.1e-6]}), "amplitude",
                        {_LAST: 1.1e-6})), "torque", _LAST,
         "torque samples disagree with the rectangular pulse A=1.1e-06 N·m, duration=0.002 s at "
         "sample_period=0.001 s",
         inside=_parquet(_edit(_edit(_GOOD, "torque", {_LAST: [1e-6]}), "amplitude",
                               {_LAST: 1e-6}))),
    # the samples after the pulse are zero within the same 1e-6 N·m
    Rule("torque-a-trailing-sample-off-zero",
         _parquet(_edit(_GOOD, "torque", {_LAST: [9.0, 9.0, 1.1e-6]})), "torque", _LAST,
         "torque samples disagree with the rectangular pulse A=9.0 N·m, duration=0.002 s at "
         "sample_period=0.001 s",
         inside=_parquet(_edit(_GOOD, "torque", {_LAST: [9.0, 9.0, -1e-6]}))),
    # an old Mac's CSV file: lines ended by \r alone; here the first line is empty
    Rule("csv-no-header-line-old-mac",
         _text("\r".join(["", *_csv_lines(_GOOD)]).encode()), None, None,
         "file holds no experiments (no header line)",
         inside=_text("\r".join(_csv_lines(_GOOD)).encode())),
    # --- durations in the wrong unit, and bounds on a pulse's samples (issue 26) ---------------
    Rule("duration-beyond-ten-seconds", _parquet(_edit(_TEN, "duration", {_LAST: 10.001})),
         "duration", _LAST, "duration 10.001 s is beyond the longest pulse read, 10 s "
         "(MAX_DURATION); if 'duration' is not in seconds, give its unit: --map "
         "duration=duration:ms", inside=_parquet(_TEN)),
    # rows 16..23 (A = 9 N·m) logged in ms, read as s: 1000 and 2000 whole periods of 1 ms
    Rule("durations-on-two-scales", _parquet(_scaled(_GOOD, range(16, 24), 1000.0)),
         "duration", None, "durations on two scales: 8 rows of 1 to 2 s (rows 16, 17, 18, 19, 20 "
         "and 3 more) beside 16 rows of 0.001 to 0.002 s, their medians 1000 times apart (two "
         "scales: no duration between them within 10 times, medians 300 times apart or more); a "
         "column holds one unit: correct the rows logged in the other (a log wholly in ms reads "
         "with --map duration=duration:ms)",
         inside=_parquet(_scaled(_GOOD, range(16, 24), 299.0))),
    Rule("durations-on-two-scales-in-ms",  # the rows in s, mapped as ms: the shorter are named
         _parquet(_scaled(_scaled(_GOOD, range(24), 1000.0), range(20, 24), 1e-3), "ms.parquet"),
         "duration", None, "durations on two scales: 4 rows of 2e-06 s (rows 20, 21, 22, 23) "
         "beside 20 rows of 0.001 to 0.002 s, their medians 500 times apart (two scales: no "
         "duration between them within 10 times, medians 300 times apart or more); a column holds "
         "one unit: correct the rows logged in the other (read from 'duration' in ms)",
         mapping={"duration": "duration:ms"}),
    Rule("durations-of-half-a-second-without-a-period",
         _parquet(_scaled(_UNCLOCKED, range(24), 250.0)), "duration", None,
         "durations of 0.5 s or more and no sample period to check them against (12 rows of "
         "0.5 s: rows 4, 5, 6, 7, 12 and 7 more); a pulse from rest lasts milliseconds; if "
         "'duration' is not in seconds, give its unit: --map duration=duration:ms; if they are "
         "seconds, give the sample period: toolkit ingest --sample-period SECONDS",
         inside=_parquet(_scaled(_UNCLOCKED, range(24), 249.0))),
    Rule("duration-beyond-the-samples-of-a-pulse",  # 10001 periods of 0.5 ms, within 10 s
         _parquet(_edit(_FIVE, "duration", {_LAST: 5.0005})), "duration", _LAST,
         "duration 5.0005 s is 10001 sample periods of 0.0005 s, beyond the 10000 samples a pulse "
         "may last (MAX_PULSE_SAMPLES); if 'duration' is not in seconds, give its unit: --map "
         "duration=duration:ms", inside=_parquet(_FIVE)),
    Rule("torque-beyond-the-samples-of-a-pulse",
         _parquet(_general(_GOOD, _LAST, [9.0] * 10_001)), "torque", _LAST,
         "10001 torque samples, beyond the 10000 samples a pulse may last (MAX_PULSE_SAMPLES)",
         inside=_parquet(_general(_GOOD, _LAST, [9.0] * 10_000))),
    Rule("period-contradicts-the-one-given", _parquet(_GOOD), "sample_period", 0,
         "sample_period 0.001 s contradicts the one given, --sample-period 0.002 s",
         sample_period=0.002),
    Rule("period-given-to-a-log-without-one", _parquet(_scaled(_UNCLOCKED, [_LAST], 1.0015)),
         "duration", _LAST, "duration 0.002003 s is no whole number of sample periods (0.001 s: "
         "2.003 periods); if 'duration' is not in seconds, give its unit: --map "
         "duration=duration:ms", inside=_parquet(_UNCLOCKED), sample_period=0.001),
]  # fmt: skip


def _named(given: object) -> str:
    """The file a message names for an input: the last of several, a table by its kind."""
    last = given[-1] if isinstance(given, list) else given
    if isinstance(last, pd.DataFrame):
        return IN_MEMORY_FRAME
    if isinstance(last, pa.Table):
        return IN_MEMORY_TABLE
    return str(last)


def _pattern(rule: Rule, given: object) -> re.Pattern[str]:
    first = str(given[0]) if isinstance(given, list) else _named(given)
    text = rule.message.replace("{file}", _named(given)).replace("{first}", first)
    return re.compile(re.escape(text).replace(re.escape(ANY), ".+"), re.DOTALL)


@pytest.mark.parametrize("rule", RULES, ids=[r.name for r in RULES])
def test_a_rule_broken_at_its_boundary_names_the_file_column_and_row(tmp_path, rule):
    given = rule.bad(tmp_path)
    with pytest.raises(rule.error) as err:
        read_experiments(given, mapping=rule.mapping, sample_period=rule.sample_period)
    file, expected = _named(given), _pattern(rule, given)
    if rule.error is DataError:
        assert (err.value.file, err.value.column, err.value.row) == (file, rule.column, rule.row)
        assert expected.fullmatch(err.value.message), err.value.message
        where = [file, *([f"column '{rule.column}'"] if rule.column else [])]
        where += [f"row {rule.row}"] if rule.row is not None else []
        assert str(err.value) == f"{', '.join(where)}: {err.value.message}"
    else:
        assert expected.fullmatch(str(err.value)), str(err.value)
    if isinstance(given, (pd.DataFrame, pa.Table)):
        return
    # The command: the same error as one line on stderr, exit 2, nothing written.
    paths = [str(p) for p in (given if isinstance(given, list) else [given])]
    maps = [arg for k, v in (rule.mapping or {}).items() for arg in ("--map", f"{k}={v}")]
    if rule.sample_period is not None:
        maps += ["--sample-period", repr(rule.sample_period)]
    out = tmp_path / "out" / "response.parquet"
    result = runner.invoke(app, ["ingest", *paths, *maps, "--out", str(out)])
    assert result.exit_code == 2, result.output
    assert result.stderr.splitlines() == [f"error: {err.value}"]
    assert not out.exists() and not (out.parent.exists() and any(out.parent.iterdir()))


INSIDE = [r for r in RULES if r.inside is not None]


@pytest.mark.parametrize("rule", INSIDE, ids=[r.name for r in INSIDE])
def test_a_log_just_inside_a_rule_is_accepted(tmp_path, rule):
    exp = read_experiments(
        rule.inside(tmp_path), mapping=rule.mapping, sample_period=rule.sample_period
    )
    assert exp.table.num_rows > 0 and len(exp.displacement) == exp.table.num_rows


def test_a_fraction_is_named_by_its_number(tmp_path):
    table = _edit(_GOOD, "final_position", {3: 12.5}, pa.float64())
    with pytest.raises(DataError) as err:
        read_experiments(table)
    assert err.value.message == "value 12.5 has a fraction; positions are integer encoder counts"


#: The modules of the experiments reader: read_experiments and the steps it calls.
READER = (
    experiments_module,
    log_module,
    columns_module,
    formats_module,
    rules_module,
    duplicates_module,
    steady_module,
)
#: The modules of toolkit/ingest/ that are not the experiments reader.
_NOT_READER = {"__init__.py", "bags.py", "matching.py", "stage.py"}

#: Raise sites no log can reach, each with the reason (checked to exist, so none goes stale).
UNREACHABLE = {
    "values are not numbers": "a value Arrow cannot read as a number is found first, by its row",
    "required column is missing": "the reader names every missing column before conform runs",
}
#: The conform step of toolkit/schemas.py that the reader runs: its raise sites are rules too.
_CONFORM = {"conform", "_cast_integral", "_cast_float", "_cast_list", "_cast_string"}


def _calls(module: object, names: set[str], functions: set[str] | None = None):
    """(where, call) of every call of one of ``names`` in the module's functions.

    In a copy mutated by mutmut, a function comes as itself, its mutants (``x_name__mutmut_3``)
    and its original (``x_name__mutmut_orig``): the mutants are skipped, and of the function
    and its original the one that holds the calls is kept (mutmut 3.8 keeps both bodies; a
    trampoline holds none), so the test holds in a mutated copy too.
    """
    path = Path(module.__file__)  # type: ignore[attr-defined]
    tree = ast.parse(path.read_text(encoding="utf-8"))
    found: dict[str, list[tuple[str, ast.Call]]] = {}
    for fn in tree.body:
        if not isinstance(fn, ast.FunctionDef) or re.search(r"__mutmut_\d+$", fn.name):
            continue
        name = re.sub(r"^x_(.+)__mutmut_orig$", r"\1", fn.name)
        if functions is not None and name not in functions:
            continue
        calls = [
            (f"{path.name}:{node.lineno}", node)
            for node in ast.walk(fn)
            if isinstance(node, ast.Call)
            and isinstance(node.func, ast.Name)
            and node.func.id in names
        ]
        if len(calls) > len(found.get(name, [])):
            found[name] = calls
    return [call for calls in found.values() for call in calls]


def _raise_sites(module: object, functions: set[str] | None = None) -> list[tuple[str, str]]:
    """(where, regular expression of the message) of every DataError a module raises:
    ``DataError(message, ...)`` and ``_fail(exp, mask, column, message)``. A message that is
    not a literal is another site's, passed on."""
    sites = []
    for where, call in _calls(module, {"DataError", "_fail"}, functions):
        message = call.args[0] if call.func.id == "DataError" else call.args[3]
        if isinstance(message, ast.Constant) and isinstance(message.value, str):
            sites.append((where, re.escape(message.value)))
        elif isinstance(message, ast.JoinedStr):
            parts = message.values
            regex = "".join(
                re.escape(p.value) if isinstance(p, ast.Constant) else ".*" for p in parts
            )
            sites.append((where, regex))
    return sites


def test_reader_names_every_module_of_the_experiments_reader():
    """READER is every module of toolkit/ingest/ but the stage, the bags and the matching, so a
    raise site in a module the reader is split into is a rule too."""
    folder = Path(experiments_module.__file__).parent
    files = {p.name for p in folder.glob("*.py")} - _NOT_READER
    assert files == {Path(m.__file__).name for m in READER}


def test_every_raise_site_is_a_rule():
    """Each DataError raise site is reached by a row of RULES of its own (a matching of sites
    to rows whose messages it can produce), or is listed as unreachable with its reason."""
    sites = [site for module in READER for site in _raise_sites(module)]
    sites += _raise_sites(schemas_module, _CONFORM)
    for text in UNREACHABLE:
        assert any(re.fullmatch(regex, text) for _, regex in sites), f"stale: {text!r}"
    sites = [s for s in sites if not any(re.fullmatch(s[1], t) for t in UNREACHABLE)]
    messages = [r.message for r in RULES if r.error is DataError]
    for message in messages:  # no row without its site
        assert any(re.fullmatch(regex, message, re.DOTALL) for _, regex in sites), message
    options = [
        [i for i, m in enumerate(messages) if re.fullmatch(regex, m, re.DOTALL)]
        for _, regex in sites
    ]
    owner: dict[int, int] = {}  # row of RULES -> the site it is matched to

    def assign(site: int, seen: set[int]) -> bool:  # an augmenting path (Kuhn's algorithm)
        for rule in options[site]:
            if rule not in seen:
                seen.add(rule)
                if rule not in owner or assign(owner[rule], seen):
                    owner[rule] = site
                    return True
        return False

    missing = [where for k, (where, _) in enumerate(sites) if not assign(k, set())]
    assert not missing, f"raise sites without a row in RULES: {missing}"
    # A wrong artefact is a UsageError: a row for each place the reader tells one.
    told = [c for module in READER for c in _calls(module, {"wrong_stage", "WrongArtefactError"})]
    assert sum(r.error is WrongArtefactError for r in RULES) >= len(told) > 0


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


def test_final_position_agrees_with_its_record_within_the_settle_band(tmp_path: Path) -> None:
    """With ``settle_band`` b, a record at rest within ±b counts is at rest, and a final_position
    within b of its last sample agrees with it; b + 1 away it contradicts it. A record that is not
    at rest by its end says nothing about a final_position measured later."""
    moving = [_START, _START + 5, _START + 9, _START + 12]  # not at rest: no check
    for band, final, agrees in (
        (2, _START + 2, True),
        (2, _START - 2, True),
        (2, _START + 3, False),
    ):
        table = _edit(_record(_GOOD, _LAST, 30), "final_position", {_LAST: final})
        path = _write(table, tmp_path / f"band{band}_{final}.parquet")
        if agrees:
            read_experiments(path, settle_band=band)
            continue
        with pytest.raises(DataError) as err:
            read_experiments(path, settle_band=band)
        assert err.value.column == "final_position" and err.value.row == _LAST
        assert str(err.value).endswith(
            f"final_position {final} counts contradicts the row's position record, at rest at "
            f"{_START} counts by its end (settle band ±2 counts)"
        )
    table = _edit(_edit(_GOOD, "position", {_LAST: moving}), "final_position", {_LAST: 2**20})
    exp = read_experiments(_write(table, tmp_path / "moving.parquet"))
    assert int(exp.displacement[_LAST]) == 2**20 - _START


# --- found by fuzzing (fuzz/corpus/experiments/regress-amplitude-too-large-to-key.parquet) -------
@pytest.mark.parametrize(
    ("column", "values", "row", "message"),
    [
        ("amplitude", [12.0, 1e308], 1, "amplitude 1e+308 N·m is too large to match pulse shapes"),
        # refused as it is read now, before the shapes are matched
        ("duration", [0.003, 1e290], 1, "duration 1e+290 s is beyond the longest pulse read, 10 s"),
    ],
)
def test_shapes_too_large_to_match_are_data_errors(
    column: str, values: list[float], row: int, message: str
) -> None:
    """rint(value * 10**decimals) overflowed int64 (an OverflowError traceback from ingest)."""
    table = pa.table(
        {
            "experiment_id": ["a", "b"],
            "amplitude": [10.0, 12.0],
            "duration": [0.003, 0.003],
            "initial_position": [100, 200],
            "final_position": [90, 180],
            column: values,
        }
    )
    with pytest.raises(DataError) as err:
        ingest(table, fit=False)
    assert (err.value.file, err.value.column, err.value.row) == (IN_MEMORY_TABLE, column, row)
    assert message in str(err.value)


def test_general_pulses_too_large_to_match_are_data_errors() -> None:
    table = pa.table(
        {
            "experiment_id": ["a", "b"],
            "amplitude": pa.nulls(2, pa.float64()),
            "duration": pa.nulls(2, pa.float64()),
            "torque": pa.array([[1.0, 2.0], [3.0, -1e300]], pa.list_(pa.float64())),
            "sample_period": [0.001, 0.001],
            "initial_position": [100, 200],
            "final_position": [90, 180],
        }
    )
    with pytest.raises(DataError) as err:
        ingest(table, fit=False)
    assert (err.value.column, err.value.row) == ("torque", 1)
    assert "torque 1e+300 N·m is too large to match pulse shapes" in str(err.value)


# --- found by fuzzing (fuzz/corpus/experiments/) and by review: beyond RULES ------------------
def test_a_duplicate_id_is_found_across_hash_blocks_of_different_widths() -> None:
    """The ids are hashed 65536 at a time; a block's longest id (20 bytes: 3 words) made every
    id of that block hash over 3 words, so ``r7`` hashed one way in the first block and another
    in the second (of 1 word), and its duplicate there was missed."""
    block = 1 << 16
    n = 70_000
    ids = [f"r{i}" for i in range(n)]
    ids[5] = "x" * 20
    ids[block + 10] = "r7"
    table = pa.table(
        {
            "experiment_id": ids,
            "amplitude": np.full(n, 9.0),
            "duration": np.full(n, 0.001),
            "initial_position": np.zeros(n, np.int64),
            "final_position": np.full(n, 3, np.int64),
        }
    )
    with pytest.raises(DataError) as err:
        read_experiments(table)
    assert (err.value.file, err.value.column, err.value.row) == (
        IN_MEMORY_TABLE,
        "experiment_id",
        block + 10,
    )
    assert err.value.message == "duplicate experiment_id 'r7' (first seen in <Arrow table> row 7)"


def test_a_long_id_costs_its_own_length_not_its_blocks() -> None:
    """A block's byte matrix is its rows times its longest id: one id of 20 kB among 70,000
    short ones asked for 1.3 GB of bytes and 10 GB of 8-byte indices. The block is halved until
    it holds at most ``_HASH_BYTES``; the duplicate beyond it is still found (tracemalloc)."""
    import tracemalloc

    n = 70_000
    ids = [f"r{i}" for i in range(n)]
    ids[3] = "x" * 20_000
    ids[n - 5] = "r11"
    tracemalloc.start()
    try:
        found = duplicates_module._first_duplicate(pa.array(ids))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert found == n - 5
    assert peak < 12 * duplicates_module._HASH_BYTES, peak
    beside = duplicates_module._string_hashes(pa.array(ids[:8]))
    alone = [duplicates_module._string_hashes(pa.array([i]))[0] for i in ids[:8]]
    assert beside.tolist() == alone


@pytest.mark.parametrize("long", [0, 1, 7, 8, 9, 20, 64])
def test_an_id_hashes_the_same_in_any_block(long: int) -> None:
    """The hash of an id is a function of its bytes only, not of the longest id beside it."""
    ids = ["", "a", "run-0001", "run-00001", "é" * 5, "x" * 17, "0" * 24]
    alone = [duplicates_module._string_hashes(pa.array([i]))[0] for i in ids]
    beside = duplicates_module._string_hashes(pa.array([*ids, "y" * long]))
    assert beside[: len(ids)].tolist() == alone
    assert len(set(alone)) == len(ids)


#: The rows of RULES whose sample periods sit at the ends of float64.
_FLOAT64_ENDS = (
    "duration-beyond-float64-periods",
    "record-span-beyond-float64",
    "a-pulse-of-2e297-periods",
)


def _no_warning(run: Callable[[], object]) -> object:
    """``run()`` with every warning an error (a RuntimeWarning of NumPy is a finding)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return run()


@pytest.mark.parametrize(
    "rule",
    [r for r in RULES if r.name in _FLOAT64_ENDS],
    ids=lambda r: r.name,
)
def test_sample_periods_at_the_ends_of_float64_raise_no_warning(tmp_path: Path, rule) -> None:
    """duration / sample_period and (len(position) - 1) * sample_period overflowed: inf periods
    passed the whole-number check, and RuntimeWarnings were printed beside the result."""
    (tmp_path / "bad").mkdir()
    (tmp_path / "inside").mkdir()
    with pytest.raises(DataError):
        _no_warning(lambda: read_experiments(rule.bad(tmp_path / "bad")))
    assert rule.inside is not None
    exp = _no_warning(lambda: read_experiments(rule.inside(tmp_path / "inside")))
    assert exp.settled.all()


def test_a_record_shorter_in_time_than_the_settle_window_is_not_at_rest() -> None:
    """window / sample_period overflowed for a period of 1e-310 s, and inf cast to int64 gave a
    window of a garbage number of samples: a record of 3e-310 s was found at rest."""
    positions = pa.array([[100, 95, 90, 90]] * 3, pa.list_(pa.int64()))
    # a window of 0.02 s: 2e308 periods of 1e-310 s (overflows), 2e298 of 1e-300 s (beyond
    # int64), 1 period of 0.02 s (the last 2 samples, at rest)
    for period, at_rest in ((1e-310, False), (5e-324, False), (1e-300, False), (0.02, True)):
        rest, settled, settling = _no_warning(
            lambda p=period: steady_module._trajectory_rest(positions, np.full(3, p), 0.02, 0)
        )
        assert rest.tolist() == [90] * 3 and settled.tolist() == [at_rest] * 3, period
        assert settling.tolist() == [2 * period] * 3
    table = _edit(_edit(_TRAJ, "sample_period", {0: 1e-310}), "duration", {0: 0.0})
    exp = _no_warning(lambda: read_experiments(table))
    assert exp.settled.tolist() == [False] + [True] * (_TRAJ.num_rows - 1)
    assert exp.excluded()["row"].tolist() == [0]


@pytest.mark.parametrize("end", ["\n", "\r\n", "\r"])
def test_csv_lines_may_end_with_a_newline_a_crlf_or_an_old_macs_cr(
    tmp_path: Path, end: str
) -> None:
    """A CSV file of lines ended by \\r alone (old Mac) raised _csv.Error from the header line."""
    lines = _csv_lines(_TRAJ)
    path = tmp_path / "log.csv"
    path.write_bytes(end.join(lines).encode() + end.encode())
    exp = read_experiments(path)
    truth = read_experiments(_TRAJ)
    assert exp.table.equals(truth.table)
    assert exp.displacement.tolist() == truth.displacement.tolist()
    # a header line longer than the 4096 bytes read first: read on to its end
    long_name = "x" * 5000
    header, *rows = lines
    path.write_bytes(end.join([f"{header},{long_name}", *(f"{r},1" for r in rows)]).encode())
    exp = read_experiments(path)
    assert exp.table.num_rows == _TRAJ.num_rows
    assert exp.displacement.tolist() == truth.displacement.tolist()


def test_text_is_told_when_the_4096_bytes_end_inside_a_character(tmp_path: Path) -> None:
    """The first 4096 bytes of a text file may cut a UTF-8 character in two: still text. A file
    that ends there is not."""
    text = "experiment_id;amplitude;durée\n".encode()
    path = tmp_path / "log.txt"
    cut = text + b"a" * (4095 - len(text)) + "é".encode() + b"\n"  # é: bytes 4095, 4096 (from 0)
    path.write_bytes(cut)
    with pytest.raises(DataError) as err:
        read_experiments(path)
    assert err.value.message == (
        "not a Parquet or CSV file (it holds text: a CSV file is read by its name, *.csv)"
    )
    path.write_bytes(cut[:4096])  # the file itself ends inside the character
    with pytest.raises(DataError) as err:
        read_experiments(path)
    assert err.value.message == "not a Parquet or CSV file"


@pytest.mark.parametrize(
    ("given", "kind"), [(42, "int"), (4.2, "float"), (b"log.parquet", "bytes")]
)
def test_read_experiments_refuses_what_is_no_input(given: object, kind: str) -> None:
    """``read_experiments(42)`` raised a bare TypeError ('int' object is not iterable)."""
    with pytest.raises(UsageError) as err:
        read_experiments(given)  # type: ignore[arg-type]
    assert str(err.value) == (
        "experiments are Parquet or CSV files, directories of them, a pandas DataFrame or a "
        f"pyarrow Table, not {kind}"
    )
