"""Pulse-shape matching: which experiments applied the same pulse.

Rectangular pulses match on amplitude and duration rounded to stated decimals; general pulses on
their torque samples at the amplitude tolerance after trailing zeros are removed, and on their
sample periods at the duration tolerance. A general pulse of one constant level is the rectangular
pulse of that amplitude and duration, and an all-zero one is the zero pulse.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc

from toolkit.errors import DataError
from toolkit.ingest.log import Experiments
from toolkit.ingest.rules import AMPLITUDE_DECIMALS, DURATION_DECIMALS, _null
from toolkit.keys import combine_keys

__all__ = ["Shapes", "match_shapes"]


@dataclass(frozen=True)
class Shapes:
    """The pulse shapes of a set of experiments.

    Attributes
    ----------
    table : pandas.DataFrame
        One row per shape (index = shape code): ``shape_id``, ``kind``, ``amplitude`` [N·m],
        ``duration`` [s], ``sample_period`` [s], ``torque`` (tuple of N·m or None), ``direction``.
    codes : ndarray of int64
        The shape code of every experiment.
    """

    table: pd.DataFrame
    codes: np.ndarray


def _factorize_keys(
    *columns: np.ndarray, scales: Sequence[float] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Codes of the distinct rows of key columns, numbered in lexicographic order.

    Parameters
    ----------
    *columns : ndarray
        Integer key columns, or float columns keyed by ``rint(value * scale)`` with ``scales``.
    scales : sequence of float, optional
        One per column: the keys are rounded block by block, never held whole.

    Returns
    -------
    codes : ndarray of int64
        The code of each row.
    keys : ndarray of int64, shape (n_codes, n_columns)
        The key of each code, sorted.
    """
    if scales is None:
        lows = [int(c.min(initial=0)) for c in columns]
        highs = [int(c.max(initial=0)) for c in columns]
    else:  # rint(v * scale) is monotone in v: the extremes' keys bound every key
        lows = [int(np.rint(c.min(initial=0.0) * s)) for c, s in zip(columns, scales, strict=True)]
        highs = [int(np.rint(c.max(initial=0.0) * s)) for c, s in zip(columns, scales, strict=True)]
    spans = [hi - lo + 1 for lo, hi in zip(lows, highs, strict=True)]
    if math.prod(spans) >= 2**62:  # too wide for one key: number each column's values first
        if scales is not None:
            columns = tuple(_rounded_keys(c, s, None) for c, s in zip(columns, scales, strict=True))
            scales = None
        factorized = [pd.factorize(c, sort=True) for c in columns]
        columns = tuple(codes for codes, _ in factorized)
        values = [np.asarray(v, dtype=np.int64) for _, v in factorized]
        lows, spans = [0] * len(columns), [len(v) for v in values]
    else:
        values = [None] * len(columns)
    used = [j for j, span in enumerate(spans) if span > 1]  # a constant column adds nothing
    if used:
        combined = combine_keys(
            [columns[j] for j in used],
            [lows[j] for j in used],
            [spans[j] for j in used],
            scales=None if scales is None else [scales[j] for j in used],
        )
    else:
        combined = np.zeros(len(columns[0]), dtype=np.int64)
    # Hash-factorise (Arrow's table grows with the distinct keys, not with the rows as pandas'
    # does), then number the few distinct keys in sorted order.
    encoded = pc.dictionary_encode(combined)
    del combined
    codes = encoded.indices.to_numpy()
    combined_uniques = encoded.dictionary.to_numpy()
    order = np.argsort(combined_uniques)
    rank = np.empty(len(order), dtype=np.int64)
    rank[order] = np.arange(len(order))
    codes, combined_uniques = rank[codes], combined_uniques[order]
    keys = np.empty((len(combined_uniques), len(columns)), dtype=np.int64)
    rest = np.asarray(combined_uniques, dtype=np.int64)
    for j in range(len(columns) - 1, -1, -1):
        rest, index = np.divmod(rest, spans[j])
        keys[:, j] = index + lows[j] if values[j] is None else values[j][index]
    return codes, keys


def _group_min(codes: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """The smallest non-NaN value per code (NaN where a code has none)."""
    out = np.full(n, np.inf)
    finite = ~np.isnan(values)
    if finite.all() and len(values) and (values == values[0]).all():
        out[:] = values[0]
    else:
        np.minimum.at(out, codes[finite], values[finite])
    out[np.isinf(out)] = np.nan
    return out


def _rounded_keys(values: np.ndarray, scale: float, rows: np.ndarray | None) -> np.ndarray:
    """``rint(values * scale)`` as int64 on ``rows`` (None: all), 0 elsewhere."""
    if rows is not None and not rows.all():
        keys = np.zeros(len(values), dtype=np.int64)
        keys[rows] = _rounded_keys(values[rows], scale, None)
        return keys
    scaled = values * scale
    np.rint(scaled, out=scaled)
    return scaled.astype(np.int64)


#: Shapes are keyed by int64 ``rint(value * 10**decimals)``: |value * 10**decimals| must stay below
#: this (with room for the key arithmetic).
KEY_LIMIT = 2.0**62


def _check_keyable(
    exp: Experiments, values: np.ndarray, scale: float, rows: np.ndarray, column: str, unit: str
) -> None:
    """Refuse a value too large to key at its tolerance, naming its file and row (DataError)."""
    with np.errstate(over="ignore", invalid="ignore"):
        bad = rows & ~(np.abs(values * scale) < KEY_LIMIT)
    if bad.any():
        r = int(np.flatnonzero(bad)[0])
        _too_large(exp, r, column, float(values[r]), unit, scale)


def _too_large(
    exp: Experiments, r: int, column: str, value: float, unit: str, scale: float
) -> None:
    """The DataError of a value too large to key (row ``r`` of the table)."""
    file, row = exp.where(r)
    raise DataError(
        f"{column} {value:g} {unit} is too large to match pulse shapes at this tolerance "
        f"(|{column}| below {KEY_LIMIT / scale:g} {unit})",
        file=file,
        column=column,
        row=row,
    )


def match_shapes(
    exp: Experiments,
    *,
    amplitude_decimals: int = AMPLITUDE_DECIMALS,
    duration_decimals: int = DURATION_DECIMALS,
) -> Shapes:
    """Group experiments by pulse shape.

    Rectangular pulses match when amplitude and duration agree after rounding to
    ``amplitude_decimals`` [N·m] and ``duration_decimals`` [s]. General pulses (torque samples)
    match when their samples agree at the amplitude tolerance after trailing zeros are removed, and
    their sample periods at the duration tolerance; a general pulse of one constant level is the
    rectangular pulse of that amplitude and duration, and an all-zero one is the zero pulse.

    Parameters
    ----------
    exp : Experiments
        Validated experiments (:func:`read_experiments`).
    amplitude_decimals : int
        Decimals to which amplitudes and torque samples [N·m] are compared.
    duration_decimals : int
        Decimals to which durations and sample periods [s] are compared.

    Returns
    -------
    Shapes
        One row per distinct shape and the shape code of every experiment. Rectangular shapes
        come first, by duration then amplitude; general shapes follow in order of first
        appearance.
    """
    t = exp.table
    a_scale, d_scale = 10.0**amplitude_decimals, 10.0**duration_decimals
    n = t.num_rows
    rect = _null(t, "torque") | ~_null(t, "amplitude")
    period_all = t.column("sample_period").to_numpy()
    for column, scale, unit, rows in (
        ("amplitude", a_scale, "N·m", rect),
        ("duration", d_scale, "s", rect),
        ("sample_period", d_scale, "s", ~rect),
    ):
        _check_keyable(exp, t.column(column).to_numpy(), scale, rows, column, unit)
    gen_keys: dict[tuple[int, tuple[int, ...]], int] = {}
    if rect.all():  # rectangular pulses only: amplitude and duration are keyed block by block
        columns = (t.column("duration").to_numpy(), t.column("amplitude").to_numpy())
        codes_raw, dur_amp = _factorize_keys(*columns, scales=(d_scale, a_scale))
        keys = np.column_stack([np.zeros(len(dur_amp), dtype=np.int64), dur_amp])
    else:
        general = np.zeros(n, dtype=np.int64)  # 0: rectangular; else 1 + index into gen_keys
        amp_key = _rounded_keys(t.column("amplitude").to_numpy(), a_scale, rect)
        dur_key = _rounded_keys(t.column("duration").to_numpy(), d_scale, rect)
        rows = np.flatnonzero(~rect)
        torque = t.column("torque").take(pa.array(rows)).to_pylist()
        period = t.column("sample_period").to_numpy()[rows]
        for r, samples, dt in zip(rows, torque, period, strict=True):
            values = np.asarray(samples, dtype=float)
            peak = float(np.max(np.abs(values), initial=0.0))
            if not peak * a_scale < KEY_LIMIT:
                _too_large(exp, int(r), "torque", peak, "N·m", a_scale)
            if not len(values) * dt * d_scale < KEY_LIMIT:  # the duration of a constant pulse
                _too_large(exp, int(r), "sample_period", float(dt), "s", len(values) * d_scale)
            q = np.rint(values * a_scale).astype(np.int64)
            nz = np.flatnonzero(q)
            q = q[: nz[-1] + 1] if len(nz) else q[:0]
            p_key = int(np.rint(dt * d_scale))
            if len(q) == 0 or (q == q[0]).all():
                amp_key[r] = int(q[0]) if len(q) else 0
                dur_key[r] = int(np.rint(len(q) * dt * d_scale))
                continue
            key = (p_key, tuple(int(v) for v in q))
            general[r] = gen_keys.setdefault(key, len(gen_keys)) + 1
        codes_raw, keys = _factorize_keys(general, dur_key, amp_key)
    period_by_code = _group_min(codes_raw, period_all, len(keys))
    gen_list = [None, *sorted(gen_keys, key=gen_keys.__getitem__)]
    records = []
    for code, (g, d, a) in enumerate(keys.tolist()):
        if g == 0:
            amplitude, duration = a / a_scale, d / d_scale
            direction = int(np.sign(a)) if d > 0 else 0
            records.append(
                (
                    f"rect:A={amplitude:+.{amplitude_decimals}f}:tau={duration:.{duration_decimals}f}",
                    "rectangular",
                    amplitude,
                    duration,
                    period_by_code[code],
                    None,
                    direction,
                )
            )
        else:
            p_key, q = gen_list[g]
            samples = tuple(v / a_scale for v in q)
            dt = p_key / d_scale
            digest = hashlib.sha256(repr((p_key, q)).encode()).hexdigest()[:16]
            records.append(
                (
                    f"torque:{digest}",
                    "general",
                    np.nan,
                    len(q) * dt,
                    dt,
                    samples,
                    int(np.sign(sum(q))),
                )
            )
    table = pd.DataFrame(
        records,
        columns=[
            "shape_id",
            "kind",
            "amplitude",
            "duration",
            "sample_period",
            "torque",
            "direction",
        ],
    )
    table["direction"] = table["direction"].astype(np.int8)
    return Shapes(table=table, codes=np.asarray(codes_raw, dtype=np.int64))
