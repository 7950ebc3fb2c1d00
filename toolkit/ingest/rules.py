"""The row rules of the experiments contract beyond column types, and its pulse tolerances.

Each rule refuses the first row that breaks it, naming the file, the column and the row: a
negative duration, half a rectangular pulse, no pulse at all, torque samples or a position record
without a sample period, a duration that no sample clock could emit or longer than its own record,
a record that does not start at the initial position, torque samples that disagree with the
rectangular pulse beside them, and (on the background worker, first of all) a duplicate
experiment id (:mod:`toolkit.ingest.duplicates`). Part of the experiments reader
(:mod:`toolkit.ingest.experiments`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from toolkit import background
from toolkit.errors import DataError
from toolkit.ingest.columns import _Mapping, _one_array
from toolkit.ingest.duplicates import _first_duplicate

if TYPE_CHECKING:
    from toolkit.ingest.log import Experiments

__all__ = ["AMPLITUDE_DECIMALS", "DURATION_DECIMALS"]


#: Rectangular pulses match when their amplitudes agree to this many decimals [N·m].
AMPLITUDE_DECIMALS = 6


#: ... and their durations to this many decimals [s] (0.1 µs).
DURATION_DECIMALS = 7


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
