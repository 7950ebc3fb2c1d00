"""The formats an experiments log comes in, each read into the contract's columns.

A Parquet file (told by its content, whatever its name), a CSV file (by its name, ``*.csv`` or
``*.tsv``: a header line, its delimiter, missing cells and list cells), or a table in memory:
one input's columns are renamed and converted by the column mapping (:mod:`toolkit.ingest.columns`),
checked and cast to the contract (:func:`toolkit.schemas.conform`). The experiment ids of a
Parquet file are read and checked on the background worker meanwhile. Part of the experiments
reader (:mod:`toolkit.ingest.experiments`).
"""

from __future__ import annotations

import codecs
import csv
import re
from concurrent.futures import Future
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from toolkit import background
from toolkit.artefacts import wrong_stage
from toolkit.errors import DataError
from toolkit.ingest.columns import _Mapping, _one_array, _renames, _to_schema_units
from toolkit.schemas import EXPERIMENTS_COLUMNS, Column, conform

__all__: list[str] = []


#: Label columns read dictionary-encoded: they repeat one value over many rows.
_LABEL_COLUMNS = ("rig",)


#: Suffixes of CSV files (anything else that is no Parquet file is refused).
_CSV_SUFFIXES = (".csv", ".tsv")


#: Cells a CSV reader reads as missing (null); ``nan`` is read as a number and refused as such.
_CSV_NULLS = ["", "NA", "N/A", "null", "NULL", "None"]


@dataclass(frozen=True)
class _Source:
    """One input: a file (Parquet or CSV, told apart by its content and name) or a table (given
    in memory, ``in_memory``, or cut out of a ROS bag)."""

    name: str
    path: Path | None = None
    table: pa.Table | None = None
    in_memory: bool = False


#: The experiment-id column of the contract, read apart from the others (see _read_one).
_ID_COLUMN = next(c for c in EXPERIMENTS_COLUMNS if c.name == "experiment_id")


_OTHER_COLUMNS = tuple(c for c in EXPERIMENTS_COLUMNS if c is not _ID_COLUMN)


_STRING_COLUMNS = tuple(c.name for c in EXPERIMENTS_COLUMNS if c.type == pa.string())


def _done(value: pa.Array) -> Future[pa.Array]:
    future: Future[pa.Array] = Future()
    future.set_result(value)
    return future


def _read_one(source: _Source, mapping: _Mapping) -> tuple[pa.Table, Future[pa.Array]]:
    """One input's columns, conformed and in the schema's units, but for the experiment ids,
    and a future of those.

    The ids of a Parquet file (strings: the slowest column to decode, needed only for the
    duplicate check and for messages) are read and checked on the background worker meanwhile.
    Their errors come first, as their column does in the contract.
    """
    if source.table is not None:
        return _read_table(source.table, mapping, source.name, in_memory=source.in_memory)
    path = source.path
    assert path is not None
    size = path.stat().st_size
    if size == 0:
        raise DataError("file is empty", file=source.name)
    with path.open("rb") as f:
        head = f.read(4096)
    if head[:4] == b"PAR1":
        return _read_parquet(path, mapping)
    if path.suffix.lower() in _CSV_SUFFIXES:
        return _read_table(_read_csv(path, head), mapping, source.name, from_text=True)
    other = wrong_stage(path, "ingest", ("experiments", "csv"))  # a controller table, ...
    if other is not None:
        raise other
    hint = ""
    try:  # the 4096 bytes read may end inside a character: not an error unless the file does
        codecs.getincrementaldecoder("utf-8")().decode(head, final=len(head) == size)
        hint = " (it holds text: a CSV file is read by its name, *.csv)"
    except UnicodeDecodeError:
        pass
    raise DataError(f"not a Parquet or CSV file{hint}", file=source.name)


def _one_line(err: Exception) -> str:
    """An Arrow error's text on one line (Arrow ends some with a newline, or splits them)."""
    return " ".join(str(err).split())


def _read_parquet(path: Path, mapping: _Mapping) -> tuple[pa.Table, Future[pa.Array]]:
    try:
        parquet = pq.ParquetFile(path)
        names = parquet.schema_arrow.names
    except UnicodeDecodeError:  # pyarrow decodes the names as it opens the file
        raise DataError("a column name is not UTF-8 text", file=str(path)) from None
    except (pa.ArrowException, OSError) as err:  # ArrowNotImplementedError too (INT(128) ...)
        raise DataError(f"not a readable Parquet file ({_one_line(err)})", file=str(path)) from None
    if parquet.metadata.num_rows == 0:
        raise DataError("file holds no experiments (0 rows)", file=str(path))
    rename = _renames(names, mapping, str(path), parquet.schema_arrow)
    canonical = [rename.get(n, n) for n in names]
    id_source = names[canonical.index(_ID_COLUMN.name)]
    ids = background.submit(_read_ids, path, id_source)
    try:
        # read as dictionaries: label columns of text (a nested one has no such leaf: KeyError)
        text = (pa.types.is_string, pa.types.is_large_string)
        labels = [
            n
            for n, t in zip(names, parquet.schema_arrow.types, strict=True)
            if rename.get(n, n) in _LABEL_COLUMNS and any(is_text(t) for is_text in text)
        ]
        others = [n for n in names if n != id_source]
        try:
            table = pq.ParquetFile(path, read_dictionary=labels).read(columns=others)
        except (pa.ArrowException, OSError) as err:
            raise DataError(
                f"not a readable Parquet file ({_one_line(err)})", file=str(path)
            ) from None
        table = table.rename_columns([rename.get(n, n) for n in table.column_names])
        return _conform_others(table, mapping, str(path)), ids
    except DataError:
        ids.result()  # an error in the ids comes first, as their column does
        raise


def _read_ids(path: Path, source: str) -> pa.Array:
    """The experiment ids of a file (column ``source``), checked, as one string array."""
    try:
        column = pq.ParquetFile(path).read(columns=[source]).column(0)
    except (pa.ArrowException, OSError) as err:
        raise DataError(f"not a readable Parquet file ({_one_line(err)})", file=str(path)) from None
    return _conform_ids(column, str(path))


def _conform_ids(column: pa.ChunkedArray, file: str) -> pa.Array:
    """Experiment ids checked as one string array; integer ids become their decimal strings."""
    column = _integers_as_strings(column)
    ids = _one_array(conform(pa.table({_ID_COLUMN.name: column}), (_ID_COLUMN,), file)[0])
    return ids.dictionary_decode() if pa.types.is_dictionary(ids.type) else ids


def _integers_as_strings(column: pa.ChunkedArray) -> pa.ChunkedArray:
    """A label column logged as integers (run numbers) as their decimal strings."""
    return column.cast(pa.string()) if pa.types.is_integer(column.type) else column


def _conform_others(table: pa.Table, mapping: _Mapping, file: str) -> pa.Table:
    """The columns but the ids, checked and cast to the contract, in the schema's units."""
    for name in _STRING_COLUMNS:
        if name in table.column_names and name != _ID_COLUMN.name:
            i = table.column_names.index(name)
            table = table.set_column(i, name, _integers_as_strings(table.column(i)))
    table = conform(table, _OTHER_COLUMNS, file)
    row = _null_inside(table, "torque")
    if row is not None:
        raise DataError(
            "a null sample inside the torque samples", file=file, column="torque", row=row
        )
    row = _null_inside(table, "position")
    if row is not None:
        raise DataError(
            "a null sample inside the position record", file=file, column="position", row=row
        )
    return _to_schema_units(table, mapping)


def _null_inside(table: pa.Table, name: str) -> int | None:
    """The first row whose list in column ``name`` holds a null element (None: no such row).

    A null list is a missing record and allowed; a null inside one is a sample not logged.
    """
    if name not in table.column_names:
        return None
    lists = _one_array(table.column(name))  # one chunk: conform joins a list column's chunks
    values = lists.flatten()  # the elements of the lists but the null ones, in order
    if not values.null_count:
        return None
    first = int(np.flatnonzero(values.is_null().to_numpy(zero_copy_only=False))[0])
    ends = np.cumsum(pc.list_value_length(lists).fill_null(0).to_numpy())
    return int(np.searchsorted(ends, first, side="right"))


def _read_table(
    raw: pa.Table,
    mapping: _Mapping,
    file: str,
    *,
    from_text: bool = False,
    in_memory: bool = False,
) -> tuple[pa.Table, Future[pa.Array]]:
    """A table read whole (CSV, or given in memory): its columns and its ids (ready)."""
    if raw.num_rows == 0:
        raise DataError("file holds no experiments (0 rows)", file=file)
    names = raw.column_names
    rename = _renames(names, mapping, file, raw.schema, in_memory=in_memory)
    table = raw.rename_columns([rename.get(n, n) for n in names])
    ids = _conform_ids(table.column(_ID_COLUMN.name), file)
    table = table.drop_columns([_ID_COLUMN.name])
    if from_text:
        table = _typed(table, file)
    return _conform_others(table, mapping, file), _done(ids)


def _read_csv(path: Path, head: bytes) -> pa.Table:
    """A CSV file, every column as strings: the header names the columns (spaces around a
    name are dropped), the delimiter is the header's (``,``, ``;`` or tab)."""
    # The header line ends at the first line end: \n, \r\n, or \r alone (an old Mac's).
    first = re.split(rb"[\r\n]", head, maxsplit=1)[0]
    if len(first) == len(head) and len(head) == 4096:
        with path.open("rb") as f:
            first = re.split(rb"[\r\n]", f.readline(), maxsplit=1)[0]
    try:
        line = first.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise DataError(
            "not a readable CSV file (its header is not UTF-8 text)", file=str(path)
        ) from None
    if not line.strip():
        raise DataError("file holds no experiments (no header line)", file=str(path))
    delimiter = max((",", ";", "\t"), key=lambda d: len(next(csv.reader([line], delimiter=d))))
    names = [n.strip() for n in next(csv.reader([line], delimiter=delimiter))]
    duplicated = sorted({n for n in names if names.count(n) > 1})
    if duplicated:
        raise DataError(
            "the file has two columns of this name", file=str(path), column=duplicated[0]
        )
    try:
        return pacsv.read_csv(
            path,
            read_options=pacsv.ReadOptions(column_names=names, skip_rows=1),
            parse_options=pacsv.ParseOptions(delimiter=delimiter),
            convert_options=pacsv.ConvertOptions(
                column_types=dict.fromkeys(names, pa.string()),
                null_values=_CSV_NULLS,
                strings_can_be_null=True,
            ),
        )
    except pa.ArrowInvalid as err:
        row = _csv_bad_row(path, delimiter, len(names))
        text = _one_line(err).removeprefix("CSV parse error: ")
        raise DataError(f"not a readable CSV file ({text})", file=str(path), row=row) from None


def _csv_bad_row(path: Path, delimiter: str, width: int) -> int | None:
    """The data row (from 0, empty lines skipped) whose number of cells is not the header's."""
    try:
        with path.open(encoding="utf-8-sig", newline="") as f:
            rows = (r for r in csv.reader(f, delimiter=delimiter) if r)
            next(rows, None)
            for i, cells in enumerate(rows):
                if len(cells) != width:
                    return i
    except (UnicodeDecodeError, csv.Error):
        return None
    return None


#: A list cell of a CSV file: numbers separated by spaces, commas or semicolons, in brackets or not.
_LIST_CELL = "numbers separated by spaces, ',' or ';', e.g. \"0 2 5 7\" or \"[0, 2, 5, 7]\""


def _typed(table: pa.Table, file: str) -> pa.Table:
    """The contract's columns of a table of strings (a CSV file's) as numbers and lists.

    A number that does not parse names its row; integer columns given as ``12.0`` are left to
    :func:`toolkit.schemas.conform`, which refuses fractions. A list cell holds numbers
    separated by spaces, commas or semicolons, optionally in brackets (``0 2 5 7``,
    ``[0, 2, 5, 7]``); an empty cell is null, ``[]`` an empty list.
    """
    columns = {c.name: c for c in _OTHER_COLUMNS}
    for i, name in enumerate(table.column_names):
        column = columns.get(name)
        if column is None or column.type == pa.string():
            continue
        text = pc.utf8_trim_whitespace(table.column(i).combine_chunks())
        text = pc.if_else(pc.equal(text, ""), pa.scalar(None, pa.string()), text)
        if pa.types.is_list(column.type):
            typed = _parse_lists(text, column, file)
        else:
            typed = _parse_numbers(text, column.type, name, file)
        table = table.set_column(i, name, typed)
    return table


def _parse_numbers(text: pa.Array, type_: pa.DataType, name: str, file: str) -> pa.Array:
    """Strings as numbers of ``type_`` (an integer column falls back to float, for ``12.0``)."""
    for target in (type_, pa.float64()):
        try:
            return pc.cast(text, target)
        except pa.ArrowInvalid:
            continue
    for row, value in enumerate(text.to_pylist()):
        if value is not None and not _is_number(value):
            raise DataError(f"value {value!r} is not a number", file=file, column=name, row=row)
    raise DataError("values are not numbers", file=file, column=name)  # pragma: no cover


def _is_number(text: str) -> bool:
    """Whether Arrow reads the text as a number (Python's ``float`` also takes ``1_000``)."""
    try:
        pc.cast(pa.array([text], pa.string()), pa.float64())
    except pa.ArrowInvalid:
        return False
    return True


def _parse_lists(text: pa.Array, column: Column, file: str) -> pa.Array:
    """List cells (see :func:`_typed`) as a list array of the contract's element type."""
    inner = pc.replace_substring_regex(text, r"^\[(.*)\]$", r"\1")
    parts = pc.split_pattern_regex(pc.utf8_trim_whitespace(inner), r"[\s,;]+")
    flat = parts.flatten()
    parents = pc.list_parent_indices(parts).to_numpy()
    keep = pc.not_equal(flat, "").to_numpy(zero_copy_only=False)
    counts = np.bincount(parents[keep], minlength=len(text))
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int32)
    cells = flat.filter(pa.array(keep))
    try:
        values = pc.cast(cells, column.type.value_type)
    except pa.ArrowInvalid:  # counts written 12.0 are left to conform; anything else is refused
        values = None
    try:
        values = pc.cast(cells, pa.float64()) if values is None else values
    except pa.ArrowInvalid:
        for index, value in enumerate(cells.to_pylist()):
            if not _is_number(value):
                row = int(parents[np.flatnonzero(keep)[index]])
                raise DataError(
                    f"cell {text[row].as_py()!r} is not a list of numbers: write {_LIST_CELL}",
                    file=file,
                    column=column.name,
                    row=row,
                ) from None
        raise
    mask = text.is_null() if text.null_count else None
    return pa.ListArray.from_arrays(pa.array(offsets), values, mask=mask)
