"""Arrow schemas of the toolkit's tables (experiments, response, plan), and their validation.

The documented schemas live in ``schemas/*.schema.json`` (columns, types, units, nullability,
meaning); the Arrow schemas below are the same contracts in code, and ``tests/test_schemas.py``
checks that the two agree. The plan's contract (``toolkit plan``, ``toolkit simulate --plan``, a
rig's runner) is here too; :mod:`toolkit.plans` reads and writes it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from toolkit.errors import DataError

__all__ = [
    "EXPERIMENTS",
    "EXPERIMENTS_COLUMNS",
    "EXPERIMENTS_VERSION",
    "PLAN",
    "PLAN_COLUMNS",
    "PLAN_VERSION",
    "RESPONSE",
    "RESPONSE_COLUMNS",
    "RESPONSE_VERSION",
    "SCHEMA_DIR",
    "Column",
    "arrow_schema",
    "conform",
    "load_schema_file",
    "type_name",
]

#: The documented schemas, shipped inside the package (``schemas/`` in the repository links here).
SCHEMA_DIR = Path(__file__).resolve().parent / "schema_files"

EXPERIMENTS_VERSION = 1
RESPONSE_VERSION = 1
PLAN_VERSION = 1


@dataclass(frozen=True)
class Column:
    """One column of a table contract.

    Parameters
    ----------
    name : str
        The column's name.
    type : pyarrow.DataType
        Its canonical Arrow type.
    unit : str or None
        Its unit (``N·m``, ``s``, ``counts``), None for labels and counts of things.
    required : bool
        The column must be present.
    nullable : bool
        Its values may be null.
    """

    name: str
    type: pa.DataType
    unit: str | None
    required: bool
    nullable: bool


EXPERIMENTS_COLUMNS: tuple[Column, ...] = (
    Column("experiment_id", pa.string(), None, True, False),
    Column("amplitude", pa.float64(), "N·m", True, True),
    Column("duration", pa.float64(), "s", True, True),
    Column("initial_position", pa.int64(), "counts", True, False),
    Column("final_position", pa.int64(), "counts", True, True),
    Column("torque", pa.list_(pa.float64()), "N·m", False, True),
    Column("position", pa.list_(pa.int64()), "counts", False, True),
    Column("sample_period", pa.float64(), "s", False, True),
    Column("rig", pa.string(), None, False, True),
)

RESPONSE_COLUMNS: tuple[Column, ...] = (
    Column("shape_id", pa.string(), None, True, False),
    Column("kind", pa.string(), None, True, False),
    Column("amplitude", pa.float64(), "N·m", True, True),
    Column("duration", pa.float64(), "s", True, False),
    Column("sample_period", pa.float64(), "s", True, True),
    Column("torque", pa.list_(pa.float64()), "N·m", True, True),
    Column("direction", pa.int8(), None, True, False),
    Column("n", pa.int64(), None, True, False),
    Column("centre", pa.float64(), "counts", True, False),
    Column("min", pa.int64(), "counts", True, False),
    Column("max", pa.int64(), "counts", True, False),
    Column("scatter", pa.float64(), "counts", True, False),
    Column("relative_scatter", pa.float64(), None, True, True),
    Column("lower", pa.float64(), "counts", True, True),
    Column("upper", pa.float64(), "counts", True, True),
    Column("fit_centre", pa.float64(), "counts", True, True),
    Column("fit_lower", pa.float64(), "counts", True, True),
    Column("fit_upper", pa.float64(), "counts", True, True),
    Column("settling_time", pa.float64(), "s", True, True),
)


PLAN_COLUMNS: tuple[Column, ...] = (
    Column("amplitude", pa.float64(), "N·m", False, True),
    Column("duration", pa.float64(), "s", False, True),
    Column("torque", pa.list_(pa.float64()), "N·m", False, True),
    Column("sample_period", pa.float64(), "s", False, True),
    Column("repeats", pa.int64(), None, False, True),
)


def arrow_schema(columns: tuple[Column, ...]) -> pa.Schema:
    """The Arrow schema of a table contract, with each field's unit in its metadata.

    Parameters
    ----------
    columns : tuple of Column
        The contract.

    Returns
    -------
    pyarrow.Schema
    """
    return pa.schema(
        [
            pa.field(c.name, c.type, nullable=c.nullable, metadata={"unit": c.unit or ""})
            for c in columns
        ]
    )


EXPERIMENTS = arrow_schema(EXPERIMENTS_COLUMNS)
RESPONSE = arrow_schema(RESPONSE_COLUMNS)
PLAN = arrow_schema(PLAN_COLUMNS)


def load_schema_file(name: str) -> dict:
    """Read the documented schema ``schemas/<name>.schema.json``.

    Parameters
    ----------
    name : str
        ``experiments``, ``response`` or ``controller``.

    Returns
    -------
    dict
        The parsed JSON Schema.
    """
    return json.loads((SCHEMA_DIR / f"{name}.schema.json").read_text(encoding="utf-8"))


def _type_name(t: pa.DataType) -> str:
    if pa.types.is_list(t) or pa.types.is_large_list(t):
        return f"list<{_type_name(t.value_type)}>"
    if pa.types.is_string(t) or pa.types.is_large_string(t) or pa.types.is_string_view(t):
        return "string"
    if pa.types.is_floating(t):
        return f"float{t.bit_width}"
    return str(t)


def type_name(t: pa.DataType) -> str:
    """The schema files' name of an Arrow type (``float64``, ``list<int64>``, ...).

    Parameters
    ----------
    t : pyarrow.DataType
        The type.

    Returns
    -------
    str
    """
    return _type_name(t)


def _first_row(mask: pa.Array | np.ndarray) -> int:
    """Index of the first true element of a boolean mask."""
    arr = mask.to_numpy(zero_copy_only=False) if isinstance(mask, pa.Array) else mask
    return int(np.flatnonzero(arr)[0])


def _cast_integral(col: pa.ChunkedArray, name: str, file: str) -> pa.ChunkedArray:
    """Cast a numeric column to int64, refusing fractions, NaN and infinities."""
    t = col.type
    if pa.types.is_integer(t):
        if pa.types.is_unsigned_integer(t) and t.bit_width == 64:
            big = pc.fill_null(pc.greater(col, pa.scalar(2**63 - 1, t)), False).combine_chunks()
            if pc.any(big).as_py():
                row = _first_row(big)
                raise DataError(
                    f"value {col[row].as_py()} is beyond the int64 range of counts",
                    file=file,
                    column=name,
                    row=row,
                )
        return col.cast(pa.int64())
    if pa.types.is_floating(t):
        values = col.to_numpy()  # nulls become NaN
        valid = ~np.asarray(col.is_null().to_numpy(zero_copy_only=False))
        bad = valid & ~np.isfinite(values)
        if bad.any():
            raise DataError(
                f"value {values[_first_row(bad)]} is not a finite integer count",
                file=file,
                column=name,
                row=_first_row(bad),
            )
        big = valid & ~((values >= -(2.0**63)) & (values < 2.0**63))  # int64's range
        if big.any():
            raise DataError(
                f"value {values[_first_row(big)]} is beyond the int64 range of counts",
                file=file,
                column=name,
                row=_first_row(big),
            )
        frac = valid & (np.floor(values) != values)
        if frac.any():
            row = _first_row(frac)
            raise DataError(
                f"value {float(values[row])!r} has a fraction; positions are integer encoder "
                "counts",
                file=file,
                column=name,
                row=row,
            )
        return pa.chunked_array(
            [pa.array(np.where(valid, values, 0).astype(np.int64), mask=~valid)]
        )
    raise DataError(f"type {_type_name(t)} is not an integer count", file=file, column=name)


def _narrowed(col: pa.ChunkedArray, column: Column, file: str) -> pa.ChunkedArray:
    """An int64 column cast to the contract's integer type, refusing values beyond its range."""
    if column.type == pa.int64():
        return col
    info = np.iinfo(column.type.to_pandas_dtype())
    out = pc.or_(pc.less(col, info.min), pc.greater(col, info.max))
    out = pc.fill_null(out, False).combine_chunks()
    if pc.any(out).as_py():
        row = _first_row(out)
        raise DataError(
            f"value {col[row].as_py()} is beyond the range of {column.type} "
            f"({info.min} to {info.max})",
            file=file,
            column=column.name,
            row=row,
        )
    return col.cast(column.type)


def _cast_float(col: pa.ChunkedArray, name: str, file: str) -> pa.ChunkedArray:
    """Cast a numeric column to float64, refusing NaN and infinities."""
    t = col.type
    if not (pa.types.is_floating(t) or pa.types.is_integer(t) or pa.types.is_null(t)):
        raise DataError(f"type {_type_name(t)} is not a number", file=file, column=name)
    # Integers beyond 2**53 have no exact float64: rounded to the nearest, as a CSV number is.
    col = col.cast(pa.float64(), safe=not pa.types.is_integer(t))
    if col.null_count == 0 and all(np.isfinite(c.to_numpy()).all() for c in col.chunks):
        return col  # the common case, checked without Arrow's intermediate arrays
    bad = pc.invert(pc.is_finite(col)).combine_chunks()
    bad = pc.fill_null(bad, False)
    if pc.any(bad).as_py():
        row = _first_row(bad)
        raise DataError(f"value {col[row].as_py()} is not finite", file=file, column=name, row=row)
    return col


def _cast_list(col: pa.ChunkedArray, column: Column, file: str) -> pa.ChunkedArray:
    """Cast a list column to the contract's list type, checking every element."""
    t = col.type
    if pa.types.is_null(t):
        return pa.chunked_array([pa.nulls(len(col), column.type)])
    if not (pa.types.is_list(t) or pa.types.is_large_list(t)):
        raise DataError(f"type {_type_name(t)} is not a list", file=file, column=column.name)
    col = col.combine_chunks()
    # flatten() leaves out what lies under a null slot (Arrow lets a null list keep values), so
    # the offsets are rebuilt from the lengths, a null slot holding none.
    lengths = pc.list_value_length(col).fill_null(0).to_numpy().astype(np.int64)
    flat = pa.chunked_array([col.flatten()])
    cast = _cast_integral if column.type.value_type == pa.int64() else _cast_float
    try:
        values = cast(flat, column.name, file).combine_chunks()
    except DataError as err:
        raise DataError(
            err.message, file=file, column=column.name, row=_parent_row(lengths, err.row)
        ) from None
    offsets = pa.array(np.concatenate([[0], np.cumsum(lengths)]), pa.int32())
    mask = col.is_null() if col.null_count else None
    return pa.chunked_array([pa.ListArray.from_arrays(offsets, values, mask=mask)])


def _parent_row(lengths: np.ndarray, flat_index: int | None) -> int | None:
    """Row of a list column, its rows of ``lengths`` elements, that holds flattened element
    ``flat_index``."""
    if flat_index is None:
        return None
    return int(np.searchsorted(np.cumsum(lengths), flat_index, side="right"))


def _is_string(t: pa.DataType) -> bool:
    return pa.types.is_string(t) or pa.types.is_large_string(t) or pa.types.is_string_view(t)


def _cast_string(col: pa.ChunkedArray, name: str, file: str) -> pa.ChunkedArray:
    t = col.type
    if _is_string(t) or pa.types.is_null(t):
        _check_utf8(col, name, file)
        return col.cast(pa.string())
    if pa.types.is_dictionary(t) and _is_string(t.value_type):
        _check_utf8(col, name, file)
        return col  # a dictionary-encoded string column stays encoded (cheap for labels)
    raise DataError(f"type {_type_name(t)} is not a string", file=file, column=name)


def _check_utf8(col: pa.ChunkedArray, name: str, file: str) -> None:
    """Refuse a string value that is not UTF-8 (Parquet stores bytes; pyarrow decodes them only
    when a value is asked for), naming its row."""
    offset = 0
    for chunk in col.chunks:
        encoded = pa.types.is_dictionary(chunk.type)
        values = chunk.dictionary if encoded else chunk
        try:
            values.validate(full=True)
        except pa.ArrowInvalid:
            raw = values.cast(pa.large_binary()).to_pylist()
            bad = next(i for i, v in enumerate(raw) if v is not None and not _decodes(v))
            if encoded:  # the first row that uses the bad dictionary entry
                uses = pc.equal(chunk.indices, pa.scalar(bad, chunk.indices.type))
                bad = int(
                    np.flatnonzero(pc.fill_null(uses, False).to_numpy(zero_copy_only=False))[0]
                )
            raise DataError(
                "a value that is not UTF-8 text", file=file, column=name, row=offset + bad
            ) from None
        offset += len(chunk)


def _decodes(raw: bytes) -> bool:
    try:
        raw.decode("utf-8")
    except UnicodeDecodeError:
        return False
    return True


def conform(table: pa.Table, columns: tuple[Column, ...], file: str) -> pa.Table:
    """Check a table against a contract and cast it to the canonical Arrow schema.

    Missing optional columns are added as nulls; extra columns are dropped. Integer columns given
    as floats are accepted only when every value is a whole number. String columns read
    dictionary-encoded (labels such as ``rig``) stay dictionary-encoded.

    Parameters
    ----------
    table : pyarrow.Table
        The table as read.
    columns : tuple of Column
        The contract (``EXPERIMENTS_COLUMNS`` or ``RESPONSE_COLUMNS``).
    file : str
        Where the table came from, for error messages.

    Returns
    -------
    pyarrow.Table
        The table with the contract's columns in order, in their canonical types.

    Raises
    ------
    DataError
        Naming the file, the column and, where there is one, the row.
    """
    out = []
    for column in columns:
        if column.name not in table.column_names:
            if column.required:
                raise DataError("required column is missing", file=file, column=column.name)
            out.append(pa.chunked_array([pa.nulls(table.num_rows, column.type)]))
            continue
        col = table.column(column.name)
        if pa.types.is_list(column.type):
            col = _cast_list(col, column, file)
        elif column.type == pa.string():
            col = _cast_string(col, column.name, file)
        elif pa.types.is_integer(column.type):
            col = _narrowed(_cast_integral(col, column.name, file), column, file)
        else:
            col = _cast_float(col, column.name, file)
        if not column.nullable and col.null_count:
            row = _first_row(col.is_null().combine_chunks())
            raise DataError("value is missing (null)", file=file, column=column.name, row=row)
        out.append(col)
    schema = arrow_schema(columns)
    for i, col in enumerate(out):
        if pa.types.is_dictionary(col.type):
            schema = schema.set(i, schema.field(i).with_type(col.type))
    return pa.Table.from_arrays(out, schema=schema)
