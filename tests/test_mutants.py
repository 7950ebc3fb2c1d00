"""Tests that kill surviving mutants (``make mutate``) of modules whose test files others own.

Each test names the module and the mutant it was written against; docs/mutants.md lists the
mutants that no test can kill (equivalent: no observable change).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pyarrow as pa
import pytest

from toolkit.errors import DataError, UsageError

# --- toolkit/response/statistics.py ----------------------------------------------------------


def test_shape_statistics_settling_time_is_the_largest_per_shape() -> None:
    """x_shape_statistics__mutmut_21, _22: the settling times reach the statistics."""
    from toolkit.response.statistics import shape_statistics

    codes = np.array([0, 0, 1, 1, 1, 2])
    disp = np.array([5, 7, -3, -3, -1, 0])
    settle = np.array([0.02, 0.05, np.nan, 0.03, 0.01, np.nan])
    out = shape_statistics(codes, disp, 4, settling_time=settle)
    np.testing.assert_array_equal(out["settling_time"], [0.05, 0.03, np.nan, np.nan])
    assert out["n"].tolist() == [2, 3, 1, 0]
    assert out["min"].tolist()[:3] == [5, -3, 0] and out["max"].tolist()[:3] == [7, -1, 0]
    assert np.isnan(shape_statistics(codes, disp, 4)["settling_time"]).all()


def test_shape_statistics_names_the_centre_rules() -> None:
    """x_shape_statistics__mutmut_4, _5, _6: the message lists the rules."""
    from toolkit.response.statistics import CENTRE_RULES, shape_statistics

    with pytest.raises(UsageError) as err:
        shape_statistics(np.array([0]), np.array([1]), 1, centre="mode")
    assert str(err.value).startswith(f"centre must be one of {', '.join(CENTRE_RULES)}, not 'mode'")


def test_shape_statistics_by_hand() -> None:
    """x__statistics_from_runs__mutmut_4 (a shape of one experiment has statistics), _8, _15,
    _18, _33, _36 (no experiment at all, or one), _45, _52 (codes without experiments), _54 (the
    midrange rule by name), _129 (the mean rule with the last code empty), _155, _156, _158 (no
    warning for a centre of 0), x__runs_by_code__mutmut_8, _10 (whole displacements given as
    floats are counts), _41 (no warning without experiments).

    [0, 1, 5]: midrange 2.5 (the mean would be 2), scatter 2.5, relative 1; [7]: centre 7,
    scatter 0. A code without experiments has n = 0, NaN statistics and min = max = 0 (the int64
    columns; the docstring's "NaN elsewhere" covers the float ones)."""
    from toolkit.response.statistics import shape_statistics

    out = shape_statistics(np.array([0, 0, 0, 2]), np.array([0, 1, 5, 7]), 4, centre="midrange")
    assert out["n"].tolist() == [3, 0, 1, 0]
    assert out["min"].tolist() == [0, 0, 7, 0] and out["max"].tolist() == [5, 0, 7, 0]
    np.testing.assert_array_equal(out["centre"], [2.5, np.nan, 7.0, np.nan])
    np.testing.assert_array_equal(out["scatter"], [2.5, np.nan, 0.0, np.nan])
    np.testing.assert_array_equal(out["relative_scatter"], [1.0, np.nan, 0.0, np.nan])
    mean = shape_statistics(np.array([0, 0, 0, 2]), np.array([0, 1, 5, 7]), 4, centre="mean")
    np.testing.assert_array_equal(mean["centre"], [2.0, np.nan, 7.0, np.nan])
    import warnings

    with warnings.catch_warnings():  # centres of 0: scatter / 0 and 0 / 0, quietly NaN
        warnings.simplefilter("error")
        zero = shape_statistics(np.array([0, 0, 1, 1]), np.array([-1, 1, 0, 0]), 2)
    np.testing.assert_array_equal(zero["relative_scatter"], [np.nan, np.nan])
    assert zero["scatter"].tolist() == [1.0, 0.0]
    floats = shape_statistics(np.array([0, 0, 0, 2]), np.array([0.0, 1.0, 5.0, 7.0]), 4)
    assert floats["min"].tolist() == [0, 0, 7, 0] and floats["max"].tolist() == [5, 0, 7, 0]
    assert floats["min"].dtype == np.int64 and floats["centre"].tolist()[0] == 2.5
    one = shape_statistics(np.array([0]), np.array([7]), 2)
    assert one["n"].tolist() == [1, 0] and one["min"].tolist() == [7, 0]
    np.testing.assert_array_equal(one["centre"], [7.0, np.nan])
    for rule in ("midrange", "mean", "median"):  # median: once an IndexError (empty runs)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            none = shape_statistics(np.zeros(0, np.int64), np.zeros(0, np.int64), 2, centre=rule)
        assert none["n"].tolist() == [0, 0] and none["min"].tolist() == [0, 0]
        assert none["max"].tolist() == [0, 0] and none["centre"].isna().all()


def test_shape_statistics_of_keys_beyond_int64() -> None:
    """x__runs_by_code__mutmut_50, _53, _131, _134, _135 (the lexsort's runs), _85, _86 (int32
    keys only below 2**31): 16 codes times a span of about 2**61 counts do not fit
    one int64 key, so the runs come from the lexsort; per code the extremes and the median are
    those of the code's own displacements."""
    import statistics

    from toolkit.response.statistics import shape_statistics

    rng = np.random.default_rng(4)
    codes = rng.integers(0, 16, 600)
    x = rng.integers(-(2**60), 2**60, 600)
    got = shape_statistics(codes, x, 16, centre="median")
    for c in range(16):
        v = x[codes == c]
        assert (got.loc[c, "n"], got.loc[c, "min"], got.loc[c, "max"]) == (len(v), v.min(), v.max())
        assert got.loc[c, "centre"] == pytest.approx(statistics.median(v.tolist()), rel=1e-12)
    # The first value again in another code, after a smaller one: its own run.
    edge = shape_statistics(np.array([0, 1, 1, 15]), np.array([2**60, -(2**60), 2**60, 0]), 16)
    assert edge["min"].tolist()[:2] == [2**60, -(2**60)] and edge["max"].tolist()[:2] == [2**60] * 2
    same = shape_statistics(np.array([0, 1, 15]), np.array([2**60, 2**60, -(2**60)]), 16)
    assert same["min"].tolist()[:2] == [2**60] * 2 and same["max"].tolist()[:2] == [2**60] * 2
    # Two codes over 2**31 - 1 counts: keys above int32 in the sort of the keys.
    wide = shape_statistics(np.array([0, 0, 1, 1]), np.array([0, 2**31 - 2, 5, 2**31 - 2]), 2)
    assert wide["min"].tolist() == [0, 5] and wide["max"].tolist() == [2**31 - 2] * 2


def test_estimate_xi_by_hand() -> None:
    """x_estimate_xi__mutmut_7 (|centre| = min_centre counts), _11 .. _28 (the keys and the rule),
    _33 .. _36, _66 .. _69 (no warning for a centre of 0), _42, _50, _54 .. _57 (the largest
    relative scatter and its shape), _80, _94 .. _97 (the inflated one and its shape).

    Eligible (|centre| >= 10): c (centre 10: scatter 3, 0.3; bounds 5, 16: 6 / 10), d (-20: 8,
    0.4; -30, -12: 10 / 20) and e (50: 5, 0.1; 40, 95: 45 / 50). f (9.5, relative 0.95) is not;
    a and b (centre 0) divide by 0."""
    import warnings

    import pandas as pd

    from toolkit.response.statistics import estimate_xi

    table = pd.DataFrame(
        {
            "shape_id": ["a", "b", "c", "d", "e", "f"],
            "centre": [0.0, 0.0, 10.0, -20.0, 50.0, 9.5],
            "scatter": [2.0, 0.0, 3.0, 8.0, 5.0, 9.0],
            "lower": [-3.0, 0.0, 5.0, -30.0, 40.0, 0.0],
            "upper": [3.0, 0.0, 16.0, -12.0, 95.0, 19.0],
        }
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = estimate_xi(table)
    assert out == {
        "value": 0.4,
        "shape_id": "d",
        "inflated": 0.9,
        "inflated_shape_id": "e",
        "shapes": 3,
        "min_centre": 10.0,
        "rule": (
            "largest scatter / |centre| over shapes with |centre| >= min_centre counts; "
            "`inflated`: the same with max(upper - centre, centre - lower) as the scatter"
        ),
    }


def test_noise_scale_by_hand() -> None:
    """x_noise_scale__mutmut_44 .. _51 (the keys of the fit), _61 (c0 at least 1 count, not 2),
    _68, _74 (a scale of 1 where the centre is NaN).

    Scatters on s0 + k |centre| exactly, so the weighted non-negative fit is exact: 1 + 0.1 |c|
    (c0 = 10), 0.15 + 0.1 |c| (c0 = 1.5) and 0.05 + 0.1 |c| (c0 = 0.5, raised to 1)."""
    from toolkit.response.statistics import noise_scale

    centre, n = np.array([10.0, -30.0, np.nan]), np.array([2, 5, 0])
    for s0, c0 in ((1.0, 10.0), (0.15, 1.5), (0.05, 1.0)):
        scale, info = noise_scale(centre, s0 + 0.1 * np.abs(centre), n)
        assert set(info) == {"s0", "k", "c0", "shapes"} and info["shapes"] == 2
        assert info["s0"] == pytest.approx(s0, rel=1e-9) and info["k"] == pytest.approx(0.1)
        assert info["c0"] == pytest.approx(c0, rel=1e-9)
        np.testing.assert_allclose(scale, [10.0 + c0, 30.0 + c0, 1.0], rtol=1e-9)


def test_noise_scale_weights_and_the_shapes_it_fits_on() -> None:
    """x_noise_scale__mutmut_13, _14 (which shapes are fitted), _25, _28 (the weights).

    Scatters off the line s0 + k |c|: the fit is the weighted least squares with weights
    1 / (|c| + 1), solved here with numpy on the shapes of two or more experiments only (a shape of
    one experiment has a scatter of 0 that says nothing)."""
    from toolkit.response.statistics import noise_scale

    centre = np.array([2.0, 5.0, 12.0, -30.0, 60.0, 40.0, np.nan])
    scatter = np.array([1.0, 1.2, 2.9, 3.1, 7.5, 0.0, np.nan])
    n = np.array([10, 10, 10, 10, 10, 1, 0])
    use = n >= 2
    w = 1.0 / (np.abs(centre[use]) + 1.0)
    design = np.column_stack([np.ones(use.sum()), np.abs(centre[use])]) * w[:, None]
    (s0, k), *_ = np.linalg.lstsq(design, scatter[use] * w, rcond=None)
    assert s0 > 0 and k > 0  # inside the non-negative orthant: nnls gives the same
    scale, info = noise_scale(centre, scatter, n)
    assert info["shapes"] == 5
    assert info["s0"] == pytest.approx(s0, rel=1e-9) and info["k"] == pytest.approx(k, rel=1e-9)
    np.testing.assert_allclose(scale[:6], np.abs(centre[:6]) + max(s0 / k, 1.0), rtol=1e-9)


def test_shape_statistics_median_of_the_last_shape_and_integer_extremes() -> None:
    """x__statistics_from_runs__mutmut_117 (the lower middle clipped one entry early) and _211
    (max as float64): the last shape's one distinct value, twice, is its median; min and max are
    int64 counts."""
    from toolkit.response.statistics import shape_statistics

    out = shape_statistics(np.array([0, 1, 1]), np.array([0, 10, 10]), 2, centre="median")
    assert out["centre"].tolist() == [0.0, 10.0]
    assert out["min"].dtype == np.int64 and out["max"].dtype == np.int64


def test_a_shape_of_one_experiment_changes_no_other_shape_s_bounds() -> None:
    """x__loo_centre__mutmut_105 (the median's lower middle past the last entry),
    x_inflated_bounds__mutmut_126, _134 (the residuals of shapes of one experiment, which say
    nothing about the scatter, in the pools): adding a shape of one experiment, last in code order
    and in the pool order (so that it takes no other shape's place in a window), leaves every other
    shape's bounds as they were."""
    from toolkit.response.statistics import inflated_bounds

    rng = np.random.default_rng(7)
    centres = np.array([20.0, 30.0, 40.0, 50.0])
    x = [np.rint(c + rng.normal(0, 0.1 * c, 12)).astype(np.int64) for c in centres]
    for rule, coverage in (("midrange", 0.9), ("median", 0.9), ("mean", 0.9), ("midrange", 0.5)):
        codes = np.repeat(np.arange(4), 12)
        disp = np.concatenate(x)
        centre = np.array([_centre(v, rule) for v in x])
        key = np.array([1.0, 2.0, 4.0, 5.0])
        base = inflated_bounds(codes, disp, centre, np.zeros(4, np.int64), key, window=2,
                               centre_rule=rule)  # fmt: skip
        lone = inflated_bounds(
            np.append(codes, 4), np.append(disp, 60), np.append(centre, 60.0),
            np.zeros(5, np.int64), np.append(key, 6.0), window=2, centre_rule=rule,
            scale=np.append(np.abs(centre) + 1.0, 61.0), coverage=coverage,
        )  # fmt: skip
        with_scale = inflated_bounds(codes, disp, centre, np.zeros(4, np.int64), key, window=2,
                                     centre_rule=rule, scale=np.abs(centre) + 1.0,
                                     coverage=coverage)  # fmt: skip
        assert base["pool"].tolist() == [36, 48, 48, 36], rule
        for name in ("lower", "upper", "pool", "rank"):
            np.testing.assert_array_equal(
                lone[name][:4], with_scale[name], err_msg=f"{rule} {name}"
            )


def _centre(v: np.ndarray, rule: str) -> float:
    if rule == "midrange":
        return (v.min() + v.max()) / 2.0
    return float(np.median(v)) if rule == "median" else float(v.mean())


def _bounds(codes, x, centre, key, **kwargs) -> dict:
    """inflated_bounds in one group (a shape per order_key), the lists of its figures."""
    from toolkit.response.statistics import inflated_bounds

    out = inflated_bounds(
        np.array(codes, dtype=np.int64),
        np.array(x, dtype=np.int64),
        np.array(centre, dtype=np.float64),
        np.zeros(len(centre), dtype=np.int64),
        np.array(key, dtype=np.float64),
        **kwargs,
    )
    for name in ("pool", "rank"):
        assert out[name].dtype == np.int64, name
    return {k: (v if k == "excluded" else v.tolist()) for k, v in out.items()}


def test_inflated_bounds_of_one_shape_by_hand() -> None:
    """x__members__mutmut_22, _34 (members outside the pools read past the runs),
    x__loo_centre__mutmut_38 (the last shape's lone minimum left in its own leave-one-out
    centre), x_inflated_bounds__mutmut_1, _2 (the default centre rule), _313, _315, _319, _321
    (pool and rank as float).

    One shape, default window 2 (the pool is the shape alone) and no noise fit (one shape): scale
    1. [3, 7]: leave-one-out residuals 3 - 7 = -4 and 7 - 3 = +4; N = 2, no rank reaches 90 %
    confidence, so m = 2 (the pooled extreme, q = 1): bounds 5 -/+ 4, confidence
    P(Binomial(2, 0.9) <= 1) = 1 - 0.81. [0, 1, 2, 9], midrange 4.5: the midrange of the others
    of 0 is (1 + 9) / 2 = 5 (their mean would be 4), of 9 it is 1: bounds 4.5 - 5 and 4.5 + 8.
    """
    out = _bounds([0, 0], [3, 7], [5.0], [0.0])
    assert out["lower"] == [1.0] and out["upper"] == [9.0]
    assert out["pool"] == [2] and out["rank"] == [2] and out["excluded"] == 0
    assert out["confidence"] == [pytest.approx(0.19, rel=1e-12)]
    out = _bounds([0, 0, 0, 0], [0, 1, 2, 9], [4.5], [0.0])
    assert out["lower"] == [-0.5] and out["upper"] == [12.5]
    assert out["pool"] == [4] and out["rank"] == [4]
    assert out["confidence"] == [pytest.approx(1 - 0.9**4, rel=1e-12)]


def test_inflated_bounds_regime_rule_by_hand() -> None:
    """x_inflated_bounds__mutmut_192 (the floor of one count), _195 (a neighbour at exactly
    regime_ratio times the median stays), _198, _199 (the count of pairs left out), _209 (a
    neighbour of one experiment adds nothing to the pool).

    Window 1, scale 1, q = 1 everywhere (pools of 2 to 6: no rank reaches 90 % confidence).
    Ranges 0, 0, 4: the middle shape's neighbourhood has median range 0, floored to one count, so
    3 counts is the most a neighbour may span; the third (4) is left out of the middle pool (one
    pair) but not of its own (median 2). Ranges 1, 1, 3 and a shape of one experiment: 3 is
    exactly 3 times the median 1, so it stays; the lone shape takes its neighbour's deviations
    (+/- 3) and adds none.
    """
    out = _bounds([0, 0, 1, 1, 2, 2], [10, 10, 20, 20, 30, 34], [10, 20, 32], [0, 1, 2],
                  window=1, scale=np.ones(3))  # fmt: skip
    assert out["lower"] == [10.0, 20.0, 28.0] and out["upper"] == [10.0, 20.0, 36.0]
    assert out["pool"] == [4, 4, 4] and out["excluded"] == 1
    out = _bounds([0, 0, 1, 1, 2, 2, 3], [10, 11, 20, 21, 30, 33, 50], [10.5, 20.5, 31.5, 50],
                  [0, 1, 2, 3], window=1, scale=np.ones(4))  # fmt: skip
    assert out["lower"] == [9.5, 17.5, 28.5, 47.0] and out["upper"] == [11.5, 23.5, 34.5, 53.0]
    assert out["pool"] == [4, 6, 4, 2] and out["rank"] == [4, 6, 4, 2] and out["excluded"] == 0
    assert out["confidence"] == pytest.approx([1 - 0.9**4, 1 - 0.9**6, 1 - 0.9**4, 0.19])


def test_inflated_bounds_ties_are_ordered_by_the_tiebreak() -> None:
    """x_inflated_bounds__mutmut_52: shapes of one order_key are neighbours in tiebreak order.

    Four shapes of key 0, window 1, no regime rule (ratio 1e9), tiebreak 0, 2, 1, 3: the pools
    are {0, 2}, {0, 2, 1}, {2, 1, 3}, {1, 3}; shape 1 (all at 10) takes shape 3's +/- 10, not
    shape 0's +/- 2 as in code order.
    """
    out = _bounds([0, 0, 1, 1, 2, 2, 3, 3], [0, 2, 10, 10, 20, 20, 30, 40], [1, 10, 20, 35],
                  [0, 0, 0, 0], window=1, scale=np.ones(4), regime_ratio=1e9,
                  tiebreak=np.array([0, 2, 1, 3]))  # fmt: skip
    assert out["lower"] == [-1.0, 0.0, 18.0, 25.0] and out["upper"] == [3.0, 20.0, 22.0, 45.0]
    assert out["pool"] == [4, 6, 6, 4]


def test_inflated_bounds_default_scale_is_the_noise_fit() -> None:
    """x_inflated_bounds__mutmut_89, _94, _95, _98: without ``scale`` the deviations are
    normalised by noise_scale of the shapes' own scatter.

    [8, 12] (centre 10, scatter 2) and [26, 34] (30, 4) lie on scatter = 1 + 0.1 |centre|, so
    c0 = 10 and the scales are 20 and 40: both shapes' normalised deviations are +/- 0.2 and
    their pooled bounds (window 1) are 10 -/+ 4 and 30 -/+ 8. With scale 1 the first would take
    the second's +/- 8 counts.
    """
    out = _bounds([0, 0, 1, 1], [8, 12, 26, 34], [10, 30], [0, 1], window=1)
    assert out["lower"] == pytest.approx([6.0, 22.0], rel=1e-12)
    assert out["upper"] == pytest.approx([14.0, 38.0], rel=1e-12)


def test_inflated_bounds_mean_rule_with_a_single_experiment_is_quiet() -> None:
    """x__loo_centre__mutmut_122, _124: the 0 / 0 of a shape of one experiment (mean rule) raises
    no warning. Its leave-one-out centre is NaN; it takes its neighbour's deviations: [1, 3]
    about the mean of the other, -/+ 2."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = _bounds([0, 1, 1], [5, 1, 3], [5, 2], [0, 1], centre_rule="mean")
    assert out["lower"] == [3.0, 0.0] and out["upper"] == [7.0, 4.0]
    assert out["pool"] == [2, 2]


def test_inflated_bounds_of_a_pool_of_none_and_of_rank_one() -> None:
    """x__order_index__mutmut_73 (rank 1 is allowed), _77, _91 (the confidence of an empty pool
    is 0). A shape of one experiment pools nothing: its bounds are its one value, rank 0,
    confidence 0. [3, 7] at coverage 0.5, confidence 0.2: P(Binomial(2, 0.5) <= 0) = 0.25 already
    reaches 0.2, so m = 1 (q = 2): the second largest residual, -4, and the second smallest, +4,
    fall inside the raw extremes, which are the bounds."""
    out = _bounds([0], [5], [5.0], [0.0])
    assert (out["lower"], out["upper"], out["pool"], out["rank"]) == ([5.0], [5.0], [0], [0])
    assert out["confidence"] == [0.0]
    out = _bounds([0, 0], [3, 7], [5.0], [0.0], coverage=0.5, confidence=0.2)
    assert (out["lower"], out["upper"], out["pool"], out["rank"]) == ([3.0], [7.0], [2], [1])
    assert out["confidence"] == [0.25]


@pytest.mark.parametrize(
    ("coverage", "confidence", "n"),
    [
        (0.75, 6.193943531973723e-161, 287),  # binom.ppf one below the rank
        (0.3, 6.09017489020978e-71, 1431),
        (0.75, 5.519120920317817e-63, 639),
        (0.75, 1.3949072267509175e-77, 348),  # binom.ppf one above the rank
        (0.5, 1.1917540784142115e-54, 1264),
        (0.9140121127761205, 4.517390109927228e-248, 563),
        (0.2, 0.9999999999999999, 675),  # one above, on a CDF that equals the confidence
        (1e-16, 0.9999999999999983, 16),  # the rank 1, binom.ppf one above: down from m = 2
        (1e-16, 0.9999999999999877, 123),  # the rank 1, binom.ppf two above
    ],
)
@pytest.mark.filterwarnings("ignore:Error in function boost:RuntimeWarning")  # at coverage 1e-16
def test_order_index_settles_the_rank_where_the_ppf_is_off(coverage, confidence, n) -> None:
    """x__order_index__mutmut_19, _20, _28, _32, _38, _40, _42, _43, _51, _52, _54, _60 (the
    loops that settle the rank on the CDF): at these
    confidences scipy's binom.ppf is one off, and the rank is still the smallest m with
    P(Binomial(n, coverage) <= m - 1) >= confidence, found here by walking the CDF."""
    from scipy import stats

    from toolkit.response.statistics import _order_index

    cdf = stats.binom.cdf(np.arange(n), n, coverage)
    want = int(np.argmax(cdf >= confidence)) + 1 if (cdf >= confidence).any() else n
    m, achieved = _order_index(np.array([n]), coverage, confidence)
    assert int(np.nan_to_num(stats.binom.ppf(confidence, n, coverage))) + 1 != want
    assert m.tolist() == [want] and achieved.tolist() == [cdf[want - 1]]


def test_inflated_bounds_do_not_pool_across_the_sign() -> None:
    """x__pool_positions__mutmut_82: a negative shape first in its group (position 0) does not
    pool with the positive one after it. [-10, -6] keeps its own -/+ 4; [10, 30] its -/+ 20."""
    out = _bounds([0, 0, 1, 1], [-10, -6, 10, 30], [-8, 20], [-1, 1], window=1,
                  scale=np.ones(2), direction=np.array([-1, 1]))  # fmt: skip
    assert out["lower"] == [-12.0, 0.0] and out["upper"] == [-4.0, 40.0]
    assert out["pool"] == [2, 2]


def test_inflated_bounds_refusals_name_the_argument() -> None:
    """x_inflated_bounds__mutmut_4 .. _14 (the names in check_fraction's messages), _15, _20
    (window), _24 .. _28 (regime_ratio: infinity refused, 1 and 1.5 accepted)."""
    args = ([0, 0], [3, 7], [5.0], [0.0])
    for name in ("coverage", "confidence"):
        with pytest.raises(UsageError, match=rf"^{name} must be a number in \(0, 1\), got 1\.5$"):
            _bounds(*args, **{name: 1.5})
    for window in (1.5, -1):
        with pytest.raises(
            UsageError, match=rf"^window must be a non-negative integer, not {window}$"
        ):
            _bounds(*args, window=window)
    for ratio in (math.inf, 0.5):
        with pytest.raises(UsageError, match=rf"^regime_ratio must be at least 1, not {ratio}$"):
            _bounds(*args, regime_ratio=ratio)
    for ratio in (1.0, 1.5):
        out = _bounds(*args, regime_ratio=ratio)
        assert out["lower"] == [1.0] and out["upper"] == [9.0]


# --- toolkit/verify/episodes.py --------------------------------------------------------------


def _table(deadzone: int = 1, range_: int = 12, alpha: float = 0.5):
    from tests.test_controller import HAND, make_doc
    from toolkit.controller import ControllerTable

    return ControllerTable(make_doc(HAND, deadzone=deadzone, range_=range_, alpha=alpha))


# Error sequences (before the first pulse, after each pulse) for deadzone 1, range 12, alpha 0.5,
# max_pulses 4, with the figures worked out by hand below; each sits on a boundary of the rule.
EPISODES = [
    [12, 6, 3, 1],  # |e1| = range: counted; reach 3 <= its bound 4; one cycle contracts (1 < 1.5)
    [1, 0],  # starts inside: reach 0, its cycle from |e| = deadzone is not counted
    [5, -3, 2, -1],  # reach 3 = its bound 3 (not exceeded); final |e| = deadzone
    [20, 9, 4, 2, 1],  # |e1| > range: neither cycle 20 -> 9 nor the corollary counts it
    [10, 7, 6, 5, 4, 3],  # never reaches the deadzone: exceeded, over max_pulses
    [8, 4, 2, 2, 1],  # reach 4 = max_pulses: a success; 4 = 0.5 * 8 does not contract
    [3, 2, 2, 1],  # reach 3 > its bound 2: exceeded, yet within max_pulses
]


def test_episode_figures_by_hand() -> None:
    """x_episode_figures__mutmut_42, _43, _44, _51, _55, _68, _130, _131, _132, _145: the success
    rule, Corollary 2.1 per episode and the contraction of Theorem 2.1 on their boundaries."""
    from toolkit.verify.episodes import episode_figures

    table = _table()
    assert table.max_pulses == 4
    out = episode_figures(EPISODES, table, 0.1)
    assert out["episodes"] == 7
    assert out["initial_inside"] == 1
    assert out["success"] == 6
    assert out["success_rate"] == pytest.approx(6 / 7)
    assert out["reached_rate"] == pytest.approx(6 / 7)
    assert out["max_pulses"] == 4
    assert out["over_max_pulses"] == 1
    assert out["corollary_exceeded"] == 2
    assert out["contraction"] == {
        "cycles": 21,
        "contracting": 2,
        "fraction": pytest.approx(2 / 21),
        "alpha": 0.5,
    }
    assert out["pulses"] == {"mean": pytest.approx(17 / 6), "p95": 4.0, "max": 4.0}
    assert out["time_to_position"] == {
        "mean": pytest.approx(1.7 / 6),
        "p95": pytest.approx(0.4),
        "max": pytest.approx(0.4),
    }
    final = out["final_error"]
    assert final["mean"] == pytest.approx(8 / 7) and final["p95"] == 3.0 and final["max"] == 3.0
    assert final["within_deadzone"] == pytest.approx(6 / 7)
    assert final["histogram"] == {"-1": 1, "0": 1, "1": 4, "3": 1}


def test_corollary_is_held_against_an_initial_error_at_the_range() -> None:
    """x_episode_figures__mutmut_55: |e1| = range is inside the guarantee."""
    from toolkit.verify.episodes import episode_figures

    table = _table()
    assert episode_figures([[12, 11, 10, 9, 8, 1]], table, 0.1)["corollary_exceeded"] == 1
    assert episode_figures([[13, 11, 10, 9, 8, 1]], table, 0.1)["corollary_exceeded"] == 0
    assert episode_figures([[11, 10, 9, 8, 7, 1]], table, 0.1)["corollary_exceeded"] == 1


def test_episode_figures_of_no_episodes() -> None:
    """x_episode_figures__mutmut_99, _104, _143: no episodes give None rates, not NaN."""
    from toolkit.verify.episodes import episode_figures

    out = episode_figures([], _table(), 0.1)
    assert out["episodes"] == 0 and out["success"] == 0 and out["over_max_pulses"] == 0
    assert out["success_rate"] is None and out["reached_rate"] is None
    assert out["final_error"]["within_deadzone"] is None
    assert out["contraction"]["fraction"] is None
    assert out["pulses"] == {"mean": None, "p95": None, "max": None}
    assert out["final_error"]["histogram"] == {}


def test_percentile_and_stats() -> None:
    """x_percentile__mutmut_2, x_stats__mutmut_19."""
    from toolkit.verify.episodes import percentile, stats

    assert percentile(np.array([3.0]), 95) == 3.0
    assert percentile(np.array([]), 95) is None
    values = np.arange(1.0, 101.0)
    assert stats(values) == {"mean": 50.5, "p95": 95.0, "max": 100.0}
    assert stats(np.array([])) == {"mean": None, "p95": None, "max": None}


GOLDEN_STARTS = [675396, 414506, 916296]
GOLDEN_OFFSETS = [-49, 72, -9]
"""draw_episodes(1024000 counts per revolution, 3 episodes, targets 100, seed 1): a change of
the draw changes every report published for a seed."""


def test_draw_episodes_is_uniform_and_reproducible() -> None:
    """x_draw_episodes__mutmut_4, _14, _25, _26, _27: starts over [0, counts_per_rev), targets
    within ±targets inclusive, and the same episodes for a seed as every earlier report."""
    from types import SimpleNamespace

    from toolkit.verify.episodes import draw_episodes

    rig = SimpleNamespace(counts_per_rev=4)
    starts, goals = draw_episodes(rig, 4000, 2, seed=3)
    assert starts.dtype == np.int64 and goals.dtype == np.int64
    assert set(starts.tolist()) == {0, 1, 2, 3}
    assert set((goals - starts).tolist()) == {-2, -1, 0, 1, 2}
    starts, goals = draw_episodes(SimpleNamespace(counts_per_rev=1024000), 3, 100, seed=1)
    assert starts.tolist() == GOLDEN_STARTS
    assert (goals - starts).tolist() == GOLDEN_OFFSETS


def test_trace_episodes_picks_the_first_closest() -> None:
    """x_trace_episodes__mutmut_2, _5, _6, _8, _10, _14, _15: the episodes closest to Fig. 8 and
    Fig. 9's displacements, the first of equally close ones, each once."""
    from toolkit.verify.episodes import trace_episodes

    starts = np.array([100, 200, 300, 400, 500, 600], dtype=np.int64)
    offsets = np.array([9, 8, 30, -29, 8, -30], dtype=np.int64)
    assert trace_episodes(starts, starts + offsets) == [1, 5]
    assert trace_episodes(starts[:1], starts[:1] + 8) == [0]  # fewer episodes than figures
    # many equally close episodes: the first of them (a stable order), then the next one
    rng = np.random.default_rng(4)
    offsets = rng.choice([7, 8, 9], size=400)
    starts = rng.integers(0, 10_000, size=400)
    first_8, first_7 = (int(np.flatnonzero(offsets == v)[0]) for v in (8, 7))
    assert trace_episodes(starts, starts + offsets) == [first_8, first_7]


def test_pulse_traces_carry_the_episode() -> None:
    """x_pulse_traces__mutmut_11 .. _15: each trace holds its episode's start, target, period,
    torque and readings, in the order asked for."""
    from types import SimpleNamespace

    from toolkit.verify.episodes import pulse_traces

    eps = [
        SimpleNamespace(
            start=10 * k, target=10 * k + 3, torque=np.full(2, k), position=np.arange(k)
        )
        for k in range(3)
    ]
    group = SimpleNamespace(episodes=np.array([5, 2, 9], dtype=np.int64))
    out = pulse_traces(SimpleNamespace(episodes=eps), group, [9, 5], 0.001)
    assert [t.episode for t in out] == [9, 5]
    for trace, ep in zip(out, (eps[2], eps[0]), strict=True):
        assert (trace.start, trace.target, trace.sample_period) == (ep.start, ep.target, 0.001)
        assert trace.pulse_torque is ep.torque and trace.pulse_position is ep.position
        assert trace.pid_torque is None and trace.pid_position is None


# --- toolkit/certify.py ----------------------------------------------------------------------


def test_plan_validation_metadata_and_repeats() -> None:
    """x_plan_validation__mutmut_1, _11, _13, _32 .. _50: the plan's provenance and repeats."""
    import toolkit
    from toolkit.certify import plan_validation
    from toolkit.controller import table_sha256
    from toolkit.schemas import PLAN_VERSION

    table = _table()
    plan = plan_validation(table)
    meta = plan.metadata
    assert set(meta) == {
        "schema_version",
        "kind",
        "repeats",
        "range",
        "deadzone",
        "desired",
        "controller_sha256",
        "toolkit_version",
    }
    assert meta["schema_version"] == PLAN_VERSION and meta["kind"] == "validation"
    assert meta["repeats"] == 20 and set(plan.frame["repeats"]) == {20}
    assert meta["controller_sha256"] == table_sha256(table)
    assert meta["toolkit_version"] == toolkit.__version__
    assert (meta["range"], meta["deadzone"]) == (12, 1)
    assert plan_validation(table, repeats=1).metadata["repeats"] == 1
    with pytest.raises(UsageError, match=r"^repeats must be at least 1 counts, got 0$"):
        plan_validation(table, repeats=0)


def test_why_not_names_the_largest_deadzone_allowed() -> None:
    """x__why_not__mutmut_11 .. _22: the limit is min(max_deadzone, range - 1)."""
    from toolkit.certify import _why_not

    choice = {"keep": "deadzone", "deadzone": 14, "range": 12}
    assert _why_not(choice, None) == (
        "covering them needs a deadzone of 14 counts, beyond the largest allowed (11)"
    )
    assert _why_not(choice, 5).endswith("beyond the largest allowed (5)")
    assert _why_not(choice, 11).endswith("beyond the largest allowed (11)")
    assert _why_not(choice, 30).endswith("beyond the largest allowed (11)")


def test_certified_summary_names_a_shrunk_range() -> None:
    """xǁCertifiedǁsummary__mutmut_11: the range's change is added to the paragraph."""
    import pandas as pd

    from toolkit.certify import Certified

    table = _table()
    d = np.arange(-12, 13)
    inside = np.abs(d) <= 1
    frame = pd.DataFrame(
        {
            "displacement": d,
            "lhs_design": np.where(inside, np.nan, 0.25),
            "lhs": np.where(inside, np.nan, 0.3),
        }
    )
    text = Certified(table, frame, 1, [], design_range=20).summary()
    assert text == (
        "out-of-sample certificate: worst left-hand side of (10) 0.3000 on fresh data "
        "(design-time 0.2500) at alpha 0.5; deadzone 1 -> 1 counts, range 20 -> 12 counts, "
        f"max_pulses {table.max_pulses}"
    )
    assert ", range" not in Certified(table, frame, 1, []).summary()


def _hand_log(table, shift: dict[int, np.ndarray] | None = None):
    """The validation plan of ``table`` as a response table (tests/toy.py ``stats_row``): row i,
    shape ``p<i>``, serves the d in ``ds``; its two repeats moved min(ds) and max(ds) + 1 (d > 0),
    min(ds) - 1 and max(ds) (d < 0). Beside it the expected raw bounds per d."""
    import pandas as pd

    from tests.toy import stats_row
    from toolkit.certify import plan_validation

    plan = plan_validation(table, repeats=2)
    rows, bounds = [], {}
    for i, (torque, ds) in enumerate(zip(plan.frame["torque"], plan.metadata["desired"],
                                         strict=True)):  # fmt: skip
        lo, hi = (min(ds), max(ds) + 1) if ds[0] > 0 else (min(ds) - 1, max(ds))
        if len(torque):
            rows.append(stats_row(f"p{i}", np.asarray(torque), np.array([lo, hi])))
        else:  # the zero pulse: a rectangular row of one period without an amplitude
            rows.append(stats_row(f"p{i}", np.zeros(1), np.array([lo, hi])) | {"amplitude": None})
        bounds.update({d: (lo, hi, f"p{i}", rows[-1]) for d in ds})
    return pd.DataFrame(rows), bounds


def test_certify_on_a_hand_made_response_table() -> None:
    """x__response_shapes__mutmut_3 (the inflated bounds read), _27 .. _43 (the torque of a
    general row), _61 (a null amplitude is no torque), _84, _87 (the nearest row and its
    shape_id), xǁ_Shapesǁmatch__mutmut_33 (a row exactly the tolerance off matches), _38 (the
    nearest, not the first, of the rows that match), x__fresh_bounds__mutmut_26, _28 (n as
    int64), _35 (nothing inside the deadzone), x_certify__mutmut_347 .. _350 (the
    certificate's columns), and the certificate by hand.

    The hand table (deadzone 1, range 12, alpha 0.5; general pulses between its nodes): every
    pulse measured twice, so that the left-hand side of (10) at d is max(hi - d, d - lo) / |d|,
    1 / |d| for the d served alone: exactly alpha at d = +/-2, which breaks (10) (lhs >= alpha).
    The deadzone rises to 2 (the range choice, range 1, is infeasible)."""
    import pandas as pd

    from toolkit.certify import certify
    from toolkit.condition import max_pulses

    table = _table()
    log, bounds = _hand_log(table)
    assert set(log["kind"]) == {"general", "rectangular"}
    # A second row of the pulse for 7, 5e-5 N·m off on each sample (within the tolerance 1e-4)
    # and wild: the nearest row, the exact one, is the measurement of that pulse.
    near = log[log["shape_id"] == bounds[7][2]].iloc[0].to_dict()
    near.update(shape_id="near7", torque=[v + 5e-5 for v in near["torque"]], min=-50, max=90,
                lower=-60.0, upper=100.0)  # fmt: skip
    # First, a rectangular row of one period without an amplitude: the zero pulse, which serves
    # no d (the pulse for 2 is 1 N·m for one period).
    zero = log[log["shape_id"] == bounds[2][2]].iloc[0].to_dict()
    zero.update(shape_id="zero", amplitude=None, min=-40, max=40, lower=-50.0, upper=50.0)
    log = pd.concat([pd.DataFrame([zero, near]), log], ignore_index=True)
    cert = certify(table, log)
    d_all = list(range(-12, 13))
    lhs = {d: max(bounds[d][1] - d, d - bounds[d][0]) / abs(d) for d in d_all if abs(d) > 1}
    assert lhs[2] == lhs[-2] == 0.5 and lhs[12] == 2 / 12 and lhs[-10] == 3 / 10
    oos = cert.table.out_of_sample
    assert cert.broken == oos["broken"] == [-2, 2]
    assert (cert.deadzone, cert.range, cert.kept, oos["deadzone"]) == (2, 12, "deadzone", 2)
    assert cert.max_pulses == max_pulses(0.5, 2, 12)
    assert cert.choices == [
        {"keep": "deadzone", "deadzone": 2, "range": 12, "max_pulses": max_pulses(0.5, 2, 12),
         "feasible": True},
        {"keep": "range", "deadzone": 1, "range": 1, "max_pulses": None, "feasible": False},
    ]  # fmt: skip
    assert oos["displacement"] == d_all
    assert oos["lhs"] == [lhs.get(d) for d in d_all]
    assert oos["lower"] == [None if abs(d) <= 1 else float(bounds[d][0]) for d in d_all]
    assert oos["upper"] == [None if abs(d) <= 1 else float(bounds[d][1]) for d in d_all]
    assert oos["n"] == [None if abs(d) <= 1 else 2 for d in d_all]
    assert oos["shape_id"] == [None if abs(d) <= 1 else bounds[d][2] for d in d_all]
    worst = max(v for d, v in lhs.items() if abs(d) > 2)  # at d = -3 and 3: the first is named
    assert (oos["worst"], oos["worst_displacement"]) == (worst, -3) and worst == 1 / 3
    assert [None if pd.isna(s) else s for s in cert.certificate["shape_id"]] == oos["shape_id"]
    assert cert.certificate["n"].dtype == np.int64
    assert cert.certificate.columns.tolist() == [
        "displacement", "lhs_design", "lhs", "lower", "upper", "n", "shape_id"
    ]  # fmt: skip
    assert cert.certificate["n"].tolist() == [0 if abs(d) <= 1 else 2 for d in d_all]
    # Without the row of the pulse for 2 (1 N·m), and a tolerance of 0.5 N·m: the pulse for 3
    # (1.5 N·m), exactly 0.5 off, is the nearest measurement of it.
    served = certify(table, log[log["shape_id"] != bounds[2][2]], tolerance=0.5)
    assert served.table.out_of_sample["shape_id"][d_all.index(2)] == bounds[3][2]
    # The index of a table in memory is not part of it: the same hash under another index.
    moved = certify(table, log.set_axis(range(100, 100 + len(log))))
    assert moved.table.provenance["validation_sha256"] == cert.table.provenance["validation_sha256"]
    # The inflated bounds of the same rows: their lower and upper columns.
    inflated = certify(table, log, statistics="inflated", max_deadzone=12).table.out_of_sample
    for d, lower, upper in zip(d_all, inflated["lower"], inflated["upper"], strict=True):
        row = bounds[d][3] if abs(d) > 1 else None
        assert (lower, upper) == ((None, None) if row is None else (row["lower"], row["upper"]))


def test_certify_the_zero_pulse() -> None:
    """xǁ_Shapesǁmatch__mutmut_11, _21, _29, _30, x__group__mutmut_12 (an emitted pulse of no
    torque matched to the rows of no torque), x__response_shapes__mutmut_59 (a null amplitude is
    0 N·m, not NaN).

    A table with a node of 0 N·m at d = 4: the pulses for 2, 3 and 4 are zero, and the zero pulse
    (a rectangular row of null amplitude, or an experiment of one 0 N·m sample) measures them."""
    from tests.test_controller import make_doc
    from toolkit.certify import certify
    from toolkit.controller import ControllerTable

    table = ControllerTable(make_doc([(-10, [-3.0, -3.0]), (0, []), (4, [0.0]), (10, [3.0, 3.0])]))
    assert [table.pulse(d).tolist() for d in (2, 3, 4)] == [[0.0], [0.0], [0.0, 0.0]]
    log, bounds = _hand_log(table)
    assert bounds[2][2] == bounds[4][2] and log.loc[log["shape_id"] == bounds[2][2],
                                                    "amplitude"].isna().all()  # fmt: skip
    cert = certify(table, log)
    oos = cert.table.out_of_sample
    shape = dict(zip(oos["displacement"], oos["shape_id"], strict=True))
    assert [shape[d] for d in (2, 3, 4)] == [bounds[2][2]] * 3
    lhs = dict(zip(oos["displacement"], oos["lhs"], strict=True))
    assert [lhs[d] for d in (2, 3, 4)] == [3 / 2, 2 / 3, 2 / 4]
    assert cert.broken == [-2, 2, 3, 4] and cert.deadzone == 4
    # The same zero pulse as an experiment: one sample of 0 N·m, moving 2 and 5.
    runs = [(t, 0, x, 1e-3) for t, x in (([0.0], 2), ([0.0], 5))]
    for d in [d for d in range(-12, 13) if abs(d) > 1 and d not in (2, 3, 4)]:
        runs.append(([float(v) for v in table.pulse(d)], 0, d, 1e-3))
    cert = certify(table, _hand_experiments(runs))
    lhs = dict(zip(cert.table.out_of_sample["displacement"], cert.table.out_of_sample["lhs"],
                   strict=True))  # fmt: skip
    assert [lhs[d] for d in (2, 3, 4)] == [3 / 2, 2 / 3, 2 / 4] and cert.broken == [2, 3, 4]
    assert cert.certificate["n"].tolist()[12 + 2 : 12 + 5] == [2, 2, 2]


def test_certify_reads_experiments_of_amplitude_and_duration(tmp_path) -> None:
    """x__experiment_shapes__mutmut_61 .. _75 (a rectangular experiment without torque samples),
    x__fresh_bounds__mutmut_55, _56, _59 (an experiments log names no shape),
    x__load_validation__mutmut_30 (the file named), _38, _39 (a DataFrame named as the log)."""
    import pyarrow.parquet as pq

    from toolkit.certify import certify

    table = _table()
    runs = _field_runs(table, {d: [d, d + (1 if d > 0 else -1)] for d in range(-12, 13)
                               if abs(d) > 1})  # fmt: skip
    log = _hand_experiments(runs)
    rect = [len(set(r[0])) == 1 for r in runs]
    assert any(rect) and not all(rect)
    amplitude = pa.array([r[0][0] if k else None for r, k in zip(runs, rect, strict=True)],
                         pa.float64())  # fmt: skip
    duration = pa.array([1e-3 * len(r[0]) if k else None for r, k in zip(runs, rect, strict=True)],
                        pa.float64())  # fmt: skip
    torque = pa.array([None if k else r[0] for r, k in zip(runs, rect, strict=True)],
                      pa.list_(pa.float64()))  # fmt: skip
    log = log.set_column(log.schema.get_field_index("amplitude"), "amplitude", amplitude)
    log = log.set_column(log.schema.get_field_index("duration"), "duration", duration)
    log = log.set_column(log.schema.get_field_index("torque"), "torque", torque)
    oos = certify(table, log).table.out_of_sample
    for d, lhs, n in zip(oos["displacement"], oos["lhs"], oos["n"], strict=True):
        if abs(d) > 1:
            served = [x for x in range(-12, 13) if abs(x) > 1
                      and table.pulse(x).tolist() == table.pulse(d).tolist()]  # fmt: skip
            xs = [x for s in served for x in (s, s + (1 if s > 0 else -1))]
            assert lhs == max(max(xs) - d, d - min(xs)) / abs(d) and n == len(xs), d
    assert oos["shape_id"] == [None] * 25
    # A sample period off, from a file and from a DataFrame: the error names where it came from.
    # (Off on the rows of torque samples only: a rectangular duration of an odd number of ms at
    # 2 ms is no whole number of periods, refused first by ingest's reader, which certify uses.)
    bad = log.set_column(log.schema.get_field_index("sample_period"), "sample_period",
                         pa.array([1e-3 if k else 2e-3 for k in rect]))  # fmt: skip
    path = tmp_path / "validation.parquet"
    pq.write_table(bad, path)
    for given, file in ((path, str(path)), (bad.to_pandas(), "<validation log>")):
        with pytest.raises(DataError) as err:
            certify(table, given)
        assert (err.value.file, err.value.row) == (file, rect.index(False))


def test_certify_log_inputs(monkeypatch, tmp_path) -> None:
    """x__load_validation__mutmut_3 .. _9, _13 .. _15 (a ROS bag, with and without its
    options), _16, _17 (the controller given as the log), xǁCertifiedǁ__init____mutmut_1, _2, _13
    (the defaults of kept and choices)."""
    from types import SimpleNamespace

    import pandas as pd

    import toolkit.certify as C
    from toolkit.artefacts import wrong_stage

    table = _table()
    log, _ = _hand_log(table)
    expected = C.certify(table, log).table.out_of_sample["lhs"]
    opts = object()
    monkeypatch.setattr(C, "is_bag", lambda path: str(path).endswith(".bag"))
    monkeypatch.setattr(
        C, "read_bag", lambda path, o: SimpleNamespace(table=log if (str(path), o) ==
                                                       ("run.bag", opts) else None)
    )  # fmt: skip
    assert C.certify(table, "run.bag", bag=opts).table.out_of_sample["lhs"] == expected
    with pytest.raises(UsageError) as err:
        C.certify(table, "run.bag")
    assert str(err.value) == (
        "run.bag: a ROS bag needs the encoder's resolution to convert joint positions: "
        "give --counts-per-rev"
    )
    path = tmp_path / "controller.json"
    table.write(path)
    want = wrong_stage(path, None, ("experiments", "response"))
    assert want is not None
    with pytest.raises(type(want)) as wrong:
        C.certify(table, path)
    assert str(wrong.value) == str(want)
    frame = pd.DataFrame({"displacement": [-1, 0, 1], "lhs": [np.nan] * 3})
    made = C.Certified(table, frame, 1, [])
    assert made.kept == "deadzone" and made.choices == []


def test_certify_log_kinds(tmp_path) -> None:
    """x__load_validation__mutmut_45 .. _58 (an object with ``to_arrow``; anything else refused by
    name), _61 (an experiments log with a shape_id column), _70 (a response file named in its
    errors), _99, _101, _102 (inflated bounds need a response table)."""
    import pyarrow.parquet as pq

    from toolkit.certify import certify
    from toolkit.io import content_sha256

    table = _table()
    runs = _field_runs(table, {d: [d] for d in range(-12, 13) if abs(d) > 1})
    log = _hand_experiments(runs)

    class Log:
        def __init__(self, t: pa.Table) -> None:
            self.t = t

        def to_arrow(self) -> pa.Table:
            return self.t

    got = certify(table, Log(log)).table
    assert got.out_of_sample["lhs"] == certify(table, log).table.out_of_sample["lhs"]
    assert got.provenance["validation_sha256"] == content_sha256(log)
    bad = log.set_column(log.schema.get_field_index("sample_period"), "sample_period",
                         pa.array([2e-3] * len(log)))  # fmt: skip
    with pytest.raises(DataError) as err:
        certify(table, Log(bad))
    assert err.value.file == "<validation log>"
    with pytest.raises(UsageError) as usage:
        certify(table, 42)
    assert str(usage.value) == "a validation log is a Parquet path or a table, not int"
    with pytest.raises(UsageError) as usage:
        certify(table, log, statistics="inflated")
    assert str(usage.value) == (
        "inflated bounds need an ingested log: run `toolkit ingest` on the validation log, or "
        "certify with statistics='raw'"
    )
    tagged = log.append_column("shape_id", pa.array(["s"] * len(log)))
    assert certify(table, tagged).table.out_of_sample["lhs"] == got.out_of_sample["lhs"]
    response, _ = _hand_log(table)
    response.loc[0, "kind"] = "weird"
    path = tmp_path / "response.parquet"
    pq.write_table(pa.Table.from_pandas(response, preserve_index=False), path)
    with pytest.raises(DataError) as err:
        certify(table, path)
    assert (err.value.file, err.value.column, err.value.row) == (str(path), "kind", 0)


def test_certify_arguments_and_messages() -> None:
    """x_certify__mutmut_8, _19 .. _24 (statistics and max_deadzone refused by name; 0 allowed),
    _184, _200, _202, _206, _208, _209 (the messages when no choice is feasible),
    x__load_validation__mutmut_33, _35, _36 (the index of a DataFrame not hashed),
    _56 .. _70 (the missing displacements listed, twelve at most), x__load_validation__mutmut_112
    .. _119 (a table of neither kind)."""
    from toolkit.certify import certify
    from toolkit.errors import InfeasibleDesign

    table = _table()
    single = [d for d in range(-9, 10) if abs(d) > 1]  # the d served by a pulse of their own
    full = {d: [d] for d in range(-12, 13) if abs(d) > 1}
    log = _hand_experiments(_field_runs(table, full))
    with pytest.raises(UsageError) as err:
        certify(table, log, statistics="mean")
    assert str(err.value) == "statistics must be raw or inflated, got 'mean'"
    for bad in (1.5, True):
        with pytest.raises(UsageError) as err:
            certify(table, log, max_deadzone=bad)
        assert str(err.value) == f"max_deadzone must be an integer number of counts: {bad!r}"
    with pytest.raises(UsageError) as err:
        certify(table, log, max_deadzone=-1)
    assert str(err.value) == "max_deadzone must not be negative: -1"
    redesign = (
        "; redesign with more repeats per shape (wider inflated bounds), a node budget for more "
        "margin (max_nodes), or a larger alpha"
    )
    with pytest.raises(InfeasibleDesign) as inf:  # 0 is allowed, and below the design deadzone 1
        certify(table, log, max_deadzone=0)
    assert str(inf.value) == (
        "the fresh data breaks condition (10) at alpha 0.5 for 0 displacement(s), d = ; covering "
        "them needs a deadzone of 1 counts, beyond the largest allowed (0)" + redesign
    )
    broken = {**full, 9: [0]}  # the pulse for 9 did not move: (10) breaks at 9
    with pytest.raises(InfeasibleDesign) as inf:
        certify(table, _hand_experiments(_field_runs(table, broken)), max_deadzone=0)
    assert str(inf.value) == (
        "the fresh data breaks condition (10) at alpha 0.5 for 1 displacement(s), d = 9; covering "
        "them needs a deadzone of 9 counts, beyond the largest allowed (0), and shrinking the "
        "range below them (range 8) keeps the design deadzone 1, beyond the largest allowed (0)"
        + redesign
    )
    # The index of a DataFrame is not part of the log: the same hash under another index.
    frame = log.to_pandas()
    moved = frame.set_axis(range(100, 100 + len(frame)))
    assert (
        certify(table, moved).table.provenance["validation_sha256"]
        == certify(table, frame).table.provenance["validation_sha256"]
    )
    assert certify(table, log, max_deadzone=np.int64(1)).deadzone == 1
    for gone, shown in ((12, ", ".join(map(str, single[:12]))),
                        (13, ", ".join(map(str, single[:12])) + " ...")):  # fmt: skip
        keep = {d: xs for d, xs in full.items() if d not in single[:gone]}
        with pytest.raises(DataError) as err:
            certify(table, _hand_experiments(_field_runs(table, keep)))
        assert err.value.message == (
            f"the validation log has no experiments of the pulse emitted for {gone} "
            f"displacement(s): d = {shown}; measure `toolkit plan --validate` first"
        )
    with pytest.raises(DataError) as err:
        certify(table, pa.table({"id": ["a"]}))
    assert err.value.message == (
        "neither a response table (shape_id, centre, ...) nor an experiments log "
        "(experiment_id, ...)"
    )
    assert err.value.file == "<validation log>"


def test_certify_feasibility_and_the_breaks_listed() -> None:
    """x_certify__mutmut_91, _95, _101, _102 (a deadzone of range - 1 is feasible, of range not),
    _164 .. _178 (the breaks listed, 24 at most; the largest deadzone allowed named).

    Hand table, range 12: the pulse for 10 to 12 (3 N·m, two periods) moved 11 and 17: (10)
    breaks at 10 (7/10) and 11 (6/11), holds at 12 (5/12), so the deadzone rises to 11 = range - 1;
    moved 10 and 30 it breaks at 12 too (18/12). Range 30: that pulse serves 10 to 30; moved 10
    and 30 it breaks at all 21 of them, the pulse for -10 to -30 moved -14 breaks at -28 .. -30 (14
    / 28 = alpha), the pulse for -2 moved 0 at -2."""
    from tests.test_controller import HAND, make_doc
    from toolkit.certify import certify
    from toolkit.controller import ControllerTable
    from toolkit.errors import InfeasibleDesign

    table = _table()
    moves = {d: [d] for d in range(-12, 13) if 1 < abs(d) < 10}
    runs = _field_runs(table, moves)
    wide = runs + [([3.0, 3.0], 0, x, 1e-3) for x in (11, 17)]
    wide += [([-3.0, -3.0], 0, -11, 1e-3)]
    cert = certify(table, _hand_experiments(wide))
    assert (cert.broken, cert.deadzone) == ([10, 11], 11)
    assert certify(table, _hand_experiments(wide), max_deadzone=11).deadzone == 11
    wider = runs + [([3.0, 3.0], 0, x, 1e-3) for x in (10, 30)] + [([-3.0, -3.0], 0, -11, 1e-3)]
    with pytest.raises(InfeasibleDesign, match=r"beyond the largest allowed \(11\)"):
        certify(table, _hand_experiments(wider), max_deadzone=12)
    big = ControllerTable(make_doc(HAND, range_=30))
    base = [
        ([float(v) for v in big.pulse(d)], 0, d, 1e-3)
        for d in range(-9, 10)
        if abs(d) > 1 and d != -2
    ]
    base += [([3.0, 3.0], 0, 10, 1e-3), ([3.0, 3.0], 0, 30, 1e-3), ([-3.0, -3.0], 0, -14, 1e-3)]
    positive = list(range(10, 31))
    for minus2, broken in ((0, [-30, -29, -28, -2, *positive]), (-2, [-30, -29, -28, *positive])):
        log = _hand_experiments([*base, ([float(v) for v in big.pulse(-2)], 0, minus2, 1e-3)])
        shown = ", ".join(map(str, broken[:24])) + (" ..." if len(broken) > 24 else "")
        head = (
            f"the fresh data breaks condition (10) at alpha 0.5 for {len(broken)} "
            f"displacement(s), d = {shown}; covering them needs a deadzone of 30 counts, beyond "
            "the largest allowed"
        )
        with pytest.raises(InfeasibleDesign) as err:
            certify(big, log)
        assert str(err.value).startswith(head + " (29)"), str(err.value)
        with pytest.raises(InfeasibleDesign) as err:
            certify(big, log, max_deadzone=5)
        assert str(err.value).startswith(head + " (5)"), str(err.value)


def _hand_experiments(runs: list[tuple[list[float], int, int | None, float]]) -> pa.Table:
    """An experiments log: one row (torque, initial, final position, sample period) per run."""
    from toolkit.schemas import EXPERIMENTS

    n = len(runs)
    return pa.Table.from_pydict(
        {
            "experiment_id": [f"e{i}" for i in range(n)],
            "amplitude": pa.nulls(n, pa.float64()),
            "duration": pa.nulls(n, pa.float64()),
            "initial_position": [r[1] for r in runs],
            "final_position": [r[2] for r in runs],
            "torque": pa.array([r[0] for r in runs], type=pa.list_(pa.float64())),
            "position": pa.nulls(n, pa.list_(pa.int64())),
            "sample_period": [r[3] for r in runs],
            "rig": ["hand"] * n,
        },
        schema=EXPERIMENTS,
    )


def _field_runs(table, moves: dict[int, list[int]]) -> list:
    """Experiments of the pulses ``table`` emits for some d, each moving as listed, from 1000."""
    return [
        ([float(v) for v in table.pulse(d)], 1000, 1000 + x, 1e-3)
        for d, xs in moves.items()
        for x in xs
    ]


def test_field_check_by_hand(monkeypatch) -> None:
    """xǁFieldCheckǁ__init____mutmut_3, _8, xǁFieldCheckǁgap_plan__mutmut_1, xǁFieldCheckǁsummary
    __mutmut_6 .. _52, x_field_check__mutmut_7, _11 (the bag options), _22 (the out-of-sample
    certificate first), _45 .. _48, _53, _60 .. _68, _80 .. _83, _88, xǁ_Shapesǁmatch__mutmut_9,
    _13 .. _18 (no logged pulse of a length, or one).

    The hand table certified on _hand_log (deadzone 2; its own lhs 1/3, 1/4, 1/5 and 1/7 at d =
    3, 4, 5, -7), then operation moved the pulse of 3 once by 3 (lhs 0), of 4 once by 6 (2/4 =
    alpha: broken), of 5 by 5 and 8 (3/5: broken), of -7 by -7, -6, -8 (1/7)."""
    from types import SimpleNamespace

    import toolkit.certify as C
    from toolkit.io import content_sha256

    certified = C.certify(_table(), _hand_log(_table())[0]).table
    oos = dict(zip(certified.out_of_sample["displacement"], certified.out_of_sample["lhs"],
                   strict=True))  # fmt: skip
    assert (certified.deadzone, oos[3], oos[4], oos[5], oos[-7]) == (2, 1 / 3, 1 / 4, 1 / 5, 1 / 7)
    log = _hand_experiments(_field_runs(certified, {3: [3], 4: [6], 5: [5, 8], -7: [-7, -6, -8]}))
    check = C.field_check(certified, log)
    d = [d for d in range(-12, 13) if abs(d) > 2]
    seen = {3: (1, 3, 3, 0.0), 4: (1, 6, 6, 0.5), 5: (2, 5, 8, 0.6), -7: (3, -8, -6, 1 / 7)}
    f = check.frame
    assert f.columns.tolist() == ["d", "n", "lower", "upper", "lhs", "lhs_table", "holds",
                                  "holds_table"]  # fmt: skip
    assert f["d"].tolist() == d
    assert f["n"].tolist() == [seen.get(k, (0,))[0] for k in d]
    for col, i in (("lower", 1), ("upper", 2), ("lhs", 3)):
        want = [seen[k][i] if k in seen else np.nan for k in d]
        np.testing.assert_array_equal(f[col].to_numpy(), want, err_msg=col)
    assert f["lhs_table"].tolist() == [oos[k] for k in d]
    assert (
        f["holds"].tolist() == [None if k not in seen else seen[k][3] < 0.5 for k in d]
        and f["holds"].tolist()[d.index(4)] is False
    )
    assert f["holds_table"].tolist() == [True] * len(d)
    assert (check.broken, check.disagree) == ([4, 5], [4, 5]) and not check.holds
    assert check.gaps == [k for k in d if k not in seen] and len(check.gaps) == 16
    assert check.sha256 == content_sha256(log)
    gaps = check.gap_plan()
    assert gaps.metadata["repeats"] == 20
    assert sorted(x for ds in gaps.metadata["desired"] for x in ds) == check.gaps
    assert check.summary() == (
        "field check at alpha 0.5, deadzone 2, range 12: 4 of 20 displacements exercised "
        "(7 pulses, 1..3 per d); worst left-hand side of (10) 0.6000 at d = 5; (10) BROKEN at "
        "d = 4, 5; differs from the table's own certificate at d = 4, 5; 16 displacements never "
        "exercised: measure them with the gap plan"
    )
    # Nothing of the log matches a pulse of the table: every d a gap.
    none = C.field_check(certified, _hand_experiments([([9.0], 0, 5, 1e-3)]))
    assert none.summary() == (
        "field check at alpha 0.5, deadzone 2, range 12: 0 of 20 displacements exercised "
        "(0 pulses, 0..0 per d); (10) holds at every exercised d; 20 displacements never "
        "exercised: measure them with the gap plan"
    )
    assert none.holds and none.broken == [] and none.disagree == []
    # One experiment of one sample in all: the pulse of 3 exercised once.
    once = C.field_check(certified, _hand_experiments(_field_runs(certified, {3: [4]})))
    assert once.frame.loc[once.frame["n"] > 0, "d"].tolist() == [3] and len(once.gaps) == 19
    # A table without an out-of-sample certificate: its design-time one, here all null.
    plain = C.field_check(_table(), log)
    assert plain.frame["lhs_table"].isna().all() and not plain.frame["holds_table"].any()
    # A ROS bag: read with the options given.
    opts = object()
    monkeypatch.setattr(C, "is_bag", lambda path: True)
    monkeypatch.setattr(C, "read_bag", lambda path, o: SimpleNamespace(table=log if o is opts
                                                                        else None))  # fmt: skip
    assert C.field_check(certified, "operation.bag", bag=opts).broken == [4, 5]


def test_certify_refuses_experiments_it_cannot_use() -> None:
    """x__experiment_shapes__mutmut_4 (the file named by conform), _11 .. _19 (the first row
    without a final position), _34, _38, _42 .. _49 (a sample period other than the
    controller's, by more than 1e-9 of it)."""
    from toolkit.certify import certify

    table = _table()
    good = _field_runs(table, {d: [d] for d in range(-12, 13) if abs(d) > 1})
    # The log is read by ingest's reader (toolkit.ingest.read_experiments): its refusals.
    with pytest.raises(DataError) as err:
        certify(table, _hand_experiments(good).drop_columns(["initial_position"]))
    assert (err.value.file, err.value.column, err.value.row) == ("<validation log>", None, None)
    assert err.value.message.startswith("missing column: initial_position; the table has: ")
    runs = list(good)
    runs[1] = (runs[1][0], runs[1][1], None, 1e-3)
    runs[3] = (runs[3][0], runs[3][1], None, 1e-3)
    with pytest.raises(DataError) as err:
        certify(table, _hand_experiments(runs))
    assert str(err.value) == (
        "<validation log>, column 'final_position', row 1: final_position is missing and no "
        "position record to compute it from"
    )
    for period in (1.001e-3, 1e-3 * (1 + 1e-7)):  # off by 0.1 %, and by 1e-7 relative
        runs = list(good)
        runs[2] = (runs[2][0], runs[2][1], runs[2][2], period)
        with pytest.raises(DataError) as err:
            certify(table, _hand_experiments(runs))
        assert (
            err.value.message == f"sample period {period} s differs from the controller's 0.001 s"
        )
        assert (err.value.file, err.value.column, err.value.row) == (
            "<validation log>",
            "sample_period",
            2,
        )
    runs = list(good)
    runs[2] = (runs[2][0], runs[2][1], runs[2][2], 1e-3 * (1 + 1e-10))  # within 1e-9 relative
    assert certify(table, _hand_experiments(runs)).broken == []
    # A period 2**-40 / 1e-9 s and a log 2**-40 s off: exactly 1e-9 periods in binary64, accepted.
    from tests.test_controller import HAND, make_doc
    from toolkit.controller import ControllerTable

    doc = make_doc(HAND)
    doc["sample_period"] = period = 0.0009094947017729282
    edge = period + 2.0**-40
    assert edge - period == 1e-9 * period
    odd = ControllerTable(doc)
    runs = [(t, a, b, edge) for t, a, b, _ in _field_runs(odd, {d: [d] for d in range(-12, 13)
                                                               if abs(d) > 1})]  # fmt: skip
    assert certify(odd, _hand_experiments(runs)).broken == []


# --- toolkit/ingest/experiments.py -----------------------------------------------------------


def test_trajectory_rest_window_by_hand() -> None:
    """x__trajectory_rest__mutmut_13 .. _91 (but for the equivalent _21, _58, _59, _71, in
    docs/mutants.md): at rest when the samples of the last ``window``
    (ceil(window / period) periods, so that many + 1 samples) span at most ``band`` counts;
    the rest position is the last sample, the settling time the first sample after the last
    movement."""
    import pyarrow as pa

    from toolkit.ingest.steady import _trajectory_rest

    rows = [
        ([7], 0.001),  # one sample (and first: its index is 0): rest 7, too short
        ([0, 5, 9, 10, 10, 10, 11], 0.001),  # last 4 samples [10 10 10 11]: spread 1, at rest
        ([0, 8, 10, 10, 11], 0.001),  # last 4 [8 10 10 11]: spread 3, moving
        ([10, 10, 11, 10], 0.001),  # exactly 4 samples: long enough, at rest
        ([10, 10, 10], 0.001),  # 3 samples: shorter than the window
        ([], 0.001),  # no samples
        ([20, 10, 10, 10, 10], 0.001),  # the 5th sample from the end lies outside the window
        ([5, 9, 10], 0.003),  # window = 1 period: the last 2 samples [9 10]
        ([3, 12, 10, 10], 0.003),  # the last 2 [10 10], the 3rd from the end is outside
        ([10, 10, 10, 12, 10], 0.001),  # the window's one outlier: next to last, above the rest
    ]
    positions = pa.array([r for r, _ in rows], type=pa.list_(pa.int64()))
    period = np.array([p for _, p in rows])
    rest, at_rest, settling = _trajectory_rest(positions, period, 0.003, 1)
    assert rest.dtype == np.int64
    assert rest.tolist() == [7, 11, 11, 10, 10, 0, 10, 10, 10, 10]
    assert at_rest.tolist() == [False, True, False, True, False, False, True, True, True, False]
    # first sample after the last one that differs from the rest position, times the period
    np.testing.assert_allclose(
        settling, np.array([0, 6, 4, 3, 0, 0, 1, 2, 2, 4]) * period, rtol=0, atol=1e-15
    )
    # a slice of a longer list array (its offsets start inside the parent's values) gives the
    # same answer for its rows as the rows on their own
    sliced = _trajectory_rest(positions[3:8], period[3:8], 0.003, 1)
    alone = _trajectory_rest(
        pa.array([r for r, _ in rows[3:8]], type=pa.list_(pa.int64())), period[3:8], 0.003, 1
    )
    for got, want in zip(sliced, alone, strict=True):
        np.testing.assert_array_equal(got, want)
    assert sliced[0].tolist() == [10, 10, 0, 10, 10]


def _log(ids: list[str]) -> pa.Table:
    """A log of rectangular pulses, one per id: A = 9 N·m for 1 ms at a 1 ms sample period, from
    rest at 0 counts to rest at 3 counts."""
    n = len(ids)
    return pa.table(
        {
            "experiment_id": pa.array(ids, pa.string()),
            "amplitude": np.full(n, 9.0),
            "duration": np.full(n, 0.001),
            "initial_position": np.zeros(n, np.int64),
            "final_position": np.full(n, 3, np.int64),
            "sample_period": np.full(n, 0.001),
        }
    )


def _campaign(**kwargs) -> pa.Table:
    """tests/test_ingest.py's good log: 24 rows, A = -9, 0, 9 N·m x tau = 1, 2 ms x 4."""
    from tests.conftest import synthetic_experiments

    return synthetic_experiments(np.array([-9.0, 0.0, 9.0]), np.array([0.001, 0.002]), 4, **kwargs)


def _with(table: pa.Table, name: str, cells: dict[int, object]) -> pa.Table:
    """The table with some cells of one column replaced."""
    values = table.column(name).to_pylist()
    for row, value in cells.items():
        values[row] = value
    i = table.schema.get_field_index(name)
    return table.set_column(i, table.schema.field(i), pa.array(values, table.schema.field(i).type))


def _refusal(given: object, **kwargs) -> DataError:
    from toolkit.ingest import read_experiments

    with pytest.raises(DataError) as err:
        read_experiments(given, **kwargs)
    return err.value


def test_pulse_shapes_are_checked_in_every_block_of_a_large_log() -> None:
    """x__check_pulse_shape__mutmut_15, _19, _21, _26, _70, _80: the shapes are
    checked 65536 rows at a time; a duration off the sample clock in the third block is found
    and named with its own number of periods, also after a block without any sample period."""
    block = 1 << 16
    n = 3 * block + 8
    bad = 2 * block + 5
    table = _log([f"e{i}" for i in range(n)])
    period = np.full(n, 0.001)
    period[block : 2 * block] = np.nan  # the second block: rectangular pulses, no sample clock
    duration = np.full(n, 0.001)
    duration[bad] = 0.0015
    table = table.set_column(5, "sample_period", pa.array(period, from_pandas=True))
    table = table.set_column(2, "duration", pa.array(duration))
    err = _refusal(table)
    assert (err.file, err.column, err.row) == ("<Arrow table>", "duration", bad)
    assert err.message == (
        "duration 0.0015 s is no whole number of sample periods (0.001 s: 1.5 periods); if "
        "'duration' is not in seconds, give its unit: --map duration=duration:ms"
    )


@pytest.mark.parametrize(
    ("ids", "row", "first"),
    [
        (["dup", "x" * 40, "dup"], 2, 0),  # a long id between the two
        (["a", "bb", "xyz", "cc", "xyz"], 4, 2),  # ids of several lengths
        (["same", "same", "same"], 1, 0),  # every id the same
        (["", "", ""], 1, 0),  # empty ids: no bytes at all
        (["run-00001", "run-00002", "run-00001"], 2, 0),  # 9 bytes: two 8-byte words
    ],
)
def test_duplicate_ids_by_hand(ids: list[str], row: int, first: int) -> None:
    """x__first_duplicate__mutmut_5, x__hash_block__mutmut_9, _19, _38,
    x__string_hashes__mutmut_19, _21, _34: the first id equal to an earlier one is named, with
    the row it was first seen in, whatever the lengths of the ids."""
    err = _refusal(_log(ids))
    assert (err.column, err.row) == ("experiment_id", row)
    assert err.message == (
        f"duplicate experiment_id {ids[row]!r} (first seen in <Arrow table> row {first})"
    )


def test_duplicate_ids_across_hash_blocks() -> None:
    """x__hash_block__mutmut_39, _54, x__string_hashes__mutmut_38, _40, _42: the ids are hashed
    65536 at a time; a duplicate in another block is found, whether a block's ids are all of
    one length or not, and at the last rows of a block."""
    block = 1 << 16
    # ids of 2 to 6 characters, then of 6 only; row 65540 repeats row 12345
    ids = [f"r{i}" for i in range(block)] + [f"s{i}" for i in range(block, block + 4464)]
    ids[block + 4] = "r12345"
    err = _refusal(_log(ids))
    assert err.row == block + 4
    assert err.message == "duplicate experiment_id 'r12345' (first seen in <Arrow table> row 12345)"
    # ids of 8 characters; the last row of the first block repeats row 7
    ids = [f"r{i:07d}" for i in range(block + 4464)]
    ids[block - 1] = ids[7]
    err = _refusal(_log(ids))
    assert err.row == block - 1
    assert err.message == "duplicate experiment_id 'r0000007' (first seen in <Arrow table> row 7)"
    # three blocks: the first row of the second one is long; the third block repeats row 3
    ids = [f"r{i}" for i in range(2 * block + 10)]
    ids[block] = "x" * 20
    ids[2 * block + 5] = "r3"
    err = _refusal(_log(ids))
    assert err.row == 2 * block + 5
    assert err.message == "duplicate experiment_id 'r3' (first seen in <Arrow table> row 3)"


def test_a_slice_or_chunks_of_a_table_in_memory_read_as_their_rows() -> None:
    """x__string_hashes__mutmut_9, x__one_array__mutmut_2, _5, _6: a table in memory that is a
    slice of a larger one, or made of two or three chunks, is read as the rows it holds."""
    from toolkit.ingest import read_experiments

    good = _campaign()
    ids = good.column("experiment_id").to_pylist()
    err = _refusal(_with(good, "experiment_id", {7: ids[3]}).slice(2, 10))
    assert (err.row, err.message) == (
        5,
        f"duplicate experiment_id {ids[3]!r} (first seen in <Arrow table> row 1)",
    )
    truth = good.column("final_position").to_numpy() - good.column("initial_position").to_numpy()
    exp = read_experiments(good.slice(2, 10))
    assert exp.table.column("experiment_id").to_pylist() == ids[2:12]
    assert exp.displacement.tolist() == truth[2:12].tolist()
    for cuts in ((0, 10, 24), (0, 5, 17, 24)):
        chunked = pa.concat_tables([good.slice(a, b - a) for a, b in itertools.pairwise(cuts)])
        assert chunked.column("experiment_id").num_chunks == len(cuts) - 1
        exp = read_experiments(chunked)
        assert exp.table.column("experiment_id").to_pylist() == ids
        assert exp.displacement.tolist() == truth.tolist()


def _csv_text(table: pa.Table, header: list[str] | None = None, sep: str = ",") -> list[str]:
    """The lines of a table as CSV (lists as numbers separated by spaces), its header replaced."""
    frame = table.to_pandas()
    for f in table.schema:
        if pa.types.is_list(f.type):
            frame[f.name] = [None if v is None else " ".join(map(str, v)) for v in frame[f.name]]
    lines = frame.to_csv(index=False, sep=sep).splitlines()
    return [sep.join(header) if header else lines[0], *lines[1:]]


def test_csv_header_lines(tmp_path) -> None:
    """x__read_csv__mutmut_2, _12, _14 .. _21, _23, _75, _79: the header names the columns (spaces
    around a name dropped, the last name whole, an unnamed last column kept), also when the
    header line is longer than the 4096 bytes read first."""
    from toolkit.ingest import read_experiments

    good = _campaign()
    names = good.column_names
    truth = good.column("final_position").to_numpy() - good.column("initial_position").to_numpy()
    long_name = "n" * 5000
    wide = good.add_column(0, long_name, pa.array(np.zeros(24)))

    def write(name: str, lines: list[str]) -> object:
        path = tmp_path / name
        path.write_text("".join(f"{line}\n" for line in lines), encoding="utf-8")
        return path

    as_rig_x = [*names[:-1], "rigX"]  # the last name ends in a letter the line end does not
    files = {
        "spaces.csv": (write("spaces.csv", _csv_text(good, [f" {n} " for n in names])), None),
        "x.csv": (write("x.csv", _csv_text(good, as_rig_x)), {"rig": "rigX"}),
        "tab.tsv": (write("tab.tsv", [f"{line}\t" for line in _csv_text(good, sep="\t")]), None),
        "long.csv": (write("long.csv", _csv_text(wide, [long_name, *as_rig_x])), {"rig": "rigX"}),
        "long.tsv": (write("long.tsv", [f"{x}\t" for x in _csv_text(wide, sep="\t")]), None),
    }
    for name, (path, mapping) in files.items():
        exp = read_experiments(path, mapping=mapping)
        assert exp.displacement.tolist() == truth.tolist(), name
        assert exp.table.column("rig").to_pylist() == ["synthetic"] * 24, name


def test_csv_cells(tmp_path) -> None:
    """x__read_csv__mutmut_90, _93, _98, x__typed__mutmut_8, _23, x__parse_lists__mutmut_26,
    _41, _49: the words for a missing value (also in a list column) are null, so is a cell of
    spaces; ``[]`` is an empty list; a string column may come first; list elements are read as
    the integers they are, beyond 2**53 too."""
    from toolkit.ingest import read_experiments

    big = 2**53 + 1  # no float64
    good = _with(_with(_campaign(), "initial_position", {23: big}), "final_position", {23: big})
    order = ["experiment_id", "rig", "amplitude", "duration", "initial_position",
             "final_position", "torque", "position", "sample_period"]  # fmt: skip
    lines = _csv_text(good.select(order))
    words = ["NA", "N/A", "null", "NULL", "None", ""]
    rows = []
    for i, line in enumerate(lines[1:]):
        cells = line.split(",")
        cells[6] = "[]" if i == 8 else words[i % len(words)]  # torque; row 8: A = 0 N·m
        cells[7] = " ".join([str(big)] * 30) if i == 23 else words[(i + 1) % len(words)]
        cells[8] = "   " if i == 5 else cells[8]  # sample_period: spaces only
        rows.append(",".join(cells))
    path = tmp_path / "cells.csv"
    path.write_text("\n".join([lines[0], *rows]) + "\n", encoding="utf-8")
    exp = read_experiments(path)
    assert exp.table.column("torque").to_pylist() == [None] * 8 + [[]] + [None] * 15
    assert exp.table.column("position").to_pylist() == [None] * 23 + [[big] * 30]
    assert exp.table.column("sample_period").to_pylist() == [0.001] * 5 + [None] + [0.001] * 18
    assert exp.table.column("initial_position")[23].as_py() == big
    assert exp.displacement[23] == 0 and exp.settled.all()


def test_column_suggestions(tmp_path) -> None:
    """x__guesses__mutmut_22, _27, _31, _34, _35, _43, _44, _57, _72 .. _76,
    x__listing__mutmut_1, _6, _8, _9, x__renames__mutmut_67, _77, _78: the ``--map`` options of
    a missing-column error, the guesses worked out by hand from the aliases and unit suffixes,
    and the file's columns listed up to 30."""
    import pyarrow.parquet as pq

    def missing(columns: list[str], mapping: dict[str, str] | None = None) -> str:
        path = tmp_path / "log.parquet"
        pq.write_table(pa.table({c: [1.0] for c in columns}), path)
        err = _refusal(path, mapping=mapping)
        assert (err.file, err.column, err.row) == (str(path), None, None)
        return err.message

    # a unit the column does not take skips that name (t_ms is no torque); the unit of a name of
    # three parts is its last part, the rest is the key; the canonical name without separators
    assert missing(["t_ms", "amp", "pulse_width_ms", "theta_start_counts", "Final-Position"]) == (
        "missing columns: experiment_id, amplitude, duration, initial_position, final_position; "
        "the file has: t_ms, amp, pulse_width_ms, theta_start_counts, Final-Position; map them "
        "with --map experiment_id=<column> --map amplitude=amp --map duration=pulse_width_ms:ms "
        "--map initial_position=theta_start_counts --map final_position=Final-Position "
        "(amplitude, duration, initial_position, final_position guessed from the column names: "
        "check them)"
    )
    # two names for one column: no guess; a suffix in the schema's unit is not carried
    base = ["experiment_id", "initial_position", "final_position"]
    assert missing([*base, "amplitude", "dur", "tau"]) == (
        "missing column: duration; the file has: experiment_id, initial_position, "
        "final_position, amplitude, dur, tau; map it with --map duration=<column>"
    )
    assert missing([*base, "amp_nm", "dur_sec"]) == (
        "missing columns: amplitude, duration; the file has: experiment_id, initial_position, "
        "final_position, amp_nm, dur_sec; map them with --map amplitude=amp_nm "
        "--map duration=dur_sec (guessed from the column names: check them)"
    )
    # a column mapped already is not offered for another one
    mapped = ["experiment_id", "amplitude", "duration", "start"]
    assert missing(mapped, {"final_position": "start"}) == (
        "missing column: initial_position; the file has: experiment_id, amplitude, duration, "
        "start; map it with --map initial_position=<column>"
    )
    # 35 columns: the first 30 and how many more; 30 columns: all of them
    extra = [f"c{i:02d}" for i in range(31)]
    assert missing([*base[:2], *extra, "amplitude", "duration"]) == (
        "missing column: final_position; the file has: experiment_id, initial_position, "
        + ", ".join(extra[:28])
        + ", ... (5 more); map it with --map final_position=<column>"
    )
    assert missing([*base[:2], *extra[:26], "amplitude", "duration"]) == (
        "missing column: final_position; the file has: experiment_id, initial_position, "
        + ", ".join(extra[:26])
        + ", amplitude, duration; map it with --map final_position=<column>"
    )
    # in memory: the mapping to pass, guesses and placeholders in the order of the columns
    table = pa.table({c: [1.0] for c in ["run", "amplitude", "duration", "initial_position"]})
    err = _refusal(table)
    assert err.message == (
        "missing columns: experiment_id, final_position; the table has: run, amplitude, "
        "duration, initial_position; map them with mapping={'experiment_id': 'run', "
        "'final_position': '<column>'} (experiment_id guessed from the column names: check them)"
    )


def test_parse_mapping_refuses_an_item_without_a_column_or_a_source() -> None:
    """x_parse_mapping__mutmut_4, _7, _8, _12: ``CANONICAL=SOURCE`` splits at the first ``=``;
    an item without one, without a canonical name or without a source is refused, with the
    form to write."""
    from toolkit.ingest import parse_mapping

    assert parse_mapping(["rig=lab=A"]) == {"rig": "lab=A"}
    for item in ("duration", "duration=", "=theta", " = "):
        with pytest.raises(UsageError) as err:
            parse_mapping([item])
        assert str(err.value) == (
            f"--map {item!r}: expected CANONICAL=SOURCE, e.g. final_position=theta"
        )


def test_exclusions_notes_and_settling_times() -> None:
    """x__steady_state__mutmut_54, _92, _94 .. _97, _153, _156 (the record's rest, the note and
    the displacement 0 of an experiment not at rest), xǁExperimentsǁexcluded__mutmut_17 .. _28
    (the frame of the excluded, also when empty)."""
    from toolkit.ingest import read_experiments

    table = _campaign(trajectories=True)
    positions = table.column("position").to_pylist()
    start = table.column("initial_position").to_pylist()
    table = _with(table, "position", {0: None, 5: [*positions[5][:-1], positions[5][-1] + 1]})
    table = _with(table, "final_position", {0: start[0] + 7})  # row 0: no record, its end given
    exp = read_experiments(table)
    assert exp.settled.tolist() == [i != 5 for i in range(24)]
    assert exp.displacement[0] == 7 and exp.displacement[5] == 0
    assert exp.notes == [
        "1 experiment(s) not at rest by the end of their position record were excluded"
    ]
    assert exp.settling_time.dtype == np.float64
    assert np.isnan(exp.settling_time).tolist() == [i == 0 for i in range(24)]
    excluded = exp.excluded()
    assert list(excluded.columns) == ["experiment_id", "file", "row", "reason"]
    assert excluded["row"].dtype == np.int64
    assert excluded.to_dict("list") == {
        "experiment_id": [table.column("experiment_id")[5].as_py()],
        "file": ["<Arrow table>"],
        "row": [5],
        "reason": ["not at rest by the end of its position record"],
    }
    none = read_experiments(_campaign()).excluded()
    assert list(none.columns) == ["experiment_id", "file", "row", "reason"]
    assert len(none) == 0 and none["row"].dtype == np.int64


def test_units_are_converted_and_noted_only_where_they_change_the_values() -> None:
    """x__to_schema_units__mutmut_3, _4, _17, x__reading_notes__mutmut_11: a unit that is the
    schema's (``Nm``, ``counts``) leaves its column as it is and is not noted; the columns after
    it are converted (a list column from its first row on)."""
    import pyarrow.compute as pc

    from toolkit.ingest import read_experiments

    good = _campaign()
    table = _with(_with(good, "amplitude", {0: None}), "duration", {0: None})
    table = _with(table, "torque", {0: [-9000.0, -4500.0]})  # row 0: a general pulse, mN·m
    table = table.rename_columns(["tau_ms" if n == "duration" else n for n in good.column_names])
    table = table.rename_columns(["q_mNm" if n == "torque" else n for n in table.column_names])
    table = table.set_column(2, "tau_ms", pc.multiply(table.column("tau_ms"), 1000.0))
    mapping = {
        "amplitude": "amplitude:Nm",
        "initial_position": "initial_position:counts",
        "duration": "tau_ms:ms",
        "torque": "q_mNm:mNm",
    }
    exp = read_experiments(table, mapping=mapping)
    durations = good.column("duration").to_pylist()
    assert exp.table.column("duration").to_pylist() == [None, *durations[1:]]
    assert exp.table.column("torque").to_pylist() == [[-9.0, -4.5]] + [None] * 23
    assert exp.table.column("initial_position").equals(good.column("initial_position"))
    assert exp.notes == [
        "duration read in ms from 'tau_ms', converted to s",
        "torque read in mNm from 'q_mNm', converted to N·m",
        "no trajectories (position): design will need --pulse-period",
    ]


def test_parquet_columns_are_read_by_name_and_labels_dictionary_encoded(tmp_path) -> None:
    """x__read_ids__mutmut_3, x__read_parquet__mutmut_44 .. _48, _55, _57: the ids are read from
    their column wherever it is; the rig column of a Parquet file comes dictionary-encoded (as
    ``conform`` keeps it), also when mapped from another name."""
    import pyarrow.parquet as pq

    from toolkit.ingest import read_experiments

    good = _campaign()
    ids = good.column("experiment_id").to_pylist()
    last = good.select([*good.column_names[1:], "experiment_id"])
    setup = good.rename_columns([*good.column_names[:-1], "setup"])
    for table, mapping in ((last, None), (setup, {"rig": "setup"})):
        path = tmp_path / "log.parquet"
        pq.write_table(table, path)
        exp = read_experiments(path, mapping=mapping)
        assert exp.table.column("experiment_id").to_pylist() == ids
        assert pa.types.is_dictionary(exp.table.schema.field("rig").type)
        assert exp.table.column("rig").to_pylist() == ["synthetic"] * 24


def test_an_unreadable_parquet_file_says_what_arrow_says(tmp_path) -> None:
    """x__read_parquet__mutmut_8, _62, x__read_ids__mutmut_10: the reason in parentheses is
    Arrow's own, on one line: for a file whose footer does not read, a data page of the ids,
    a data page of another column."""
    import pyarrow.parquet as pq

    from tests.test_ingest import _corrupt_page, _truncated

    def arrow_says(read) -> str:
        with pytest.raises((pa.ArrowInvalid, OSError)) as err:
            read()
        return " ".join(str(err.value).split())

    for folder, make, read in (
        ("footer", _truncated, lambda p: pq.ParquetFile(p)),
        ("ids", _corrupt_page("experiment_id"),
         lambda p: pq.ParquetFile(p).read(columns=["experiment_id"])),
        ("amplitude", _corrupt_page("amplitude"),
         lambda p: pq.ParquetFile(p).read(columns=["amplitude"])),
    ):  # fmt: skip
        (tmp_path / folder).mkdir()
        path = make(tmp_path / folder)
        reason = arrow_says(lambda: read(path))  # noqa: B023 (called at once)
        assert _refusal(path).message == f"not a readable Parquet file ({reason})", folder


def test_a_file_of_text_is_told_by_its_first_4096_bytes(tmp_path) -> None:
    """x__read_one__mutmut_22, _23: a file that is neither Parquet nor named *.csv is said to
    hold text when its first 4096 bytes are UTF-8, whatever follows."""
    path = tmp_path / "log.txt"
    path.write_bytes(b"experiment_id,amplitude\n" + b"a" * (4096 - 24) + b"\xff\xfe\n")
    assert _refusal(path).message == (
        "not a Parquet or CSV file (it holds text: a CSV file is read by its name, *.csv)"
    )


def test_the_inputs_read_experiments_takes_and_refuses(tmp_path) -> None:
    """x__as_sources__mutmut_30, _32, _33, _38, _44, _50, _53 .. _55, _88 .. _93, _95 .. _97,
    x_read_experiments__mutmut_3, _5, _8, _58, _63, _66: tables in memory one after the other (the
    ids first among the columns, each input's first row in ``starts``, int64); the index of a
    DataFrame is no column; the exact refusals of an input that is no table, of none at all, of a
    path that does not exist and of a settle window or band out of range."""
    import pandas as pd

    from toolkit.errors import MissingFileError
    from toolkit.ingest import read_experiments

    good = _campaign()
    ids = good.column("experiment_id").to_pylist()
    for given, names in (
        ([good.slice(0, 10).to_pandas(), good.slice(10)], ["<DataFrame>", "<Arrow table>"]),
        ([good.slice(0, 10), good.slice(10).to_pandas()], ["<Arrow table>", "<DataFrame>"]),
    ):
        exp = read_experiments(given)
        assert [(f.path, f.rows) for f in exp.files] == list(zip(names, [10, 14], strict=True))
        assert exp.starts.dtype == np.int64 and exp.starts.tolist() == [0, 10]
        assert exp.table.column_names == good.column_names  # the schema's order, ids first
        assert exp.table.column("experiment_id").to_pylist() == ids
    exp = read_experiments([good.slice(0, 10), good.slice(10, 7), good.slice(17)])
    assert exp.starts.tolist() == [0, 10, 17] and exp.where(20) == ("<Arrow table>", 3)
    err = _refusal(good.to_pandas().set_index("experiment_id"))
    assert err.message == (
        "missing column: experiment_id; the table has: amplitude, duration, initial_position, "
        "final_position, torque, position, sample_period, rig; map it with "
        "mapping={'experiment_id': '<column>'}"
    )
    mixed = pd.DataFrame({"experiment_id": [1, "a"], "amplitude": [9.0, 9.0]})
    with pytest.raises(pa.ArrowException) as arrow:
        pa.Table.from_pandas(mixed, preserve_index=False)
    reason = " ".join(str(arrow.value).split())
    assert _refusal(mixed).message == f"not a table of experiments ({reason})"
    missing = tmp_path / "nowhere.parquet"
    for given, error, message in (
        ([42], UsageError, "experiments are Parquet or CSV files, directories of them, a pandas "
         "DataFrame or a pyarrow Table, not int"),
        ([], UsageError, "no experiment files given"),
        (missing, MissingFileError, f"{missing}: no such file or directory"),
    ):  # fmt: skip
        with pytest.raises(error) as err:
            read_experiments(given)
        assert str(err.value) == message
    for kwargs, message in (
        ({"settle_window": 0.0}, "settle window must be positive, got 0.0 s"),
        ({"settle_band": -1}, "settle band must be >= 0 counts, got -1"),
    ):
        with pytest.raises(UsageError) as err:
            read_experiments(good, **kwargs)
        assert str(err.value) == message


def test_a_bag_among_the_inputs(monkeypatch, tmp_path) -> None:
    """x__as_sources__mutmut_11 .. _27, x_read_experiments__mutmut_15, _16: an input that is a
    ROS bag is read by ``read_bag`` (here a stand-in) with the bag options given, is named by
    its path, and its left-out pulses are noted first, each with the bag's name; without the
    options it is refused; the inputs after it are read too."""
    from pathlib import Path

    import toolkit.ingest.experiments as experiments
    from toolkit.ingest import BagOptions, read_experiments
    from toolkit.ingest.bags import BagLog

    good = _campaign()
    bag = tmp_path / "run.bag"
    bag.write_bytes(b"a bag")
    calls = []

    def read_bag(path, options):
        calls.append((path, options))
        return BagLog("run.bag", good.slice(0, 10), 0.001, ["pulse at 12.5 s: cut off"])

    monkeypatch.setattr(experiments, "is_bag", lambda p: Path(p) == bag)
    monkeypatch.setattr(experiments, "read_bag", read_bag)
    with pytest.raises(UsageError) as err:
        read_experiments(bag)
    assert str(err.value) == (
        f"{bag}: a ROS bag needs the encoder's resolution to convert joint positions: give "
        "--counts-per-rev"
    )
    assert calls == []
    options = BagOptions(counts_per_rev=4096)
    exp = read_experiments([bag, good.slice(10)], bag=options)
    assert calls == [(bag, options)]
    assert [(f.path, f.rows) for f in exp.files] == [(str(bag), 10), ("<Arrow table>", 14)]
    assert exp.notes[0] == "run.bag: pulse at 12.5 s: cut off"
    assert exp.table.column("experiment_id").to_pylist() == good.column("experiment_id").to_pylist()


def test_a_mapping_refused_and_the_hashes_left_to_finish() -> None:
    """x__resolve__mutmut_6, _8, _11, x_read_experiments__mutmut_84, _88: the exact refusals of
    a mapping to no column of the schema and of a column name that is no string; with
    ``defer=True`` the files' hashes are empty until ``finish`` has run."""
    from toolkit.ingest import read_experiments

    good = _campaign()
    for mapping, message in (
        ({"nope": "x"}, "--map 'nope=x': 'nope' is not a column of the experiments schema "
         "(amplitude, duration, experiment_id, final_position, initial_position, position, rig, "
         "sample_period, torque)"),
        ({"duration": 5}, "--map duration: the column name must be a string, not 5"),
    ):  # fmt: skip
        with pytest.raises(UsageError) as err:
            read_experiments(good, mapping=mapping)
        assert str(err.value) == message
    exp = read_experiments([good.slice(0, 10), good.slice(10)], defer=True)
    assert [f.sha256 for f in exp.files] == ["", ""]
    exp.finish()
    assert [len(f.sha256) for f in exp.files] == [64, 64]
    assert set(exp.files[0].sha256 + exp.files[1].sha256) <= set("0123456789abcdef")
