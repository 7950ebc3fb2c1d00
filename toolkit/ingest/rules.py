"""The row rules of the experiments contract beyond column types, and its pulse tolerances.

Each rule refuses the first row that breaks it, naming the file, the column and the row: a
negative duration, half a rectangular pulse, no pulse at all, torque samples or a position record
without a sample period, a sample period that contradicts the one given, a duration that no sample
clock could emit or longer than its own record, a pulse of more samples than
:data:`~toolkit._checks.MAX_PULSE_SAMPLES`, a record that does not start at the initial position,
torque samples that disagree with the rectangular pulse beside them, and (on the background
worker, first of all) a duplicate experiment id (:mod:`toolkit.ingest.duplicates`). Part of the
experiments reader (:mod:`toolkit.ingest.experiments`).

Durations in the wrong unit are refused with the rows that show it (the first few), and the
``--map duration=COLUMN:ms`` that reads them: a duration beyond :data:`MAX_DURATION`; durations
on two scales (:data:`SCALE_GAP`, :data:`SCALE_RATIO`: the rule is stated there); and, without a
sample period to check them against, durations of :data:`UNCLOCKED_DURATION` or more.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from toolkit import background
from toolkit._checks import MAX_PULSE_SAMPLES
from toolkit.errors import DataError
from toolkit.ingest.columns import _Mapping, _one_array
from toolkit.ingest.duplicates import _first_duplicate

if TYPE_CHECKING:
    from toolkit.ingest.log import Experiments

__all__ = [
    "AMPLITUDE_DECIMALS",
    "DURATION_DECIMALS",
    "MAX_DURATION",
    "SCALE_GAP",
    "SCALE_RATIO",
    "UNCLOCKED_DURATION",
]


#: Rectangular pulses match when their amplitudes agree to this many decimals [N·m].
AMPLITUDE_DECIMALS = 6


#: ... and their durations to this many decimals [s] (0.1 µs).
DURATION_DECIMALS = 7


#: The longest pulse duration read, with a sample period or without [s]: a pulse applied from rest
#: to move a joint a few counts lasts milliseconds (the paper's: 1 to 10 ms), and 10 s is the
#: longest that :data:`~toolkit._checks.MAX_PULSE_SAMPLES` allows at its 1 ms sample period.
MAX_DURATION = 10.0


#: Without a sample period, durations of this long or longer are refused [s]: no clock checks
#: them, and such a duration is nearly always one in ms read as s (1 to 10 ms logged as 1 to 10).
UNCLOCKED_DURATION = 0.5


#: Two scales in one column: the distinct positive durations, sorted, split where one is the most
#: times the one before it; the log is refused when that gap is at least SCALE_GAP times ...
SCALE_GAP = 10.0


#: ... and the median duration of the longer group is at least SCALE_RATIO times the shorter
#: group's (the same pulses in ms and in s: 1000 times). A sweep of durations with no gap of 10
#: times between neighbours passes, however many decades it spans.
SCALE_RATIO = 300.0


#: Rows named in a message that lists the rows of a rule broken by many.
_ROWS_SHOWN = 5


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


def _check_rows(
    exp: Experiments, mapping: _Mapping, sample_period: float | None = None
) -> Callable[[], None]:
    """Row rules of the experiments contract beyond column types.

    The duplicate-id check runs on a thread meanwhile; the returned callable waits for it and
    raises its error. It takes precedence over any other row error, as if it ran first. A
    ``sample_period`` given [s] fills the rows that log none (``exp.table`` is replaced) and
    must agree with the rows that log one.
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
        if sample_period is not None:
            _give_sample_period(exp, sample_period)
        _check_other_rows(exp, mapping)
    except DataError:
        check_duplicates()
        raise
    return check_duplicates


def _give_sample_period(exp: Experiments, given: float) -> None:
    """The sample period given [s] in the rows that log none; a row that logs another (beyond
    1e-9 of it, relative) is refused."""
    column = exp.table.column("sample_period")
    logged = column.to_numpy()
    with np.errstate(invalid="ignore"):
        other = ~_null(exp.table, "sample_period") & ~(np.abs(logged - given) <= 1e-9 * given)
    if other.any():
        r = int(np.flatnonzero(other)[0])
        file, row = exp.where(r)
        raise DataError(
            f"sample_period {logged[r]:g} s contradicts the one given, --sample-period {given:g} s",
            file=file,
            column="sample_period",
            row=row,
        )
    if column.null_count:
        index = exp.table.schema.get_field_index("sample_period")
        filled = pc.fill_null(column, pa.scalar(given, pa.float64()))
        exp.table = exp.table.set_column(index, exp.table.schema.field(index), filled)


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
    _check_duration_units(exp, mapping, duration, ~dur_null, period_null)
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
    if not torque_null.all():
        samples = pc.list_value_length(t.column("torque")).fill_null(0).to_numpy()
        long = samples > MAX_PULSE_SAMPLES
        if long.any():
            r = int(np.flatnonzero(long)[0])
            file, row = exp.where(r)
            raise DataError(
                f"{int(samples[r])} torque samples, beyond the {MAX_PULSE_SAMPLES} samples a pulse "
                "may last (MAX_PULSE_SAMPLES)",
                file=file,
                column="torque",
                row=row,
            )
    both = ~torque_null & ~amp_null
    if both.any():
        _check_agree(exp, np.flatnonzero(both))


def _rows_text(exp: Experiments, rows: np.ndarray) -> tuple[str, str]:
    """The file of the first of ``rows`` and ``rows 3, 4, 5, 6, 7 and 35 more`` (its rows)."""
    places = [exp.where(int(r)) for r in rows[: _ROWS_SHOWN * 4]]
    file = places[0][0]
    shown = [row for f, row in places if f == file][:_ROWS_SHOWN]
    text = ("row " if len(rows) == 1 else "rows ") + ", ".join(map(str, shown))
    more = len(rows) - len(shown)
    if more:
        text += f" and {more} more"
    return file, text


def _span(values: np.ndarray) -> str:
    """``1 to 10 s`` (or ``5 s``) of some durations."""
    low, high = float(values.min()), float(values.max())
    return f"{low:g} s" if low == high else f"{low:g} to {high:g} s"


def _check_duration_units(
    exp: Experiments,
    mapping: _Mapping,
    duration: np.ndarray,
    known: np.ndarray,
    period_null: np.ndarray,
) -> None:
    """Refuse durations in the wrong unit: beyond :data:`MAX_DURATION`, on two scales
    (:data:`SCALE_GAP`, :data:`SCALE_RATIO`), or without a sample period from
    :data:`UNCLOCKED_DURATION` up."""
    hint = _unit_hint(mapping, "duration")
    beyond = known & (duration > MAX_DURATION)
    if beyond.any():
        r = int(np.flatnonzero(beyond)[0])
        file, row = exp.where(r)
        raise DataError(
            f"duration {duration[r]:g} s is beyond the longest pulse read, {MAX_DURATION:g} s "
            f"(MAX_DURATION){hint}",
            file=file,
            column="duration",
            row=row,
        )
    positive = known & (duration > 0)
    distinct = np.unique(duration[positive])
    if distinct.size >= 2:
        gaps = distinct[1:] / distinct[:-1]
        k = int(np.argmax(gaps))
        short, long = positive & (duration <= distinct[k]), positive & (duration > distinct[k])
        ratio = float(np.median(duration[long]) / np.median(duration[short]))
        if gaps[k] >= SCALE_GAP and ratio >= SCALE_RATIO:
            named, other = (long, short) if long.sum() <= short.sum() else (short, long)
            file, rows = _rows_text(exp, np.flatnonzero(named))
            source = mapping.sources.get("duration", "duration")
            how = (
                f"read from '{source}' in {mapping.units['duration']}"
                if "duration" in mapping.units
                else f"a log wholly in ms reads with --map duration={source}:ms"
            )
            raise DataError(
                f"durations on two scales: {int(named.sum())} rows of {_span(duration[named])} "
                f"({rows}) beside {int(other.sum())} rows of {_span(duration[other])}, their "
                f"medians {ratio:.0f} times apart (two scales: no duration between them within "
                f"{SCALE_GAP:g} times, medians {SCALE_RATIO:g} times apart or more); a column "
                f"holds one unit: correct the rows logged in the other ({how})",
                file=file,
                column="duration",
            )
    unclocked = known & period_null & (duration >= UNCLOCKED_DURATION)
    if unclocked.any():
        file, rows = _rows_text(exp, np.flatnonzero(unclocked))
        raise DataError(
            f"durations of {UNCLOCKED_DURATION:g} s or more and no sample period to check them "
            f"against ({int(unclocked.sum())} rows of {_span(duration[unclocked])}: {rows}); a "
            f"pulse from rest lasts milliseconds{hint}; if they are seconds, give the sample "
            "period: toolkit ingest --sample-period SECONDS",
            file=file,
            column="duration",
        )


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

    A rectangular pulse of a known sample period lasts a whole number of periods, at most
    :data:`~toolkit._checks.MAX_PULSE_SAMPLES` of them; one with a logged position record lasts
    no longer than that record, ``(len(position) - 1)`` periods. Each usually means a duration
    (or a sample period) logged in another unit than seconds.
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
        many = steps > MAX_PULSE_SAMPLES  # inf too: more periods than float64 holds
        if many.any():
            r = start + int(np.flatnonzero(many)[0])
            file, row = exp.where(r)
            raise DataError(
                f"duration {duration[r]:g} s is {steps[r - start]:.6g} sample periods of "
                f"{period[r]:g} s, beyond the {MAX_PULSE_SAMPLES} samples a pulse may last "
                f"(MAX_PULSE_SAMPLES){_unit_hint(mapping, 'duration')}",
                file=file,
                column="duration",
                row=row,
            )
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
        # k is the whole number of periods _check_pulse_shape found, within its tolerance (at
        # most MAX_PULSE_SAMPLES), and may be more than the samples logged: the pulse is k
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
