"""Tests of toolkit.condition: condition (10) and Corollary 2.1 against the paper's definitions."""

from __future__ import annotations

import math

import numpy as np

from toolkit.condition import lhs_bounds, margin, max_pulses


def test_lhs_of_bounds_is_condition_10_with_the_midrange_centre() -> None:
    rng = np.random.default_rng(3)
    lo = rng.uniform(-50, 50, 1000)
    hi = lo + rng.uniform(0, 20, 1000)
    d = rng.integers(1, 80, 1000) * rng.choice([-1, 1], 1000)
    paper = margin((hi - lo) / 2, (hi + lo) / 2, d)
    np.testing.assert_allclose(lhs_bounds(lo, hi, d), paper, rtol=1e-12, atol=1e-12)
    assert np.isinf(lhs_bounds(np.nan, 3.0, 2))


def test_max_pulses_matches_the_paper_and_the_definition() -> None:
    assert max_pulses(0.5, 4, 128) == 6  # paper, section 4.3
    assert max_pulses(0.5, 0, 128) == max_pulses(0.5, 1, 128) == 8
    rng = np.random.default_rng(0)
    for _ in range(300):
        a = float(rng.uniform(0.05, 0.95))
        rng_ = int(rng.integers(2, 5000))
        dz = int(rng.integers(1, rng_))
        n = max_pulses(a, dz, rng_)
        # smallest n with a**n * range < deadzone (Corollary 2.1 proof)
        assert a**n * rng_ < dz * (1 + 1e-12)
        assert n == 1 or a ** (n - 1) * rng_ >= dz * (1 - 1e-12)
        x = (math.log(dz) - math.log(rng_)) / math.log(a)
        if abs(x - round(x)) > 1e-9:
            assert n == math.floor(x) + 1
