"""Tests of toolkit.condition: condition (10) and Corollary 2.1 against the paper's definitions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from toolkit.condition import (
    DEFAULT_RESERVE,
    design_alpha,
    lhs_bounds,
    margin,
    max_pulses,
    round_half_away,
)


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


def _corollary_by_hand(alpha: float, deadzone: int, range_: int) -> int:
    """n_o of Corollary 2.1 in integers: the least n >= 1 with alpha**n * range < deadzone.

    alpha is the exact rational p/q of its binary value, so alpha**n * range < deadzone is
    p**n * range < deadzone * q**n, decided without logarithms, floor() or rounding.
    """
    p, q = float(alpha).as_integer_ratio()
    dz = max(deadzone, 1)  # errors are integers: a deadzone of 0 is |e| < 1
    n = 1
    while not p**n * range_ < dz * q**n:
        n += 1
    return n


# binary-exact alphas (the floor() boundaries of the formula sit exactly on their powers), their
# neighbours one ulp away (where the rounded logarithms land on the wrong side), and others
DYADIC = (0.5, 0.25, 0.75, 0.125, 0.375, 0.625, 0.875)
ALPHAS = (
    *DYADIC,
    *(math.nextafter(a, 0.0) for a in DYADIC),
    *(math.nextafter(a, 1.0) for a in DYADIC),
    0.1,
    0.3,
    0.45,
    0.9,
    0.95,
)


def test_max_pulses_is_corollary_2_1_by_hand_on_a_grid() -> None:
    for alpha in ALPHAS:
        for range_ in (1, 2, 3, 4, 5, 8, 12, 16, 27, 32, 64, 81, 100, 128, 243, 256, 1000, 1024):
            for deadzone in range(0, range_ + 3):  # past the range too: one pulse is enough
                want = _corollary_by_hand(alpha, deadzone, range_)
                assert max_pulses(alpha, deadzone, range_) == want, (alpha, deadzone, range_)


def test_max_pulses_at_exact_powers_of_alpha() -> None:
    """deadzone = range * alpha**k exactly: (ln Δo - ln Θ*)/ln α = k is an integer, alpha**k *
    range < deadzone fails, so n_o = Integer[k] + 1 = k + 1 (the paper's 0.5, 4, 128 -> 6 is one
    of these); an alpha one ulp smaller meets the deadzone after k pulses, one ulp larger after
    k + 1."""
    seen = 0
    for alpha in DYADIC:
        p, q = alpha.as_integer_ratio()
        for k in range(1, 12):
            for c in (1, 3, 5):
                range_, deadzone = c * q**k, c * p**k
                if range_ > 2**40:
                    continue
                seen += 1
                assert max_pulses(alpha, deadzone, range_) == k + 1, (alpha, deadzone, range_)
                below, above = math.nextafter(alpha, 0.0), math.nextafter(alpha, 1.0)
                assert max_pulses(below, deadzone, range_) == k, (below, deadzone, range_)
                assert max_pulses(above, deadzone, range_) == k + 1, (above, deadzone, range_)
                # one count either side of the boundary
                assert max_pulses(alpha, deadzone + 1, range_) == k
                assert max_pulses(alpha, deadzone - 1, range_) == _corollary_by_hand(
                    alpha, deadzone - 1, range_
                )
    assert seen > 150


def test_max_pulses_is_one_when_the_range_is_within_the_deadzone() -> None:
    for alpha in (0.05, 0.5, 0.95, math.nextafter(0.5, 0.0)):
        for range_ in (1, 2, 7, 100):
            for deadzone in (range_, range_ + 1, 10 * range_):
                assert max_pulses(alpha, deadzone, range_) == 1


def test_condition_10_is_evaluated_in_float64() -> None:
    """float32 statistics are widened before (10) is evaluated: a borderline left-hand side must
    not move with the precision of the caller's arrays."""
    rng = np.random.default_rng(5)
    lo = rng.uniform(-60, 60, 500).astype(np.float32)
    hi = (lo + rng.uniform(0, 9, 500)).astype(np.float32)
    d = (rng.integers(1, 70, 500) * rng.choice([-1, 1], 500)).astype(np.float32)
    scatter, centre = ((hi - lo) / 2).astype(np.float32), ((hi + lo) / 2).astype(np.float32)
    got = margin(scatter, centre, d)
    s64, c64, d64 = (x.astype(np.float64) for x in (scatter, centre, d))
    assert got.dtype == np.float64
    np.testing.assert_array_equal(got, (s64 + np.abs(c64 - d64)) / np.abs(d64))
    got = lhs_bounds(lo, hi, d)
    lo64, hi64 = lo.astype(np.float64), hi.astype(np.float64)
    assert got.dtype == np.float64
    np.testing.assert_array_equal(got, np.maximum(hi64 - d64, d64 - lo64) / np.abs(d64))


def test_design_alpha_keeps_the_reserve_below_alpha() -> None:
    assert design_alpha(0.5, 0.0) == 0.5
    assert design_alpha(0.5, 0.1) == 0.5 * (1.0 - 0.1)
    assert design_alpha(0.8, 0.25) == pytest.approx(0.6, abs=1e-15)
    assert design_alpha(np.float32(0.5), np.float32(0.5)) == 0.25
    assert type(design_alpha(np.float32(0.5), np.float32(0.5))) is float
    assert design_alpha(0.5, DEFAULT_RESERVE) < 0.5


def test_round_half_away_from_zero() -> None:
    x = [-3.5, -2.5, -1.5, -0.5, -0.4, -0.0, 0.0, 0.4, 0.5, 1.5, 2.5, 3.5, 2.49, -2.51, 7.0, -7.0]
    want = [-4, -3, -2, -1, 0, 0, 0, 0, 1, 2, 3, 4, 2, -3, 7, -7]
    got = round_half_away(np.array(x))
    assert got.dtype == np.int64
    assert got.tolist() == want
    assert round_half_away(x).tolist() == want  # a list too
    assert round_half_away(np.array([3, -3, 0])).tolist() == [3, -3, 0]  # integers unchanged
    # float32 input is rounded in float64: its largest value below 1/2 rounds to 0, not to 1
    half_minus = np.nextafter(np.float32(0.5), np.float32(0.0))
    assert round_half_away(np.array([half_minus, -half_minus])).tolist() == [0, 0]
    # the largest binary64 below 1/2, where floor(x + 0.5) gives 1 (x + 0.5 rounds up to 1.0)
    below = np.nextafter(0.5, 0.0)
    assert round_half_away(np.array([below, -below])).tolist() == [0, 0]
    # just below and at the halves of large values, where x + 0.5 is not exact either
    big = float(2**52 - 1) + 0.5
    assert round_half_away(np.array([big, -big])).tolist() == [2**52, -(2**52)]
    assert round_half_away(np.array([np.nextafter(2.5, 0.0), 2.5])).tolist() == [2, 3]


def test_worst_is_the_largest_left_hand_side_and_its_d() -> None:
    """condition.worst: None entries (inside the deadzone) are skipped, ties go to the largest d,
    and a certificate with no value outside the deadzone has no worst."""
    from toolkit.condition import worst

    assert worst([None, 0.2, 0.45, None, 0.1], [-2, -1, 0, 1, 2]) == (0.45, 0)
    assert worst([0.3, None, 0.3], [-5, 0, 5]) == (0.3, 5)
    assert worst([0.3, 0.3], [-5, -4]) == (0.3, -4)
    assert worst([None, None], [-1, 1]) == (None, None)
    assert worst([], []) == (None, None)
    with pytest.raises(ValueError):
        worst([0.1, 0.2], [1])
