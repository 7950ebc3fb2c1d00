"""The one reader of the experiments artefact: validation and the steady state per experiment.

Experiment logs are Parquet or CSV files, directories of them, or tables in memory, one row per
pulse applied from rest (``schemas/experiments.schema.json``); a column mapping renames a rig's
columns and converts their units (``duration=pulse_ms:ms``). :func:`read_experiments` checks every
column and row of the contract, naming the file, the column and the row of the first violation
(every missing column at once), and computes each
experiment's steady-state displacement (from its position record where it logged one; an
experiment not at rest by the end of its record is excluded and reported). Nothing here assumes a
sign convention.
"""

from __future__ import annotations

import codecs
import csv
import os
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import Future
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from toolkit import background
from toolkit.artefacts import WrongArtefactError, table_kind, wrong_stage
from toolkit.errors import DataError, MissingFileError, UsageError
from toolkit.ingest.bags import BagOptions, is_bag, read_bag
from toolkit.io import content_sha256, data_sha256
from toolkit.schemas import EXPERIMENTS_COLUMNS, Column, arrow_schema, conform

__all__ = [
    "AMPLITUDE_DECIMALS",
    "DURATION_DECIMALS",
    "IN_MEMORY_FRAME",
    "IN_MEMORY_TABLE",
    "SETTLE_WINDOW",
    "UNITS",
    "Experiments",
    "SourceFile",
    "parse_mapping",
    "read_experiments",
]

#: Rectangular pulses match when their amplitudes agree to this many decimals [N·m].
AMPLITUDE_DECIMALS = 6
#: ... and their durations to this many decimals [s] (0.1 µs).
DURATION_DECIMALS = 7
#: Label columns read dictionary-encoded: they repeat one value over many rows.
_LABEL_COLUMNS = ("rig",)
#: A trajectory has settled when its last samples over this window stay within the band [s].
SETTLE_WINDOW = 0.02


@dataclass(frozen=True)
class SourceFile:
    """One file (or table in memory) that was read.

    Attributes
    ----------
    path : str
        The file, as found from the paths given (a directory's files in sorted order), or
        ``<DataFrame>`` / ``<Arrow table>`` for a table given in memory.
    rows : int
        Experiments read from it [-].
    sha256 : str
        SHA-256 of the file's data (a Parquet file's content, a CSV file's bytes; a table's
        content, :func:`toolkit.io.content_sha256`), in hexadecimal; empty
        until :meth:`Experiments.finish` has run when the file was read with ``defer=True``.
    """

    path: str
    rows: int
    sha256: str


@dataclass
class Experiments:
    """Validated experiments of one or more files, in the canonical schema.

    Attributes
    ----------
    table : pyarrow.Table
        All rows, in the order of the files, cast to ``toolkit.schemas.EXPERIMENTS``.
    files : list of SourceFile
        The files read, in order.
    starts : ndarray of int64
        The index in :attr:`table` of each file's first row [-] (see :meth:`where`).
    displacement : ndarray of int64
        Steady-state displacement, final − initial position [counts] (0 where not settled).
    settling_time : ndarray of float64 or None
        Time from the pulse start to rest [s]; NaN where no trajectory was logged, and None when
        no experiment logged one.
    settled : ndarray of bool
        False for experiments whose trajectory had not come to rest by the end of its record.
    notes : list of str
        Remarks on the reading for the response metadata: units converted, what later stages
        will need that the log lacks (``no sample_period: design will need --sample-period``),
        how many experiments were excluded as not at rest.
    finish : callable
        Waits for the work :func:`read_experiments` left on the background worker with
        ``defer=True`` (the duplicate-id check, the file hashes in :attr:`files`) and raises the
        duplicate-id error; a no-op otherwise.
    """

    table: pa.Table
    files: list[SourceFile]
    starts: np.ndarray
    displacement: np.ndarray
    settling_time: np.ndarray | None
    settled: np.ndarray
    notes: list[str] = field(default_factory=list)
    finish: Callable[[], None] = field(default=lambda: None, repr=False)

    def where(self, row: int) -> tuple[str, int]:
        """File and row within that file of a row of :attr:`table`.

        Parameters
        ----------
        row : int
            Index of a row of :attr:`table`, counted from 0 over all files.

        Returns
        -------
        file : str
            The path of the file the row came from.
        row : int
            Its row in that file, counted from 0.
        """
        index = int(np.searchsorted(self.starts, row, side="right")) - 1
        return self.files[index].path, int(row - self.starts[index])

    def excluded(self) -> pd.DataFrame:
        """The experiments left out of the statistics, with the file, the row and the reason."""
        rows = np.flatnonzero(~self.settled)
        ids = self.table.column("experiment_id").take(pa.array(rows)).to_pylist()
        return pd.DataFrame(
            {
                "experiment_id": ids,
                "file": [self.where(r)[0] for r in rows],
                "row": np.array([self.where(r)[1] for r in rows], dtype=np.int64),
                "reason": "not at rest by the end of its position record",
            }
        )


#: The name of experiments given in memory, in messages: a pandas DataFrame, an Arrow table.
IN_MEMORY_FRAME = "<DataFrame>"
IN_MEMORY_TABLE = "<Arrow table>"

#: Units a ``--map`` may give a column, each with its divisor to the schema's unit (s, N·m,
#: counts): ``duration=pulse_ms:ms`` reads ``pulse_ms`` and divides it by 1000.
_TIME_UNITS = {"s": 1.0, "ms": 1e3, "us": 1e6, "µs": 1e6, "μs": 1e6}
_TORQUE_UNITS = {
    **dict.fromkeys(("N·m", "Nm", "N*m", "N.m"), 1.0),
    **dict.fromkeys(("mN·m", "mNm", "mN*m", "mN.m"), 1e3),
}
_COUNT_UNITS = {"counts": 1.0}
UNITS: dict[str, dict[str, float]] = {
    "amplitude": _TORQUE_UNITS,
    "duration": _TIME_UNITS,
    "initial_position": _COUNT_UNITS,
    "final_position": _COUNT_UNITS,
    "torque": _TORQUE_UNITS,
    "position": _COUNT_UNITS,
    "sample_period": _TIME_UNITS,
}
"""Canonical column -> the units its mapping may name -> the divisor to the schema's unit."""
_ALLOWED = {
    "amplitude": "N·m, mN·m (also Nm, N*m, N.m, mNm)",
    "torque": "N·m, mN·m (also Nm, N*m, N.m, mNm)",
    "duration": "s, ms, us (µs)",
    "sample_period": "s, ms, us (µs)",
    "initial_position": "counts (positions are encoder counts)",
    "final_position": "counts (positions are encoder counts)",
    "position": "counts (positions are encoder counts)",
}
#: Suffixes of CSV files (anything else that is no Parquet file is refused).
_CSV_SUFFIXES = (".csv", ".tsv")
#: Cells a CSV reader reads as missing (null); ``nan`` is read as a number and refused as such.
_CSV_NULLS = ["", "NA", "N/A", "null", "NULL", "None"]
#: Names a rig may log a column under, for the suggestions of a missing-column error (lower
#: case, without separators): suggested, never applied.
_ALIASES = {
    "experiment_id": ("id", "run", "runid", "exp", "expid", "experiment", "trial", "trialid",
                      "shot", "test", "testid"),
    "amplitude": ("amp", "a", "level", "torqueamplitude", "pulseamplitude", "q", "tq"),
    "duration": ("dur", "tau", "width", "pulse", "pulsewidth", "pulseduration", "length",
                 "pulselength", "tpulse"),
    "initial_position": ("start", "initial", "begin", "thetastart", "theta0", "startposition",
                         "posstart", "pos0", "thetainitial", "before", "x0"),
    "final_position": ("end", "final", "stop", "thetaend", "theta1", "endposition", "posend",
                       "pos1", "thetafinal", "after", "x1"),
    "torque": ("torquesamples", "samples", "command", "commands", "qsamples"),
    "position": ("trajectory", "positions", "encoder", "theta", "record", "trace"),
    "sample_period": ("dt", "ts", "period", "sampletime", "samplingperiod", "controlperiod"),
    "rig": ("rigname", "setup", "machine", "device"),
}  # fmt: skip
#: Unit suffixes a column name may carry (``pulse_ms``): the unit a suggestion maps it with.
_NAME_UNITS = {"ms": "ms", "us": "us", "s": "s", "sec": "s", "nm": "N·m", "mnm": "mN·m",
               "counts": "", "cnt": "", "cts": ""}  # fmt: skip


@dataclass(frozen=True)
class _Source:
    """One input: a file (Parquet or CSV, told apart by its content and name) or a table."""

    name: str
    path: Path | None = None
    table: pa.Table | None = None


@dataclass(frozen=True)
class _Mapping:
    """A column mapping split into the file's column of each canonical name and its unit."""

    sources: dict[str, str]
    units: dict[str, str]


def _split_source(canonical: str, value: str, item: str) -> tuple[str, str | None]:
    """``SOURCE[:UNIT]`` -> the source column and its unit (None: the schema's), checked."""
    source, unit = value.strip(), None
    if ":" in source:
        source, _, unit = source.rpartition(":")
        source, unit = source.strip(), unit.strip() or None
    source = source or canonical  # ``duration=:ms``: the column keeps its name, in ms
    if unit is not None:
        allowed = UNITS.get(canonical)
        if allowed is None:
            raise UsageError(
                f"--map {item!r}: column {canonical} takes no unit (a column name holding ':' "
                f"ends with ':', e.g. {canonical}={value}:)"
            )
        if unit not in allowed:
            raise UsageError(
                f"--map {item!r}: '{unit}' is not a unit of column {canonical}; allowed: "
                f"{_ALLOWED[canonical]}"
            )
    return source, unit


def _resolve(mapping: Mapping[str, str]) -> _Mapping:
    """A mapping of the library or of :func:`parse_mapping`, checked (UsageError)."""
    known = {c.name for c in EXPERIMENTS_COLUMNS}
    sources: dict[str, str] = {}
    units: dict[str, str] = {}
    for canonical, value in mapping.items():
        item = f"{canonical}={value}"
        if canonical not in known:
            raise UsageError(
                f"--map {item!r}: '{canonical}' is not a column of the experiments schema "
                f"({', '.join(sorted(known))})"
            )
        if not isinstance(value, str):
            raise UsageError(f"--map {canonical}: the column name must be a string, not {value!r}")
        source, unit = _split_source(canonical, value, item)
        sources[canonical] = source
        if unit is not None:
            units[canonical] = unit
    return _Mapping(sources, units)


def _as_sources(paths: object, bag: BagOptions | None, notes: list[str]) -> list[_Source]:
    """Inputs to read: files, directories of them (recursively, sorted), tables in memory, and
    ROS bags (cut into experiments by :func:`toolkit.ingest.bags.read_bag`; the pulses left
    out are appended to ``notes``)."""
    single = isinstance(paths, (str, bytes, os.PathLike, pd.DataFrame, pa.Table, Mapping))
    single = single or not isinstance(paths, Iterable)  # 42: refused below, as [42] is
    items = [paths] if single else list(paths)  # type: ignore[call-overload]
    out: list[_Source] = []
    for p in items:
        if isinstance(p, (str, os.PathLike)) and Path(p).exists() and is_bag(p):
            if bag is None:
                raise UsageError(
                    f"{p}: a ROS bag needs the encoder's resolution to convert joint positions: "
                    "give --counts-per-rev"
                )
            log = read_bag(p, bag)
            notes.extend(f"{log.path}: {line}" for line in log.left_out)
            out.append(_Source(str(p), table=log.table))
            continue
        if isinstance(p, pd.DataFrame):
            try:
                table = pa.Table.from_pandas(p, preserve_index=False)
            except (pa.ArrowException, TypeError, ValueError) as err:
                raise DataError(
                    f"not a table of experiments ({_one_line(err)})", file=IN_MEMORY_FRAME
                ) from None
            out.append(_Source(IN_MEMORY_FRAME, table=table.replace_schema_metadata(None)))
            continue
        if isinstance(p, pa.Table):
            out.append(_Source(IN_MEMORY_TABLE, table=p))
            continue
        if not isinstance(p, (str, os.PathLike)):
            raise UsageError(
                "experiments are Parquet or CSV files, directories of them, a pandas DataFrame "
                f"or a pyarrow Table, not {type(p).__name__}"
            )
        path = Path(p)
        if path.is_dir():
            files = sorted(
                f
                for f in path.rglob("*")
                if f.is_file() and f.suffix.lower() in (".parquet", *_CSV_SUFFIXES)
            )
            if not files:
                raise DataError("directory holds no *.parquet or *.csv files", file=str(path))
            out.extend(_Source(str(f), path=f) for f in files)
        elif path.exists():
            out.append(_Source(str(path), path=path))
        else:
            raise MissingFileError(path, "file or directory")
    if not out:
        raise UsageError("no experiment files given")
    return out


#: The experiment-id column of the contract, read apart from the others (see _read_one).
_ID_COLUMN = next(c for c in EXPERIMENTS_COLUMNS if c.name == "experiment_id")
_OTHER_COLUMNS = tuple(c for c in EXPERIMENTS_COLUMNS if c is not _ID_COLUMN)
_REQUIRED = tuple(c.name for c in EXPERIMENTS_COLUMNS if c.required)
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
        return _read_table(source.table, mapping, source.name)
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
    raw: pa.Table, mapping: _Mapping, file: str, *, from_text: bool = False
) -> tuple[pa.Table, Future[pa.Array]]:
    """A table read whole (CSV, or given in memory): its columns and its ids (ready)."""
    if raw.num_rows == 0:
        raise DataError("file holds no experiments (0 rows)", file=file)
    names = raw.column_names
    rename = _renames(names, mapping, file, raw.schema)
    table = raw.rename_columns([rename.get(n, n) for n in names])
    ids = _conform_ids(table.column(_ID_COLUMN.name), file)
    table = table.drop_columns([_ID_COLUMN.name])
    if from_text:
        table = _typed(table, file)
    return _conform_others(table, mapping, file), _done(ids)


def _renames(
    names: Sequence[str], mapping: _Mapping, file: str, schema: pa.Schema
) -> dict[str, str]:
    """The file's column name -> canonical name of a ``--map``, checked against the file.

    Every required column the file lacks after the mapping is reported at once, with the file's
    own columns and the ``--map`` options to add (with a guess where a column's name suggests
    one: shown, never applied). A file that is another artefact of the pipeline (a response
    table, a plan) says so instead.
    """
    duplicated = sorted({n for n in names if names.count(n) > 1})
    if duplicated:
        raise DataError("the file has two columns of this name", file=file, column=duplicated[0])
    for canonical, source in mapping.sources.items():
        if source not in names:
            raise DataError(
                f"mapped column not found (--map {canonical}={source}); the file has: "
                f"{_listing(names)}",
                file=file,
                column=source,
            )
        if canonical in names and canonical != source:
            raise DataError(
                f"file has both '{canonical}' and the column mapped to it, '{source}'",
                file=file,
                column=canonical,
            )
    rename = {source: canonical for canonical, source in mapping.sources.items()}
    present = {rename.get(n, n) for n in names}
    missing = [c for c in _REQUIRED if c not in present]
    if missing:
        in_memory = file in (IN_MEMORY_FRAME, IN_MEMORY_TABLE)
        kind = table_kind(schema)
        if kind in ("response", "plan") and not mapping.sources:
            raise WrongArtefactError(None if in_memory else file, kind, "experiments", "ingest")
        known = {c.name for c in EXPERIMENTS_COLUMNS}
        free = [n for n in names if n not in rename and n not in known]
        guesses = _guesses(missing, free)
        if in_memory:
            pairs = ", ".join(f"{c!r}: {guesses.get(c, '<column>')!r}" for c in missing)
            options = f"mapping={{{pairs}}}"
        else:
            options = " ".join(f"--map {c}={guesses.get(c, '<column>')}" for c in missing)
        if not guesses:
            guessed = ""
        elif len(guesses) == len(missing):
            guessed = " (guessed from the column names: check them)"
        else:
            guessed = f" ({', '.join(guesses)} guessed from the column names: check them)"
        what = "column" if len(missing) == 1 else "columns"
        raise DataError(
            f"missing {what}: {', '.join(missing)}; the {'table' if in_memory else 'file'} has: "
            f"{_listing(names)}; map {'it' if len(missing) == 1 else 'them'} with "
            f"{options}{guessed}",
            file=file,
        )
    return rename


def _listing(names: Sequence[str], most: int = 30) -> str:
    shown = ", ".join(names[:most])
    return shown + (f", ... ({len(names) - most} more)" if len(names) > most else "")


def _guesses(missing: Sequence[str], free: Sequence[str]) -> dict[str, str]:
    """``--map`` values a missing column's aliases suggest among the file's unused columns.

    A guess is made only when exactly one column matches and no other missing column claims it;
    a unit suffix of the name (``pulse_ms``) is carried into the suggestion (``pulse_ms:ms``).
    """
    matches: dict[str, list[tuple[str, str]]] = {}
    for canonical in missing:
        for name in free:
            key = "".join(ch for ch in name.lower() if ch.isalnum())
            parts = [p for p in re.split(r"[^0-9a-zA-Z]+", name.lower()) if p]
            unit = ""
            if len(parts) > 1 and parts[-1] in _NAME_UNITS and canonical in UNITS:
                unit = _NAME_UNITS[parts[-1]]
                if unit and unit not in UNITS[canonical]:
                    continue
                key = "".join(parts[:-1])
            if key == canonical.replace("_", "") or key in _ALIASES.get(canonical, ()):
                matches.setdefault(canonical, []).append((name, unit))
    claimed = [name for found in matches.values() for name, _ in found]
    out = {}
    for canonical, found in matches.items():
        if len(found) == 1 and claimed.count(found[0][0]) == 1:
            name, unit = found[0]
            out[canonical] = f"{name}:{unit}" if unit and unit not in ("s", "N·m") else name
    return out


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


def _to_schema_units(table: pa.Table, mapping: _Mapping) -> pa.Table:
    """Columns mapped with a unit (``duration=pulse_ms:ms``) divided into the schema's unit."""
    for name, unit in mapping.units.items():
        divisor = UNITS[name][unit]
        if divisor == 1.0:
            continue
        i = table.column_names.index(name)
        column = _one_array(table.column(i))
        if pa.types.is_list(column.type):
            offsets = pc.subtract(column.offsets, column.offsets[0])
            values = pc.divide(column.flatten(), divisor)
            mask = column.is_null() if column.null_count else None
            converted = pa.ListArray.from_arrays(offsets, values, mask=mask)
        else:
            converted = pc.divide(column, divisor)
        table = table.set_column(i, table.schema.field(i), converted)
    return table


def parse_mapping(items: Sequence[str]) -> dict[str, str]:
    """Parse ``canonical=source[:unit]`` column mappings (``final_position=theta_end``).

    Parameters
    ----------
    items : sequence of str
        The ``--map`` arguments, each ``CANONICAL=SOURCE`` or ``CANONICAL=SOURCE:UNIT``: a column
        of the experiments schema, the name the rig logs it under, and the unit the rig logs it
        in when that is not the schema's (``duration=pulse_ms:ms``). Units: ``s``, ``ms``, ``us``
        (``µs``) for ``duration`` and ``sample_period``; ``N·m``, ``mN·m`` (also ``Nm``, ``N*m``,
        ``N.m``, ``mNm``) for ``amplitude`` and ``torque``; only ``counts`` for the positions.
        The unit is what follows the last ``:``; a column name that holds a ``:`` ends with one
        (``rig=lab:A:``). ``duration=:ms`` keeps the column's name. Spaces around names are
        ignored.

    Returns
    -------
    dict of str to str
        Canonical column name -> ``SOURCE`` or ``SOURCE:UNIT`` (the last one given for a
        column), the form :func:`read_experiments` takes: its values are read and divided into
        the schema's unit (``{"duration": "pulse_ms:ms"}``; ``{"duration": "pulse"}`` is in s).

    Raises
    ------
    UsageError
        For an item without ``=`` or a name, a canonical name not in the experiments schema, or
        a unit its column does not take (naming the column and the units it allows).
    """
    mapping: dict[str, str] = {}
    for item in items:
        canonical, sep, source = item.partition("=")
        canonical, source = canonical.strip(), source.strip()
        if not sep or not canonical or not source:
            raise UsageError(
                f"--map {item!r}: expected CANONICAL=SOURCE, e.g. final_position=theta"
            )
        _resolve({canonical: source})  # the name and its unit, checked
        name, unit = _split_source(canonical, source, item)
        mapping[canonical] = f"{name}:{unit}" if unit else (f"{name}:" if ":" in name else name)
    return mapping


def read_experiments(
    paths: str | os.PathLike[str] | pd.DataFrame | pa.Table | Sequence[Any],
    *,
    mapping: Mapping[str, str] | None = None,
    settle_window: float = SETTLE_WINDOW,
    settle_band: int = 0,
    defer: bool = False,
    bag: BagOptions | None = None,
) -> Experiments:
    """Read and validate experiment logs, and compute each experiment's steady-state displacement.

    A file is read as Parquet when it is one (by its content, whatever its name), as CSV when
    its name ends ``.csv`` (or ``.tsv``); anything else is refused as ``not a Parquet or CSV
    file``. A CSV file has a header line naming its columns and the delimiter of that line
    (``,``, ``;`` or a tab); empty cells, ``NA``, ``N/A``, ``null`` and ``None`` are missing
    values. A list column (``torque``, ``position``) holds a whole list in one cell: numbers
    separated by spaces, commas or semicolons, in brackets or not (``0 2 5 7``, ``0;2;5;7``,
    ``"[0, 2, 5, 7]"``, quoted when the delimiter is a comma); ``[]`` is an empty list. Rows are
    counted from 0 after the header, as in Parquet. Integer experiment ids (run numbers) are
    read as their decimal strings.

    Parameters
    ----------
    paths : path, DataFrame, pyarrow.Table or a sequence of them
        Parquet or CSV files, directories holding them (read recursively, in sorted order), or
        tables in memory (a pandas DataFrame or a pyarrow Table, named ``<DataFrame>`` and
        ``<Arrow table>`` in messages, and hashed by their content).
    mapping : mapping, optional
        Canonical column name -> the name the rig logs it under, with the unit after a colon
        when it is not the schema's (``{"final_position": "theta_end", "duration":
        "pulse_ms:ms"}``; see :func:`parse_mapping` for the units). Mapped values are divided
        into the schema's units (s, N·m) on reading.
    settle_window : float
        A logged trajectory is at rest when its samples over the last ``settle_window`` [s] stay
        within ``settle_band``; experiments not at rest are excluded and reported.
    settle_band : int
        Largest spread of the final window still counted as rest [counts].
    defer : bool
        Leave the duplicate-id check and the file hashes running on the background worker; the
        caller must call :meth:`Experiments.finish` before using the result (``ingest`` does,
        after the statistics).
    bag : BagOptions, optional
        Where the experiments are in ROS bags given among ``paths`` (topics, joint, counts per
        revolution [counts/rev]); required when a bag is given. A bag is cut into experiments by
        :func:`toolkit.ingest.bags.read_bag` and hashed by their content.

    Returns
    -------
    Experiments
        With notes on what the log lacks for later stages (no sample period, no trajectories)
        and on the units converted.

    Raises
    ------
    MissingFileError
        A path that is neither a file nor a directory.
    UsageError
        A mapping to a column the schema does not have, or with a unit its column does not take;
        an input that is neither a path nor a table (``42``).
    DataError
        For the first contract violation, naming the file, the column and the row: among them
        every required column missing (all at once, with the ``--map`` options to add), a null
        sample inside a ``torque`` or ``position`` list, a duration that is no whole number of
        sample periods (within 1e-6 of the number of periods, relative), and a rectangular pulse
        longer than its own position record (``(len(position) - 1) * sample_period``, which
        must be within the float64 range).
    """
    if settle_window <= 0:
        raise UsageError(f"settle window must be positive, got {settle_window} s")
    if settle_band < 0:
        raise UsageError(f"settle band must be >= 0 counts, got {settle_band}")
    resolved = _resolve(mapping or {})
    bag_notes: list[str] = []
    sources = _as_sources(paths, bag, bag_notes)
    tables: list[pa.Table] = []
    ids: list[Future[pa.Array]] = []
    for source in sources:
        try:
            table, file_ids = _read_one(source, resolved)
        except DataError:
            for earlier in ids:  # an earlier file's error comes first
                earlier.result()
            raise
        tables.append(table)
        ids.append(file_ids)
    rows = [t.num_rows for t in tables]
    if any(not t.schema.equals(tables[0].schema) for t in tables[1:]):
        tables[:] = [_plain_labels(t) for t in tables]  # e.g. Parquet's encoded rig beside CSV's
    table = _contiguous(tables)
    pa.default_memory_pool().release_unused()  # the reader's buffers, for the arrays that follow
    id_arrays = [f.result() for f in ids]
    id_column = pa.chunked_array(
        [id_arrays[0] if len(id_arrays) == 1 else pa.concat_arrays(id_arrays)], pa.string()
    )
    table = table.add_column(0, arrow_schema((_ID_COLUMN,)).field(0), id_column)
    starts = np.cumsum([0, *rows[:-1]]).astype(np.int64)
    experiments = Experiments(
        table=table,
        files=[SourceFile(s.name, n, "") for s, n in zip(sources, rows, strict=True)],
        starts=starts,
        displacement=np.zeros(table.num_rows, dtype=np.int64),
        settling_time=None,
        settled=np.ones(table.num_rows, dtype=bool),
        notes=[*bag_notes, *_reading_notes(table, resolved)],
    )
    check_duplicates = _check_rows(experiments, resolved)
    # Hashed on the background worker, after the duplicate check, from the page cache.
    hashes = [background.submit(_source_sha256, s) for s in sources]
    _steady_state(experiments, settle_window, settle_band)

    def finish() -> None:
        check_duplicates()
        experiments.files = [
            SourceFile(f.path, f.rows, digest.result())
            for f, digest in zip(experiments.files, hashes, strict=True)
        ]

    experiments.finish = finish
    if not defer:
        finish()
    return experiments


def _source_sha256(source: _Source) -> str:
    """SHA-256 of a file's data (:func:`toolkit.io.data_sha256`), or of a table's content."""
    return data_sha256(source.path) if source.table is None else content_sha256(source.table)


def _plain_labels(table: pa.Table) -> pa.Table:
    """Dictionary-encoded label columns decoded, so that tables of any source join."""
    for i, field_ in enumerate(table.schema):
        if pa.types.is_dictionary(field_.type):
            decoded = table.column(i).cast(field_.type.value_type)
            table = table.set_column(i, field_.with_type(field_.type.value_type), decoded)
    return table


def _reading_notes(table: pa.Table, mapping: _Mapping) -> list[str]:
    """What the reading did (units converted) and what later stages will need (the periods)."""
    notes = [
        f"{name} read in {unit} from '{mapping.sources[name]}', converted to "
        f"{'s' if UNITS[name] is _TIME_UNITS else 'N·m'}"
        for name, unit in mapping.units.items()
        if UNITS[name][unit] != 1.0
    ]
    if _null(table, "sample_period").all():
        notes.append("no sample_period: design will need --sample-period")
    if _null(table, "position").all():
        notes.append("no trajectories (position): design will need --pulse-period")
    return notes


def _contiguous(tables: list[pa.Table]) -> pa.Table:
    """The tables one after the other, each column in one chunk (so ``to_numpy`` is zero-copy).

    Columns are joined one at a time and each is dropped from ``tables`` (emptied) as it is, so
    the memory held at once is the tables plus one column, not twice the tables.
    """
    schema = tables[0].schema
    columns = []
    for name in schema.names:
        chunks = [chunk for t in tables for chunk in t.column(name).chunks]
        tables[:] = [t.drop_columns([name]) for t in tables]
        whole = pa.chunked_array(chunks, type=schema.field(name).type)
        columns.append(whole if len(chunks) == 1 else pa.chunked_array([whole.combine_chunks()]))
        del chunks, whole
    tables.clear()
    return pa.Table.from_arrays(columns, schema=schema)


def _fail(exp: Experiments, mask: np.ndarray, column: str, message: str) -> None:
    """Raise a DataError for the first row of ``mask``, if any."""
    if mask.any():
        file, row = exp.where(int(np.flatnonzero(mask)[0]))
        raise DataError(message, file=file, column=column, row=row)


def _null(table: pa.Table, name: str) -> np.ndarray:
    col = table.column(name)
    if col.null_count in (0, len(col)):
        return np.full(len(col), col.null_count > 0)
    return np.asarray(col.is_null().to_numpy(zero_copy_only=False))


def _check_rows(exp: Experiments, mapping: _Mapping) -> Callable[[], None]:
    """Row rules of the experiments contract beyond column types.

    The duplicate-id check runs on a thread meanwhile; the returned callable waits for it and
    raises its error. It takes precedence over any other row error, as if it ran first.
    """
    ids = _one_array(exp.table.column("experiment_id"))
    future = background.submit(_first_duplicate, ids)
    where = exp.where

    def check_duplicates() -> None:
        dup = future.result()
        if dup is None:
            return
        value = ids[dup].as_py()
        file, row = where(dup)
        mask = pc.equal(ids, value).to_numpy(zero_copy_only=False)
        earlier = where(int(np.flatnonzero(mask)[0]))
        raise DataError(
            f"duplicate experiment_id {value!r} (first seen in {earlier[0]} row {earlier[1]})",
            file=file,
            column="experiment_id",
            row=row,
        )

    try:
        _check_other_rows(exp, mapping)
    except DataError:
        check_duplicates()
        raise
    return check_duplicates


def _check_other_rows(exp: Experiments, mapping: _Mapping) -> None:
    t = exp.table
    amp_null, dur_null = _null(t, "amplitude"), _null(t, "duration")
    torque_null, pos_null = _null(t, "torque"), _null(t, "position")
    period_null = _null(t, "sample_period")
    duration = t.column("duration").to_numpy()
    _fail(exp, ~dur_null & (duration < 0), "duration", "negative duration")
    half = amp_null != dur_null  # the column named is the one missing in the first such row
    _fail(
        exp,
        half,
        "amplitude" if half.any() and amp_null[np.flatnonzero(half)[0]] else "duration",
        "a rectangular pulse needs both amplitude and duration",
    )
    _fail(
        exp,
        amp_null & torque_null,
        "amplitude",
        "no pulse: give amplitude and duration, or torque samples",
    )
    _fail(exp, ~torque_null & period_null, "sample_period", "torque samples need a sample_period")
    _fail(exp, ~pos_null & period_null, "sample_period", "a position record needs a sample_period")
    period = t.column("sample_period").to_numpy()
    _fail(exp, ~period_null & ~(period > 0), "sample_period", "sample_period must be positive")
    if not pos_null.all():  # the time a record spans [s]: within float64, so are its times
        samples = pc.list_value_length(t.column("position")).fill_null(0).to_numpy()
        with np.errstate(over="ignore"):
            span = np.maximum(samples - 1, 0) * period
        _fail(
            exp,
            ~pos_null & np.isinf(span),
            "sample_period",
            "sample_period too large: the position record's span, (len(position) - 1) * "
            "sample_period, is beyond the float64 range",
        )
    _check_pulse_shape(exp, mapping, duration, period, ~dur_null & ~period_null, ~pos_null)
    _fail(
        exp,
        _null(t, "final_position") & pos_null,
        "final_position",
        "final_position is missing and no position record to compute it from",
    )
    if not pos_null.all():
        first = _list_first(t.column("position"))
        initial = t.column("initial_position").to_numpy()
        _fail(
            exp,
            ~pos_null & (first != initial),
            "position",
            "position record does not start at initial_position",
        )
    both = ~torque_null & ~amp_null
    if both.any():
        _check_agree(exp, np.flatnonzero(both))


#: Largest displacement the runtimes take: their errors are int32 (±(2**31 - 1)) [counts].
_INT32_LIMIT = 2**31 - 1
#: Rows checked at a time for the pulse shapes: the temporaries stay small on large logs.
_CHECK_BLOCK = 1 << 16
#: A duration is a whole number n of sample periods within this fraction of n (at least 1e-6).
_WHOLE_TOLERANCE = 1e-6


def _check_pulse_shape(
    exp: Experiments,
    mapping: _Mapping,
    duration: np.ndarray,
    period: np.ndarray,
    known: np.ndarray,
    recorded: np.ndarray,
) -> None:
    """Refuse durations that no sample clock could emit and pulses longer than their record.

    A rectangular pulse of a known sample period lasts a whole number of periods; one with a
    logged position record lasts no longer than that record, ``(len(position) - 1)`` periods.
    Either usually means a duration logged in another unit than seconds.
    """
    if not known.any():
        return
    lengths = None
    if (known & recorded).any():
        lengths = pc.list_value_length(exp.table.column("position")).fill_null(0).to_numpy()
    for start in range(0, len(duration), _CHECK_BLOCK):
        block = slice(start, start + _CHECK_BLOCK)
        rows = known[block]
        if not rows.any():
            continue
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            steps = np.where(rows, duration[block] / period[block], 0.0)
            off = np.abs(steps - np.rint(steps)) > _WHOLE_TOLERANCE * np.maximum(steps, 1.0)
        off |= np.isinf(steps)  # more periods than float64 holds: no whole number of them
        if off.any():
            r = start + int(np.flatnonzero(off)[0])
            file, row = exp.where(r)
            raise DataError(
                f"duration {duration[r]:.10g} s is no whole number of sample periods "
                f"({period[r]:g} s: {steps[r - start]:.10g} periods)"
                f"{_unit_hint(mapping, 'duration')}",
                file=file,
                column="duration",
                row=row,
            )
        if lengths is None:
            continue
        with_record = rows & recorded[block]
        record = np.maximum(lengths[block] - 1, 0) * period[block]  # finite: checked before
        with np.errstate(over="ignore"):  # a record near 1.8e308 s, plus the tolerance: inf
            long = with_record & (duration[block] > record * (1.0 + _WHOLE_TOLERANCE))
        if long.any():
            r = start + int(np.flatnonzero(long)[0])
            file, row = exp.where(r)
            samples = int(lengths[r])
            raise DataError(
                f"pulse of {duration[r]:g} s is longer than its own position record "
                f"({samples} samples every {period[r]:g} s: {max(samples - 1, 0) * period[r]:g} s)"
                f"{_unit_hint(mapping, 'duration')}",
                file=file,
                column="duration",
                row=row,
            )


def _unit_hint(mapping: _Mapping, name: str) -> str:
    """What to do when the column is in another unit than the schema's."""
    source = mapping.sources.get(name, name)
    if name in mapping.units:
        return f" (read from '{source}' in {mapping.units[name]})"
    return f"; if '{source}' is not in seconds, give its unit: --map {name}={source}:ms"


#: Rows hashed at a time: the block's byte matrix and temporaries stay in cache (and small).
_HASH_BLOCK = 1 << 16


def _string_hashes(ids: pa.StringArray) -> np.ndarray:
    """A 64-bit hash of every string, computed on the Arrow buffers in blocks of rows."""
    offsets = np.frombuffer(ids.buffers()[1], dtype=np.int32)[
        ids.offset : ids.offset + len(ids) + 1
    ]
    data_buffer = ids.buffers()[2]
    data = np.frombuffer(data_buffer, dtype=np.uint8) if data_buffer else np.zeros(0, np.uint8)
    out = np.empty(len(ids), dtype=np.uint64)
    for start in range(0, len(ids), _HASH_BLOCK):
        block = offsets[start : start + _HASH_BLOCK + 1].astype(np.int64)
        out[start : start + len(block) - 1] = _hash_block(data, block)
    return out


def _hash_block(data: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Hashes of the strings ``data[offsets[i]:offsets[i + 1]]``: 8-byte words, mixed in turn.

    Each string's hash mixes its own words only (at least one, zero-padded), never the padding
    up to the block's longest string: a string hashes the same in every block.
    """
    n = len(offsets) - 1
    lengths = np.diff(offsets)
    longest = int(lengths.max(initial=0))
    width = max(-(-longest // 8) * 8, 8)
    matrix = np.zeros((n, width), dtype=np.uint8)
    fixed = bool((lengths == longest).all())
    if longest and fixed:  # fixed width: the buffer is already a matrix
        matrix[:, :longest] = data[offsets[0] : offsets[-1]].reshape(n, longest)
    elif longest:
        index = offsets[:-1, None] + np.arange(longest)
        matrix[:, :longest] = np.take(data, index, mode="clip")
        matrix[np.arange(width)[None, :] >= lengths[:, None]] = 0
    words = matrix.view(np.uint64)
    h = lengths.astype(np.uint64) * np.uint64(0x9E3779B97F4A7C15)
    for w in range(words.shape[1]):
        mixed = (h ^ words[:, w]) * np.uint64(0xBF58476D1CE4E5B9)
        mixed ^= mixed >> np.uint64(29)
        if fixed or w == 0:  # every string of the block has this word
            h = mixed
        else:  # the strings longer than w words only
            np.copyto(h, mixed, where=lengths > 8 * w)
    return h


def _first_duplicate(ids: pa.StringArray) -> int | None:
    """Index of the first string equal to an earlier one, or None when all are unique."""
    sorted_h = _string_hashes(ids)
    sorted_h.sort()  # in place: the common case, no duplicate, needs no second copy
    if not (sorted_h[1:] == sorted_h[:-1]).any():
        return None
    h = _string_hashes(ids)
    order = np.argsort(h, kind="stable")
    same = h[order][1:] == h[order][:-1]
    # Equal hashes: compare the strings themselves (collisions are possible, if unlikely).
    candidates = np.unique(np.concatenate([order[1:][same], order[:-1][same]]))
    values = ids.take(pa.array(candidates)).to_pylist()
    seen: set[str] = set()
    for i, v in sorted(zip(candidates.tolist(), values, strict=True)):
        if v in seen:
            return i
        seen.add(v)
    return None


def _one_array(col: pa.ChunkedArray) -> pa.Array:
    """The column as one array: its only chunk as it is, or the chunks joined (a copy)."""
    return col.chunk(0) if col.num_chunks == 1 else col.combine_chunks()


def _list_first(col: pa.ChunkedArray) -> np.ndarray:
    """First element of every list (0 for null or empty lists)."""
    arr = _one_array(col)
    offsets = arr.offsets.to_numpy()
    lengths = np.diff(offsets)
    flat = arr.values.to_numpy()
    out = np.zeros(len(arr), dtype=flat.dtype)
    has = lengths > 0
    out[has] = flat[offsets[:-1][has]]
    return out


def _check_agree(exp: Experiments, rows: np.ndarray) -> None:
    """Rows giving both a rectangular pulse and torque samples must describe the same pulse."""
    t = exp.table
    tol = 10.0**-AMPLITUDE_DECIMALS
    amplitude = t.column("amplitude").to_numpy()
    duration = t.column("duration").to_numpy()
    period = t.column("sample_period").to_numpy()
    torque = t.column("torque")
    for r in rows:
        samples = np.asarray(torque[int(r)].as_py(), dtype=float)
        steps = duration[r] / period[r]
        k = round(steps)
        # k is the whole number of periods _check_pulse_shape found, within its tolerance, and
        # may be far more than the samples (2e297 at a period of 1e-300 s): the pulse is k
        # samples of the amplitude then zeros, compared without building it (the samples are
        # zero past the last one logged)
        agree = (
            np.allclose(samples[:k], amplitude[r], rtol=0, atol=tol)
            and np.allclose(samples[k:], 0.0, rtol=0, atol=tol)
            and (k <= len(samples) or abs(amplitude[r]) <= tol)
        )
        if not agree:
            file, row = exp.where(int(r))
            raise DataError(
                f"torque samples disagree with the rectangular pulse A={amplitude[r]} N·m, "
                f"duration={duration[r]} s at sample_period={period[r]} s",
                file=file,
                column="torque",
                row=row,
            )


def _steady_state(exp: Experiments, window: float, band: int) -> None:
    """Displacement, settling time and rest of every experiment (trajectories where logged)."""
    t = exp.table
    initial = t.column("initial_position").to_numpy()
    final_null = _null(t, "final_position")
    final = t.column("final_position")
    final = final.fill_null(0).to_numpy() if final_null.any() else final.to_numpy()
    pos_null = _null(t, "position")
    if not pos_null.all():
        rows = np.flatnonzero(~pos_null)
        positions = t.column("position").take(pa.array(rows)).combine_chunks()
        period = t.column("sample_period").to_numpy()[rows]
        rest, at_rest, settling = _trajectory_rest(positions, period, window, band)
        exp.settling_time = np.full(t.num_rows, np.nan)
        exp.settling_time[rows] = settling
        use = final_null[rows]
        # A final_position logged beside a record that ends at rest must be that rest position.
        contradicts = ~use & at_rest & (np.abs(final[rows] - rest) > band)
        if contradicts.any():
            k = int(np.flatnonzero(contradicts)[0])
            file, row = exp.where(int(rows[k]))
            within = f" (settle band ±{band} counts)" if band else ""
            raise DataError(
                f"final_position {int(final[rows[k]])} counts contradicts the row's position "
                f"record, at rest at {int(rest[k])} counts by its end{within}",
                file=file,
                column="final_position",
                row=row,
            )
        final = final.copy()
        final[rows[use]] = rest[use]
        exp.settled[rows[use]] = at_rest[use]
        unsettled = int((~at_rest[use]).sum())
        if unsettled:
            exp.notes.append(
                f"{unsettled} experiment(s) not at rest by the end of their position record "
                "were excluded"
            )
    with np.errstate(over="ignore"):
        displacement = np.subtract(final, initial, dtype=np.int64)  # wraps on overflow
    overflow = ((final ^ initial) & (final ^ displacement)) < 0
    beyond = exp.settled & (
        overflow | (displacement < -_INT32_LIMIT) | (displacement > _INT32_LIMIT)
    )
    if beyond.any():
        k = int(np.flatnonzero(beyond)[0])
        file, row = exp.where(k)
        what = "final_position" if not final_null[k] else "the rest of the position record"
        raise DataError(
            f"displacement {int(final[k]) - int(initial[k])} counts ({what} minus "
            f"initial_position) is beyond the ±{_INT32_LIMIT} counts the runtimes take (int32)",
            file=file,
            column="final_position" if not final_null[k] else "position",
            row=row,
        )
    if not exp.settled.all():
        displacement[~exp.settled] = 0
    exp.displacement = displacement


def _trajectory_rest(
    positions: pa.ListArray, period: np.ndarray, window: float, band: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rest position, whether at rest, and settling time of each logged trajectory.

    Returns
    -------
    rest : ndarray of int64
        The last sample [counts].
    at_rest : ndarray of bool
        The samples of the last ``window`` [s] span at most ``band`` counts.
    settling : ndarray of float64
        Time of the first sample after the last movement [s].
    """
    # a sliced list array keeps its parent's values and offsets: take this slice's samples only
    offsets = positions.offsets.to_numpy().astype(np.int64)
    flat = positions.values.to_numpy()[offsets[0] : offsets[-1]]
    offsets = offsets - offsets[0]
    lengths = np.diff(offsets)
    ends = offsets[1:]
    n = len(lengths)
    with np.errstate(over="ignore"):
        periods = window / period  # inf for a period below window / 1.8e308
    # a window longer than the record needs more samples than it has: capped there, it still does
    periods = np.minimum(periods - 1e-9, lengths)
    need = np.maximum(np.ceil(periods).astype(np.int64), 1) + 1
    long_enough = lengths >= need
    rest = np.where(lengths > 0, flat[np.maximum(ends - 1, 0)], 0)
    at_rest = long_enough.copy()
    # The spread over the final window, row by row in a vectorised sweep over the window offsets.
    spread_hi = rest.copy()
    spread_lo = rest.copy()
    for k in range(2, int(need[long_enough].max(initial=1)) + 1):
        take = long_enough & (need >= k)
        v = flat[np.where(take, ends - k, 0)]
        spread_hi = np.where(take, np.maximum(spread_hi, v), spread_hi)
        spread_lo = np.where(take, np.minimum(spread_lo, v), spread_lo)
    at_rest &= (spread_hi - spread_lo) <= band
    # Settling: the first sample of the final run of samples equal to the rest position.
    row_of = np.repeat(np.arange(n), lengths)
    local = np.arange(len(flat)) - offsets[row_of]
    moving = flat != rest[row_of]
    last_moving = np.full(n, -1, dtype=np.int64)
    np.maximum.at(last_moving, row_of[moving], local[moving])
    settling = (last_moving + 1) * period
    return rest.astype(np.int64), at_rest, settling
