"""The one reader of the experiments artefact: validation and the steady state per experiment.

Experiment logs are Parquet or CSV files, directories of them, or tables in memory, one row per
pulse applied from rest (``schemas/experiments.schema.json``); a column mapping renames a rig's
columns and converts their units (``duration=pulse_ms:ms``). :func:`read_experiments` checks every
column and row of the contract, naming the file, the column and the row of the first violation
(every missing column at once), and computes each
experiment's steady-state displacement (from its position record where it logged one; an
experiment not at rest by the end of its record is excluded and reported). Nothing here assumes a
sign convention.

The reader's steps are modules of their own: the column mapping and its units
(:mod:`toolkit.ingest.columns`), the formats read (:mod:`toolkit.ingest.formats`), the row rules
(:mod:`toolkit.ingest.rules`, the duplicate ids :mod:`toolkit.ingest.duplicates`) and the steady
state (:mod:`toolkit.ingest.steady`); what it returns is :mod:`toolkit.ingest.log`.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping, Sequence
from concurrent.futures import Future
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa

from toolkit import background
from toolkit._checks import check_positive
from toolkit.errors import DataError, UsageError
from toolkit.ingest.bags import BagOptions, is_bag, read_bag
from toolkit.ingest.columns import _TIME_UNITS, UNITS, _Mapping, _resolve, parse_mapping
from toolkit.ingest.formats import _CSV_SUFFIXES, _ID_COLUMN, _one_line, _read_one, _Source
from toolkit.ingest.log import Experiments, SourceFile
from toolkit.ingest.rules import AMPLITUDE_DECIMALS, DURATION_DECIMALS, _check_rows, _null
from toolkit.ingest.steady import SETTLE_WINDOW, _steady_state
from toolkit.io import content_sha256, data_sha256, input_error
from toolkit.schemas import arrow_schema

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


#: The name of experiments given in memory, in messages: a pandas DataFrame, an Arrow table.
IN_MEMORY_FRAME = "<DataFrame>"


IN_MEMORY_TABLE = "<Arrow table>"


def _as_sources(
    paths: object, bag: BagOptions | None, notes: list[str], table_name: str | None = None
) -> list[_Source]:
    """Inputs to read: files, directories of them (recursively, sorted), tables in memory (named
    ``table_name``, by default :data:`IN_MEMORY_FRAME` or :data:`IN_MEMORY_TABLE`), and ROS bags
    (cut into experiments by :func:`toolkit.ingest.bags.read_bag`; the pulses left out are
    appended to ``notes``)."""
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
            name = IN_MEMORY_FRAME if table_name is None else table_name
            try:
                table = pa.Table.from_pandas(p, preserve_index=False)
            except (pa.ArrowException, TypeError, ValueError) as err:
                raise DataError(
                    f"not a table of experiments ({_one_line(err)})", file=name
                ) from None
            table = table.replace_schema_metadata(None)
            out.append(_Source(name, table=table, in_memory=True))
            continue
        if isinstance(p, pa.Table):
            name = IN_MEMORY_TABLE if table_name is None else table_name
            out.append(_Source(name, table=p, in_memory=True))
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
            raise input_error(path, "file or directory")
    if not out:
        raise UsageError("no experiment files given")
    return out


def read_experiments(
    paths: str | os.PathLike[str] | pd.DataFrame | pa.Table | Sequence[Any],
    *,
    mapping: Mapping[str, str] | None = None,
    settle_window: float = SETTLE_WINDOW,
    settle_band: int = 0,
    defer: bool = False,
    bag: BagOptions | None = None,
    table_name: str | None = None,
    sample_period: float | None = None,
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
    table_name : str, optional
        The name of the tables given in memory, in messages and in :attr:`Experiments.files`
        (``"<validation log>"``); by default ``<DataFrame>`` for a pandas DataFrame and
        ``<Arrow table>`` for a pyarrow Table.
    sample_period : float, optional
        The control sample period [s] of the rows that log none (``--sample-period``); the
        rows' durations are then checked against it. A row that logs another is refused.

    Returns
    -------
    Experiments
        With notes on what the log lacks for later stages (no sample period, no trajectories),
        on the units converted and on a sample period given.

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
        sample periods (within 1e-6 of the number of periods, relative), a pulse of more than
        :data:`~toolkit._checks.MAX_PULSE_SAMPLES` samples, and a rectangular pulse longer than
        its own position record (``(len(position) - 1) * sample_period``, which must be within
        the float64 range). Durations in the wrong unit, with the rows that show it and the
        ``--map`` that reads them: beyond :data:`~toolkit.ingest.rules.MAX_DURATION` (10 s), on
        two scales (:data:`~toolkit.ingest.rules.SCALE_RATIO`), or, without a sample period,
        :data:`~toolkit.ingest.rules.UNCLOCKED_DURATION` (0.5 s) or more.
    """
    if settle_window <= 0:
        raise UsageError(f"settle window must be positive, got {settle_window} s")
    if settle_band < 0:
        raise UsageError(f"settle band must be >= 0 counts, got {settle_band}")
    period = check_positive(sample_period, "sample_period", "s")
    resolved = _resolve(mapping or {})
    bag_notes: list[str] = []
    sources = _as_sources(paths, bag, bag_notes, table_name)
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
        notes=bag_notes,
    )
    rows_before = int(_null(table, "sample_period").sum()) if period is not None else 0
    check_duplicates = _check_rows(experiments, resolved, period)
    experiments.notes.extend(_reading_notes(experiments.table, resolved))
    if rows_before:
        experiments.notes.append(
            f"sample_period {period:g} s given (--sample-period) to the {rows_before} rows that "
            "logged none"
        )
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
        notes.append(
            "no sample_period: give it with --sample-period SECONDS (to ingest, which checks the "
            "durations against it, or to design)"
        )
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
