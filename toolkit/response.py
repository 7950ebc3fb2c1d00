"""Displacement statistics per pulse shape and the fitted response curves (paper, sections 2.1, 3).

Identification, the first half of section 3 of the paper: for every pulse shape the repeats of
the experiment give the centre Δθctr, the extremes Δθmin and Δθmax and the scatter
|Δθmax − Δθctr| that enter condition (10)::

    (|Δθmax − Δθctr| + |Δθctr − Δθd|) / |Δθd| < alpha < 1                               (10)

This module computes, from the per-experiment displacements that :mod:`toolkit.ingest` matched to
pulse shapes:

* the statistics per shape (``n``, ``centre``, ``min``, ``max``, ``scatter``,
  ``relative_scatter``, ``settling_time``), vectorised over one counting sort (or sort) of the
  displacements by shape;
* inflated bounds ``lower``/``upper``: distribution-free one-sided tolerance bounds of
  leave-one-out deviations pooled over a neighbourhood of shapes, normalised by a fitted noise
  model (:func:`noise_scale`), so that ten repeats are not taken for the true extremes
  (:func:`inflated_bounds`);
* the estimate of the paper's ξ (|ε1| ≤ ξ|Δθ|, section 2.1; :func:`estimate_xi`);
* the check of the modelling assumption of section 2.1, that the displacement does not depend on
  the initial position (:func:`position_check`);
* shape-constrained fits per duration (Fig. 6): a monotone, smooth centre curve and monotone,
  smooth envelopes that contain every sample, each a cvxpy problem solved with Clarabel and cached
  by its number of knots (:func:`fit_curves`).

The result is a :class:`Response`: the table of ``schemas/response.schema.json`` and its metadata.
"""

from __future__ import annotations

import itertools
import json
import math
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cvxpy as cp
import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
from scipy import stats

from toolkit import background
from toolkit.errors import DataError, ToolkitError, UsageError
from toolkit.io import write_parquet
from toolkit.keys import combine_keys
from toolkit.schemas import RESPONSE, RESPONSE_COLUMNS, RESPONSE_VERSION, conform

if TYPE_CHECKING:
    from matplotlib.axes import Axes

__all__ = [
    "CENTRE_RULES",
    "DEFAULT_CONFIDENCE",
    "DEFAULT_COVERAGE",
    "DEFAULT_ENVELOPE_SMOOTHING",
    "DEFAULT_SMOOTHING",
    "DEFAULT_WINDOW",
    "DEFAULT_XI_MIN_CENTRE",
    "METADATA_KEY",
    "FitError",
    "Response",
    "build_response",
    "clear_fit_cache",
    "estimate_xi",
    "fit_cache_info",
    "fit_curves",
    "inflated_bounds",
    "noise_scale",
    "position_check",
    "read_response",
    "shape_statistics",
]

METADATA_KEY = "toolkit.response"
"""Key of the JSON metadata in the Parquet file's schema metadata."""

CENTRE_RULES = ("midrange", "median", "mean")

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

DEFAULT_SMOOTHING = 1e-7
"""Weight of the integrated squared curvature of the centre fit (dimensionless, see fit_curves)."""

DEFAULT_ENVELOPE_SMOOTHING = 1e-7
"""Weight of the integrated squared curvature of the envelope fits (dimensionless)."""

DEFAULT_XI_MIN_CENTRE = 10.0
"""Smallest |centre| [counts] of the shapes that enter the estimate of xi.

Below it the ±1 count quantisation of the encoder alone gives a relative scatter of 0.1 or more,
which is resolution, not the friction randomness that xi describes.
"""

POSITION_ALPHA = 0.01
"""Family-wise significance level of the initial-position check (Bonferroni over durations)."""

POSITION_MAX_ROWS = 10_000
"""Rows per duration the initial-position check uses at most (a seeded random subset beyond)."""

POSITION_SEED = 0
"""Seed of the subset drawn for the initial-position check, for reproducible p-values."""

POSITION_BINS = 10
"""Initial-position quantile bins of the Kruskal–Wallis test (fewer when rows are few)."""

POSITION_MIN_PER_BIN = 20
POSITION_MIN_ROWS = 20

_CENTRE_WHY = {
    "midrange": (
        "(min + max) / 2: minimises the scatter term max(max - centre, centre - min) of (10)"
    ),
    "median": "median of the repeats (mean of the two middle values for even n)",
    "mean": "arithmetic mean of the repeats",
}

_BOUNDS_RULE = (
    "Per shape, normalised leave-one-out deviations r = (x - centre of the shape's other "
    "experiments) / (|centre| + c0) of every experiment of shapes with >= 2 experiments (c0 from "
    "`noise_model`; leave-one-out because a fresh experiment is judged against a centre it did "
    "not enter, and residuals about the centre of the same ten repeats understate that) are "
    "pooled over the shape's neighbourhood: the shapes of the same "
    "kind and duration ordered by amplitude (by impulse, sum of torque samples times sample "
    "period, for general shapes), the `window` nearest on each side and the shape itself, not "
    "across the sign change of the direction (the zero pulse pools with both sides, a shape of "
    "either direction with its own side and the zero pulse). With N pooled deviations, the upper "
    "bound is centre + r(m) * (|centre| + c0), r(m) the m-th smallest, for the smallest m with "
    "P(Binomial(N, coverage) <= m - 1) >= confidence (a one-sided distribution-free tolerance "
    "bound: at least `coverage` of the displacements lie below it with probability "
    "`confidence`, if the normalised deviations of the neighbourhood share one distribution); "
    "the lower bound is the mirror image (the m-th largest). When N is too small for any m "
    "(N < ln(1 - confidence) / ln(coverage)), the pooled extreme is used and its achieved "
    "confidence 1 - coverage^N is recorded per shape under `below_confidence`. Bounds never lie "
    "inside the raw extremes: lower <= min and upper >= max."
)


class FitError(ToolkitError, RuntimeError):
    """A fit of the response curves that the solver could not solve."""

    exit_code = 1


# --------------------------------------------------------------------------------------------
# Statistics per shape
# --------------------------------------------------------------------------------------------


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
        experiments, NaN if none) [s]. Codes without experiments have ``n`` = 0 and NaN elsewhere.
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
    pool_lo: np.ndarray,
    pool_hi: np.ndarray,
    window: int,
    q: np.ndarray,
    *,
    largest: bool,
    pools: np.ndarray | None = None,
    budget: int = 1 << 18,
) -> np.ndarray:
    """The q-th largest (or smallest) value of each pool of consecutive runs, vectorised.

    Run i (one per pool position) holds distinct values ``r[first[i] : first[i] + distinct[i]]``,
    ascending, with multiplicities ``weights``; pool i is the union of runs ``pool_lo[i] ..
    pool_hi[i]`` (within ``window`` of i). The q extreme elements of a union lie among the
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
    members, valid = _members(pool_lo, pool_hi, window)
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
    pool_lo: np.ndarray,
    pool_hi: np.ndarray,
    window: int,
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
    members, valid = _members(pool_lo, pool_hi, window)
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
    their own side and it. With N pooled deviations the upper bound is centre + r(m)·scale, r(m)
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
        Neighbours on each side (0: the shape alone).
    tiebreak : ndarray, optional
        Secondary sort key per code for shapes of equal ``order_key`` (default: the code).

    Returns
    -------
    dict of ndarray
        Per shape code: ``lower``, ``upper`` [counts], ``pool`` (N), ``rank`` (m) and
        ``confidence`` (achieved). NaN (0 for ``pool``) for codes without experiments.
    """
    _check_fraction("coverage", coverage)
    _check_fraction("confidence", confidence)
    if int(window) != window or window < 0:
        raise UsageError(f"window must be a non-negative integer, not {window!r}")
    window = int(window)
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
    cum = np.concatenate(([0], np.cumsum(np.where(informative, runs.counts, 0)[ordered])))
    pool = cum[hi + 1] - cum[lo]
    m, achieved = _order_index(pool, coverage, confidence)
    q = np.maximum(pool - m + 1, 1)
    args = (r, weights, runs.first[ordered], runs.distinct[ordered], lo, hi, window, q)
    sc = scale[ordered]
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
    }
    out["lower"][ordered] = np.minimum(c[ordered] + r_lo * sc, vmin)
    out["upper"][ordered] = np.maximum(c[ordered] + r_hi * sc, vmax)
    out["pool"][ordered] = pool
    out["rank"][ordered] = m
    out["confidence"][ordered] = achieved
    return out


def _check_fraction(name: str, value: float) -> None:
    if not (isinstance(value, int | float) and 0.0 < float(value) < 1.0):
        raise UsageError(f"{name} must be a number strictly between 0 and 1, not {value!r}")


# --------------------------------------------------------------------------------------------
# xi
# --------------------------------------------------------------------------------------------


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


# --------------------------------------------------------------------------------------------
# Initial-position check
# --------------------------------------------------------------------------------------------

_CHECK_COLUMNS = (
    "duration",
    "rows",
    "rows_used",
    "spearman_rho",
    "spearman_p",
    "kruskal_h",
    "kruskal_bins",
    "kruskal_p",
    "epsilon_squared",
    "p_value",
    "tested",
    "warn",
    "note",
)


def position_check(
    duration: np.ndarray,
    residual: np.ndarray,
    initial_position: np.ndarray,
    *,
    alpha: float = POSITION_ALPHA,
    max_rows: int = POSITION_MAX_ROWS,
    seed: int = POSITION_SEED,
    bins: int = POSITION_BINS,
) -> pd.DataFrame:
    """Check, per duration, that the displacement does not depend on the initial position (2.1).

    Two tests per duration on the normalised residuals r = (x − centre) / scale (see
    :func:`noise_scale`) of each experiment about its own shape's centre: Spearman's rank
    correlation between r and the initial position (monotone dependence) and the Kruskal–Wallis
    test of r across quantile bins of the initial position (any dependence, e.g. a periodic one
    from position-dependent friction). The duration's p-value is Bonferroni over the two,
    min(1, 2·min(p_S, p_KW)), and it warns when that is below ``alpha`` divided by the number of
    durations tested. Beyond ``max_rows`` rows a duration is tested on a random subset drawn
    with ``seed`` (the p-values are then those of the subset: enough power for a rank
    correlation of about 0.05).

    Parameters
    ----------
    duration : ndarray of float
        Pulse duration of each experiment [s].
    residual : ndarray of float
        Normalised residual of each experiment (dimensionless).
    initial_position : ndarray of int
        Initial position of each experiment [counts].
    alpha : float
        Family-wise significance level.
    max_rows : int
        Rows per duration at most.
    seed : int
        Seed of the subset.
    bins : int
        Quantile bins of the initial position (fewer when a duration has few rows).

    Returns
    -------
    pandas.DataFrame
        One row per duration [s], sorted: ``rows``, ``rows_used``, ``spearman_rho``,
        ``spearman_p``, ``kruskal_h``, ``kruskal_bins``, ``kruskal_p``, ``epsilon_squared`` (the
        Kruskal–Wallis effect size), ``p_value``, ``tested``, ``warn``, ``note``.
    """
    duration = np.asarray(duration, dtype=np.float64)
    residual = np.asarray(residual, dtype=np.float64)
    position = np.asarray(initial_position, dtype=np.int64)
    values, dcode = np.unique(duration, return_inverse=True)
    return _position_check(
        values,
        np.arange(len(values)),
        dcode.astype(np.int64),
        lambda rows: residual[rows],
        position,
        alpha=alpha,
        max_rows=max_rows,
        seed=seed,
        bins=bins,
    )


def _position_check(
    values: np.ndarray,
    group: np.ndarray,
    codes: np.ndarray,
    residual_of: Callable[[np.ndarray], np.ndarray],
    position: np.ndarray,
    *,
    alpha: float = POSITION_ALPHA,
    max_rows: int = POSITION_MAX_ROWS,
    seed: int = POSITION_SEED,
    bins: int = POSITION_BINS,
) -> pd.DataFrame:
    """The check with row i's duration ``values[group[codes[i]]]`` (group -1: not tested) and
    the residuals of a set of rows computed on demand by ``residual_of``."""
    check = _PositionCheck(values, group, codes, position, max_rows=max_rows, seed=seed, bins=bins)
    check.start(residual_of)
    return check.result(alpha)


class _PositionCheck:
    """The initial-position check in steps, so that most of it overlaps the caller's work.

    Constructing it starts drawing each duration's rows on the background worker (that needs
    only the shape codes); :meth:`start` starts the tests of each duration once the residuals
    can be computed; :meth:`result` runs on the caller's thread the tests the worker has not
    begun, and assembles the table.
    """

    def __init__(
        self,
        values: np.ndarray,
        group: np.ndarray,
        codes: np.ndarray,
        position: np.ndarray,
        *,
        max_rows: int,
        seed: int,
        bins: int,
    ) -> None:
        self._values = values
        self._rows = background.submit(_row_sets, group, codes, len(values), max_rows, seed)
        self._position = position
        self._bins = bins
        self._tests: background.Shared[dict[str, Any]] | None = None

    def start(self, residual_of: Callable[[np.ndarray], np.ndarray]) -> None:
        """Start the tests; ``residual_of(rows)`` gives the normalised residuals of rows."""
        calls = [(d, residual_of) for d in range(len(self._values))]
        self._tests = background.Shared(self._test, calls)

    def _test(self, d: int, residual_of: Callable[[np.ndarray], np.ndarray]) -> dict[str, Any]:
        row_sets, totals = self._rows.result()
        rows = row_sets[d]
        r = np.asarray(residual_of(rows), dtype=np.float64)
        pos = self._position[rows].astype(np.float64)
        return _check_one(float(self._values[d]), int(totals[d]), r, pos, self._bins)

    def result(self, alpha: float = POSITION_ALPHA) -> pd.DataFrame:
        """The table of :func:`position_check`, with the warning threshold in its attrs."""
        if self._tests is None:
            raise RuntimeError("start() the position check before asking for its result")
        records = self._tests.results()
        frame = pd.DataFrame.from_records(records, columns=list(_CHECK_COLUMNS))
        tested = int(frame["tested"].sum()) if len(frame) else 0
        threshold = alpha / max(tested, 1)
        if len(frame):
            frame["warn"] = frame["tested"] & (frame["p_value"] < threshold)
        frame = frame.astype({"tested": bool, "warn": bool})
        frame.attrs["threshold"] = threshold
        frame.attrs["alpha"] = alpha
        return frame


def _row_sets(
    group: np.ndarray,
    codes: np.ndarray,
    n_groups: int,
    max_rows: int,
    seed: int,
    spare: float | None = None,
) -> tuple[list[np.ndarray], np.ndarray]:
    """The rows of each group, ascending; beyond ``max_rows``, a seeded uniform random subset.

    Row i is in group ``group[codes[i]]`` (-1: in none). Rather than sort every row by group, a
    seeded Bernoulli draw keeps each row of a large group with a probability a little above
    ``max_rows / rows`` (``spare`` expected rows more: six standard deviations and 20 by
    default), and ``max_rows`` rows are then drawn from those kept. A group the first draw left
    short (rarely) is drawn from all its rows. Either way the subset is uniform.

    Returns
    -------
    row_sets : list of ndarray of int64
        The rows used, per group.
    totals : ndarray of int64
        The rows of each group.
    """
    codes = np.asarray(codes, dtype=np.int64)
    group = np.asarray(group, dtype=np.int64)
    valid = group >= 0
    per_code = np.bincount(codes, minlength=len(group))
    totals = np.bincount(group[valid], weights=per_code[valid], minlength=n_groups)
    totals = totals.astype(np.int64)
    large = totals > max_rows
    rng = np.random.default_rng(seed)
    if large.any():
        extra = 6.0 * math.sqrt(max_rows) + 20.0 if spare is None else spare
        keep = np.where(large, np.minimum((max_rows + extra) / np.maximum(totals, 1), 1.0), 1.0)
        keep_code = np.where(valid, keep[np.maximum(group, 0)], 0.0).astype(np.float32)
        rows = np.flatnonzero(rng.random(len(codes), dtype=np.float32) < keep_code[codes])
    else:
        rows = np.flatnonzero(valid[codes])
    of_row = group[codes[rows]]
    if n_groups > 1:  # a stable radix sort of small integers; rows stay ascending in a group
        order = np.argsort(of_row.astype(np.int16 if n_groups < 2**15 else np.int32), kind="stable")
        edges = np.searchsorted(of_row[order], np.arange(n_groups + 1))
        row_sets = [rows[order[edges[g] : edges[g + 1]]] for g in range(n_groups)]
    else:
        row_sets = [rows] if n_groups else []
    for g in np.flatnonzero(large):
        kept = row_sets[g]
        if len(kept) < max_rows:  # the draw fell short: draw from all the group's rows
            kept = np.flatnonzero(group[codes] == g)
        row_sets[g] = kept[np.sort(rng.choice(len(kept), max_rows, replace=False))]
    return row_sets, totals


def _check_one(
    duration: float, total: int, r: np.ndarray, pos: np.ndarray, bins: int
) -> dict[str, Any]:
    rec: dict[str, Any] = dict.fromkeys(_CHECK_COLUMNS, math.nan)
    rec.update(duration=duration, rows=total, rows_used=len(r), tested=False, warn=False, note="")
    rec["kruskal_bins"] = 0
    if len(r) < POSITION_MIN_ROWS:
        rec["note"] = f"fewer than {POSITION_MIN_ROWS} experiments with repeats: not tested"
        return rec
    if np.ptp(pos) == 0:
        rec["note"] = "initial position never varied: the assumption is not checked"
        return rec
    if np.ptp(r) == 0:
        rec.update(spearman_rho=0.0, spearman_p=1.0, kruskal_h=0.0, kruskal_p=1.0, p_value=1.0)
        rec.update(epsilon_squared=0.0, tested=True, note="displacements repeat exactly")
        return rec
    rank_r, ties_r = _ranks(r)
    rank_p, _ = _ranks(pos)
    rho, p_s = _spearman(rank_p, rank_r)
    rec.update(spearman_rho=rho, spearman_p=p_s)
    n_bins = int(min(bins, len(r) // POSITION_MIN_PER_BIN))
    edges = np.unique(np.quantile(pos, np.linspace(0.0, 1.0, n_bins + 1))[1:-1])
    which = np.searchsorted(edges, pos, side="right")
    p_values = [p_s]
    if len(edges):
        h, k, p_kw = _kruskal(rank_r, ties_r, which)
        n = len(r)
        rec.update(kruskal_h=h, kruskal_bins=k, kruskal_p=p_kw)
        rec["epsilon_squared"] = float(max(h - k + 1, 0.0) / (n - k)) if n > k else math.nan
        p_values.append(p_kw)
    rec["p_value"] = min(1.0, len(p_values) * min(p_values))
    rec["tested"] = True
    return rec


def _ranks(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Average ranks (1-based, ties share their mean rank) and the sizes of the tie blocks.

    The order within a tie block does not change average ranks, so the fastest sort will do.
    """
    order = np.argsort(x)
    xs = x[order]
    new = np.concatenate(([True], xs[1:] != xs[:-1]))
    starts = np.flatnonzero(new)
    sizes = np.diff(np.append(starts, len(x)))
    ranks = np.empty(len(x), dtype=np.float64)
    ranks[order] = np.repeat(starts + (sizes + 1) / 2.0, sizes)
    return ranks, sizes


def _spearman(rank_a: np.ndarray, rank_b: np.ndarray) -> tuple[float, float]:
    """Spearman's rho from average ranks, and its two-sided p-value (t approximation, as scipy)."""
    n = len(rank_a)
    a, b = rank_a - rank_a.mean(), rank_b - rank_b.mean()
    rho = float(np.dot(a, b) / math.sqrt(float(np.dot(a, a)) * float(np.dot(b, b))))
    rho = max(-1.0, min(1.0, rho))
    if abs(rho) == 1.0:
        return rho, 0.0
    t = rho * math.sqrt((n - 2) / ((1.0 - rho) * (1.0 + rho)))
    return rho, float(2.0 * stats.t.sf(abs(t), n - 2))


def _kruskal(
    ranks: np.ndarray, tie_sizes: np.ndarray, group: np.ndarray
) -> tuple[float, int, float]:
    """Kruskal–Wallis H (tie-corrected) of ranks across groups, the groups used and its p-value."""
    n = len(ranks)
    size = np.bincount(group)
    total = np.bincount(group, weights=ranks)
    used = size > 0
    k = int(used.sum())
    if k < 2:
        return math.nan, k, math.nan
    h = 12.0 / (n * (n + 1.0)) * float(np.sum(total[used] ** 2 / size[used])) - 3.0 * (n + 1.0)
    ties = tie_sizes.astype(np.float64)
    h /= 1.0 - float(np.sum(ties**3 - ties)) / (float(n) ** 3 - n)
    return float(h), k, float(stats.chi2.sf(h, k - 1))


# --------------------------------------------------------------------------------------------
# Fits
# --------------------------------------------------------------------------------------------


class _FitProblem:
    """The three fits of one duration as one DPP problem with ``k`` knots (compiled once).

    Scaled units: amplitude mapped onto [0, 1], counts divided by the largest |value|. Parameters:
    ``sqrt_w`` and ``target`` (sqrt of the normalised weights and its product with the centres),
    ``lo``/``hi`` (the sample minima and maxima at the knots), ``d1`` (signed first differences:
    monotonicity, zero rows between unlinked knots) and ``d2c``/``d2e`` (the curvature operators
    times the square roots of the smoothing weights; zero rows across the sign change).
    """

    def __init__(self, k: int) -> None:
        self.k = k
        self.sqrt_w = cp.Parameter(k, nonneg=True)
        self.target = cp.Parameter(k)
        self.lo = cp.Parameter(k)
        self.hi = cp.Parameter(k)
        self.d1 = cp.Parameter((k - 1, k))
        self.centre = cp.Variable(k)
        self.lower = cp.Variable(k)
        self.upper = cp.Variable(k)
        objective = (
            cp.sum_squares(cp.multiply(self.sqrt_w, self.centre) - self.target)
            + cp.sum(self.lo - self.lower) / k
            + cp.sum(self.upper - self.hi) / k
        )
        self.d2c: cp.Parameter | None = None
        self.d2e: cp.Parameter | None = None
        if k >= 3:
            self.d2c = cp.Parameter((k - 2, k))
            self.d2e = cp.Parameter((k - 2, k))
            objective = (
                objective
                + cp.sum_squares(self.d2c @ self.centre)
                + cp.sum_squares(self.d2e @ self.lower)
                + cp.sum_squares(self.d2e @ self.upper)
            )
        constraints = [
            self.d1 @ self.centre >= 0,
            self.d1 @ self.lower >= 0,
            self.d1 @ self.upper >= 0,
            self.lower <= self.lo,
            self.upper >= self.hi,
        ]
        self.problem = cp.Problem(cp.Minimize(objective), constraints)
        if not self.problem.is_dcp(dpp=True):  # pragma: no cover - a programming error
            raise RuntimeError("the fit problem is not DPP")


class _FitCache:
    """Compiled fit problems by number of knots, with hit and miss counters."""

    def __init__(self) -> None:
        self.problems: dict[int, _FitProblem] = {}
        self.hits = 0
        self.misses = 0

    def get(self, k: int) -> _FitProblem:
        problem = self.problems.get(k)
        if problem is None:
            self.misses += 1
            problem = self.problems[k] = _FitProblem(k)
        else:
            self.hits += 1
        return problem


_CACHE = _FitCache()


def fit_cache_info() -> dict[str, Any]:
    """Counters of the fit-problem cache: ``hits``, ``misses`` and the cached ``sizes`` (knots)."""
    return {"hits": _CACHE.hits, "misses": _CACHE.misses, "sizes": sorted(_CACHE.problems)}


def clear_fit_cache() -> None:
    """Drop the compiled fit problems and reset the counters."""
    _CACHE.problems.clear()
    _CACHE.hits = _CACHE.misses = 0


def _curvature(u: np.ndarray, linked3: np.ndarray, weight: float) -> np.ndarray:
    """Rows approximating sqrt(weight ∫ f''² du) at non-uniform knots ``u``.

    Row i is 2 f[u_i, u_i+1, u_i+2] (the second divided difference, ≈ f'') times
    sqrt(weight (u_i+2 − u_i) / 2), so that the squared norm is a Riemann sum of weight ∫ f''².
    """
    k = len(u)
    d = np.zeros((k - 2, k))
    h0 = u[1:-1] - u[:-2]
    h1 = u[2:] - u[1:-1]
    h = u[2:] - u[:-2]
    rows = np.arange(k - 2)
    d[rows, rows] = 2.0 / (h0 * h)
    d[rows, rows + 1] = -2.0 / (h0 * h1)
    d[rows, rows + 2] = 2.0 / (h1 * h)
    d *= np.sqrt(weight * h / 2.0)[:, None]
    d[~linked3] = 0.0
    return d


def _segments(linked: np.ndarray) -> list[slice]:
    """Runs of knots joined by monotonicity constraints."""
    cuts = [0, *(np.flatnonzero(~linked) + 1).tolist(), len(linked) + 1]
    return [slice(a, b) for a, b in itertools.pairwise(cuts)]


def _fit_one(
    amplitude: np.ndarray,
    direction: np.ndarray,
    n: np.ndarray,
    centre: np.ndarray,
    vmin: np.ndarray,
    vmax: np.ndarray,
    sense: int,
    smoothing: float,
    envelope_smoothing: float,
    label: str,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, str]:
    """Fit one duration's knots (sorted by amplitude). Returns centre, lower, upper, status."""
    k = len(amplitude)
    if k == 1:
        return centre.copy(), vmin.astype(float), vmax.astype(float), "single knot"
    # Knots on opposite sides of zero are joined only through the zero-amplitude anchor.
    linked = ~((direction[:-1] < 0) & (direction[1:] > 0))
    scale_y = float(max(np.abs(vmin).max(), np.abs(vmax).max(), np.abs(centre).max(), 1.0))
    u = (amplitude - amplitude[0]) / (amplitude[-1] - amplitude[0])
    w = n / n.sum()
    p = _CACHE.get(k)
    p.sqrt_w.value = np.sqrt(w)
    p.target.value = np.sqrt(w) * centre / scale_y
    p.lo.value = vmin / scale_y
    p.hi.value = vmax / scale_y
    d1 = np.zeros((k - 1, k))
    rows = np.arange(k - 1)
    d1[rows, rows], d1[rows, rows + 1] = -sense, sense
    d1[~linked] = 0.0
    p.d1.value = d1
    if k >= 3:
        linked3 = linked[:-1] & linked[1:] & ~((direction[:-2] < 0) & (direction[2:] > 0))
        p.d2c.value = _curvature(u, linked3, smoothing)
        p.d2e.value = _curvature(u, linked3, envelope_smoothing)
    try:
        # No warm start: a reused Clarabel solver object gives last-bit differences between a
        # first and a repeated solve, and the artefact must not depend on what ran before.
        p.problem.solve(solver=cp.CLARABEL, warm_start=False)
    except cp.error.SolverError as err:
        raise FitError(f"fit of {label}: the solver failed ({err})") from None
    status = p.problem.status
    if status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        raise FitError(f"fit of {label}: the solver returned status {status!r}")
    f = np.asarray(p.centre.value, dtype=float) * scale_y
    lo = np.minimum(np.asarray(p.lower.value, dtype=float) * scale_y, vmin)
    hi = np.maximum(np.asarray(p.upper.value, dtype=float) * scale_y, vmax)
    # Remove the solver's tolerance-level violations of monotonicity, keeping lo <= min, hi >= max.
    for seg in _segments(linked):
        if sense > 0:
            f[seg] = np.maximum.accumulate(f[seg])
            lo[seg] = np.minimum.accumulate(lo[seg][::-1])[::-1]
            hi[seg] = np.maximum.accumulate(hi[seg])
        else:
            f[seg] = np.minimum.accumulate(f[seg])
            lo[seg] = np.minimum.accumulate(lo[seg])
            hi[seg] = np.maximum.accumulate(hi[seg][::-1])[::-1]
    return f, lo, hi, status


def fit_curves(
    table: pd.DataFrame,
    *,
    smoothing: float = DEFAULT_SMOOTHING,
    envelope_smoothing: float = DEFAULT_ENVELOPE_SMOOTHING,
) -> tuple[pd.DataFrame, list[dict[str, Any]]]:
    """Shape-constrained response curves per duration (paper, Fig. 6), fitted with cvxpy + Clarabel.

    For the rectangular shapes of each duration, with the measured amplitudes as knots, split by
    direction (A < 0 and A > 0; the zero-amplitude shape, when measured, is the anchor of both and
    joins them):

    * ``fit_centre``: monotone in amplitude, least squares to the centres weighted by ``n``
      (weights normalised to sum 1), plus ``smoothing`` times the integrated squared curvature;
    * ``fit_lower`` ≤ the minimum at every knot and ``fit_upper`` ≥ the maximum, monotone, as
      tight as possible: the mean gap to the extremes plus ``envelope_smoothing`` times the
      integrated squared curvature.

    Units are scaled for the solver: amplitude onto [0, 1] over the duration's knots, counts by
    the largest |value|, so the smoothing weights are dimensionless (curvature is penalised within
    a direction, never across the sign change). The direction of monotonicity is read from the
    data, per duration: the sign of the n-weighted covariance of amplitude and centre (increasing
    when it is 0), since sign conventions come from the data. Each duration is one DPP problem,
    compiled once per number of knots and reused (:func:`fit_cache_info`).

    Fit values are stored at the measured amplitudes only; the design stage interpolates linearly
    between knots of the same duration and direction.

    Parameters
    ----------
    table : pandas.DataFrame
        Response rows: ``kind``, ``amplitude`` [N·m], ``duration`` [s], ``direction``, ``n``,
        ``centre`` [counts], ``min`` [counts], ``max`` [counts].
    smoothing, envelope_smoothing : float
        Non-negative curvature weights (dimensionless).

    Returns
    -------
    fits : pandas.DataFrame
        ``fit_centre``, ``fit_lower``, ``fit_upper`` [counts], aligned with ``table``; NaN for
        general shapes.
    info : list of dict
        Per duration: ``duration`` [s], ``knots``, ``monotonicity`` and the solver ``status``.

    Raises
    ------
    FitError
        If the solver fails.
    """
    for name, value in (("smoothing", smoothing), ("envelope_smoothing", envelope_smoothing)):
        if not (np.isfinite(value) and value >= 0):
            raise UsageError(f"{name} must be a finite non-negative number, not {value!r}")
    fits = pd.DataFrame(np.nan, index=table.index, columns=["fit_centre", "fit_lower", "fit_upper"])
    info: list[dict[str, Any]] = []
    rect = table[table["kind"] == "rectangular"]
    for duration, part in rect.groupby("duration", sort=True):
        part = part.sort_values("amplitude", kind="mergesort")
        a = part["amplitude"].to_numpy(dtype=float)
        if len(a) > 1 and (np.diff(a) <= 0).any():
            dup = part["shape_id"].to_numpy()[np.flatnonzero(np.diff(a) <= 0)[0]]
            raise DataError(f"two rectangular shapes share the amplitude of {dup}", column="shape")
        n = part["n"].to_numpy(dtype=float)
        c = part["centre"].to_numpy(dtype=float)
        cov = float(np.sum(n * (a - np.average(a, weights=n)) * (c - np.average(c, weights=n))))
        sense = -1 if cov < 0 else 1
        label = f"duration {duration * 1e3:g} ms"
        f, lo, hi, status = _fit_one(
            a,
            part["direction"].to_numpy(dtype=np.int64),
            n,
            c,
            part["min"].to_numpy(dtype=float),
            part["max"].to_numpy(dtype=float),
            sense,
            smoothing,
            envelope_smoothing,
            label,
        )
        fits.loc[part.index, "fit_centre"] = f
        fits.loc[part.index, "fit_lower"] = lo
        fits.loc[part.index, "fit_upper"] = hi
        info.append(
            {
                "duration": float(duration),
                "knots": len(a),
                "monotonicity": "increasing" if sense > 0 else "decreasing",
                "status": status,
            }
        )
    return fits, info


# --------------------------------------------------------------------------------------------
# The response
# --------------------------------------------------------------------------------------------

_NAMES = tuple(c.name for c in RESPONSE_COLUMNS)


def _jsonable(value: Any) -> Any:
    """Plain JSON types: NaN and infinities become None, numpy scalars Python numbers."""
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple | np.ndarray):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


@dataclass(eq=False)
class Response:
    """The response artefact: statistics per pulse shape, the checks, the fits and the metadata.

    Attributes
    ----------
    table : pandas.DataFrame
        One row per shape, the columns of ``schemas/response.schema.json`` in order, sorted by
        kind, duration, amplitude and shape_id.
    metadata : dict
        JSON-serialisable: schema version, centre rule, bounds rule and settings, xi, the
        initial-position check, the fit settings, warnings, and the keys of the ingest stage.
    position_check : pandas.DataFrame
        The initial-position check per duration (see :func:`position_check`).
    xi : float
        Estimate of the paper's ξ (see :func:`estimate_xi`); NaN when no shape qualifies.
    warnings : list of str
        Findings a user must see (the assumption check failing, bounds below confidence, ...).
    """

    table: pd.DataFrame
    metadata: dict[str, Any]
    position_check: pd.DataFrame
    xi: float
    warnings: list[str] = field(default_factory=list)

    def to_frame(self) -> pd.DataFrame:
        """The response table (a copy)."""
        return self.table.copy()

    def to_arrow(self) -> pa.Table:
        """The table with the ``toolkit.schemas.RESPONSE`` schema and the metadata (JSON, sorted
        keys) under ``toolkit.response`` in the schema metadata."""
        t = self.table
        arrays = []
        for column in RESPONSE_COLUMNS:
            values = t[column.name]
            if pa.types.is_list(column.type):
                data = [None if v is None else [float(x) for x in v] for v in values.tolist()]
                arrays.append(pa.array(data, type=column.type))
            elif column.type == pa.string():
                arrays.append(pa.array([str(v) for v in values.tolist()], type=pa.string()))
            elif pa.types.is_integer(column.type):
                arrays.append(pa.array(values.to_numpy(dtype=np.int64)).cast(column.type))
            else:
                v = values.to_numpy(dtype=np.float64)
                arrays.append(pa.array(v, type=pa.float64(), mask=np.isnan(v)))
        text = json.dumps(_jsonable(self.metadata), sort_keys=True, ensure_ascii=False)
        schema = RESPONSE.with_metadata({METADATA_KEY: text})
        return pa.Table.from_arrays(arrays, schema=schema)

    def write(self, path: str | os.PathLike[str]) -> None:
        """Write ``response.parquet`` atomically and byte-reproducibly."""
        write_parquet(self.to_arrow(), path)

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict for ``--json``: the shapes, xi, the check, warnings and metadata."""
        shapes = []
        for rec in self.table.to_dict(orient="records"):
            torque = rec["torque"]
            rec["torque"] = None if torque is None else [float(x) for x in torque]
            shapes.append(_jsonable(rec))
        return {
            "schema": "response",
            "schema_version": RESPONSE_VERSION,
            "shapes": shapes,
            "xi": _jsonable(self.metadata.get("xi", {})),
            "position_check": _jsonable(self.position_check.to_dict(orient="records")),
            "warnings": list(self.warnings),
            "metadata": _jsonable(self.metadata),
        }

    def summary(self) -> str:
        """A readable text summary: a table per duration, xi and the initial-position check."""
        t = self.table
        meta = self.metadata
        bounds = meta.get("bounds", {})
        head = (
            f"{len(t)} pulse shapes, {int(t['n'].sum())} experiments; centre = "
            f"{meta.get('centre', {}).get('rule', '?')}"
        )
        if bounds.get("computed"):
            head += (
                f"; bounds at {bounds['coverage']:.0%} coverage, {bounds['confidence']:.0%} "
                f"confidence (window {bounds['window']})"
            )
        lines = [head]
        for (kind, duration), part in t.groupby(["kind", "duration"], sort=True):
            lines.append("")
            lines.append(f"duration {duration * 1e3:g} ms, {kind} ({len(part)} shapes)")
            lines.append(_format_block(part, kind))
        lines.append("")
        lines.append(_format_xi(meta.get("xi", {})))
        lines.append(_format_check(self.position_check))
        for w in self.warnings:
            lines.append(f"warning: {w}")
        return "\n".join(lines)

    def plot(self, durations: Sequence[float] | None = None, ax: Axes | None = None) -> Axes:
        """Centre, min and max (and the fits) against amplitude, a colour per duration (Fig. 6).

        Parameters
        ----------
        durations : sequence of float, optional
            Durations to draw [s]; all rectangular durations by default.
        ax : matplotlib.axes.Axes, optional
            Where to draw; a new Agg figure otherwise (never through pyplot).

        Returns
        -------
        matplotlib.axes.Axes
        """
        if ax is None:
            from toolkit.plots import new_figure

            ax = new_figure(7.0, 4.5).add_subplot(1, 1, 1)
        t = self.table[self.table["kind"] == "rectangular"]
        available = sorted(t["duration"].unique())
        chosen = available if durations is None else [float(d) for d in durations]
        cycle = [c["color"] for c in _color_cycle()]
        for i, d in enumerate(chosen):
            part = t[np.isclose(t["duration"], d)].sort_values("amplitude")
            if part.empty:
                continue
            colour = cycle[i % len(cycle)]
            a = part["amplitude"].to_numpy()
            ax.plot(a, part["centre"], "o", color=colour, ms=3, label=f"τ = {d * 1e3:g} ms")
            ax.plot(a, part["min"], "v", color=colour, ms=2.5, alpha=0.6)
            ax.plot(a, part["max"], "^", color=colour, ms=2.5, alpha=0.6)
            if part["fit_centre"].notna().any():
                for side in _plot_sides(part):
                    ax.plot(side["amplitude"], side["fit_centre"], "-", color=colour, lw=1.5)
                    ax.plot(side["amplitude"], side["fit_lower"], "--", color=colour, lw=0.9)
                    ax.plot(side["amplitude"], side["fit_upper"], "--", color=colour, lw=0.9)
        ax.set_xlabel("pulse amplitude A [N·m]")
        ax.set_ylabel("displacement Δθ [counts]")
        ax.axhline(0.0, color="0.8", lw=0.5, zorder=0)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize="small")
        return ax


def _color_cycle() -> list[dict[str, str]]:
    import matplotlib

    return list(matplotlib.rcParams["axes.prop_cycle"])


def _plot_sides(part: pd.DataFrame) -> list[pd.DataFrame]:
    """The knots of each direction, the zero-amplitude anchor in both."""
    neg, zero, pos = part["direction"] < 0, part["direction"] == 0, part["direction"] > 0
    if not (neg.any() and pos.any()):
        return [part]
    return [part[neg | zero], part[pos | zero]]


def _fmt(value: float, spec: str) -> str:
    return (
        "-"
        if value is None or (isinstance(value, float) and math.isnan(value))
        else format(value, spec)
    )


def _format_block(part: pd.DataFrame, kind: str) -> str:
    first = "amplitude [N·m]" if kind == "rectangular" else "shape"
    header = (
        f"  {first:>18} {'n':>6} {'centre':>9} {'min':>7} {'max':>7} {'scatter':>8} "
        f"{'rel.':>6} {'lower':>9} {'upper':>9}"
    )
    lines = [header]
    for rec in part.itertuples(index=False):
        label = _fmt(rec.amplitude, "+.3f") if kind == "rectangular" else str(rec.shape_id)[:18]
        lines.append(
            f"  {label:>18} {rec.n:>6d} {_fmt(rec.centre, '.1f'):>9} {rec.min:>7d} {rec.max:>7d} "
            f"{_fmt(rec.scatter, '.1f'):>8} {_fmt(rec.relative_scatter, '.3f'):>6} "
            f"{_fmt(rec.lower, '.1f'):>9} {_fmt(rec.upper, '.1f'):>9}"
        )
    return "\n".join(lines)


def _format_xi(xi: Mapping[str, Any]) -> str:
    value = xi.get("value")
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return f"xi: not estimated (no shape with |centre| >= {xi.get('min_centre', '?'):g} counts)"
    text = (
        f"xi = {value:.3f}: largest relative scatter over {xi['shapes']} shapes with |centre| >= "
        f"{xi['min_centre']:g} counts (at {xi['shape_id']})"
    )
    inflated = xi.get("inflated")
    if inflated is not None and not (isinstance(inflated, float) and math.isnan(inflated)):
        text += f"; {inflated:.3f} with the inflated bounds (at {xi['inflated_shape_id']})"
    return text


def _format_check(check: pd.DataFrame) -> str:
    tested = check[check["tested"]] if len(check) else check
    if not len(tested):
        return "initial-position check: nothing could be tested"
    threshold = check.attrs.get("threshold", POSITION_ALPHA / len(tested))
    worst = tested.loc[tested["p_value"].idxmin()]
    if tested["warn"].any():
        bad = ", ".join(f"{d * 1e3:g} ms" for d in tested.loc[tested["warn"], "duration"])
        return (
            f"initial-position check: the displacement DEPENDS on the initial position at {bad} "
            f"(p = {worst['p_value']:.2g} < {threshold:.2g}); the model of section 2.1 is in doubt"
        )
    return (
        f"initial-position check: no dependence found over {len(tested)} durations "
        f"(smallest p = {worst['p_value']:.2g} at {worst['duration'] * 1e3:g} ms; "
        f"warning below {threshold:.2g})"
    )


def build_response(
    shapes: pd.DataFrame,
    samples: pd.DataFrame,
    *,
    centre: str = "midrange",
    coverage: float = DEFAULT_COVERAGE,
    confidence: float = DEFAULT_CONFIDENCE,
    window: int = DEFAULT_WINDOW,
    bounds: bool = True,
    fit: bool = True,
    smoothing: float = DEFAULT_SMOOTHING,
    envelope_smoothing: float = DEFAULT_ENVELOPE_SMOOTHING,
    xi_min_centre: float = DEFAULT_XI_MIN_CENTRE,
    metadata: Mapping[str, Any] | None = None,
) -> Response:
    """The response artefact from experiments matched to pulse shapes (paper, section 3).

    Parameters
    ----------
    shapes : pandas.DataFrame
        Indexed by shape code 0..S-1: ``shape_id``, ``kind`` ("rectangular" | "general"),
        ``amplitude`` [N·m] (NaN for general), ``duration`` [s], ``sample_period`` [s] (or NaN),
        ``torque`` (tuple of samples [N·m] or None), ``direction`` (-1, 0, +1).
    samples : pandas.DataFrame
        One row per experiment kept: ``shape`` (code), ``displacement`` [counts],
        ``initial_position`` [counts] and, optionally, ``settling_time`` [s] (NaN without a
        trajectory; the column may be left out when no experiment logged one).
    centre : {"midrange", "median", "mean"}
        Centre rule (midrange minimises the scatter term of (10)).
    coverage, confidence : float
        Of the inflated bounds (:func:`inflated_bounds`); 0.9 and 0.9 by default.
    window : int
        Neighbouring amplitudes pooled on each side for the bounds (2 by default).
    bounds : bool
        Compute the inflated bounds (else ``lower``/``upper`` are null).
    fit : bool
        Fit the response curves (:func:`fit_curves`; else the ``fit_*`` columns are null).
    smoothing, envelope_smoothing : float
        Curvature weights of the fits (dimensionless).
    xi_min_centre : float
        Smallest |centre| of the shapes in the estimate of xi [counts].
    metadata : mapping, optional
        The ingest stage's keys (files, hashes, tolerances, exclusions), merged in; a key that
        this function writes itself is refused.

    Returns
    -------
    Response

    Raises
    ------
    DataError
        No experiments, or shape codes outside the shape table.
    UsageError
        An option outside its domain, or a metadata key that collides.
    FitError
        If a fit cannot be solved.
    """
    if centre not in CENTRE_RULES:
        raise UsageError(f"centre must be one of {', '.join(CENTRE_RULES)}, not {centre!r}")
    _check_fraction("coverage", coverage)
    _check_fraction("confidence", confidence)
    if int(window) != window or window < 0:
        raise UsageError(f"window must be a non-negative integer, not {window!r}")
    _check_inputs(shapes, samples)
    n_codes = len(shapes)
    codes = samples["shape"].to_numpy(dtype=np.int64)
    x = samples["displacement"].to_numpy(dtype=np.int64)
    settle = (
        samples["settling_time"].to_numpy(dtype=np.float64)
        if "settling_time" in samples.columns
        else None
    )
    # Initial-position check on residuals about each shape's own centre (shapes with repeats):
    # its rows are drawn on the background worker while the statistics are computed here.
    duration = shapes["duration"].to_numpy(dtype=np.float64)
    repeated = np.bincount(codes, minlength=n_codes) >= 2
    dvalues, dshape = np.unique(duration[repeated], return_inverse=True)
    dcode_shape = np.full(n_codes, -1, dtype=np.int64)
    dcode_shape[repeated] = dshape
    assumption_check = _PositionCheck(
        dvalues,
        dcode_shape,
        codes,
        samples["initial_position"].to_numpy(dtype=np.int64),
        max_rows=POSITION_MAX_ROWS,
        seed=POSITION_SEED,
        bins=POSITION_BINS,
    )
    runs = _runs_by_code(codes, x, n_codes)
    st = _statistics_from_runs(runs, centre, codes, settle)
    kind = shapes["kind"].to_numpy(dtype=object)
    direction = shapes["direction"].to_numpy(dtype=np.int64)
    warnings: list[str] = []

    c = st["centre"].to_numpy()
    scale, noise = noise_scale(c, st["scatter"].to_numpy(), st["n"].to_numpy())
    assumption_check.start(lambda rows: (x[rows] - c[codes[rows]]) / scale[codes[rows]])
    lower = np.full(n_codes, np.nan)
    upper = np.full(n_codes, np.nan)
    bounds_meta: dict[str, Any] = {"computed": bool(bounds)}
    if bounds:
        group = pd.factorize(pd.MultiIndex.from_arrays([kind, duration]), sort=True)[0]
        b = inflated_bounds(
            codes,
            x,
            st["centre"].to_numpy(),
            group,
            _order_key(shapes),
            coverage=coverage,
            confidence=confidence,
            window=window,
            direction=direction,
            scale=scale,
            centre_rule=centre,
            tiebreak=_rank_of(shapes["shape_id"]),
            _runs=runs,
        )
        lower, upper = b["lower"], b["upper"]
        has = st["n"].to_numpy() > 0
        short = has & (b["confidence"] < confidence)
        ids = shapes["shape_id"].to_numpy()
        bounds_meta.update(
            coverage=float(coverage),
            confidence=float(confidence),
            window=int(window),
            rule=_BOUNDS_RULE,
            min_pool=math.ceil(math.log(1.0 - confidence) / math.log(coverage)),
            below_confidence={
                str(ids[i]): round(float(b["confidence"][i]), 6) for i in np.flatnonzero(short)
            },
        )
        if short.any():
            warnings.append(
                f"{int(short.sum())} shapes have too few pooled experiments for "
                f"{coverage:.0%}/{confidence:.0%} bounds; their pooled extremes reach "
                f"{float(b['confidence'][short].min()):.0%} confidence at least "
                "(metadata bounds.below_confidence)"
            )

    check = assumption_check.result()
    for rec in check[check["warn"]].itertuples(index=False):
        warnings.append(
            f"duration {rec.duration * 1e3:g} ms: the displacement depends on the initial "
            f"position (Spearman rho = {rec.spearman_rho:.3f}, p = {rec.spearman_p:.2g}; "
            f"Kruskal-Wallis p = {rec.kruskal_p:.2g}); the model of section 2.1 assumes not"
        )
    for rec in check[~check["tested"]].itertuples(index=False):
        warnings.append(f"duration {rec.duration * 1e3:g} ms: {rec.note}")

    table = pd.DataFrame(
        {
            "shape_id": shapes["shape_id"].astype(object).to_numpy(),
            "kind": kind,
            "amplitude": shapes["amplitude"].to_numpy(dtype=np.float64),
            "duration": duration,
            "sample_period": shapes["sample_period"].to_numpy(dtype=np.float64),
            "torque": [None if v is None else tuple(v) for v in shapes["torque"].tolist()],
            "direction": direction.astype(np.int8),
            "n": st["n"].to_numpy(dtype=np.int64),
            "centre": c,
            "min": st["min"].to_numpy(dtype=np.int64),
            "max": st["max"].to_numpy(dtype=np.int64),
            "scatter": st["scatter"].to_numpy(),
            "relative_scatter": st["relative_scatter"].to_numpy(),
            "lower": lower,
            "upper": upper,
            "fit_centre": np.nan,
            "fit_lower": np.nan,
            "fit_upper": np.nan,
            "settling_time": st["settling_time"].to_numpy(),
        }
    )
    empty = table["n"].to_numpy() == 0
    if empty.any():
        warnings.append(
            f"{int(empty.sum())} pulse shapes have no experiment left after exclusions and are "
            "not in the table"
        )
        table = table[~empty]
    table = table.sort_values(
        ["kind", "duration", "amplitude", "shape_id"], kind="mergesort", na_position="last"
    ).reset_index(drop=True)

    fits_meta: dict[str, Any] = {"made": bool(fit)}
    if fit:
        fits, info = fit_curves(table, smoothing=smoothing, envelope_smoothing=envelope_smoothing)
        table[["fit_centre", "fit_lower", "fit_upper"]] = fits.to_numpy()
        fits_meta.update(
            solver="CLARABEL",
            smoothing=float(smoothing),
            envelope_smoothing=float(envelope_smoothing),
            knots="the measured amplitudes of each duration (rectangular shapes only)",
            interpolation="linear between knots of the same duration and direction",
            monotonicity="per duration, the sign of the n-weighted covariance of amplitude and "
            "centre",
            durations=info,
        )
        inaccurate = [i["duration"] for i in info if i["status"] == cp.OPTIMAL_INACCURATE]
        if inaccurate:
            warnings.append(
                "fits solved only to reduced accuracy at durations "
                + ", ".join(f"{d * 1e3:g} ms" for d in inaccurate)
            )

    xi = estimate_xi(table, min_centre=xi_min_centre)
    if math.isnan(xi["value"]):
        warnings.append(f"xi not estimated: no shape has |centre| >= {xi_min_centre:g} counts")
    elif xi["value"] >= 1.0:
        warnings.append(
            f"xi = {xi['value']:.3f} >= 1 (at {xi['shape_id']}): the scatter exceeds the "
            "displacement, outside the paper's model 0 < xi < 1"
        )
    mine: dict[str, Any] = {
        "schema": "response",
        "schema_version": RESPONSE_VERSION,
        "centre": {"rule": centre, "meaning": _CENTRE_WHY[centre]},
        "bounds": bounds_meta,
        "noise_model": {
            **noise,
            "rule": (
                "scatter = s0 + k |centre| fitted by non-negative least squares with weights "
                "1 / (|centre| + 1) over shapes with >= 2 experiments; deviations are normalised "
                "by |centre| + c0, c0 = max(s0 / k, 1) counts (by 1 count when k = 0)"
            ),
        },
        "xi": xi,
        "position_check": {
            "rule": (
                "per duration, residuals (x - centre) / (|centre| + c0) of shapes with >= 2 "
                "experiments against initial position: Spearman rank correlation and "
                "Kruskal-Wallis over initial-position quantile bins; p_value = min(1, 2 min(p)); "
                "warn when p_value < alpha / durations tested"
            ),
            "alpha": POSITION_ALPHA,
            "threshold": float(check.attrs["threshold"]),
            "max_rows": POSITION_MAX_ROWS,
            "seed": POSITION_SEED,
            "durations": check.to_dict(orient="records"),
        },
        "fits": fits_meta,
        "statistics": {
            "shapes": len(table),
            "experiments_used": len(samples),
            "shapes_without_experiments": int(empty.sum()),
        },
        "warnings": warnings,
    }
    lead = dict(metadata or {})
    clash = sorted(set(lead) & set(mine))
    if clash:
        raise UsageError(f"metadata keys {clash} are written by build_response itself")
    full = _jsonable({**lead, **mine})
    return Response(
        table=table,
        metadata=full,
        position_check=check,
        xi=float(xi["value"]),
        warnings=list(warnings),
    )


def _check_inputs(shapes: pd.DataFrame, samples: pd.DataFrame) -> None:
    need_shapes = ("shape_id", "kind", "amplitude", "duration", "sample_period", "torque",
                   "direction")  # fmt: skip
    missing = [c for c in need_shapes if c not in shapes.columns]
    if missing:
        raise UsageError(f"shapes lacks columns {missing}")
    need_samples = ("shape", "displacement", "initial_position")
    missing = [c for c in need_samples if c not in samples.columns]
    if missing:
        raise UsageError(f"samples lacks columns {missing}")
    if not shapes.index.equals(pd.RangeIndex(len(shapes))):
        raise UsageError("shapes must be indexed by shape code 0 .. S-1")
    if len(samples) == 0:
        raise DataError("no experiments to summarise")
    kinds = set(shapes["kind"].unique()) - {"rectangular", "general"}
    if kinds:
        raise DataError(f"unknown shape kind {sorted(kinds)[0]!r}", column="kind")
    codes = samples["shape"].to_numpy()
    bad = (codes < 0) | (codes >= len(shapes))
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raise DataError(
            f"shape code {codes[row]} is outside 0 .. {len(shapes) - 1}", column="shape", row=row
        )


def _rank_of(values: pd.Series) -> np.ndarray:
    """Rank of each string value in sorted order (a deterministic numeric tie-break)."""
    return pd.factorize(values.astype(object).to_numpy(), sort=True)[0].astype(np.int64)


def _order_key(shapes: pd.DataFrame) -> np.ndarray:
    """Position along a neighbourhood: amplitude [N·m], or impulse [N·m·s] for general shapes."""
    key = shapes["amplitude"].to_numpy(dtype=np.float64).copy()
    general = np.flatnonzero(shapes["kind"].to_numpy(dtype=object) == "general")
    if len(general):
        torque = shapes["torque"].to_numpy(dtype=object)[general]
        lengths = np.array([len(t) for t in torque], dtype=np.int64)
        flat = np.concatenate([np.asarray(t, dtype=np.float64) for t in torque])
        owner = np.repeat(np.arange(len(general)), lengths)
        sums = np.bincount(owner, weights=flat, minlength=len(general))
        period = shapes["sample_period"].to_numpy(dtype=np.float64)[general]
        key[general] = sums * np.where(np.isnan(period), 1.0, period)
    return key


def read_response(path: str | os.PathLike[str]) -> Response:
    """Read a ``response.parquet`` written by :meth:`Response.write`.

    Raises
    ------
    DataError
        If the file is not Parquet, or not a response table (missing metadata, columns or types,
        a newer schema version), naming the file and the column.
    """
    name = str(path)
    if not Path(path).exists():
        raise FileNotFoundError(f"{name}: no such file")
    try:
        raw = pq.read_table(path)
    except (pa.ArrowException, OSError) as err:
        raise DataError(f"not a Parquet file ({err})", file=name) from None
    meta = raw.schema.metadata or {}
    text = meta.get(METADATA_KEY.encode())
    if text is None:
        raise DataError(f"not a response table: no '{METADATA_KEY}' metadata", file=name)
    try:
        metadata = json.loads(text)
    except ValueError as err:
        raise DataError(f"the '{METADATA_KEY}' metadata is not JSON ({err})", file=name) from None
    version = metadata.get("schema_version") if isinstance(metadata, dict) else None
    if metadata.get("schema") != "response" or not isinstance(version, int):
        raise DataError("not a response table: no response schema version", file=name)
    if version > RESPONSE_VERSION:
        raise DataError(
            f"response schema version {version} is newer than this toolkit's {RESPONSE_VERSION}",
            file=name,
        )
    table = conform(raw, RESPONSE_COLUMNS, name)
    frame = pd.DataFrame(
        {
            c.name: (
                table.column(c.name).to_pylist()
                if c.type == pa.string() or pa.types.is_list(c.type)
                else table.column(c.name).to_numpy()
            )
            for c in RESPONSE_COLUMNS
        }
    )
    frame["torque"] = [None if v is None else tuple(v) for v in frame["torque"]]
    for c in RESPONSE_COLUMNS:
        if c.type == pa.float64():
            frame[c.name] = frame[c.name].astype(np.float64)
    check_meta = metadata.get("position_check", {})
    check = pd.DataFrame.from_records(check_meta.get("durations", []), columns=list(_CHECK_COLUMNS))
    check = check.astype({"tested": bool, "warn": bool})
    for col in _CHECK_COLUMNS:
        if col not in ("tested", "warn", "note", "rows", "rows_used", "kruskal_bins"):
            check[col] = pd.to_numeric(check[col]).astype(np.float64)
    check.attrs["threshold"] = check_meta.get("threshold", POSITION_ALPHA)
    check.attrs["alpha"] = check_meta.get("alpha", POSITION_ALPHA)
    xi = metadata.get("xi", {}).get("value")
    return Response(
        table=frame,
        metadata=metadata,
        position_check=check,
        xi=math.nan if xi is None else float(xi),
        warnings=list(metadata.get("warnings", [])),
    )
