"""The Arrow schemas in code agree with the documented schema files, and conform() casts."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pytest

from toolkit.errors import DataError
from toolkit.schemas import (
    EXPERIMENTS_COLUMNS,
    EXPERIMENTS_VERSION,
    RESPONSE_COLUMNS,
    RESPONSE_VERSION,
    conform,
    load_schema_file,
    type_name,
)


@pytest.mark.parametrize(
    ("name", "columns", "version"),
    [
        ("experiments", EXPERIMENTS_COLUMNS, EXPERIMENTS_VERSION),
        ("response", RESPONSE_COLUMNS, RESPONSE_VERSION),
    ],
)
def test_code_agrees_with_schema_file(name, columns, version):
    doc = load_schema_file(name)
    assert doc["name"] == name
    assert doc["version"] == version
    documented = [
        (c["name"], c["type"], c["unit"], c["required"], c["nullable"]) for c in doc["columns"]
    ]
    in_code = [(c.name, type_name(c.type), c.unit, c.required, c.nullable) for c in columns]
    assert documented == in_code
    assert all(c["description"].strip() for c in doc["columns"])


def test_conform_casts_whole_floats_and_adds_optional_columns():
    table = pa.table(
        {
            "experiment_id": ["a", "b"],
            "amplitude": pa.array([1, 2], pa.int32()),
            "duration": [0.001, 0.002],
            "initial_position": [10.0, 20.0],
            "final_position": pa.array([11, 25], pa.int32()),
            "extra": [1, 2],
        }
    )
    out = conform(table, EXPERIMENTS_COLUMNS, "f.parquet")
    assert out.column_names == [c.name for c in EXPERIMENTS_COLUMNS]
    assert out.column("initial_position").type == pa.int64()
    assert out.column("initial_position").to_pylist() == [10, 20]
    assert out.column("amplitude").type == pa.float64()
    assert out.column("torque").null_count == 2


def test_conform_names_row_of_a_fraction_in_a_list():
    table = pa.table(
        {
            "experiment_id": ["a", "b", "c"],
            "amplitude": [1.0, 1.0, 1.0],
            "duration": [0.001] * 3,
            "initial_position": [0, 0, 0],
            "final_position": [1, 1, 1],
            "position": pa.array([[0.0, 1.0], None, [0.0, 0.5]]),
            "sample_period": [0.001] * 3,
        }
    )
    with pytest.raises(DataError) as err:
        conform(table, EXPERIMENTS_COLUMNS, "f.parquet")
    assert (err.value.file, err.value.column, err.value.row) == ("f.parquet", "position", 2)
    assert "fraction" in str(err.value)


def test_conform_refuses_nan():
    table = pa.table(
        {
            "experiment_id": ["a", "b"],
            "amplitude": [1.0, np.nan],
            "duration": [0.001, 0.001],
            "initial_position": [0, 0],
            "final_position": [1, 1],
        }
    )
    with pytest.raises(DataError, match=r"f\.parquet, column 'amplitude', row 1: value nan"):
        conform(table, EXPERIMENTS_COLUMNS, "f.parquet")
