"""Tests of toolkit.response: statistics, inflated bounds, the initial-position check, xi, fits."""

from __future__ import annotations

import json
import math
import statistics
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from toolkit import response as R
from toolkit.errors import DataError, UsageError
from toolkit.response import fits as F
from toolkit.response import position as P
from toolkit.response import statistics as S
from toolkit.schemas import RESPONSE, RESPONSE_COLUMNS

SHAPE_COLUMNS = [
    "shape_id",
    "kind",
    "amplitude",
    "duration",
    "sample_period",
    "torque",
    "direction",
]


def rect_shapes(amplitudes, durations) -> pd.DataFrame:
    """Rectangular shapes for every (duration, amplitude), code order = duration-major."""
    records = [
        (
            f"rect:A={a:+.3f}:tau={d:.4f}",
            "rectangular",
            float(a),
            float(d),
            np.nan,
            None,
            np.sign(a),
        )
        for d in durations
        for a in amplitudes
    ]
    shapes = pd.DataFrame(records, columns=SHAPE_COLUMNS)
    shapes["direction"] = shapes["direction"].astype(np.int8)
    return shapes


def campaign(
    curve,
    *,
    amplitudes=range(-20, 21),
    durations=(0.001, 0.003),
    reps=10,
    rel=0.08,
    absolute=0.5,
    seed=0,
    dependence=None,
):
    """Synthetic pulse-response experiments: x = round(curve(A, tau) (1 + rel Z) + absolute Z')."""
    rng = np.random.default_rng(seed)
    shapes = rect_shapes(list(amplitudes), durations)
    true = np.array(
        [curve(a, d) for a, d in zip(shapes["amplitude"], shapes["duration"], strict=True)]
    )
    code = np.repeat(np.arange(len(shapes)), reps)
    position = rng.integers(-500_000, 500_000, len(code))
    factor = 1.0 + rel * rng.standard_normal(len(code))
    if dependence is not None:
        factor = factor + dependence(position)
    x = np.rint(true[code] * factor + absolute * rng.standard_normal(len(code))).astype(np.int64)
    samples = pd.DataFrame(
        {
            "shape": code,
            "displacement": x,
            "initial_position": position,
            "settling_time": rng.uniform(0.02, 0.08, len(code)),
        }
    )
    return shapes, samples, true


def knee(a: float, d: float) -> float:
    """A Fig. 1-like response: nothing below a breakaway amplitude, then a power law."""
    return float(np.sign(a) * d * 1e3 * max(abs(a) - 4.0, 0.0) ** 1.3)


def by_id(table: pd.DataFrame) -> pd.DataFrame:
    return table.set_index("shape_id")


# --------------------------------------------------------------------------------------------
# Statistics: property test against a naive per-group computation
# --------------------------------------------------------------------------------------------


def naive_centre(values: list[int], rule: str) -> float:
    if rule == "midrange":
        return (min(values) + max(values)) / 2
    if rule == "median":
        return float(statistics.median(values))
    return sum(values) / len(values)


@st.composite
def experiments(draw):
    n_rect = draw(st.integers(1, 8))
    n_general = draw(st.integers(0, 3))
    amps = draw(
        st.lists(st.integers(-6, 6), min_size=n_rect, max_size=n_rect, unique=True).map(sorted)
    )
    dur = draw(st.sampled_from([0.001, 0.002]))
    records = [
        (f"r{i}", "rectangular", float(a), dur, np.nan, None, int(np.sign(a)))
        for i, a in enumerate(amps)
    ]
    for j in range(n_general):
        torque = tuple(draw(st.lists(st.sampled_from([-2.0, -1.0, 1.0, 3.0]), min_size=2,
                                     max_size=4)))  # fmt: skip
        records.append((f"g{j}", "general", np.nan, 0.001 * len(torque), 0.001, torque,
                        int(np.sign(sum(torque)))))  # fmt: skip
    shapes = pd.DataFrame(records, columns=SHAPE_COLUMNS)
    shapes["direction"] = shapes["direction"].astype(np.int8)
    n = draw(st.integers(1, 120))
    magnitude = draw(st.sampled_from([3, 50, 10**6]))
    codes = draw(st.lists(st.integers(0, len(shapes) - 1), min_size=n, max_size=n))
    x = draw(st.lists(st.integers(-magnitude, magnitude), min_size=n, max_size=n))
    pos = draw(st.lists(st.integers(-(10**6), 10**6), min_size=n, max_size=n))
    settle = draw(st.lists(st.one_of(st.just(math.nan), st.floats(0.0, 1.0)), min_size=n,
                           max_size=n))  # fmt: skip
    samples = pd.DataFrame(
        {
            "shape": np.array(codes, dtype=np.int64),
            "displacement": np.array(x, dtype=np.int64),
            "initial_position": np.array(pos, dtype=np.int64),
            "settling_time": np.array(settle, dtype=np.float64),
        }
    )
    rule = draw(st.sampled_from(R.CENTRE_RULES))
    window = draw(st.integers(0, 2))
    return shapes, samples, rule, window


def naive_bounds(shapes, samples, table, rule, c0, coverage, confidence, window):
    """Per-shape pooled tolerance bounds of leave-one-out residuals, the slow and obvious way."""
    stats_by = by_id(table)
    groups: dict[tuple, list] = {}
    for rec in shapes.itertuples(index=False):
        if rec.shape_id not in stats_by.index:
            continue
        if rec.kind == "general":
            key = sum(rec.torque) * rec.sample_period
        else:
            key = rec.amplitude
        groups.setdefault((rec.kind, rec.duration), []).append((rec.direction, key, rec.shape_id))
    values = {sid: [] for sid in stats_by.index}
    for code, x in zip(samples["shape"], samples["displacement"], strict=True):
        values[shapes["shape_id"][code]].append(int(x))

    def scale(sid):
        c = abs(stats_by.loc[sid, "centre"])
        return 1.0 if c0 is None else c + c0

    def residuals(sid):
        xs = values[sid]
        if len(xs) < 2:
            return []
        return [
            (x - naive_centre(xs[:k] + xs[k + 1 :], rule)) / scale(sid) for k, x in enumerate(xs)
        ]

    out = {}
    for members in groups.values():
        members.sort()
        for i, (d, _, sid) in enumerate(members):
            near = []
            for j in range(max(0, i - window), min(len(members), i + window + 1)):
                dj = members[j][0]
                if (d > 0 and dj < 0) or (d < 0 and dj > 0):
                    continue
                near.append(members[j][2])
            spread = {  # normalised range of the neighbours with two or more experiments
                o: (max(values[o]) - min(values[o])) / scale(o) for o in near if len(values[o]) > 1
            }
            typical = max(np.median(list(spread.values())), 1 / scale(sid)) if spread else 0.0
            pool = []
            for o in near:
                if spread.get(o, 0.0) <= S.REGIME_RATIO * typical:
                    pool += residuals(o)
            pool.sort()
            n = len(pool)
            row = stats_by.loc[sid]
            if n == 0:
                out[sid] = (row["min"], row["max"], 0)
                continue
            m = next(
                (m for m in range(1, n + 1) if stats.binom.cdf(m - 1, n, coverage) >= confidence),
                n,
            )
            upper = max(row["centre"] + pool[m - 1] * scale(sid), row["max"])
            lower = min(row["centre"] + pool[n - m] * scale(sid), row["min"])
            out[sid] = (lower, upper, n)
    return out


@settings(max_examples=60, deadline=None)
@given(experiments())
def test_statistics_and_bounds_match_naive(case):
    shapes, samples, rule, window = case
    r = R.build_response(shapes, samples, centre=rule, window=window, fit=False)
    table = by_id(r.table)
    groups: dict[int, list[int]] = {}
    for code, x in zip(samples["shape"], samples["displacement"], strict=True):
        groups.setdefault(int(code), []).append(int(x))
    assert set(table.index) == {shapes["shape_id"][c] for c in groups}
    for code, values in groups.items():
        row = table.loc[shapes["shape_id"][code]]
        centre = naive_centre(values, rule)
        scatter = max(max(values) - centre, centre - min(values))
        assert row["n"] == len(values)
        assert row["min"] == min(values) and row["max"] == max(values)
        assert row["centre"] == pytest.approx(centre, rel=1e-12, abs=1e-9)
        assert row["scatter"] == pytest.approx(scatter, rel=1e-12, abs=1e-9)
        if centre == 0:
            assert np.isnan(row["relative_scatter"])
        else:
            assert row["relative_scatter"] == pytest.approx(scatter / abs(centre), rel=1e-9)
        settle = samples["settling_time"][samples["shape"] == code].dropna()
        if len(settle):
            assert row["settling_time"] == settle.max()
        else:
            assert np.isnan(row["settling_time"])
        assert row["lower"] <= row["min"] and row["upper"] >= row["max"]
    c0 = r.metadata["noise_model"]["c0"]
    expected = naive_bounds(shapes, samples, r.table, rule, c0, 0.9, 0.9, window)
    for sid, (lower, upper, _) in expected.items():
        assert table.loc[sid, "lower"] == pytest.approx(lower, rel=1e-9, abs=1e-9)
        assert table.loc[sid, "upper"] == pytest.approx(upper, rel=1e-9, abs=1e-9)
    # The table is sorted by (kind, duration, amplitude, shape_id).
    key = r.table[["kind", "duration", "amplitude", "shape_id"]]
    assert key.equals(
        key.sort_values(list(key.columns), kind="mergesort", na_position="last").reset_index(
            drop=True
        )
    )


@pytest.mark.parametrize("magnitude", [5, 10**6, 2**59])
def test_runs_paths_agree(magnitude):
    """Counting sort, np.sort and lexsort paths group the same values (incl. the median)."""
    rng = np.random.default_rng(3)
    codes = rng.integers(0, 7, 3000)
    x = rng.integers(-magnitude, magnitude, 3000)
    got = R.shape_statistics(codes, x, 8, centre="median")
    for c in range(7):
        v = x[codes == c]
        assert got.loc[c, "n"] == len(v)
        assert got.loc[c, "min"] == v.min() and got.loc[c, "max"] == v.max()
        # Exact up to the float64 rounding of the two middle values.
        assert got.loc[c, "centre"] == pytest.approx(statistics.median(v.tolist()), rel=1e-15)
    assert got.loc[7, "n"] == 0 and np.isnan(got.loc[7, "centre"])


# --------------------------------------------------------------------------------------------
# Inflated bounds
# --------------------------------------------------------------------------------------------


def test_clustered_shape_gets_neighbourhood_bounds():
    shapes, samples, true = campaign(knee, amplitudes=range(8, 19), durations=(0.005,), rel=0.1)
    target = shapes.index[shapes["amplitude"] == 13.0][0]
    rows = samples["shape"] == target
    samples.loc[rows, "displacement"] = round(true[target])  # ten identical repeats
    r = R.build_response(shapes, samples, fit=False)
    row = by_id(r.table).loc[shapes["shape_id"][target]]
    assert row["min"] == row["max"] == round(true[target])
    neighbours = by_id(r.table).drop(index=shapes["shape_id"][target])
    typical = float(np.median(neighbours["relative_scatter"]))
    width = min(row["upper"] - row["centre"], row["centre"] - row["lower"]) / abs(row["centre"])
    assert width > 0.5 * typical > 0.0


def test_bounds_reach_coverage_where_raw_extremes_do_not():
    rng = np.random.default_rng(1000)
    shapes, samples, true = campaign(
        lambda a, d: 30.0 + 6.0 * a * d * 1e3,
        amplitudes=range(1, 41),
        durations=(0.001, 0.002, 0.003),
        rel=0.1,
        seed=0,
    )
    r = R.build_response(shapes, samples, fit=False)
    table = by_id(r.table)
    upper_ok, lower_ok, raw_ok = [], [], []
    for code, c in enumerate(true):
        fresh = np.rint(c * (1 + 0.1 * rng.standard_normal(4000)) + 0.5 * rng.standard_normal(4000))
        row = table.loc[shapes["shape_id"][code]]
        upper_ok.append(np.mean(fresh <= row["upper"]) >= 0.9)
        lower_ok.append(np.mean(fresh >= row["lower"]) >= 0.9)
        raw_ok.append(np.mean(fresh <= row["max"]) >= 0.9)
    # Nominal: each side covers 90 % of fresh displacements in 90 % of the shapes (the pools
    # overlap, so over 120 shapes the observed fraction scatters by a few per cent). The raw
    # maximum of ten repeats does so with probability 1 - 0.9**10 = 0.65.
    assert (np.mean(upper_ok) + np.mean(lower_ok)) / 2 >= 0.85
    assert min(np.mean(upper_ok), np.mean(lower_ok)) >= 0.8
    assert np.mean(raw_ok) < 0.8
    assert not r.metadata["bounds"]["below_confidence"]


def test_zero_pulse_pools_both_sides_and_small_pools_fall_back():
    shapes, samples, _ = campaign(knee, amplitudes=range(-3, 4), durations=(0.001,))
    n_codes = len(shapes)
    st_ = R.shape_statistics(samples["shape"], samples["displacement"], n_codes)
    b = R.inflated_bounds(
        samples["shape"].to_numpy(),
        samples["displacement"].to_numpy(),
        st_["centre"].to_numpy(),
        np.zeros(n_codes, dtype=np.int64),
        shapes["amplitude"].to_numpy(),
        window=2,
        direction=shapes["direction"].to_numpy(),
    )
    pool = dict(zip(shapes["amplitude"], b["pool"], strict=True))
    # A = 0 pools -2..2; A = 1 pools 0..3 (not the negatives); A = -1 pools -3..0.
    assert pool[0.0] == 50 and pool[1.0] == 40 and pool[-1.0] == 40
    assert pool[-3.0] == pool[3.0] == 30
    assert (b["confidence"] >= 0.9).all()
    alone = R.inflated_bounds(
        samples["shape"].to_numpy(),
        samples["displacement"].to_numpy(),
        st_["centre"].to_numpy(),
        np.arange(n_codes),  # every shape its own group: 10 samples, too few for 90/90
        shapes["amplitude"].to_numpy(),
    )
    assert np.allclose(alone["confidence"], 1 - 0.9**10)
    assert (alone["rank"] == 10).all() and (alone["pool"] == 10).all()  # the pooled extreme
    assert (alone["upper"] >= st_["max"]).all() and (alone["lower"] <= st_["min"]).all()


def test_pigeonhole_shortcut_brackets_the_exact_order_statistic():
    """The cheap bound that lets large pools skip the exact computation never undercuts it."""
    rng = np.random.default_rng(8)
    n_codes = 60
    codes = rng.integers(0, n_codes, 20_000)
    x = rng.integers(-40, 40, len(codes)) * rng.integers(1, 4, n_codes)[codes]
    runs = S._runs_by_code(codes, x, n_codes)
    r = runs.values / 7.0
    group = np.repeat(np.arange(6), 10)
    lo, hi = S._pool_positions(group, 2)
    pool = np.array([runs.counts[a : b + 1].sum() for a, b in zip(lo, hi, strict=True)])
    m, _ = S._order_index(pool, 0.9, 0.9)
    q = pool - m + 1
    members, valid = S._members(lo, hi, 2)
    args = (r, runs.weights, runs.first, runs.distinct, members, valid, q)
    for largest in (True, False):
        exact = S._pool_order_statistic(*args, largest=largest)
        bound = S._pigeonhole_bound(*args, largest=largest)
        for i in range(n_codes):
            values = np.sort(np.concatenate([x[codes == j] / 7.0 for j in range(lo[i], hi[i] + 1)]))
            truth = values[-q[i]] if largest else values[q[i] - 1]
            assert exact[i] == truth
            assert (bound[i] >= truth) if largest else (bound[i] <= truth)


def test_order_index_is_the_smallest_rank():
    n = np.array([1, 10, 21, 22, 50, 1000])
    m, achieved = S._order_index(n, 0.9, 0.9)
    for ni, mi, ai in zip(n, m, achieved, strict=True):
        if ai >= 0.9:
            assert stats.binom.cdf(mi - 1, ni, 0.9) >= 0.9
            assert mi == 1 or stats.binom.cdf(mi - 2, ni, 0.9) < 0.9
        else:
            assert mi == ni and ai == pytest.approx(1 - 0.9**ni)
    assert list(achieved >= 0.9) == [False, False, False, True, True, True]


# --------------------------------------------------------------------------------------------
# Initial-position check
# --------------------------------------------------------------------------------------------


def test_rank_tests_match_scipy():
    rng = np.random.default_rng(2)
    x = rng.integers(0, 30, 700).astype(float)  # many ties
    y = x * 0.1 + rng.integers(0, 5, 700)
    rx, _ = P._ranks(x)
    ry, ties = P._ranks(y)
    rho, p = P._spearman(rx, ry)
    ref = stats.spearmanr(x, y)
    assert rho == pytest.approx(ref.statistic, rel=1e-10)
    assert p == pytest.approx(ref.pvalue, rel=1e-6)
    group = rng.integers(0, 6, 700)
    h, k, p_kw = P._kruskal(ry, ties, group)
    ref = stats.kruskal(*[y[group == g] for g in range(6)])
    assert k == 6
    assert h == pytest.approx(ref.statistic, rel=1e-10)
    assert p_kw == pytest.approx(ref.pvalue, rel=1e-8)


def linear_campaign(dependence, seed):
    return campaign(
        lambda a, d: 10.0 + 8.0 * a,
        amplitudes=range(1, 31),
        durations=(0.001, 0.002, 0.004),
        reps=20,
        seed=seed,
        dependence=dependence,
    )


#: Seeds of the independent campaigns; false alarms a binomial at the stated rate allows at 1e-3.
QUIET_SEEDS = range(20)


def test_position_check_quiet_on_independent_data():
    """On campaigns whose displacement does not depend on the start, the check stays quiet.

    The initial positions are drawn independently of everything else, so under this null the
    ranks of the residuals are exchangeable with respect to them: Spearman's p and the
    Kruskal–Wallis p (H against chi2 with k − 1 degrees of freedom) are valid p-values. Per
    campaign the check warns when some duration has 2 min(p_S, p_KW) < 0.01 / 3, a family-wise
    false-alarm rate of at most 1 % (POSITION_ALPHA); the effect size ε² = (H − k + 1) / (n − k)
    is held below its own null quantile, (chi2_{1 − 0.01/3}(k − 1) − k + 1) / (n − k), at most 1 %
    over the three durations. A campaign is a false alarm when either fires: at most 2 %. Over 20
    independent campaigns the test allows the false alarms (3) that a binomial(20, 0.02) exceeds
    with probability below 1e-3, and holds the pooled Spearman and Kruskal–Wallis p-values (60
    each) to the uniform distribution they have under the null (Kolmogorov–Smirnov at 1e-4 each),
    so that a check which stopped looking (p = 1 everywhere) fails too. The test fails on a
    correct check with probability below 1.2e-3.
    """
    rate = P.POSITION_ALPHA + 0.01
    allowed = int(stats.binom.isf(1e-3, len(QUIET_SEEDS), rate))  # 3
    assert stats.binom.sf(allowed, len(QUIET_SEEDS), rate) <= 1e-3
    alarms, p_spearman, p_kruskal = [], [], []
    for seed in QUIET_SEEDS:
        shapes, samples, _ = linear_campaign(None, seed=seed)
        r = R.build_response(shapes, samples, fit=False)
        check = r.position_check
        # 30 amplitudes x 20 repeats per duration, ten bins of 60: the shape of the null
        assert len(check) == 3 and check["tested"].all()
        assert (check["rows_used"] == 600).all() and (check["kruskal_bins"] == 10).all()
        assert check.attrs["threshold"] == pytest.approx(P.POSITION_ALPHA / 3)
        n, k = check["rows_used"], check["kruskal_bins"]
        limit = (stats.chi2.isf(0.01 / 3, k - 1) - (k - 1)) / (n - k)
        warned = bool(check["warn"].any())
        # the table's verdict is its p-value against the threshold, and the report says so
        assert warned == bool((check["p_value"] < check.attrs["threshold"]).any())
        assert warned == any("initial position" in w for w in r.warnings)
        if warned or (check["epsilon_squared"] >= limit).any():
            alarms.append(seed)
        p_spearman += check["spearman_p"].tolist()
        p_kruskal += check["kruskal_p"].tolist()
    assert len(alarms) <= allowed, f"false alarms on seeds {alarms} (at most {allowed} expected)"
    for p_values in (p_spearman, p_kruskal):
        assert stats.kstest(p_values, "uniform").pvalue > 1e-4


def test_position_check_catches_linear_dependence():
    shapes, samples, _ = linear_campaign(lambda p: 0.05 * p / 500_000, seed=22)
    r = R.build_response(shapes, samples, fit=False)
    check = r.position_check
    assert check["warn"].all()
    assert (check["spearman_rho"] > 0.1).all()
    assert any("depends on the initial position" in w for w in r.warnings)
    assert "DEPENDS" in r.summary()


def test_position_check_catches_non_monotone_dependence():
    # Friction varying periodically with position: no rank correlation, but bins differ.
    shapes, samples, _ = linear_campaign(
        lambda p: 0.06 * np.sin(2 * np.pi * 3 * (p + 500_000) / 1_000_000), seed=23
    )
    r = R.build_response(shapes, samples, fit=False)
    check = r.position_check
    assert check["warn"].all()
    assert (check["kruskal_p"] < 1e-6).all()
    assert (check["epsilon_squared"] > 0.02).all()
    assert (check["spearman_p"] > 1e-4).any()  # the rank correlation alone would miss some


def test_position_check_subsamples_deterministically():
    rng = np.random.default_rng(4)
    n = 30_000
    duration = np.repeat([0.001, 0.002], n // 2)
    residual = rng.standard_normal(n)
    position = rng.integers(0, 10**6, n)
    a = R.position_check(duration, residual, position, max_rows=5000)
    b = R.position_check(duration, residual, position, max_rows=5000)
    assert (a["rows_used"] == 5000).all() and (a["rows"] == n // 2).all()
    pd.testing.assert_frame_equal(a, b)
    const = R.position_check(duration, residual, np.zeros(n, dtype=np.int64))
    assert not const["tested"].any() and "never varied" in const["note"][0]


@pytest.mark.parametrize("spare", [None, -3000.0])  # -3000: the first draw keeps too few rows
def test_position_subsets_are_uniform_exact_and_seeded(spare):
    rng = np.random.default_rng(5)
    codes = rng.integers(0, 6, 50_000)
    group = np.array([0, 0, 1, 1, -1, 2])  # code 4 is in no group
    sets, totals = P._row_sets(group, codes, 3, 5000, seed=0, spare=spare)
    again, _ = P._row_sets(group, codes, 3, 5000, seed=0, spare=spare)
    for g, rows in enumerate(sets):
        members = np.flatnonzero(group[codes] == g)
        assert totals[g] == len(members) > 5000
        assert len(rows) == 5000 and np.isin(rows, members).all() and (np.diff(rows) > 0).all()
        assert abs(rows.mean() / len(codes) - 0.5) < 0.02  # spread over the whole log
        assert np.array_equal(rows, again[g])
    few, totals = P._row_sets(group, codes, 3, 20_000, seed=0, spare=spare)
    assert [len(r) for r in few] == totals.tolist()  # small groups: every row


# --------------------------------------------------------------------------------------------
# xi
# --------------------------------------------------------------------------------------------


def test_xi_is_the_largest_relative_scatter_over_large_centres():
    shapes, samples, _ = campaign(knee, seed=9)
    r = R.build_response(shapes, samples, fit=False)
    t = r.table
    eligible = t[t["centre"].abs() >= R.DEFAULT_XI_MIN_CENTRE]
    assert r.xi == pytest.approx(float(eligible["relative_scatter"].max()))
    assert r.metadata["xi"]["shapes"] == len(eligible)
    c = eligible["centre"]
    inflated = np.maximum(eligible["upper"] - c, c - eligible["lower"]) / c.abs()
    assert r.metadata["xi"]["inflated"] == pytest.approx(float(inflated.max()))
    assert r.metadata["xi"]["inflated"] >= r.xi
    small = R.build_response(shapes, samples, fit=False, xi_min_centre=1e9)
    assert math.isnan(small.xi) and any("xi not estimated" in w for w in small.warnings)


# --------------------------------------------------------------------------------------------
# Fits
# --------------------------------------------------------------------------------------------


def assert_monotone(values: np.ndarray, sense: int) -> None:
    steps = np.diff(values) * sense
    assert (steps >= 0).all(), steps.min()


@pytest.mark.parametrize("sign", [1, -1])
def test_fits_are_monotone_and_contain_every_sample(sign):
    shapes, samples, _ = campaign(knee, seed=31, rel=0.12)
    samples["displacement"] *= sign  # the sign convention comes from the data
    r = R.build_response(shapes, samples)
    for info in r.metadata["fits"]["durations"]:
        assert info["monotonicity"] == ("increasing" if sign > 0 else "decreasing")
    for _, part in r.table.groupby("duration"):
        part = part.sort_values("amplitude")
        for column in ("fit_centre", "fit_lower", "fit_upper"):
            assert_monotone(part[column].to_numpy(), sign)
        assert (part["fit_lower"] <= part["min"]).all()
        assert (part["fit_upper"] >= part["max"]).all()
        assert (part["fit_lower"] <= part["fit_centre"] + 1e-6).all()
    # The raw centres are not monotone here: the fit does remove something.
    raw = r.table[r.table["duration"] == 0.003].sort_values("amplitude")["centre"].to_numpy()
    assert (np.diff(raw) * sign < 0).any()


def test_fit_centre_follows_a_known_curve_better_than_raw_centres():
    def logistic(a, d):
        return 260.0 / (1.0 + math.exp(-(a - 12.0) / 2.5)) - 260.0 / (1.0 + math.exp(12.0 / 2.5))

    errors_fit, errors_raw = [], []
    for seed in range(3):
        shapes, samples, _ = campaign(
            logistic, amplitudes=range(0, 25), durations=(0.004,), rel=0.1, seed=100 + seed
        )
        t = R.build_response(shapes, samples, bounds=False).table
        truth = np.array([logistic(a, 0.004) for a in t["amplitude"]])
        errors_fit.append(np.sqrt(np.mean((t["fit_centre"] - truth) ** 2)))
        errors_raw.append(np.sqrt(np.mean((t["centre"] - truth) ** 2)))
    assert np.mean(errors_fit) < 0.9 * np.mean(errors_raw)
    assert max(errors_fit) < 0.05 * 260.0


def test_fit_problem_is_dpp_and_cached_by_knots():
    R.clear_fit_cache()
    shapes, samples, _ = campaign(knee, amplitudes=range(-5, 6), durations=(0.001, 0.002))
    R.build_response(shapes, samples, bounds=False)
    info = R.fit_cache_info()
    assert info == {"hits": 1, "misses": 1, "sizes": [11]}  # two durations of 11 knots
    problem = F._CACHE.problems[11].problem
    assert problem.is_dcp(dpp=True)
    R.build_response(shapes, samples, bounds=False)
    assert R.fit_cache_info()["hits"] == 3 and R.fit_cache_info()["misses"] == 1
    assert F._CACHE.problems[11].problem is problem


def test_fit_memory_grows_with_the_knots_not_their_cube():
    """A campaign's validation logs measured 1,232 amplitudes of one duration and its ingest asked
    for 83 GiB: the fit's difference operators were dense (k - 1) x k and (k - 2) x k parameter
    matrices, O(k³) in cvxpy (300 knots took 1.3 GiB). Banded now, and past MAX_CACHED_KNOTS
    sparse constants: 2,000 knots fit within a few MiB (tracemalloc), monotone and containing
    every sample, as the cached DPP problem fits the same knots (to the solver's tolerance)."""
    import tracemalloc

    amplitudes = np.linspace(-20.0, 20.0, 2000)
    shapes, samples, _ = campaign(knee, amplitudes=amplitudes, durations=(0.005,), reps=2)
    table = R.build_response(shapes, samples, fit=False).table
    tracemalloc.start()
    try:
        fits, info = F.fit_curves(table)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert info[0]["knots"] == 2000 > F.MAX_CACHED_KNOTS and info[0]["status"] == "optimal"
    assert peak < 32 * 2**20, peak / 2**20
    order = np.argsort(table["amplitude"].to_numpy())
    sign = np.sign(table["amplitude"].to_numpy()[order])
    for side in (order[sign < 0], order[sign > 0]):
        for column in ("fit_centre", "fit_lower", "fit_upper"):
            assert_monotone(fits[column].to_numpy()[side], 1)  # within a direction
    assert (fits["fit_lower"] <= table["min"]).all() and (fits["fit_upper"] >= table["max"]).all()
    # the same knots through the cached DPP problem: the same curves
    part = table.iloc[order[::8]].reset_index(drop=True)  # 250 knots: cached
    sparse, _ = F.fit_curves(part)
    old, F.MAX_CACHED_KNOTS = F.MAX_CACHED_KNOTS, 0
    try:
        constant, _ = F.fit_curves(part)
    finally:
        F.MAX_CACHED_KNOTS = old
    scale = float(np.abs(part["max"]).max())
    np.testing.assert_allclose(sparse.to_numpy(), constant.to_numpy(), rtol=0, atol=1e-6 * scale)


def test_general_shapes_and_fit_false_give_null_fits():
    shapes, samples, _ = campaign(knee, amplitudes=range(-5, 6), durations=(0.001,))
    general = pd.DataFrame(
        [("torque:abc", "general", np.nan, 0.002, 0.001, (4.0, 2.0), 1)], columns=SHAPE_COLUMNS
    )
    shapes = pd.concat([shapes, general], ignore_index=True)
    shapes["direction"] = shapes["direction"].astype(np.int8)
    extra = pd.DataFrame(
        {
            "shape": len(shapes) - 1,
            "displacement": [3, 4, 5],
            "initial_position": [0, 10, 20],
            "settling_time": np.nan,
        }
    )
    samples = pd.concat([samples, extra], ignore_index=True)
    r = R.build_response(shapes, samples)
    row = by_id(r.table).loc["torque:abc"]
    assert row["n"] == 3 and row["kind"] == "general"
    assert row[["fit_centre", "fit_lower", "fit_upper"]].isna().all()
    assert r.table.loc[r.table["kind"] == "rectangular", "fit_centre"].notna().all()
    off = R.build_response(shapes, samples, fit=False)
    assert off.table[["fit_centre", "fit_lower", "fit_upper"]].isna().all().all()
    assert off.metadata["fits"] == {"made": False}


# --------------------------------------------------------------------------------------------
# The artefact
# --------------------------------------------------------------------------------------------


def test_write_read_round_trip_is_byte_identical(tmp_path):
    shapes, samples, _ = campaign(knee, amplitudes=range(-8, 9), seed=41)
    r = R.build_response(shapes, samples, metadata={"files": [{"name": "a.parquet"}]})
    first = tmp_path / "response.parquet"
    r.write(first)
    back = R.read_response(first)
    pd.testing.assert_frame_equal(back.table, r.table)
    pd.testing.assert_frame_equal(back.position_check, r.position_check, check_dtype=False)
    assert back.metadata == r.metadata and back.metadata["files"] == [{"name": "a.parquet"}]
    assert back.xi == r.xi and back.warnings == r.warnings
    second = tmp_path / "again.parquet"
    back.write(second)
    assert first.read_bytes() == second.read_bytes()
    # Deterministic: an independent build writes the same bytes.
    third = tmp_path / "rebuilt.parquet"
    R.build_response(shapes, samples, metadata={"files": [{"name": "a.parquet"}]}).write(third)
    assert first.read_bytes() == third.read_bytes()
    table = pq.read_table(first)
    assert table.schema.equals(RESPONSE, check_metadata=False)
    assert json.loads(table.schema.metadata[R.METADATA_KEY.encode()]) == r.metadata


def test_read_response_refuses_other_files(tmp_path):
    junk = tmp_path / "junk.parquet"
    junk.write_text("not parquet")
    with pytest.raises(DataError, match="not a Parquet file"):
        R.read_response(junk)
    plain = tmp_path / "plain.parquet"
    pq.write_table(pa.table({"x": [1, 2]}), plain)
    with pytest.raises(DataError, match="not a response table"):
        R.read_response(plain)
    shapes, samples, _ = campaign(knee, amplitudes=range(1, 4), durations=(0.001,))
    good = R.build_response(shapes, samples, fit=False).to_arrow()
    broken = tmp_path / "broken.parquet"
    pq.write_table(good.drop_columns(["centre"]), broken)
    with pytest.raises(DataError, match="centre"):
        R.read_response(broken)


def test_summary_json_and_plot():
    shapes, samples, _ = campaign(knee, amplitudes=range(-12, 13), seed=51)
    r = R.build_response(shapes, samples)
    text = r.summary(verbose=True)  # the table of every shape, per duration
    assert "duration 1 ms, rectangular" in text and "duration 3 ms" in text
    assert "xi = " in text and "initial-position check" in text
    short = r.summary()  # the shapes by kind only
    assert "  rectangular: 50 shapes at 2 durations (1, 3 ms)" in short
    assert "duration 1 ms, rectangular" not in short and "xi = " in short
    blob = r.to_json()
    json.dumps(blob, allow_nan=False)
    assert len(blob["shapes"]) == len(r.table)
    assert set(blob["shapes"][0]) == {c.name for c in RESPONSE_COLUMNS}
    ax = r.plot()
    assert len(ax.lines) >= 2 * 3  # centre, min, max per duration at least
    ax = r.plot(durations=[0.001])
    assert ax.get_legend_handles_labels()[1] == ["τ = 1 ms"]
    assert list(r.to_frame().columns) == [c.name for c in RESPONSE_COLUMNS]


def test_bad_inputs():
    shapes, samples, _ = campaign(knee, amplitudes=range(1, 4), durations=(0.001,))
    with pytest.raises(UsageError, match="centre"):
        R.build_response(shapes, samples, centre="mode")
    with pytest.raises(UsageError, match="coverage"):
        R.build_response(shapes, samples, coverage=1.0)
    with pytest.raises(UsageError, match="metadata keys"):
        R.build_response(shapes, samples, metadata={"xi": 1})
    bad = samples.copy()
    bad.loc[5, "shape"] = 99
    with pytest.raises(DataError, match="row 5"):
        R.build_response(shapes, bad)
    with pytest.raises(DataError, match="no experiments"):
        R.build_response(shapes, samples.iloc[:0])
    unused = samples[samples["shape"] != 1]
    r = R.build_response(shapes, unused, fit=False)
    assert len(r.table) == 2 and any("no experiment left" in w for w in r.warnings)


SAMPLE = [
    f"{__import__('pathlib').Path(__file__).parent.parent}/sample_data/{name}.parquet"
    for name in ("paper_campaign", "fine_campaign")
]


@pytest.fixture(scope="module")
def sample_response():
    import toolkit

    return toolkit.ingest(SAMPLE)


def test_bounds_do_not_widen_across_breakaway(sample_response):
    """A shape that sticks in some repeats and slides in others does not widen its neighbours.

    On the paper rig 8 N·m for 9 ms sticks or slides (0..-78 counts); before the regime rule its
    deviations, pooled into 10 N·m (raw -110..-103), gave that shape bounds -208..-1.7.
    """
    f = sample_response.table
    f = f[f["n"] >= 2]
    beyond = np.maximum(f["min"] - f["lower"], f["upper"] - f["max"])
    raw_range = np.maximum(f["max"] - f["min"], 1)
    assert (beyond <= 3 * raw_range).all(), f.loc[(beyond > 3 * raw_range), "shape_id"].tolist()
    bounds = sample_response.metadata["bounds"]
    assert bounds["regime_ratio"] == S.REGIME_RATIO and bounds["regime_excluded"] > 0


def test_bounds_cover_fresh_repeats_per_family(sample_response):
    """Fresh repeats of the bundled rig fall outside the bounds at most at the stated rate, per
    family (duration and direction), not only on average.

    Each side is a 90 %/90 % tolerance bound: at most 10 % of fresh displacements beyond it, in
    90 % of the shapes. A family holds 20 fresh repeats of 10-60 shapes; 0.15 leaves three
    binomial standard deviations of 400 repeats above 10 %. The rig's displacements are integer
    counts with many ties, so the observed rates lie well below 10 % (the bounds never lie inside
    the raw extremes).
    """
    from toolkit.sim import simulate
    from toolkit.sim.shapes import rectangular

    f = sample_response.table
    f = f[(f["kind"] == "rectangular") & (f["n"] >= 2) & (f["direction"] != 0)].reset_index()
    shapes = [rectangular([a], [d])[0] for a, d in zip(f["amplitude"], f["duration"], strict=True)]
    fresh = simulate("paper", shapes, reps=20, seed=77)
    x = (
        fresh.column("final_position").to_numpy() - fresh.column("initial_position").to_numpy()
    ).astype(np.float64)
    row = np.repeat(np.arange(len(f)), 20)
    family = [f"{t * 1e3:g} ms {s:+d}" for t, s in zip(f["duration"], f["direction"], strict=True)]
    outside = pd.DataFrame(
        {
            "family": np.repeat(family, 20),
            "above": x > f["upper"].to_numpy()[row],
            "below": x < f["lower"].to_numpy()[row],
        }
    )
    rates = outside.groupby("family")[["above", "below"]].mean()
    assert len(rates) == 20  # ten durations, two directions
    assert (rates <= 0.15).all().all(), rates[(rates > 0.15).any(axis=1)]
    assert rates.to_numpy().mean() <= 0.1


# --- found by fuzzing (fuzz/corpus/response/regress-*) ------------------------------------------
@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("regress-column-name-not-utf8.parquet", "a column name is not UTF-8 text"),
        ("regress-int128-column.parquet", "not a Parquet file (Integers with more than 64 bits"),
        ("regress-direction-beyond-int8.parquet", "value 8388609 is beyond the range of int8"),
    ],
)
def test_response_files_pyarrow_reads_only_in_part_are_data_errors(name: str, message: str):
    """UnicodeDecodeError, ArrowNotImplementedError and ArrowInvalid tracebacks before."""
    corpus = Path(__file__).resolve().parents[1] / "fuzz" / "corpus" / "response"
    with pytest.raises(DataError) as err:
        R.read_response(corpus / name)
    assert message in str(err.value) and "\n" not in str(err.value)
