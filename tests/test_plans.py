"""Tests of toolkit.plans: the plan artefact, hand-written plans and bad ones."""

from __future__ import annotations

import math
from pathlib import Path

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
