"""One integer key for rows of several columns, block by block."""

from __future__ import annotations

import numpy as np
import pytest

from toolkit.keys import BLOCK, combine_keys


@pytest.mark.parametrize("n", [0, 1, BLOCK - 1, BLOCK, 3 * BLOCK + 5])
def test_keys_match_the_whole_array_formula_and_sort_lexicographically(n):
    rng = np.random.default_rng(n)
    a = rng.integers(-50, 50, n)
    b = rng.uniform(-2.0, 2.0, n)  # a float column keyed at 1e-3
    c = rng.integers(10**12, 10**12 + 7, n)
    b_key = np.rint(b * 1e3).astype(np.int64)
    lows = [-50, -2000, 10**12]
    spans = [100, 4001, 7]
    key = combine_keys((a, b, c), lows, spans, scales=(None, 1e3, None))
    assert key.dtype == np.int64 and len(key) == n
    expected = ((a - lows[0]) * spans[1] + (b_key - lows[1])) * spans[2] + (c - lows[2])
    assert np.array_equal(key, expected)
    order = np.lexsort((c, b_key, a))
    assert np.all(np.diff(key[order]) >= 0)


def test_keys_in_a_narrower_type():
    codes = np.array([0, 2, 1, 2])
    values = np.array([-3, 4, 0, -3])
    key = combine_keys((codes, values), (0, -3), (3, 8), np.int32)
    assert key.dtype == np.int32 and key.tolist() == [0, 23, 11, 16]
