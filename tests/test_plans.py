"""Tests of toolkit.plans: the plan artefact, hand-written plans and bad ones."""

from __future__ import annotations

import math
import re
import warnings
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from tests.toy import PERIOD
from toolkit.errors import DataError, MissingFileError
from toolkit.plans import read_plan


def _write(tmp_path: Path, columns: dict) -> Path:
    path = tmp_path / "plan.parquet"
    pq.write_table(pa.table(columns), path)
    return path


def test_hand_written_plans_and_bad_plans(tmp_path: Path) -> None:
    ok = _write(
        tmp_path,
        {
            "amplitude": [8.0, None],
            "duration": [0.003, None],
            "torque": [None, [1.0, 2.0]],
            "sample_period": [None, PERIOD],
            "repeats": [10, 5],
        },
    )
    plan = read_plan(ok)
    assert plan.metadata == {} and len(plan) == 2
    no_repeats = read_plan(_write(tmp_path, {"amplitude": [8.0], "duration": [0.003]}))
    assert no_repeats.frame["repeats"].isna().all()  # the campaign's default applies
    assert math.isnan(plan.frame.at[1, "amplitude"]) and list(plan.frame.at[1, "torque"]) == [1, 2]
    cases = [
        ({"amplitude": [None], "duration": [None], "repeats": [3]}, "torque"),
        ({"torque": [[1.0]], "repeats": [3]}, "sample_period"),
        ({"amplitude": [8.0], "duration": [0.003], "repeats": [0]}, "repeats"),
        ({"amplitude": ["x"], "duration": [0.003], "repeats": [1]}, "amplitude"),
    ]
    for columns, column in cases:
        with pytest.raises(DataError) as err:
            read_plan(_write(tmp_path, columns))
        assert err.value.column == column
    text = tmp_path / "text.parquet"
    text.write_text("no")
    with pytest.raises(DataError, match="not a Parquet file"):
        read_plan(text)


def test_a_missing_plan_is_a_missing_file(tmp_path: Path) -> None:
    with pytest.raises(MissingFileError, match="no such file") as err:
        read_plan(tmp_path / "absent.parquet")
    assert isinstance(err.value, FileNotFoundError) and err.value.exit_code == 2


# --- found by fuzzing (fuzz/corpus/plan/regress-*) ----------------------------------------------
FUZZ_PLANS = Path(__file__).resolve().parents[1] / "fuzz" / "corpus" / "plan"


@pytest.mark.parametrize(
    ("metadata", "message"),
    [
        (b"{", "the 'toolkit.plan' metadata is not JSON (Expecting property name"),  # a traceback
        (b"\xff", "the 'toolkit.plan' metadata is not JSON ('utf-8' codec can't decode"),
        (b"[]", "the 'toolkit.plan' metadata is not a JSON object"),
    ],
)
def test_metadata_that_is_not_a_json_object_is_a_data_error(
    tmp_path: Path, metadata: bytes, message: str
) -> None:
    table = pa.table({"amplitude": [8.0], "duration": [0.003], "repeats": [2]})
    path = tmp_path / "plan.parquet"
    pq.write_table(table.replace_schema_metadata({b"toolkit.plan": metadata}), path)
    with pytest.raises(DataError) as err:
        read_plan(path)
    assert str(err.value).startswith(f"{path}: {message}")


def test_repeats_up_to_int64_max_beside_a_null_are_read_exactly(tmp_path: Path) -> None:
    """Through pandas' float64 (for the null), 2**63 - 1 raised 'cannot safely cast'."""
    path = _write(tmp_path, {"amplitude": [8.0, 9.0], "duration": [0.003] * 2})
    table = pq.read_table(path).append_column("repeats", pa.array([2**63 - 1, None]))
    pq.write_table(table, path)
    assert read_plan(path).frame["repeats"].tolist() == [2**63 - 1, pd.NA]


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("regress-column-name-not-utf8.parquet", "a column name is not UTF-8 text"),
        ("regress-int128-column.parquet", "not a Parquet file (Integers with more than 64 bits"),
    ],
)
def test_parquet_that_pyarrow_reads_only_in_part_is_a_data_error(name: str, message: str) -> None:
    """A column name of bytes that are not UTF-8 (UnicodeDecodeError) and Parquet's INT(128)
    (ArrowNotImplementedError): fuzzer-made files, kept in the corpus."""
    with pytest.raises(DataError, match=re.escape(message)):
        read_plan(FUZZ_PLANS / name)


def test_both_forms_of_a_pulse_of_an_overflowing_length_differ_without_warnings(
    tmp_path: Path,
) -> None:
    """2 samples * 1e308 s overflowed in numpy (a RuntimeWarning on stderr beside the error)."""
    columns = {
        "amplitude": [1.0],
        "duration": [0.002],
        "torque": pa.array([[1.0, 1.0]], pa.list_(pa.float64())),
        "sample_period": [1e308],
        "repeats": [1],
    }
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(DataError, match="describe different pulses") as err:
            read_plan(_write(tmp_path, columns))
    assert (err.value.column, err.value.row) == ("torque", 0)


def test_a_json_plan_needs_the_sample_period_of_its_rectangular_pulses() -> None:
    """Found with the runner work: a campaign started without logs gave a {plan_json} runner
    (the ROS 1 export's) a ValueError traceback from round(NaN); now one line naming the fix,
    and the identification plan carries a sample period given to the campaign."""
    from toolkit.campaign import identification_plan
    from toolkit.errors import UsageError

    with pytest.raises(UsageError, match="--sample-period"):
        identification_plan(repeats=1).to_json()
    shapes = identification_plan(repeats=1, sample_period=0.001).to_json()["shapes"]
    long = next(s for s in shapes if s["duration"] == pytest.approx(0.01) and s["amplitude"])
    assert len(long["samples"]) == 10 and long["sample_period"] == 0.001
