"""The first hour with your own rig: units, CSV, tables in memory, ids, missing columns, output.

Each test runs the command as a user types it (``typer.testing.CliRunner`` on ``toolkit.cli.app``,
or the installed ``toolkit`` script) or calls the library, and checks the exact message and exit
code: a data or usage error is one line on stderr, exit 2, and nothing written.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

import toolkit
from tests.conftest import synthetic_experiments
from toolkit.cli import app
from toolkit.errors import DataError, UsageError
from toolkit.ingest import ingest, parse_mapping, read_experiments
from toolkit.response import read_response

runner = CliRunner()
SAMPLE = Path(__file__).resolve().parent.parent / "sample_data"
TOOLKIT = Path(sys.executable).parent / "toolkit"


def _small(**kwargs) -> pa.Table:
    return synthetic_experiments(np.array([-9.0, 0.0, 9.0]), np.array([0.001, 0.002]), 4, **kwargs)


def _replace(table: pa.Table, name: str, values, new_name: str | None = None) -> pa.Table:
    i = table.schema.get_field_index(name)
    array = values if isinstance(values, pa.Array) else pa.array(values)
    return table.set_column(i, pa.field(new_name or name, array.type), array)


def _write(table: pa.Table, path: Path) -> Path:
    pq.write_table(table, path)
    return path


def _to_csv(table: pa.Table, path: Path, cell=lambda v: " ".join(map(str, v)), **kwargs) -> Path:
    """A table as a rig's logger writes it: one list per cell, a header line."""
    frame = table.to_pandas()
    for field in table.schema:
        if pa.types.is_list(field.type):
            frame[field.name] = [None if v is None else cell(list(v)) for v in frame[field.name]]
    frame.to_csv(path, index=False, **kwargs)
    return path


def _ingest(*args: str | Path):
    return runner.invoke(app, ["ingest", *(str(a) for a in args)])


def _refused(result, out: Path) -> str:
    """The one error line of a refused command (exit 2, nothing written)."""
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, lines
    assert not out.exists()
    return lines[0]


def _frames_equal(a: Path, b: Path) -> None:
    pd.testing.assert_frame_equal(read_response(a).to_frame(), read_response(b).to_frame())


# --- 1. units in the column mapping ---------------------------------------------------------


def test_parse_mapping_carries_the_unit_in_the_value():
    assert parse_mapping(["duration=pulse_ms:ms"]) == {"duration": "pulse_ms:ms"}
    assert parse_mapping(["duration=pulse"]) == {"duration": "pulse"}
    assert parse_mapping(["duration=:ms"]) == {"duration": "duration:ms"}  # the name kept
    assert parse_mapping(["rig=lab:A:"]) == {"rig": "lab:A:"}  # a name with a colon
    for unit in ("s", "ms", "us", "µs"):
        assert parse_mapping([f"sample_period=dt:{unit}"]) == {"sample_period": f"dt:{unit}"}
    for unit in ("N·m", "Nm", "N*m", "N.m", "mN·m", "mNm", "mN*m", "mN.m"):
        assert parse_mapping([f"amplitude=a:{unit}", f"torque=q:{unit}"])["torque"] == f"q:{unit}"
    assert parse_mapping(["initial_position=start:counts"]) == {"initial_position": "start:counts"}


@pytest.mark.parametrize(
    ("item", "message"),
    [
        (
            "initial_position=start:deg",
            "--map 'initial_position=start:deg': 'deg' is not a unit of column "
            "initial_position; allowed: counts (positions are encoder counts)",
        ),
        (
            "position=theta:rad",
            "--map 'position=theta:rad': 'rad' is not a unit of column position; allowed: "
            "counts (positions are encoder counts)",
        ),
        (
            "duration=pulse:min",
            "--map 'duration=pulse:min': 'min' is not a unit of column duration; allowed: "
            "s, ms, us (µs)",
        ),
        (
            "amplitude=amp:kNm",
            "--map 'amplitude=amp:kNm': 'kNm' is not a unit of column amplitude; allowed: "
            "N·m, mN·m (also Nm, N*m, N.m, mNm)",
        ),
        (
            "experiment_id=run:s",
            "--map 'experiment_id=run:s': column experiment_id takes no unit (a column name "
            "holding ':' ends with ':', e.g. experiment_id=run:s:)",
        ),
    ],
)
def test_a_unit_the_column_does_not_take_is_a_usage_error(tmp_path, item, message):
    with pytest.raises(UsageError) as err:
        parse_mapping([item])
    assert str(err.value) == message
    canonical, _, value = item.partition("=")
    with pytest.raises(UsageError) as err:  # the library's mapping is checked the same way
        read_experiments(_write(_small(), tmp_path / "log.parquet"), mapping={canonical: value})
    assert str(err.value) == message
    out = tmp_path / "response.parquet"
    line = _refused(_ingest(tmp_path / "log.parquet", "--map", item, "--out", out), out)
    assert line == f"error: {message}"


@pytest.fixture(scope="module")
def logs_in_ms(tmp_path_factory) -> dict[str, Path]:
    """A realistic log (the bundled rig, trajectories logged) and the same with durations in ms."""
    folder = tmp_path_factory.mktemp("ms")
    log = toolkit.simulate("paper", "paper", reps=2, seed=1, trajectories=True)
    ms = _replace(log, "duration", log.column("duration").to_numpy() * 1000, "pulse_ms")
    return {"s": _write(log, folder / "log_s.parquet"), "ms": _write(ms, folder / "log_ms.parquet")}


def test_durations_in_ms_mapped_without_a_unit_are_refused(logs_in_ms, tmp_path):
    out = tmp_path / "response.parquet"
    result = _ingest(logs_in_ms["ms"], "--map", "duration=pulse_ms", "--out", out)
    assert _refused(result, out) == (
        f"error: {logs_in_ms['ms']}, column 'duration', row 2: pulse of 1 s is longer than its "
        "own position record (101 samples every 0.001 s: 0.1 s); if 'pulse_ms' is not in "
        "seconds, give its unit: --map duration=pulse_ms:ms"
    )


def test_durations_in_ms_mapped_with_their_unit_give_the_same_response(logs_in_ms, tmp_path):
    ms, s = tmp_path / "from_ms.parquet", tmp_path / "from_s.parquet"
    result = _ingest(logs_in_ms["ms"], "--map", "duration=pulse_ms:ms", "--out", ms, "--no-fit")
    assert result.exit_code == 0, result.output
    assert "note: duration read in ms from 'pulse_ms', converted to s" in result.output
    assert _ingest(logs_in_ms["s"], "--out", s, "--no-fit").exit_code == 0
    _frames_equal(ms, s)
    assert read_response(ms).metadata["mapping"] == {"duration": "pulse_ms:ms"}


def test_a_duration_that_is_no_whole_number_of_sample_periods_is_refused(tmp_path):
    table = _small()
    duration = table.column("duration").to_numpy().copy()
    duration[5] = 0.0015  # at a sample period of 1 ms
    path = _write(_replace(table, "duration", duration), tmp_path / "half.parquet")
    out = tmp_path / "response.parquet"
    assert _refused(_ingest(path, "--out", out), out) == (
        f"error: {path}, column 'duration', row 5: duration 0.0015 s is no whole number of "
        "sample periods (0.001 s: 1.5 periods); if 'duration' is not in seconds, give its "
        "unit: --map duration=duration:ms"
    )
    duration[5] = 0.002 * (1 + 5e-7)  # within the 1e-6 relative tolerance
    ingest(_write(_replace(table, "duration", duration), tmp_path / "ok.parquet"), fit=False)
    no_period = _replace(table, "sample_period", pa.nulls(table.num_rows, pa.float64()))
    duration[5] = 0.0015  # without a sample period any duration goes
    ingest(_write(_replace(no_period, "duration", duration), tmp_path / "free.parquet"), fit=False)


def test_torque_units_are_converted_on_read(tmp_path):
    table = _small()
    torque = [None] * table.num_rows
    torque[3] = [-9000.0, -4500.0]  # a general shape, in mN·m
    amp = table.column("amplitude").to_numpy() * 1000
    amp_list, dur_list = list(amp), table.column("duration").to_pylist()
    amp_list[3] = dur_list[3] = None
    table = _replace(table, "torque", pa.array(torque, pa.list_(pa.float64())), "q_mNm")
    table = _replace(table, "amplitude", pa.array(amp_list, pa.float64()), "amp_mNm")
    table = _replace(table, "duration", pa.array(dur_list, pa.float64()))
    path = _write(table, tmp_path / "mnm.parquet")
    exp = read_experiments(
        path, mapping=parse_mapping(["amplitude=amp_mNm:mNm", "torque=q_mNm:mN·m"])
    )
    assert exp.table.column("torque")[3].as_py() == [-9.0, -4.5]
    assert exp.table.column("amplitude").to_pylist()[:3] == [-9.0, -9.0, -9.0]
    assert exp.notes[:2] == [
        "amplitude read in mNm from 'amp_mNm', converted to N·m",
        "torque read in mN·m from 'q_mNm', converted to N·m",
    ]


# --- 2. CSV ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "cell",
    [
        lambda v: " ".join(map(str, v)),
        lambda v: ";".join(map(str, v)),
        lambda v: "[" + ", ".join(map(str, v)) + "]",
    ],
    ids=["spaces", "semicolons", "brackets"],
)
def test_a_csv_log_ingests_to_the_same_response_as_parquet(tmp_path, cell):
    table = _small(trajectories=True)
    parquet = _write(table, tmp_path / "myrig.parquet")
    csv = _to_csv(table, tmp_path / "myrig.csv", cell)
    a, b = tmp_path / "a.parquet", tmp_path / "b.parquet"
    assert _ingest(parquet, "--out", a, "--no-fit").exit_code == 0
    result = _ingest(csv, "--out", b, "--no-fit")
    assert result.exit_code == 0, result.output
    assert "read myrig.csv (24 rows)" in result.output
    _frames_equal(a, b)


def test_a_directory_of_csv_files_and_a_semicolon_delimiter(tmp_path):
    table = _small()
    folder = tmp_path / "logs"
    folder.mkdir()
    _to_csv(table.slice(0, 10), folder / "day1.csv")
    _to_csv(table.slice(10), folder / "day2.csv", sep=";")
    exp = read_experiments(folder)
    assert [Path(f.path).name for f in exp.files] == ["day1.csv", "day2.csv"]
    assert exp.where(12) == (str(folder / "day2.csv"), 2)
    whole = read_experiments(_write(table, tmp_path / "all.parquet"))
    assert np.array_equal(exp.displacement, whole.displacement)
    assert exp.table.column("experiment_id").equals(whole.table.column("experiment_id"))
    mixed = read_experiments([folder / "day1.csv", _write(table.slice(10), tmp_path / "p.parquet")])
    assert np.array_equal(mixed.displacement, whole.displacement)  # rig: CSV string + dictionary


def test_csv_errors_name_the_file_the_column_and_the_data_row(tmp_path):
    table = _small(trajectories=True)
    frame_ok = _to_csv(table, tmp_path / "ok.csv")
    text = frame_ok.read_text().splitlines()
    cases = {}

    def case(name: str, lines: list[str]) -> Path:
        path = tmp_path / f"{name}.csv"
        path.write_text("\n".join(lines) + "\n")
        cases[name] = path
        return path

    header = text[0].split(",")
    col = {n: i for i, n in enumerate(header)}
    bad_number = [c.split(",") for c in text]
    bad_number[4][col["amplitude"]] = "9 N·m"  # data row 3
    case("number", [",".join(r) for r in bad_number])
    bad_list = [c.split(",") for c in text]
    bad_list[2][col["position"]] = "10 11 x"  # data row 1
    case("list", [",".join(r) for r in bad_list])
    case("ragged", [*text[:6], ",".join(text[6].split(",")[:-2]), *text[7:]])  # data row 5
    out = tmp_path / "response.parquet"
    assert _refused(_ingest(cases["number"], "--out", out), out) == (
        f"error: {cases['number']}, column 'amplitude', row 3: value '9 N·m' is not a number"
    )
    assert _refused(_ingest(cases["list"], "--out", out), out) == (
        f"error: {cases['list']}, column 'position', row 1: cell '10 11 x' is not a list of "
        "numbers: write numbers separated by spaces, ',' or ';', e.g. \"0 2 5 7\" or "
        '"[0, 2, 5, 7]"'
    )
    line = _refused(_ingest(cases["ragged"], "--out", out), out)
    assert line.startswith(f"error: {cases['ragged']}, row 5: not a readable CSV file (Expected")


def test_a_file_neither_parquet_nor_csv_says_so(tmp_path):
    binary = tmp_path / "log.dat"
    binary.write_bytes(bytes(range(256)))
    text = tmp_path / "log.txt"
    text.write_text("experiment_id,amplitude\n")
    out = tmp_path / "response.parquet"
    assert _refused(_ingest(binary, "--out", out), out) == (
        f"error: {binary}: not a Parquet or CSV file"
    )
    assert _refused(_ingest(text, "--out", out), out) == (
        f"error: {text}: not a Parquet or CSV file (it holds text: a CSV file is read by its "
        "name, *.csv)"
    )


def test_the_installed_command_reads_a_csv_file(tmp_path):
    csv = _to_csv(_small(trajectories=True), tmp_path / "myrig.csv")
    out = tmp_path / "response.parquet"
    done = subprocess.run(
        [str(TOOLKIT), "ingest", str(csv), "--out", str(out), "--no-fit"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines()[-1] == f"wrote {out}"


# --- 3. tables in memory; 4. integer ids ----------------------------------------------------


def test_the_library_takes_a_dataframe_and_an_arrow_table(tmp_path):
    table = _small()
    from_file = ingest(_write(table, tmp_path / "log.parquet"), fit=False).to_frame()
    renamed = table.to_pandas().rename(columns={"final_position": "theta_end"})
    frame = toolkit.ingest(renamed, mapping={"final_position": "theta_end"}, fit=False)
    pd.testing.assert_frame_equal(frame.to_frame(), from_file)
    assert frame.metadata["files"][0]["name"] == "<DataFrame>"
    arrow = toolkit.ingest(table, fit=False)
    pd.testing.assert_frame_equal(arrow.to_frame(), from_file)
    assert arrow.metadata["files"][0]["name"] == "<Arrow table>"
    assert len(arrow.metadata["files"][0]["sha256"]) == 64


def test_messages_about_a_table_in_memory_name_it(tmp_path):
    frame = _small().to_pandas()
    frame.loc[7, "experiment_id"] = frame.loc[1, "experiment_id"]
    with pytest.raises(DataError) as err:
        toolkit.ingest(frame, fit=False)
    assert str(err.value) == (
        "<DataFrame>, column 'experiment_id', row 7: duplicate experiment_id 'syn-0-000001' "
        "(first seen in <DataFrame> row 1)"
    )
    with pytest.raises(DataError) as err:
        toolkit.ingest(_small().drop_columns(["final_position"]), fit=False)
    assert str(err.value) == (
        "<Arrow table>: missing column: final_position; the table has: experiment_id, "
        "amplitude, duration, initial_position, torque, position, sample_period, rig; map it "
        "with mapping={'final_position': '<column>'}"
    )
    with pytest.raises(UsageError, match="not dict"):
        toolkit.ingest({"experiment_id": [1]})


def test_integer_experiment_ids_are_read_as_strings(tmp_path):
    table = _small()
    ids = pa.array(np.arange(100, 100 + table.num_rows))
    path = _write(_replace(table, "experiment_id", ids, "run"), tmp_path / "ints.parquet")
    exp = read_experiments(path, mapping={"experiment_id": "run"})
    assert exp.table.column("experiment_id").to_pylist()[:2] == ["100", "101"]
    frame = table.to_pandas().assign(experiment_id=np.arange(table.num_rows))
    assert toolkit.ingest(frame, fit=False).metadata["experiments"] == table.num_rows
    dup = np.arange(table.num_rows)
    dup[9] = 3
    out = tmp_path / "response.parquet"
    path = _write(_replace(table, "experiment_id", pa.array(dup)), tmp_path / "dup.parquet")
    assert _refused(_ingest(path, "--out", out), out) == (
        f"error: {path}, column 'experiment_id', row 9: duplicate experiment_id '3' (first seen "
        f"in {path} row 3)"
    )


# --- 5. missing columns ---------------------------------------------------------------------


def test_every_missing_column_at_once_with_the_map_line_to_copy(tmp_path):
    table = _small().select(
        ["experiment_id", "amplitude", "duration", "initial_position", "final_position"]
    )
    table = table.rename_columns(["run", "amp", "dur", "start", "end"])
    path = _write(table, tmp_path / "rig.parquet")
    out = tmp_path / "response.parquet"
    partial = ["--map", "amplitude=amp", "--map", "duration=dur", "--map", "initial_position=start"]
    assert _refused(_ingest(path, *partial, "--out", out), out) == (
        f"error: {path}: missing columns: experiment_id, final_position; the file has: run, amp, "
        "dur, start, end; map them with --map experiment_id=run --map final_position=end "
        "(guessed from the column names: check them)"
    )
    opaque = _write(table.rename_columns(["c1", "c2", "c3", "c4", "c5"]), tmp_path / "c.parquet")
    assert _refused(_ingest(opaque, "--out", out), out) == (
        f"error: {opaque}: missing columns: experiment_id, amplitude, duration, "
        "initial_position, final_position; the file has: c1, c2, c3, c4, c5; map them with "
        "--map experiment_id=<column> --map amplitude=<column> --map duration=<column> "
        "--map initial_position=<column> --map final_position=<column>"
    )
    both = ["--map", "experiment_id=run", "--map", "final_position=end"]
    result = _ingest(path, *partial, *both, "--out", out, "--no-fit")
    assert result.exit_code == 0, result.output


def test_a_unit_in_a_column_name_is_suggested_with_the_map(tmp_path):
    table = _small().rename_columns(
        ["experiment_id", "amplitude", "pulse_ms", "initial_position", "final_position",
         "torque", "position", "sample_period", "rig"]
    )  # fmt: skip
    path = _to_csv(table, tmp_path / "rig.csv")
    with pytest.raises(DataError) as err:
        read_experiments(path)
    assert str(err.value).endswith(
        "map it with --map duration=pulse_ms:ms (guessed from the column names: check them)"
    )


# --- 5b. durations in another unit, without a sample period to tell (issue 26) ----------------


def _unclocked(table: pa.Table) -> pa.Table:
    return _replace(table, "sample_period", pa.nulls(table.num_rows, pa.float64()))


def test_durations_in_ms_without_a_sample_period_are_refused_with_both_ways_out(tmp_path):
    """A log of 1 and 2 ms pulses logged as 1 and 2 was read as seconds: ingest printed "1000,
    2000 ms". Refused now, naming the rows; the unit, or a sample period, reads it."""
    table = _unclocked(_small())
    ms = table.column("duration").to_numpy() * 1000
    path = _write(_replace(table, "duration", ms), tmp_path / "log.parquet")
    out = tmp_path / "response.parquet"
    assert _refused(_ingest(path, "--out", out, "--no-fit"), out) == (
        f"error: {path}, column 'duration': durations of 0.5 s or more and no sample period to "
        "check them against (24 rows of 1 to 2 s: rows 0, 1, 2, 3, 4 and 19 more); a pulse "
        "from rest lasts milliseconds; if 'duration' is not in seconds, give its unit: --map "
        "duration=duration:ms; if they are seconds, give the sample period: toolkit ingest "
        "--sample-period SECONDS"
    )
    result = _ingest(path, "--map", "duration=duration:ms", "--out", out, "--no-fit")
    assert result.exit_code == 0, result.output
    assert "at 2 durations (1, 2 ms)" in result.output
    seconds = tmp_path / "seconds.parquet"  # they are seconds after all: the clock checks them
    result = _ingest(path, "--sample-period", "0.001", "--out", seconds, "--no-fit")
    assert result.exit_code == 0, result.output
    assert "at 2 durations (1000, 2000 ms)" in result.output
    note = "note: sample_period 0.001 s given (--sample-period) to the 24 rows that logged none"
    assert note in result.output.splitlines()
    assert set(read_response(seconds).to_frame()["sample_period"]) == {0.001}


def test_a_log_half_in_ms_is_refused_by_the_rows_on_the_other_scale(tmp_path):
    """Half a log in ms, half in s, at a sample period of 1 ms: 1 ms and 1000 ms are both whole
    numbers of periods, and the log was accepted silently."""
    table = _small()
    duration = table.column("duration").to_numpy().copy()
    duration[:8] *= 1000  # A = -9 N·m in ms
    path = _write(_replace(table, "duration", duration), tmp_path / "log.parquet")
    out = tmp_path / "response.parquet"
    line = _refused(_ingest(path, "--out", out), out)
    assert line.startswith(
        f"error: {path}, column 'duration': durations on two scales: 8 rows of 1 to 2 s (rows 0, "
        "1, 2, 3, 4 and 3 more) beside 16 rows of 0.001 to 0.002 s, their medians 1000 times "
        "apart"
    )
    assert line.endswith("(a log wholly in ms reads with --map duration=duration:ms)")


def test_a_sweep_of_durations_over_decades_is_one_scale(tmp_path):
    """The two-scales rule needs a gap of 10 times between neighbouring durations: a sweep
    doubling from 0.1 ms to 0.8 s (13 doublings, 8192 periods) passes."""
    table = _small()
    periods = 2 ** (np.arange(table.num_rows) % 14)
    table = _replace(table, "duration", periods * 1e-4)
    table = _replace(table, "sample_period", np.full(table.num_rows, 1e-4))
    exp = read_experiments(_write(table, tmp_path / "sweep.parquet"))
    assert exp.table.column("duration").to_numpy().max() == pytest.approx(0.8192)


def test_an_absurd_duration_is_refused_with_the_limit_even_at_a_sample_period(tmp_path):
    table = _small()
    duration = table.column("duration").to_numpy().copy()
    duration[3] = 1e6  # a million seconds, a whole number of 1 ms periods
    path = _write(_replace(table, "duration", duration), tmp_path / "log.parquet")
    out = tmp_path / "response.parquet"
    assert _refused(_ingest(path, "--out", out), out) == (
        f"error: {path}, column 'duration', row 3: duration 1e+06 s is beyond the longest pulse "
        "read, 10 s (MAX_DURATION); if 'duration' is not in seconds, give its unit: --map "
        "duration=duration:ms"
    )


def test_the_sample_period_given_to_ingest_is_the_one_design_uses(tmp_path):
    """The note said "design will need --sample-period" and ingest had no such option: it has one
    now, and the response carries the period to design; the pulse period given there, with no
    trajectory to check it against, is said to be unchecked."""
    path = _write(_unclocked(_small()), tmp_path / "bare.parquet")
    response = tmp_path / "response.parquet"
    result = _ingest(path, "--sample-period", "0.001", "--out", response, "--no-fit")
    assert result.exit_code == 0, result.output
    assert not any("no sample_period" in line for line in result.output.splitlines())
    controller = tmp_path / "controller.json"
    args = ["design", str(response), "--alpha", "0.8", "--range", "20", "--out", str(controller)]
    result = runner.invoke(app, [*args, "--pulse-period", "0.02", "--allow-few-repeats"])
    assert result.exit_code == 0, result.output
    assert "warning: pulse period 0.02 s given and not checked: the response table has no " in (
        result.output
    )
    document = json.loads(controller.read_text())
    assert document["sample_period"] == 0.001
    assert document["pulse_period_rule"]["checked"] is False
    bad = tmp_path / "bad.parquet"
    line = _refused(_ingest(path, "--sample-period", "-1", "--out", bad), bad)
    assert line == "error: sample_period must be a positive number [s], got -1.0"


# --- 6. what later stages will need; 7. the printed summary ---------------------------------


def test_a_log_without_periods_or_trajectories_says_what_design_will_need(tmp_path):
    table = _replace(_small(), "sample_period", pa.nulls(24, pa.float64()))
    out = tmp_path / "response.parquet"
    result = _ingest(_write(table, tmp_path / "bare.parquet"), "--out", out, "--no-fit")
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    note = (
        "no sample_period: give it with --sample-period SECONDS (to ingest, which checks the "
        "durations against it, or to design)"
    )
    assert f"note: {note}" in lines
    assert "note: no trajectories (position): design will need --pulse-period" in lines
    assert read_response(out).metadata["notes"] == [
        note,
        "no trajectories (position): design will need --pulse-period",
    ]


@pytest.fixture(scope="module")
def sample_outputs(tmp_path_factory) -> dict[str, str]:
    folder = tmp_path_factory.mktemp("sample")
    logs = [SAMPLE / "paper_campaign.parquet", SAMPLE / "fine_campaign.parquet"]
    outputs = {}
    for name, extra in (("short", []), ("verbose", ["--verbose"]), ("json", ["--json"])):
        result = _ingest(*logs, "--out", folder / f"{name}.parquet", *extra)
        assert result.exit_code == 0, result.output
        outputs[name] = result.stdout
    return outputs


def test_the_sample_data_prints_a_short_summary(sample_outputs):
    lines = sample_outputs["short"].splitlines()
    assert len(lines) <= 25, lines
    assert lines[:4] == [
        "read paper_campaign.parquet (4510 rows), fine_campaign.parquet (1360 rows)",
        "experiments: 5870 read, 5870 used",
        "550 pulse shapes; centre = midrange; bounds at 90% coverage, 90% confidence (window 2)",
        "  rectangular: 550 shapes at 11 durations (0 to 10 ms), amplitudes -20 to +20 N·m, "
        "10 to 20 repeats",
    ]
    assert any(line.startswith("xi = ") for line in lines)
    assert lines[-2:] == [
        "the statistics of every shape: --verbose; everything as JSON: --json",
        f"wrote {lines[-1].removeprefix('wrote ')}",
    ]


def test_verbose_prints_every_shape_and_json_stays_complete(sample_outputs):
    verbose = sample_outputs["verbose"].splitlines()
    assert len(verbose) > 550
    assert "duration 0 ms, rectangular (41 shapes)" in verbose
    doc = json.loads(sample_outputs["json"])
    assert len(doc["shapes"]) == 550 and {"shapes", "xi", "warnings", "metadata"} <= set(doc)


def test_blends_get_a_readable_label_and_keep_their_shape_id(tmp_path):
    table = _small()
    torque = [None] * table.num_rows
    amp, dur = table.column("amplitude").to_pylist(), table.column("duration").to_pylist()
    for r in (0, 1, 2):  # one blend, three repeats
        torque[r] = [20.0, 8.0]
        amp[r] = dur[r] = None
    torque[3] = [-20.0, -20.0, -0.384615, -0.384615, -0.384615]
    amp[3] = dur[3] = None
    table = _replace(table, "torque", pa.array(torque, pa.list_(pa.float64())))
    table = _replace(table, "amplitude", pa.array(amp, pa.float64()))
    table = _replace(table, "duration", pa.array(dur, pa.float64()))
    out = tmp_path / "response.parquet"
    result = _ingest(_write(table, tmp_path / "blends.parquet"), "--out", out, "--no-fit")
    assert result.exit_code == 0, result.output
    assert "  general (blends): 2 shapes of 2, 5 samples, 1 to 3 repeats, e.g." in result.output
    assert "    2 samples: 20, 8 N·m at 1 ms (n = 3)" in result.output
    assert "torque:" not in result.output
    verbose = _ingest(tmp_path / "blends.parquet", "--out", out, "--no-fit", "-v").output
    assert "  5 samples: -20 ×2, -0.3846 ×3 N·m at 1 ms " in verbose
    ids = read_response(out).to_frame().query("kind == 'general'")["shape_id"]
    assert all(i.startswith("torque:") and len(i) == len("torque:") + 16 for i in ids)
