"""Identification: the response artefact from experiments matched to pulse shapes (paper, §3).

:func:`build_response` reads as the first half of section 3 of the paper: the options and the
inputs are checked; the check of the assumption that the displacement does not depend on the
initial position starts on the background worker (:mod:`toolkit.response.position`); the repeats
of each pulse shape give its statistics and the noise model, and the shapes pooled per kind and
duration its inflated bounds (:mod:`toolkit.response.statistics`); the table is assembled per
shape, the response curves fitted per duration (:mod:`toolkit.response.fits`), ξ estimated, and
the metadata that says how each number was made written beside them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import cvxpy as cp
import numpy as np
import pandas as pd

from toolkit._checks import check_fraction
from toolkit.errors import DataError, UsageError
from toolkit.io import jsonable
from toolkit.response.artefact import Response
from toolkit.response.fits import DEFAULT_ENVELOPE_SMOOTHING, DEFAULT_SMOOTHING, fit_curves
from toolkit.response.position import (
    POSITION_ALPHA,
    POSITION_BINS,
    POSITION_MAX_ROWS,
    POSITION_SEED,
    _PositionCheck,
)
from toolkit.response.statistics import (
    BOUNDS_RULE,
    CENTRE_RULES,
    DEFAULT_CONFIDENCE,
    DEFAULT_COVERAGE,
    DEFAULT_WINDOW,
    DEFAULT_XI_MIN_CENTRE,
    REGIME_RATIO,
    _Runs,
    _runs_by_code,
    _statistics_from_runs,
    estimate_xi,
    inflated_bounds,
    noise_scale,
)
from toolkit.schemas import RESPONSE_VERSION

__all__ = ["build_response"]

_CENTRE_WHY = {
    "midrange": (
        "(min + max) / 2: minimises the scatter term max(max - centre, centre - min) of (10)"
    ),
    "median": "median of the repeats (mean of the two middle values for even n)",
    "mean": "arithmetic mean of the repeats",
}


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
        Neighbouring amplitudes pooled on each side for the bounds (2 by default) [-].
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
    _check_options(centre, coverage, confidence, window)
    _check_inputs(shapes, samples)
    codes = samples["shape"].to_numpy(dtype=np.int64)
    x = samples["displacement"].to_numpy(dtype=np.int64)

    # The assumption check draws its rows on the background worker meanwhile.
    assumption_check = _start_position_check(shapes, samples, codes)
    runs, st, scale, noise = _per_shape(codes, x, len(shapes), centre, _settling_times(samples))
    c = st["centre"].to_numpy()
    assumption_check.start(lambda rows: (x[rows] - c[codes[rows]]) / scale[codes[rows]])
    lower, upper, bounds_meta, warnings = _bounds(
        shapes,
        st,
        runs,
        codes,
        x,
        scale,
        bounds=bounds,
        centre=centre,
        coverage=coverage,
        confidence=confidence,
        window=window,
    )
    check = assumption_check.result()
    warnings += _check_warnings(check)

    table, dropped = _shape_table(shapes, st, lower, upper)
    if dropped:
        warnings.append(
            f"{dropped} pulse shapes have no experiment left after exclusions and are not in "
            "the table"
        )
    fits_meta, found = _fits(
        table, fit=fit, smoothing=smoothing, envelope_smoothing=envelope_smoothing
    )
    warnings += found
    xi = estimate_xi(table, min_centre=xi_min_centre)
    warnings += _xi_warnings(xi, xi_min_centre)

    full = _metadata(
        metadata,
        centre=centre,
        bounds=bounds_meta,
        noise=noise,
        xi=xi,
        check=check,
        fits=fits_meta,
        statistics={
            "shapes": len(table),
            "experiments_used": len(samples),
            "shapes_without_experiments": dropped,
        },
        warnings=warnings,
    )
    return Response(
        table=table,
        metadata=full,
        position_check=check,
        xi=float(xi["value"]),
        warnings=list(warnings),
    )


def _check_options(centre: str, coverage: float, confidence: float, window: int) -> None:
    """Refuse a centre rule, a coverage, a confidence or a window outside its domain."""
    if centre not in CENTRE_RULES:
        raise UsageError(f"centre must be one of {', '.join(CENTRE_RULES)}, not {centre!r}")
    check_fraction(coverage, "coverage")
    check_fraction(confidence, "confidence")
    if int(window) != window or window < 0:
        raise UsageError(f"window must be a non-negative integer, not {window!r}")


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


def _settling_times(samples: pd.DataFrame) -> np.ndarray | None:
    """The settling time of each experiment [s] (NaN without a trajectory); None without the
    column."""
    if "settling_time" not in samples.columns:
        return None
    return samples["settling_time"].to_numpy(dtype=np.float64)


def _start_position_check(
    shapes: pd.DataFrame, samples: pd.DataFrame, codes: np.ndarray
) -> _PositionCheck:
    """Start the initial-position check: per duration, on the shapes with repeats.

    Its rows are drawn on the background worker while the statistics are computed; its tests
    start once the residuals about each shape's own centre can be computed.
    """
    n_codes = len(shapes)
    duration = shapes["duration"].to_numpy(dtype=np.float64)
    repeated = np.bincount(codes, minlength=n_codes) >= 2
    dvalues, dshape = np.unique(duration[repeated], return_inverse=True)
    dcode_shape = np.full(n_codes, -1, dtype=np.int64)
    dcode_shape[repeated] = dshape
    return _PositionCheck(
        dvalues,
        dcode_shape,
        codes,
        samples["initial_position"].to_numpy(dtype=np.int64),
        max_rows=POSITION_MAX_ROWS,
        seed=POSITION_SEED,
        bins=POSITION_BINS,
    )


def _per_shape(
    codes: np.ndarray, x: np.ndarray, n_codes: int, centre: str, settle: np.ndarray | None
) -> tuple[_Runs, pd.DataFrame, np.ndarray, dict[str, Any]]:
    """The repeats grouped per shape (one sort of the displacements), their statistics under the
    centre rule, and the noise model: its scale per shape [counts] and its parameters."""
    runs = _runs_by_code(codes, x, n_codes)
    st = _statistics_from_runs(runs, centre, codes, settle)
    scale, noise = noise_scale(
        st["centre"].to_numpy(), st["scatter"].to_numpy(), st["n"].to_numpy()
    )
    return runs, st, scale, noise


def _bounds(
    shapes: pd.DataFrame,
    st: pd.DataFrame,
    runs: _Runs,
    codes: np.ndarray,
    x: np.ndarray,
    scale: np.ndarray,
    *,
    bounds: bool,
    centre: str,
    coverage: float,
    confidence: float,
    window: int,
) -> tuple[np.ndarray, np.ndarray, dict[str, Any], list[str]]:
    """The inflated bounds of each shape, pooled over its neighbours of one kind and duration.

    Returns the lower and upper bounds [counts] (NaN without ``bounds``), their metadata and the
    warning of the shapes whose pools are too small for the confidence asked.
    """
    n_codes = len(shapes)
    meta: dict[str, Any] = {"computed": bool(bounds)}
    if not bounds:
        return np.full(n_codes, np.nan), np.full(n_codes, np.nan), meta, []
    kind = shapes["kind"].to_numpy(dtype=object)
    duration = shapes["duration"].to_numpy(dtype=np.float64)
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
        direction=shapes["direction"].to_numpy(dtype=np.int64),
        scale=scale,
        centre_rule=centre,
        tiebreak=_rank_of(shapes["shape_id"]),
        _runs=runs,
    )
    has = st["n"].to_numpy() > 0
    short = has & (b["confidence"] < confidence)
    ids = shapes["shape_id"].to_numpy()
    meta.update(
        coverage=float(coverage),
        confidence=float(confidence),
        window=int(window),
        regime_ratio=REGIME_RATIO,
        regime_excluded=int(b["excluded"]),
        rule=BOUNDS_RULE,
        min_pool=math.ceil(math.log(1.0 - confidence) / math.log(coverage)),
        below_confidence={
            str(ids[i]): round(float(b["confidence"][i]), 6) for i in np.flatnonzero(short)
        },
    )
    warnings = []
    if short.any():
        warnings.append(
            f"{int(short.sum())} shapes have too few pooled experiments for "
            f"{coverage:.0%}/{confidence:.0%} bounds; their pooled extremes reach "
            f"{float(b['confidence'][short].min()):.0%} confidence at least "
            "(metadata bounds.below_confidence)"
        )
    return b["lower"], b["upper"], meta, warnings


def _check_warnings(check: pd.DataFrame) -> list[str]:
    """What the initial-position check found: the durations where the displacement depends on
    the initial position, then the durations it could not test."""
    warnings = []
    for rec in check[check["warn"]].itertuples(index=False):
        warnings.append(
            f"duration {rec.duration * 1e3:g} ms: the displacement depends on the initial "
            f"position (Spearman rho = {rec.spearman_rho:.3f}, p = {rec.spearman_p:.2g}; "
            f"Kruskal-Wallis p = {rec.kruskal_p:.2g}); the model of section 2.1 assumes not"
        )
    for rec in check[~check["tested"]].itertuples(index=False):
        warnings.append(f"duration {rec.duration * 1e3:g} ms: {rec.note}")
    return warnings


def _shape_table(
    shapes: pd.DataFrame, st: pd.DataFrame, lower: np.ndarray, upper: np.ndarray
) -> tuple[pd.DataFrame, int]:
    """The table, one row per shape with experiments, in the columns of the response schema.

    Sorted by kind, duration, amplitude and shape_id; the ``fit_*`` columns are NaN until the
    fits. Returns the table and the number of shapes left out for having no experiment.
    """
    table = pd.DataFrame(
        {
            "shape_id": shapes["shape_id"].astype(object).to_numpy(),
            "kind": shapes["kind"].to_numpy(dtype=object),
            "amplitude": shapes["amplitude"].to_numpy(dtype=np.float64),
            "duration": shapes["duration"].to_numpy(dtype=np.float64),
            "sample_period": shapes["sample_period"].to_numpy(dtype=np.float64),
            "torque": [None if v is None else tuple(v) for v in shapes["torque"].tolist()],
            "direction": shapes["direction"].to_numpy(dtype=np.int64).astype(np.int8),
            "n": st["n"].to_numpy(dtype=np.int64),
            "centre": st["centre"].to_numpy(),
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
        table = table[~empty]
    table = table.sort_values(
        ["kind", "duration", "amplitude", "shape_id"], kind="mergesort", na_position="last"
    ).reset_index(drop=True)
    return table, int(empty.sum())


def _fits(
    table: pd.DataFrame, *, fit: bool, smoothing: float, envelope_smoothing: float
) -> tuple[dict[str, Any], list[str]]:
    """Fit the response curves of each duration into the table's ``fit_*`` columns (in place).

    Returns the fits' metadata and the warning of durations solved only to reduced accuracy.
    """
    meta: dict[str, Any] = {"made": bool(fit)}
    if not fit:
        return meta, []
    fits, info = fit_curves(table, smoothing=smoothing, envelope_smoothing=envelope_smoothing)
    table[["fit_centre", "fit_lower", "fit_upper"]] = fits.to_numpy()
    meta.update(
        solver="CLARABEL",
        smoothing=float(smoothing),
        envelope_smoothing=float(envelope_smoothing),
        knots="the measured amplitudes of each duration (rectangular shapes only)",
        interpolation="linear between knots of the same duration and direction",
        monotonicity="per duration, the sign of the n-weighted covariance of amplitude and centre",
        durations=info,
    )
    inaccurate = [i["duration"] for i in info if i["status"] == cp.OPTIMAL_INACCURATE]
    if not inaccurate:
        return meta, []
    return meta, [
        "fits solved only to reduced accuracy at durations "
        + ", ".join(f"{d * 1e3:g} ms" for d in inaccurate)
    ]


def _xi_warnings(xi: Mapping[str, Any], xi_min_centre: float) -> list[str]:
    """What a user must know of the estimate of ξ: none made, or one outside 0 < ξ < 1."""
    if math.isnan(xi["value"]):
        return [f"xi not estimated: no shape has |centre| >= {xi_min_centre:g} counts"]
    if xi["value"] >= 1.0:
        return [
            f"xi = {xi['value']:.3f} >= 1 (at {xi['shape_id']}): that shape's random scatter "
            "is at least as large as its centre displacement (typically a pulse at breakaway "
            "that sticks in some repeats and slides in others), outside the paper's model "
            "0 < xi < 1; information, not a failure: the design does not use xi (condition "
            "(10) takes the measured bounds of each emitted pulse), such a shape just cannot be "
            "a node for small d"
        ]
    return []


def _metadata(
    lead: Mapping[str, Any] | None,
    *,
    centre: str,
    bounds: dict[str, Any],
    noise: dict[str, Any],
    xi: dict[str, Any],
    check: pd.DataFrame,
    fits: dict[str, Any],
    statistics: dict[str, int],
    warnings: list[str],
) -> dict[str, Any]:
    """The response's metadata: how each number was made, the ingest stage's keys (``lead``)
    merged in; a key of ``lead`` that this stage writes itself is refused."""
    mine: dict[str, Any] = {
        "schema": "response",
        "schema_version": RESPONSE_VERSION,
        "centre": {"rule": centre, "meaning": _CENTRE_WHY[centre]},
        "bounds": bounds,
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
        "fits": fits,
        "statistics": statistics,
        "warnings": warnings,
    }
    given = dict(lead or {})
    clash = sorted(set(given) & set(mine))
    if clash:
        raise UsageError(f"metadata keys {clash} are written by build_response itself")
    return jsonable({**given, **mine})
