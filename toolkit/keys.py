"""One integer key for rows of several columns (integers, or floats at a tolerance), by blocks.

Grouping a million experiments by (shape, displacement) or by (duration, amplitude) starts from
one key per row whose order is the lexicographic order of the columns. Computed a block of rows
at a time, the key costs its own array and no full-size temporaries, and stays in cache.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["BLOCK", "combine_keys"]

#: Rows per block: small enough for the temporaries to stay in cache.
BLOCK = 1 << 16


def combine_keys(
    columns: Sequence[np.ndarray],
    lows: Sequence[int],
    spans: Sequence[int],
    dtype: type[np.integer] = np.int64,
    scales: Sequence[float | None] | None = None,
) -> np.ndarray:
    """``((k0 - lo0) * span1 + (k1 - lo1)) * span2 + ...`` for every row, as ``dtype``.

    Parameters
    ----------
    columns : sequence of ndarray
        Columns of equal length; column j's keys ``k_j`` lie in ``lows[j] .. lows[j] +
        spans[j] - 1``. A column's key is its value, or ``rint(value * scales[j])`` when it has
        a scale (a float column keyed at a tolerance).
    lows, spans : sequence of int
        Each column's smallest key and number of possible keys; the product of the spans must
        fit ``dtype``.
    dtype : numpy integer type
        Of the key.
    scales : sequence of float or None, optional
        Per column, the scale of a float column, or None for an integer one: keys per unit of
        the column's values, the inverse of its tolerance (``1e7`` for durations at 0.1 µs).

    Returns
    -------
    ndarray
        The key of each row, in ``0 .. prod(spans) - 1``.
    """
    n = len(columns[0])
    key = np.empty(n, dtype=dtype)
    for start in range(0, n, BLOCK):
        block = slice(start, start + BLOCK)
        part = np.zeros(min(BLOCK, n - start), dtype=np.int64)
        for j, (col, lo, span) in enumerate(zip(columns, lows, spans, strict=True)):
            part *= span
            scale = scales[j] if scales is not None else None
            part += col[block] if scale is None else np.rint(col[block] * scale).astype(np.int64)
            part -= lo
        key[block] = part
    return key
