"""Displacement statistics per pulse shape, their inflated bounds, and ξ (paper, sections 2.1, 3).

For every pulse shape the repeats of the experiment give the centre Δθctr, the extremes Δθmin and
Δθmax and the scatter |Δθmax − Δθctr| that enter condition (10). Ten repeats are not the true
extremes, so beside them :func:`inflated_bounds` gives distribution-free one-sided tolerance bounds
of leave-one-out deviations pooled over neighbouring shapes, normalised by a fitted noise model
(:func:`noise_scale`); :func:`estimate_xi` estimates the paper's ξ (|ε1| ≤ ξ|Δθ|). Everything is
vectorised over one counting sort (or sort) of the displacements by shape.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats

from toolkit._checks import check_fraction
from toolkit.errors import UsageError
from toolkit.keys import combine_keys

__all__ = [
    "CENTRE_RULES",
    "DEFAULT_CONFIDENCE",
    "DEFAULT_COVERAGE",
    "DEFAULT_WINDOW",
    "DEFAULT_XI_MIN_CENTRE",
    "REGIME_RATIO",
    "estimate_xi",
    "inflated_bounds",
    "noise_scale",
    "shape_statistics",
]

CENTRE_RULES = ("midrange", "median", "mean")
"""Rules for the centre of a shape's displacements."""

DEFAULT_COVERAGE = 0.9
"""Coverage of the inflated bounds: the fraction of future displacements each side must bound.

With the paper's ten repeats per shape and ``DEFAULT_WINDOW`` = 2, a pool holds 50 samples (30 at
the ends of an amplitude sweep); a 90 %/90 % one-sided bound needs at least 22, so it is reached
everywhere in such a campaign, while 95 % would need 45 and fail at the ends of every sweep.
"""

DEFAULT_CONFIDENCE = 0.9
"""Confidence that a bound reaches its coverage (see ``DEFAULT_COVERAGE``)."""

DEFAULT_WINDOW = 2
"""Neighbouring amplitudes pooled on each side of a shape for its inflated bounds."""

REGIME_RATIO = 3.0
"""A neighbour joins a shape's pool only while its normalised range is at most this many times
the median normalised range of the neighbourhood (at least one count, normalised).

The tolerance bound assumes that the pooled normalised deviations share one distribution. Where
the response changes regime (across breakaway a shape may stick in some repeats and slide in
others) that fails, and one erratic neighbour would widen a calm shape's bounds many times over
without saying anything about it. The median of the neighbourhood, not the shape's own range, is
the reference, so a shape whose repeats happen to cluster still takes its neighbours' wider
deviations (the winner's curse stays guarded). Under the assumption itself, the sample range of
ten repeats exceeds three times another shape's by chance with probability 0.25 % for normal
deviations and 0.01 % for uniform ones (3 % and 1.4 % for five repeats), and the median of a
neighbourhood is steadier than one shape, so the rule almost never removes a neighbour that
shares the distribution.
"""

DEFAULT_XI_MIN_CENTRE = 10.0
"""Smallest |centre| [counts] of the shapes that enter the estimate of xi.

Below it the ±1 count quantisation of the encoder alone gives a relative scatter of 0.1 or more,
which is resolution, not the friction randomness that xi describes.
"""

BOUNDS_RULE = (
    "Per shape, normalised leave-one-out deviations r = (x - centre of the shape's other "
    "experiments) / (|centre| + c0) of every experiment of shapes with >= 2 experiments (c0 from "
    "`noise_model`; leave-one-out because a fresh experiment is judged against a centre it did "
    "not enter, and residuals about the centre of the same ten repeats understate that) are "
    "pooled over the shape's neighbourhood: the shapes of the same "
    "kind and duration ordered by amplitude (by impulse, sum of torque samples times sample "
    "period, for general shapes), the `window` nearest on each side and the shape itself, not "
    "across the sign change of the direction (the zero pulse pools with both sides, a shape of "
    "either direction with its own side and the zero pulse), and of those only the neighbours in "
    "the same regime: a neighbour whose normalised range (max - min) / (|centre| + c0) exceeds "
    "`regime_ratio` times the median of the neighbourhood's (at least one count, normalised) is "
    "left out, so a "
    "shape that sticks in some repeats and slides in others does not widen its calm neighbours. "
    "With N pooled deviations, the upper "
    "bound is centre + r(m) * (|centre| + c0), r(m) the m-th smallest, for the smallest m with "
    "P(Binomial(N, coverage) <= m - 1) >= confidence (a one-sided distribution-free tolerance "
    "bound: at least `coverage` of the displacements lie below it with probability "
    "`confidence`, if the normalised deviations of the neighbourhood share one distribution); "
    "the lower bound is the mirror image (the m-th largest). When N is too small for any m "
    "(N < ln(1 - confidence) / ln(coverage)), the pooled extreme is used and its achieved "
    "confidence 1 - coverage^N is recorded per shape under `below_confidence`. Bounds never lie "
    "inside the raw extremes: lower <= min and upper >= max."
)
"""The inflated bounds' rule in words, written into the response metadata."""


@dataclass
class _Runs:
    """Displacements grouped by shape code, as sorted runs of distinct values with multiplicities.

    Displacements are integer counts with many repeats, so each shape's sorted displacements are
    held run-length encoded: entry e has value ``values[e]`` [counts], seen ``weights[e]`` times,
    in shape ``codes[e]``; a shape's entries are ``first[s] .. first[s] + distinct[s] - 1``,
    ascending. ``counts[s]`` is the shape's number of experiments.
    """

    values: np.ndarray
    weights: np.ndarray
    codes: np.ndarray
    first: np.ndarray
    distinct: np.ndarray
    counts: np.ndarray


def _runs_by_code(codes: np.ndarray, values: np.ndarray, n_codes: int) -> _Runs:
    """Group integer values by code: one counting sort (``bincount``) of a combined key when its
    range is small against the number of values, else one ``np.sort`` of it (``np.lexsort`` only
    if the combined key would overflow)."""
    codes = np.asarray(codes, dtype=np.int64)
    values = np.asarray(values, dtype=np.int64)
    counts = np.bincount(codes, minlength=n_codes).astype(np.int64)
    if len(values) == 0:
        empty = np.zeros(0, dtype=np.int64)
        return _Runs(empty, empty, empty, np.zeros(n_codes, np.int64), counts * 0, counts)
    lo, hi = int(values.min()), int(values.max())
    span = hi - lo + 1
    if n_codes * span < 2**62:
        size = n_codes * span
        if size <= 4 * len(values) + (1 << 16):
            hist = np.bincount(
                combine_keys((codes, values), (0, lo), (n_codes, span)), minlength=size
            )
            ukey = np.flatnonzero(hist)
            weights = hist[ukey].astype(np.int64)
        else:
            dtype = np.int32 if size <= 2**31 else np.int64  # half the bytes to sort when it fits
            key = combine_keys((codes, values), (0, lo), (n_codes, span), dtype)
            key.sort()
            head = np.flatnonzero(np.concatenate(([True], key[1:] != key[:-1])))
            ukey = key[head].astype(np.int64)
            weights = np.diff(np.append(head, len(key))).astype(np.int64)
        ucodes, rest = np.divmod(ukey, span)
        uvalues = rest + lo
    else:
        order = np.lexsort((values, codes))
        sv, sc = values[order], codes[order]
        head = np.flatnonzero(np.concatenate(([True], (sv[1:] != sv[:-1]) | (sc[1:] != sc[:-1]))))
        uvalues, ucodes = sv[head], sc[head]
        weights = np.diff(np.append(head, len(sv))).astype(np.int64)
    distinct = np.bincount(ucodes, minlength=n_codes).astype(np.int64)
    first = np.concatenate(([0], np.cumsum(distinct)[:-1])).astype(np.int64)
    uvalues, ucodes = uvalues.astype(np.int64), ucodes.astype(np.int64)
    return _Runs(uvalues, weights, ucodes, first, distinct, counts)


def shape_statistics(
    codes: np.ndarray,
    displacement: np.ndarray,
    n_codes: int,
    *,
    centre: str = "midrange",
    settling_time: np.ndarray | None = None,
) -> pd.DataFrame:
    """Displacement statistics per pulse shape (paper, section 3: Δθctr, Δθmin, Δθmax).

    Vectorised: one counting sort (or sort) of the displacements by shape code, then array reads;
    no Python loop over shapes.

    Parameters
    ----------
    codes : ndarray of int
        Shape code of each experiment, in ``0 .. n_codes - 1``.
    displacement : ndarray of int
        Steady-state displacement of each experiment, final − initial position [counts].
    n_codes : int
        Number of shape codes.
    centre : {"midrange", "median", "mean"}
        Centre rule: midrange (min + max) / 2 minimises the scatter term of (10); median (the mean
        of the two middle values for an even count); mean.
    settling_time : ndarray of float, optional
        Time to rest of each experiment [s]; NaN where no trajectory was logged.

    Returns
    -------
    pandas.DataFrame
        Indexed by code: ``n``, ``centre`` [counts], ``min`` [counts], ``max`` [counts],
        ``scatter`` = max(max − centre, centre − min) [counts], ``relative_scatter`` =
        scatter / |centre| (NaN where the centre is 0), ``settling_time`` (largest of the shape's
        experiments, NaN if none) [s]. Codes without experiments have ``n`` = 0, ``min`` and
        ``max`` 0 (int64) and NaN elsewhere.
    """
    if centre not in CENTRE_RULES:
        raise UsageError(f"centre must be one of {', '.join(CENTRE_RULES)}, not {centre!r}")
    codes = np.asarray(codes, dtype=np.int64)
    runs = _runs_by_code(codes, displacement, n_codes)
    return _statistics_from_runs(runs, centre, codes, settling_time)


def _statistics_from_runs(
    runs: _Runs, centre: str, codes: np.ndarray, settling_time: np.ndarray | None
) -> pd.DataFrame:
    n = runs.counts
    has = n > 0
    size = len(runs.values)
    vmin = runs.values[np.where(has, runs.first, 0)] if size else np.zeros(len(n), np.int64)
    last = np.where(has, runs.first + runs.distinct - 1, 0)
    vmax = runs.values[last] if size else np.zeros(len(n), np.int64)
    vmin, vmax = np.where(has, vmin, 0), np.where(has, vmax, 0)
    if centre == "midrange":
        c = (vmin.astype(np.float64) + vmax.astype(np.float64)) / 2.0
    elif centre == "median" and not size:  # no experiment at all: every centre is NaN below
        c = np.zeros(len(n))
    elif centre == "median":
        # Global positions of the two middle values in the (virtual) sorted array.
        start = np.concatenate(([0], np.cumsum(n)[:-1]))
        cum = np.cumsum(runs.weights)
        at = np.searchsorted(cum, start + np.maximum(n - 1, 0) // 2, side="right")
        bt = np.searchsorted(cum, start + n // 2, side="right")
        at, bt = np.minimum(at, size - 1), np.minimum(bt, size - 1)
        c = (runs.values[at].astype(np.float64) + runs.values[bt].astype(np.float64)) / 2.0
    else:
        total = np.bincount(
            runs.codes, weights=(runs.values * runs.weights).astype(np.float64), minlength=len(n)
        )
        c = total / np.where(has, n, 1)
    c = np.where(has, c, np.nan)
    scatter = np.maximum(vmax - c, c - vmin)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.where(c != 0, scatter / np.abs(c), np.nan)
    settle = np.full(len(n), np.nan)
    if settling_time is not None:
        st = np.asarray(settling_time, dtype=np.float64)
        finite = ~np.isnan(st)
        if finite.any():
            np.fmax.at(settle, codes[finite], st[finite])
    return pd.DataFrame(
        {
            "n": n,
            "centre": c,
            "min": vmin.astype(np.int64),
            "max": vmax.astype(np.int64),
            "scatter": scatter,
            "relative_scatter": rel,
            "settling_time": settle,
        }
    )


# --------------------------------------------------------------------------------------------
# Inflated bounds
# --------------------------------------------------------------------------------------------


def _order_index(
    n: np.ndarray, coverage: float, confidence: float
) -> tuple[np.ndarray, np.ndarray]:
    """The rank m of the one-sided tolerance bound for pools of ``n`` samples, and its confidence.

    m is the smallest rank with P(Binomial(n, coverage) <= m - 1) >= confidence: the m-th
    smallest of n i.i.d. samples lies above the coverage-quantile with that probability. Where no
    m <= n reaches it, m = n (the pooled maximum) and the achieved confidence 1 - coverage^n.
    """
    n = np.asarray(n, dtype=np.int64)
    m = np.nan_to_num(stats.binom.ppf(confidence, n, coverage)).astype(np.int64) + 1
    # ppf is computed in floating point: settle the smallest m exactly on the CDF.
    for _ in range(3):
        too_small = (m <= n) & (stats.binom.cdf(m - 1, n, coverage) < confidence)
        m = np.where(too_small, m + 1, m)
        too_big = (m >= 2) & (stats.binom.cdf(m - 2, n, coverage) >= confidence)
        m = np.where(too_big, m - 1, m)
    m = np.clip(m, np.minimum(n, 1), n)
    achieved = np.where(n > 0, stats.binom.cdf(m - 1, n, coverage), 0.0)
    return m, achieved


def _pool_order_statistic(
    r: np.ndarray,
    weights: np.ndarray,
    first: np.ndarray,
    distinct: np.ndarray,
    members: np.ndarray,
    valid: np.ndarray,
    q: np.ndarray,
    *,
    largest: bool,
    pools: np.ndarray | None = None,
    budget: int = 1 << 18,
) -> np.ndarray:
    """The q-th largest (or smallest) value of each pool of consecutive runs, vectorised.

    Run i (one per pool position) holds distinct values ``r[first[i] : first[i] + distinct[i]]``,
    ascending, with multiplicities ``weights``; pool i is the union of runs ``members[i]`` where
    ``valid[i]`` (:func:`_members`). The q extreme elements of a union lie among the
    min(q, distinct) extreme distinct values of each run, so each pool gathers those tails
    (padded), sorts its row, and reads the value where the cumulative multiplicity reaches q.
    Pools are processed in chunks of similar tail length holding about ``budget`` values each.
    Only the pools listed in ``pools`` are computed (all by default; NaN elsewhere).
    """
    n_pools = len(q)
    out = np.full(n_pools, np.nan)
    pools = np.arange(n_pools) if pools is None else np.asarray(pools, dtype=np.int64)
    if len(pools) == 0:
        return out
    width = members.shape[1]
    tail = np.minimum(q, np.where(valid, distinct[members], 0).max(axis=1))
    order = pools[np.argsort(tail[pools], kind="stable")]
    bucket = np.floor(np.log2(np.maximum(tail[order], 1))).astype(np.int64)
    for chunk_all in np.split(order, np.flatnonzero(np.diff(bucket)) + 1):
        length = int(tail[chunk_all].max())
        step = max(1, budget // (width * length))
        for a in range(0, len(chunk_all), step):
            chunk = chunk_all[a : a + step]
            mem, ok = members[chunk], valid[chunk]
            take = np.where(ok, np.minimum(distinct[mem], length), 0)
            t = np.arange(length, dtype=np.int64)
            if largest:
                index = (first[mem] + distinct[mem] - 1)[:, :, None] - t
            else:
                index = first[mem][:, :, None] + t
            inside = t[None, None, :] < take[:, :, None]
            index = np.where(inside, index, 0).reshape(len(chunk), -1)
            inside = inside.reshape(len(chunk), -1)
            # Key ascending in the order we walk: from the extreme inwards; padding last.
            key = np.where(inside, -r[index] if largest else r[index], np.inf)
            walk = np.argsort(key, axis=1, kind="stable")
            key = np.take_along_axis(key, walk, axis=1)
            mult = np.take_along_axis(np.where(inside, weights[index], 0), walk, axis=1)
            reach = np.argmax(np.cumsum(mult, axis=1) >= q[chunk, None], axis=1)
            value = key[np.arange(len(chunk)), reach]
            out[chunk] = -value if largest else value
    return out


def _members(
    pool_lo: np.ndarray, pool_hi: np.ndarray, window: int
) -> tuple[np.ndarray, np.ndarray]:
    """Run index of each pool's members, shape (pools, 2 window + 1), and which are in the pool."""
    offsets = np.arange(2 * window + 1, dtype=np.int64) - window
    members = np.arange(len(pool_lo), dtype=np.int64)[:, None] + offsets[None, :]
    valid = (members >= pool_lo[:, None]) & (members <= pool_hi[:, None])
    return np.clip(members, 0, max(len(pool_lo) - 1, 0)), valid


def _pigeonhole_bound(
    r: np.ndarray,
    weights: np.ndarray,
    first: np.ndarray,
    distinct: np.ndarray,
    members: np.ndarray,
    valid: np.ndarray,
    q: np.ndarray,
    *,
    largest: bool,
) -> np.ndarray:
    """A cheap bound on each pool's q-th largest value (upper bound) or q-th smallest (lower).

    The q largest elements of a pool of W non-empty runs put at least ceil(q / W) into one run,
    so the q-th largest is at most the largest ceil(q / W)-th largest over the runs (and the
    mirror for the smallest). Where this bound already lies inside a shape's raw extremes the
    exact order statistic cannot move its inflated bound, and is not computed.
    """
    cw = np.cumsum(weights)
    last = first + distinct - 1  # every run in a pool has at least one entry
    end = cw[last]
    size = end - (cw[first] - weights[first])
    m_size = np.where(valid, size[members], 0)
    runs = np.maximum((m_size > 0).sum(axis=1), 1)
    k = -(-q // runs)  # ceil(q / runs)
    usable = m_size >= k[:, None]
    if largest:
        position = end[members] - k[:, None]
    else:
        position = end[members] - m_size + k[:, None] - 1
    entry = np.minimum(np.searchsorted(cw, np.maximum(position, 0), side="right"), len(r) - 1)
    value = r[entry]
    if largest:
        return np.where(usable, value, -np.inf).max(axis=1)
    return np.where(usable, value, np.inf).min(axis=1)


def _pool_positions(
    group: np.ndarray, window: int, direction: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """First and last position of each position's neighbourhood, for positions sorted by group.

    The neighbourhood is the ``window`` positions on each side within the same group. With
    ``direction`` (positions sorted by it within a group, as an amplitude order gives), it does
    not cross the sign change: a positive shape pools with positive and zero-direction shapes, a
    negative one with negative and zero-direction ones, a zero-direction shape with both sides.
    """
    n = len(group)
    pos = np.arange(n, dtype=np.int64)
    if n == 0:
        return pos, pos
    change = np.concatenate(([True], group[1:] != group[:-1]))
    end_mark = np.concatenate((change[1:], [True]))
    start = np.maximum.accumulate(np.where(change, pos, 0))
    end = np.minimum.accumulate(np.where(end_mark, pos, n)[::-1])[::-1]
    if direction is not None:
        d = np.asarray(direction)
        gid = np.cumsum(change) - 1
        first_nonneg = np.full(int(gid[-1]) + 1, n, dtype=np.int64)
        np.minimum.at(first_nonneg, gid[d >= 0], pos[d >= 0])
        last_nonpos = np.full(int(gid[-1]) + 1, -1, dtype=np.int64)
        np.maximum.at(last_nonpos, gid[d <= 0], pos[d <= 0])
        start = np.where(d > 0, np.maximum(start, first_nonneg[gid]), start)
        end = np.where(d < 0, np.minimum(end, last_nonpos[gid]), end)
    return np.maximum(pos - window, start), np.minimum(pos + window, end)


def noise_scale(
    centre: np.ndarray, scatter: np.ndarray, n: np.ndarray
) -> tuple[np.ndarray, dict[str, Any]]:
    """Scale of the random displacement per shape: |centre| + c0 [counts].

    Section 2.1 of the paper bounds the random displacement by ξ|Δθ|; measured displacements
    also carry an encoder-resolution floor, so the noise model is scatter ≈ s0 + k·|centre|,
    fitted by non-negative least squares with relative weights 1 / (|centre| + 1) over the shapes
    with at least two experiments. Deviations divided by s0 + k·|centre|, or equivalently (only
    ratios matter) by |centre| + c0 with c0 = s0 / k, share one distribution under that model,
    which is what lets :func:`inflated_bounds` pool neighbouring shapes, including across the
    breakaway knee where the displacement leaves the resolution floor. c0 is at least 1 count;
    when k = 0 (scatter does not grow with the displacement) the scale is 1 count everywhere.

    Parameters
    ----------
    centre : ndarray of float
        Centre per shape [counts] (NaN for shapes without experiments).
    scatter : ndarray of float
        Scatter per shape [counts].
    n : ndarray of int
        Experiments per shape.

    Returns
    -------
    scale : ndarray of float
        Per shape [counts] (1 where the centre is NaN).
    info : dict
        ``s0`` [counts], ``k``, ``c0`` [counts] (None when k = 0) and ``shapes`` (fitted on).
    """
    from scipy.optimize import nnls

    c = np.abs(np.asarray(centre, dtype=np.float64))
    sc = np.asarray(scatter, dtype=np.float64)
    use = (np.asarray(n) >= 2) & np.isfinite(c) & np.isfinite(sc)
    s0 = k = 0.0
    if use.sum() >= 2:
        w = 1.0 / (c[use] + 1.0)
        design = np.column_stack([np.ones(int(use.sum())), c[use]]) * w[:, None]
        (s0, k), _ = nnls(design, sc[use] * w)
        s0, k = float(s0), float(k)
    info: dict[str, Any] = {"s0": s0, "k": k, "c0": None, "shapes": int(use.sum())}
    if k > 0.0:
        c0 = max(s0 / k, 1.0)
        info["c0"] = c0
        scale = np.where(np.isfinite(c), c + c0, 1.0)
    else:
        scale = np.ones(len(c))
    return scale, info


def _loo_centre(runs: _Runs, rule: str) -> np.ndarray:
    """Per run-length entry, the shape's centre without one experiment of that value [counts].

    A fresh experiment is judged against a centre estimated from the n measured ones; the
    leave-one-out residual x − centre(others) is the same situation, whereas x − centre(all)
    understates it (the midrange of ten repeats sits half-way between the two extremes it was
    computed from). NaN for shapes with a single experiment. Ascending within each shape, like
    the values.
    """
    e_code = runs.codes
    n = runs.counts[e_code]
    v = runs.values.astype(np.float64)
    size = len(v)
    index = np.arange(size, dtype=np.int64)
    first = runs.first[e_code]
    last = first + runs.distinct[e_code] - 1
    if rule == "midrange":
        lone = runs.weights == 1
        lo = np.where((index == first) & lone, np.minimum(first + 1, size - 1), first)
        hi = np.where((index == last) & lone, np.maximum(last - 1, 0), last)
        centre = (v[lo] + v[hi]) / 2.0
    elif rule == "median":
        cum = np.cumsum(runs.weights)
        run_start = np.concatenate(([0], np.cumsum(runs.counts)[:-1]))[e_code]
        below = cum - runs.weights - run_start  # this entry's first position within its shape
        rest = n - 1
        halves = []
        for t in (np.maximum(rest - 1, 0) // 2, rest // 2):
            pos = run_start + t + (t >= below)
            halves.append(v[np.minimum(np.searchsorted(cum, pos, side="right"), size - 1)])
        centre = (halves[0] + halves[1]) / 2.0
    else:
        total = np.bincount(e_code, weights=v * runs.weights, minlength=len(runs.counts))
        with np.errstate(divide="ignore", invalid="ignore"):
            centre = (total[e_code] - v) / (n - 1)
    return np.where(n >= 2, centre, np.nan)


def inflated_bounds(
    codes: np.ndarray,
    displacement: np.ndarray,
    centre: np.ndarray,
    group: np.ndarray,
    order_key: np.ndarray,
    *,
    coverage: float = DEFAULT_COVERAGE,
    confidence: float = DEFAULT_CONFIDENCE,
    window: int = DEFAULT_WINDOW,
    regime_ratio: float = REGIME_RATIO,
    direction: np.ndarray | None = None,
    scale: np.ndarray | None = None,
    centre_rule: str = "midrange",
    tiebreak: np.ndarray | None = None,
    _runs: _Runs | None = None,
) -> dict[str, np.ndarray]:
    """Distribution-free inflated bounds of the displacement per shape, pooled over neighbours.

    The rule (also in the response metadata): normalised leave-one-out deviations
    r = (x − centre of the shape's other experiments) / scale (``scale`` from :func:`noise_scale`
    by default; shapes with one experiment contribute none) are pooled over each shape's
    neighbourhood, the shapes of the same ``group`` ordered by ``direction`` and ``order_key``,
    the ``window`` nearest on each side and the shape itself, never across the sign change of
    ``direction``: a zero-direction shape (the zero pulse) pools with both sides, the others with
    their own side and it, and of those only the neighbours in the same regime (``regime_ratio``:
    a shape that sticks in some repeats and slides in others must not widen its calm
    neighbours). With N pooled deviations the upper bound is centre + r(m)·scale, r(m)
    the m-th smallest, for the smallest m with P(Binomial(N, coverage) ≤ m − 1) ≥ confidence: a
    one-sided distribution-free tolerance bound (coverage of the displacement distribution with
    that confidence, as long as neighbouring shapes share the distribution of r, which is what
    the noise model of :func:`noise_scale` states). The lower bound mirrors it. When N is too
    small for any m, the pooled extreme is used and the achieved confidence 1 − coverage^N
    returned. Bounds are never inside the raw extremes (lower ≤ min, upper ≥ max).

    Leave-one-out, because a fresh experiment is judged against a centre it did not enter: the
    residuals of ten repeats about their own midrange understate that deviation, and bounds built
    from them fall short of their coverage (jackknife residuals do not).

    Pooling is what prevents the winner's curse: a shape whose ten repeats happen to cluster gets
    the wider deviations of its neighbours.

    Parameters
    ----------
    codes : ndarray of int
        Shape code of each experiment, ``0 .. S - 1``.
    displacement : ndarray of int
        Displacement of each experiment [counts].
    centre : ndarray of float
        Centre per shape code [counts]; NaN for a code without experiments.
    centre_rule : {"midrange", "median", "mean"}
        The rule ``centre`` was computed with (for the leave-one-out centres).
    group : ndarray of int
        Neighbourhood group per shape code (e.g. a code of kind and duration).
    order_key : ndarray of float
        Position of each shape along its group (amplitude [N·m] or impulse [N·m·s]).
    direction : ndarray of int, optional
        Sign of each shape's net torque (-1, 0, +1); without it, pools ignore the sign.
    scale : ndarray of float, optional
        Positive scale of the random displacement per shape code [counts] (default: from
        :func:`noise_scale`). Only ratios between shapes matter.
    coverage, confidence : float
        In (0, 1).
    window : int
        Neighbouring shapes pooled on each side (0: the shape alone) [-].
    regime_ratio : float
        A neighbour whose normalised range exceeds this many times the neighbourhood's median
        (at least one count, normalised) is not pooled (:data:`REGIME_RATIO`) [-].
    tiebreak : ndarray, optional
        Secondary sort key per code for shapes of equal ``order_key`` (default: the code).

    Returns
    -------
    dict of ndarray
        Per shape code: ``lower``, ``upper`` [counts], ``pool`` (N), ``rank`` (m) and
        ``confidence`` (achieved). NaN (0 for ``pool``) for codes without experiments. Beside
        them ``excluded``: how many (shape, neighbour) pairs the regime rule left out.
    """
    check_fraction(coverage, "coverage")
    check_fraction(confidence, "confidence")
    if int(window) != window or window < 0:
        raise UsageError(f"window must be a non-negative integer, not {window!r}")
    window = int(window)
    if not (math.isfinite(regime_ratio) and regime_ratio >= 1.0):
        raise UsageError(f"regime_ratio must be at least 1, not {regime_ratio!r}")
    codes = np.asarray(codes, dtype=np.int64)
    n_codes = len(centre)
    runs = _runs if _runs is not None else _runs_by_code(codes, displacement, n_codes)
    has = runs.counts > 0
    present = np.flatnonzero(has)
    tie = np.arange(n_codes) if tiebreak is None else np.asarray(tiebreak)
    sign = np.zeros(n_codes, np.int64) if direction is None else np.asarray(direction, np.int64)
    keys = (tie[present], np.asarray(order_key)[present], sign[present], np.asarray(group)[present])
    ordered = present[np.lexsort(keys)]  # codes in pool order: group, direction, key, tiebreak
    c = np.asarray(centre, dtype=np.float64)
    vmin = runs.values[runs.first[ordered]]
    vmax = runs.values[runs.first[ordered] + runs.distinct[ordered] - 1]
    if scale is None:
        scatter = np.full(n_codes, np.nan)
        scatter[ordered] = np.maximum(vmax - c[ordered], c[ordered] - vmin)
        scale = noise_scale(c, scatter, runs.counts)[0]
    scale = np.asarray(scale, dtype=np.float64)
    # Leave-one-out residuals; a shape with one experiment says nothing about scatter.
    r = (runs.values - _loo_centre(runs, centre_rule)) / scale[runs.codes]
    informative = runs.counts >= 2
    weights = np.where(informative[runs.codes], runs.weights, 0)
    r = np.where(informative[runs.codes], r, 0.0)
    lo, hi = _pool_positions(
        np.asarray(group)[ordered], window, None if direction is None else sign[ordered]
    )
    members, valid = _members(lo, hi, window)
    sc = scale[ordered]
    spread = np.where(informative[ordered], (vmax - vmin) / sc, np.nan)  # normalised range
    near = np.where(valid, spread[members], np.nan)
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN rows: no informative member
        typical = np.nanmedian(near, axis=1)
    typical = np.fmax(typical, 1.0 / sc) * regime_ratio
    same_regime = ~(near > typical[:, None])
    excluded = int((valid & ~same_regime).sum())
    valid &= same_regime
    size = np.where(informative, runs.counts, 0)[ordered]
    pool = np.where(valid, size[members], 0).sum(axis=1)
    m, achieved = _order_index(pool, coverage, confidence)
    q = np.maximum(pool - m + 1, 1)
    args = (r, weights, runs.first[ordered], runs.distinct[ordered], members, valid, q)
    # Exact order statistics only where a cheap bound does not already settle the result.
    r_hi = _pigeonhole_bound(*args, largest=True)
    r_lo = _pigeonhole_bound(*args, largest=False)
    need = np.flatnonzero((pool > 0) & (c[ordered] + r_hi * sc > vmax))
    r_hi[need] = _pool_order_statistic(*args, largest=True, pools=need)[need]
    need = np.flatnonzero((pool > 0) & (c[ordered] + r_lo * sc < vmin))
    r_lo[need] = _pool_order_statistic(*args, largest=False, pools=need)[need]
    r_hi = np.where(pool > 0, r_hi, 0.0)
    r_lo = np.where(pool > 0, r_lo, 0.0)
    out = {
        "lower": np.full(n_codes, np.nan),
        "upper": np.full(n_codes, np.nan),
        "pool": np.zeros(n_codes, dtype=np.int64),
        "rank": np.zeros(n_codes, dtype=np.int64),
        "confidence": np.full(n_codes, np.nan),
        "excluded": excluded,
    }
    out["lower"][ordered] = np.minimum(c[ordered] + r_lo * sc, vmin)
    out["upper"][ordered] = np.maximum(c[ordered] + r_hi * sc, vmax)
    out["pool"][ordered] = pool
    out["rank"][ordered] = m
    out["confidence"][ordered] = achieved
    return out


def estimate_xi(
    table: pd.DataFrame, *, min_centre: float = DEFAULT_XI_MIN_CENTRE
) -> dict[str, Any]:
    """Estimate the paper's ξ, the bound |ε1| ≤ ξ|Δθ| of section 2.1.

    ξ is taken as the largest relative scatter, scatter / |centre|, over the shapes whose
    |centre| is at least ``min_centre`` counts (smaller displacements are dominated by the
    encoder's ±1 count quantisation); beside it, the same figure with the inflated bounds,
    max(upper − centre, centre − lower) / |centre|, the ξ the design stage meets when it uses them.

    Parameters
    ----------
    table : pandas.DataFrame
        A response table (columns ``shape_id``, ``centre``, ``scatter``, ``lower``, ``upper``).
    min_centre : float
        Smallest |centre| of the shapes that count [counts].

    Returns
    -------
    dict
        ``value`` (NaN when no shape counts), ``shape_id`` where it is reached, ``inflated`` and
        ``inflated_shape_id`` (NaN/None without bounds), ``shapes`` (how many counted),
        ``min_centre`` and ``rule`` (in words).
    """
    c = table["centre"].to_numpy(dtype=np.float64)
    eligible = np.abs(c) >= min_centre
    out: dict[str, Any] = {
        "value": math.nan,
        "shape_id": None,
        "inflated": math.nan,
        "inflated_shape_id": None,
        "shapes": int(eligible.sum()),
        "min_centre": float(min_centre),
        "rule": (
            "largest scatter / |centre| over shapes with |centre| >= min_centre counts; "
            "`inflated`: the same with max(upper - centre, centre - lower) as the scatter"
        ),
    }
    if not eligible.any():
        return out
    ids = table["shape_id"].to_numpy()
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = table["scatter"].to_numpy(dtype=np.float64) / np.abs(c)
    i = int(np.flatnonzero(eligible)[np.argmax(rel[eligible])])
    out["value"], out["shape_id"] = float(rel[i]), str(ids[i])
    lower = table["lower"].to_numpy(dtype=np.float64)
    upper = table["upper"].to_numpy(dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        inflated = np.maximum(upper - c, c - lower) / np.abs(c)
    ok = eligible & ~np.isnan(inflated)
    if ok.any():
        j = int(np.flatnonzero(ok)[np.argmax(inflated[ok])])
        out["inflated"], out["inflated_shape_id"] = float(inflated[j]), str(ids[j])
    return out
