"""The one reader of the experiments artefact: validation and the steady state per experiment.

Experiment logs are Parquet files or directory datasets, one row per pulse applied from rest
(``schemas/experiments.schema.json``). :func:`read_experiments` checks every column and row of the
contract, naming the file, the column and the row of the first violation, and computes each
experiment's steady-state displacement (from its position record where it logged one; an
experiment not at rest by the end of its record is excluded and reported). Nothing here assumes a
sign convention.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Future
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from toolkit import background
from toolkit.errors import DataError, MissingFileError, UsageError
from toolkit.io import file_sha256
from toolkit.schemas import EXPERIMENTS_COLUMNS, arrow_schema, conform

__all__ = [
    "AMPLITUDE_DECIMALS",
    "DURATION_DECIMALS",
    "SETTLE_WINDOW",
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
    """One Parquet file that was read.

    Attributes
    ----------
    path : str
        The file, as found from the paths given (a directory's files in sorted order).
    rows : int
        Experiments read from it [-].
    sha256 : str
        SHA-256 of the file's bytes, in hexadecimal; empty until :meth:`Experiments.finish` has
        run when the file was read with ``defer=True``.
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
        Remarks on the reading for the response metadata (how many experiments were excluded
        as not at rest).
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


def _expand(paths: Sequence[str | Path]) -> list[Path]:
    """Files to read: each argument a Parquet file or a directory dataset of them."""
    out: list[Path] = []
    for p in paths:
        path = Path(p)
        if path.is_dir():
            files = sorted(f for f in path.rglob("*.parquet") if f.is_file())
            if not files:
                raise DataError("directory holds no *.parquet files", file=str(path))
            out.extend(files)
        elif path.exists():
            out.append(path)
        else:
            raise MissingFileError(path, "file or directory")
    if not out:
        raise UsageError("no experiment files given")
    return out


#: The experiment-id column of the contract, read apart from the others (see _read_one).
_ID_COLUMN = next(c for c in EXPERIMENTS_COLUMNS if c.name == "experiment_id")
_OTHER_COLUMNS = tuple(c for c in EXPERIMENTS_COLUMNS if c is not _ID_COLUMN)


def _read_one(path: Path, mapping: Mapping[str, str]) -> tuple[pa.Table, Future[pa.Array]]:
    """One file's columns, conformed, but for the experiment ids, and a future of those.

    The ids (strings: the slowest column to decode, needed only for the duplicate check and for
    messages) are read and checked on the background worker meanwhile. Their errors come first,
    as their column does in the contract.
    """
    if path.stat().st_size == 0:
        raise DataError("file is empty", file=str(path))
    try:
        parquet = pq.ParquetFile(path)
        names = parquet.schema_arrow.names
    except (pa.ArrowInvalid, OSError) as err:
        raise DataError(f"not a readable Parquet file ({err})", file=str(path)) from None
    if parquet.metadata.num_rows == 0:
        raise DataError("file holds no experiments (0 rows)", file=str(path))
    rename = _renames(names, mapping, path)
    canonical = [rename.get(n, n) for n in names]
    if _ID_COLUMN.name not in canonical:
        raise DataError("required column is missing", file=str(path), column=_ID_COLUMN.name)
    id_source = names[canonical.index(_ID_COLUMN.name)]
    ids = background.submit(_read_ids, path, id_source)
    try:
        labels = [n for n in names if rename.get(n, n) in _LABEL_COLUMNS]
        others = [n for n in names if n != id_source]
        try:
            table = pq.ParquetFile(path, read_dictionary=labels).read(columns=others)
        except (pa.ArrowInvalid, OSError) as err:
            raise DataError(f"not a readable Parquet file ({err})", file=str(path)) from None
        table = table.rename_columns([rename.get(n, n) for n in table.column_names])
        return conform(table, _OTHER_COLUMNS, str(path)), ids
    except DataError:
        ids.result()  # an error in the ids comes first, as their column does
        raise


def _read_ids(path: Path, source: str) -> pa.Array:
    """The experiment ids of a file (column ``source``), checked, as one string array."""
    try:
        column = pq.ParquetFile(path).read(columns=[source]).column(0)
    except (pa.ArrowInvalid, OSError) as err:
        raise DataError(f"not a readable Parquet file ({err})", file=str(path)) from None
    ids = _one_array(conform(pa.table({_ID_COLUMN.name: column}), (_ID_COLUMN,), str(path))[0])
    return ids.dictionary_decode() if pa.types.is_dictionary(ids.type) else ids


def _renames(names: Sequence[str], mapping: Mapping[str, str], path: Path) -> dict[str, str]:
    """The file's column name -> canonical name of a ``--map``, checked against the file."""
    for canonical, source in mapping.items():
        if source not in names:
            raise DataError(
                f"mapped column not found (--map {canonical}={source})",
                file=str(path),
                column=source,
            )
        if canonical in names and canonical != source:
            raise DataError(
                f"file has both '{canonical}' and the column mapped to it, '{source}'",
                file=str(path),
                column=canonical,
            )
    return {source: canonical for canonical, source in mapping.items()}


def parse_mapping(items: Sequence[str]) -> dict[str, str]:
    """Parse ``canonical=source`` column mappings (``final_position=theta_end``).

    Parameters
    ----------
    items : sequence of str
        The ``--map`` arguments, each ``CANONICAL=SOURCE``: a column of the experiments schema
        and the name the rig logs it under; spaces around either name are ignored.

    Returns
    -------
    dict of str to str
        Canonical column name -> the rig's column name (the last one given for a column).

    Raises
    ------
    UsageError
        For an item without ``=`` or a name, or a canonical name not in the experiments schema.
    """
    known = {c.name for c in EXPERIMENTS_COLUMNS}
    mapping: dict[str, str] = {}
    for item in items:
        canonical, sep, source = item.partition("=")
        canonical, source = canonical.strip(), source.strip()
        if not sep or not canonical or not source:
            raise UsageError(
                f"--map {item!r}: expected CANONICAL=SOURCE, e.g. final_position=theta"
            )
        if canonical not in known:
            raise UsageError(
                f"--map {item!r}: '{canonical}' is not a column of the experiments schema "
                f"({', '.join(sorted(known))})"
            )
        mapping[canonical] = source
    return mapping


def read_experiments(
    paths: str | Path | Sequence[str | Path],
    *,
    mapping: Mapping[str, str] | None = None,
    settle_window: float = SETTLE_WINDOW,
    settle_band: int = 0,
    defer: bool = False,
) -> Experiments:
    """Read and validate experiment files, and compute each experiment's steady-state displacement.

    Parameters
    ----------
    paths : path or sequence of paths
        Parquet files, or directories holding them (read recursively, in sorted order).
    mapping : mapping, optional
        Canonical column name -> the name the rig logs (``{"final_position": "theta_end"}``).
    settle_window : float
        A logged trajectory is at rest when its samples over the last ``settle_window`` [s] stay
        within ``settle_band``; experiments not at rest are excluded and reported.
    settle_band : int
        Largest spread of the final window still counted as rest [counts].
    defer : bool
        Leave the duplicate-id check and the file hashes running on the background worker; the
        caller must call :meth:`Experiments.finish` before using the result (``ingest`` does,
        after the statistics).

    Returns
    -------
    Experiments

    Raises
    ------
    MissingFileError
        A path that is neither a file nor a directory.
    DataError
        For the first contract violation, naming the file, the column and the row.
    """
    if isinstance(paths, (str, Path)):
        paths = [paths]
    if settle_window <= 0:
        raise UsageError(f"settle window must be positive, got {settle_window} s")
    if settle_band < 0:
        raise UsageError(f"settle band must be >= 0 counts, got {settle_band}")
    paths = _expand(paths)
    tables: list[pa.Table] = []
    ids: list[Future[pa.Array]] = []
    for path in paths:
        try:
            table, file_ids = _read_one(path, mapping or {})
        except DataError:
            for earlier in ids:  # an earlier file's error comes first
                earlier.result()
            raise
        tables.append(table)
        ids.append(file_ids)
    rows = [t.num_rows for t in tables]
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
        files=[SourceFile(str(p), n, "") for p, n in zip(paths, rows, strict=True)],
        starts=starts,
        displacement=np.zeros(table.num_rows, dtype=np.int64),
        settling_time=None,
        settled=np.ones(table.num_rows, dtype=bool),
    )
    check_duplicates = _check_rows(experiments)
    # Hashed on the background worker, after the duplicate check, from the page cache.
    hashes = [background.submit(file_sha256, p) for p in paths]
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


def _check_rows(exp: Experiments) -> Callable[[], None]:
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
        _check_other_rows(exp)
    except DataError:
        check_duplicates()
        raise
    return check_duplicates


def _check_other_rows(exp: Experiments) -> None:
    t = exp.table
    amp_null, dur_null = _null(t, "amplitude"), _null(t, "duration")
    torque_null, pos_null = _null(t, "torque"), _null(t, "position")
    period_null = _null(t, "sample_period")
    duration = t.column("duration").to_numpy()
    _fail(exp, ~dur_null & (duration < 0), "duration", "negative duration")
    _fail(
        exp,
        amp_null != dur_null,
        "amplitude" if amp_null.any() else "duration",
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
    """Hashes of the strings ``data[offsets[i]:offsets[i + 1]]``: 8-byte words, mixed in turn."""
    n = len(offsets) - 1
    lengths = np.diff(offsets)
    longest = int(lengths.max(initial=0))
    width = max(-(-longest // 8) * 8, 8)
    matrix = np.zeros((n, width), dtype=np.uint8)
    if longest and (lengths == longest).all():  # fixed width: the buffer is already a matrix
        matrix[:, :longest] = data[offsets[0] : offsets[-1]].reshape(n, longest)
    elif longest:
        index = offsets[:-1, None] + np.arange(longest)
        matrix[:, :longest] = np.take(data, index, mode="clip")
        matrix[np.arange(width)[None, :] >= lengths[:, None]] = 0
    words = matrix.view(np.uint64)
    h = lengths.astype(np.uint64) * np.uint64(0x9E3779B97F4A7C15)
    for w in range(words.shape[1]):
        h = (h ^ words[:, w]) * np.uint64(0xBF58476D1CE4E5B9)
        h ^= h >> np.uint64(29)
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
        expected = np.zeros(max(k, len(samples)))
        expected[:k] = amplitude[r]
        got = np.zeros(len(expected))
        got[: len(samples)] = samples
        if abs(steps - k) > 1e-6 or not np.allclose(got, expected, rtol=0, atol=tol):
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
        final = final.copy()
        final[rows[use]] = rest[use]
        exp.settled[rows[use]] = at_rest[use]
        unsettled = int((~at_rest[use]).sum())
        if unsettled:
            exp.notes.append(
                f"{unsettled} experiment(s) not at rest by the end of their position record "
                "were excluded"
            )
    displacement = np.subtract(final, initial, dtype=np.int64)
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
    offsets = positions.offsets.to_numpy().astype(np.int64)
    offsets = offsets - offsets[0]
    flat = positions.values.to_numpy()
    lengths = np.diff(offsets)
    ends = offsets[1:]
    n = len(lengths)
    need = np.maximum(np.ceil(window / period - 1e-9).astype(np.int64), 1) + 1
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
