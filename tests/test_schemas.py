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
    Column,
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


def _three_rows(position: pa.Array) -> pa.Table:
    """Three rectangular pulses of 1 N·m, 1 ms with the position records given."""
    return pa.table(
        {
            "experiment_id": ["a", "b", "c"],
            "amplitude": [1.0, 1.0, 1.0],
            "duration": [0.001] * 3,
            "initial_position": [0, 0, 0],
            "final_position": [1, 1, 3],
            "position": position,
            "sample_period": [0.001] * 3,
        }
    )


def test_conform_names_row_of_a_fraction_in_a_list():
    table = _three_rows(pa.array([[0.0, 1.0], None, [0.0, 0.5]]))
    with pytest.raises(DataError) as err:
        conform(table, EXPERIMENTS_COLUMNS, "f.parquet")
    assert (err.value.file, err.value.column, err.value.row) == ("f.parquet", "position", 2)
    assert "fraction" in str(err.value)


def _with_hidden_values(values: list[float]) -> pa.ListArray:
    """[values[0:2], null, values[4:5]]: the null slot keeps values[2:4] under it, as Arrow
    allows (a table built in memory; Parquet writes a null slot empty)."""
    offsets = pa.array([0, 2, 4, 5], pa.int32())
    return pa.ListArray.from_arrays(offsets, pa.array(values), mask=pa.array([False, True, False]))


def test_conform_reads_a_list_whose_null_slot_holds_values():
    table = _three_rows(_with_hidden_values([0.0, 1.0, 99.0, 98.0, 3.0]))
    out = conform(table, EXPERIMENTS_COLUMNS, "f.parquet")
    assert out.column("position").to_pylist() == [[0, 1], None, [3]]
    bad = _three_rows(_with_hidden_values([0.0, 1.0, 99.0, 98.0, 3.5]))
    with pytest.raises(DataError) as err:  # the fraction is in row 2, not the null row 1
        conform(bad, EXPERIMENTS_COLUMNS, "f.parquet")
    assert (err.value.column, err.value.row) == ("position", 2)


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


# --- found by fuzzing (fuzz/corpus/experiments/regress-*) -------------------------------------
def _experiments(**columns: pa.Array) -> pa.Table:
    base = {
        "experiment_id": pa.array(["a", "b"]),
        "amplitude": pa.array([10.0, 12.0]),
        "duration": pa.array([0.003, 0.003]),
        "initial_position": pa.array([100, 200]),
        "final_position": pa.array([90, 180]),
    }
    return pa.table({**base, **columns})


def test_conform_rounds_integers_beyond_2_53_into_a_float_column():
    """uint64 2**63 as an amplitude: Arrow's safe cast to float64 raised ArrowInvalid."""
    table = _experiments(amplitude=pa.array([2**63, 2**53 + 1], pa.uint64()))
    out = conform(table, EXPERIMENTS_COLUMNS, "f.parquet")
    assert out.column("amplitude").to_pylist() == [2.0**63, 2.0**53]


@pytest.mark.parametrize(
    ("values", "shown"),
    [
        (pa.array([200, 2**64 - 15], pa.uint64()), "18446744073709551601"),  # ArrowInvalid before
        (pa.array([200.0, 1e300]), "1e+300"),  # cast to INT64_MIN with a RuntimeWarning before
        (pa.array([200.0, 2.0**63]), "9.223372036854776e+18"),
    ],
)
def test_conform_refuses_counts_beyond_int64(values: pa.Array, shown: str) -> None:
    table = _experiments(initial_position=values)
    with pytest.raises(DataError) as err:
        conform(table, EXPERIMENTS_COLUMNS, "f.parquet")
    assert (err.value.column, err.value.row) == ("initial_position", 1)
    assert str(err.value).endswith(f"value {shown} is beyond the int64 range of counts")


def test_conform_keeps_the_int64_extremes_as_counts():
    table = _experiments(
        initial_position=pa.array([2**63 - 1, 0], pa.uint64()),
        final_position=pa.array([-(2.0**63), 1.0]),
    )
    out = conform(table, EXPERIMENTS_COLUMNS, "f.parquet")
    assert out.column("initial_position").to_pylist() == [2**63 - 1, 0]
    assert out.column("final_position").to_pylist() == [-(2**63), 1]


def test_conform_refuses_values_beyond_a_narrow_integer_column():
    """A response's direction (int8) of 8388609: Arrow's cast raised ArrowInvalid."""
    from toolkit.schemas import Column

    table = pa.table({"direction": pa.array([1, None, 8388609])})
    with pytest.raises(DataError) as err:
        conform(table, (Column("direction", pa.int8(), None, True, True),), "r.parquet")
    assert (err.value.column, err.value.row) == ("direction", 2)
    assert str(err.value).endswith("value 8388609 is beyond the range of int8 (-128 to 127)")
    out = conform(table.slice(0, 2), (Column("direction", pa.int8(), None, True, True),), "r")
    assert out.column("direction").type == pa.int8()
    assert out.column("direction").to_pylist() == [1, None]


def test_conform_names_the_row_of_a_string_that_is_not_utf8(tmp_path):
    """Parquet stores strings as bytes and pyarrow decodes them only when asked (a fuzz finding:
    a traceback at the duplicate-id check); conform names the row, plain or dictionary-encoded."""
    import pyarrow.parquet as pq

    ids = pa.array([b"a", b"b", b"\x8a\x00", b"d"], pa.binary())
    path = tmp_path / "ids.parquet"
    pq.write_table(pa.table({"id": ids.cast(pa.string(), safe=False)}), path)
    read = pq.read_table(path)
    column = Column("id", pa.string(), None, True, False)
    with pytest.raises(DataError, match=r"column 'id', row 2: a value that is not UTF-8 text"):
        conform(read, (column,), "ids.parquet")
    words = pa.array([b"x", b"\x8a\x00"], pa.binary()).cast(pa.string(), safe=False)
    labels = pa.DictionaryArray.from_arrays(pa.array([0, 0, 1, 1], pa.int32()), words)
    encoded = pa.table({"id": labels})  # the bad entry first used by row 2
    with pytest.raises(DataError, match=r"column 'id', row 2: a value that is not UTF-8 text"):
        conform(encoded, (column,), "ids.parquet")
    fine = pa.table({"id": pa.array(["a", None, "é"])})
    labels = (Column("id", pa.string(), None, True, True),)
    assert conform(fine, labels, "f").column(0).to_pylist() == ["a", None, "é"]
