"""Shape-constrained response curves per duration (paper, Fig. 6), fitted with cvxpy + Clarabel.

For the rectangular shapes of each duration: a monotone, smooth centre curve and monotone, smooth
envelopes that contain every sample (:func:`fit_curves`). A duration of at most
:data:`MAX_CACHED_KNOTS` knots is one DPP problem, compiled once per number of knots and cached
(:func:`fit_cache_info`, :func:`clear_fit_cache`); a longer one is compiled for its own data.

Memory, per duration of k knots: the difference operators are banded (monotonicity a first
difference, curvature a second one), so the problem has O(k) non-zeros. A cached DPP problem
holds its parameters' quadratic coefficients as cvxpy does, a dense array of (4k) x (11k) values
(about 170 k² bytes: 11 MiB at 256 knots); past :data:`MAX_CACHED_KNOTS` the operators are
sparse constants and the peak is O(k) (4 MiB at 1,232 knots). Parameters as dense (k − 1) x k
and (k − 2) x k matrices made it O(k³): 1.3 GiB at 300 knots, and the 83 GiB that a campaign's
ingest asked for when its validation logs held 1,232 amplitudes of one duration.
"""

from __future__ import annotations

import itertools
from typing import Any

import cvxpy as cp
import numpy as np
import pandas as pd

from toolkit.errors import DataError, FitError, UsageError

__all__ = [
    "DEFAULT_ENVELOPE_SMOOTHING",
    "DEFAULT_SMOOTHING",
    "MAX_CACHED_KNOTS",
    "clear_fit_cache",
    "fit_cache_info",
    "fit_curves",
]

DEFAULT_SMOOTHING = 1e-7
"""Weight of the integrated squared curvature of the centre fit (dimensionless, see fit_curves)."""

DEFAULT_ENVELOPE_SMOOTHING = 1e-7
"""Weight of the integrated squared curvature of the envelope fits (dimensionless)."""


MAX_CACHED_KNOTS = 256
"""Most knots of a duration whose fit is a cached DPP problem [-]; longer ones are compiled for
their own data, with sparse constant operators (peak memory O(knots) rather than O(knots²))."""


class _FitProblem:
    """The three fits of one duration with ``k`` knots as one problem.

    Scaled units: amplitude mapped onto [0, 1], counts divided by the largest |value|. The data:
    ``sqrt_w`` and ``target`` (sqrt of the normalised weights and its product with the centres),
    ``lo``/``hi`` (the sample minima and maxima at the knots), ``d1`` (the sign of each first
    difference: monotonicity, 0 between unlinked knots) and ``d2c``/``d2e`` (the three bands of
    the curvature operators times the square roots of the smoothing weights, (3, k − 2) each;
    zero rows across the sign change). Without ``data`` they are cvxpy parameters (a DPP
    problem, compiled once and solved for any values set); with it, constants.
    """

    def __init__(self, k: int, data: dict[str, np.ndarray] | None = None) -> None:
        self.k = k
        bands = 3 if k >= 3 else 0

        def value(name: str, size: int, **kind: bool) -> Any:
            if data is not None:
                return data[name]
            return cp.Parameter(size, **kind)

        self.sqrt_w = value("sqrt_w", k, nonneg=True)
        self.target = value("target", k)
        self.lo = value("lo", k)
        self.hi = value("hi", k)
        self.d1 = value("d1", k - 1)
        self.d2c = [value("d2c", k - 2) for _ in range(bands)] if data is None else data["d2c"]
        self.d2e = [value("d2e", k - 2) for _ in range(bands)] if data is None else data["d2e"]
        self.centre = cp.Variable(k)
        self.lower = cp.Variable(k)
        self.upper = cp.Variable(k)
        objective = (
            cp.sum_squares(cp.multiply(self.sqrt_w, self.centre) - self.target)
            + cp.sum(self.lo - self.lower) / k
            + cp.sum(self.upper - self.hi) / k
        )
        if bands:
            objective = (
                objective
                + cp.sum_squares(_banded(self.d2c, self.centre))
                + cp.sum_squares(_banded(self.d2e, self.lower))
                + cp.sum_squares(_banded(self.d2e, self.upper))
            )
        constraints = [
            cp.multiply(self.d1, cp.diff(self.centre)) >= 0,
            cp.multiply(self.d1, cp.diff(self.lower)) >= 0,
            cp.multiply(self.d1, cp.diff(self.upper)) >= 0,
            self.lower <= self.lo,
            self.upper >= self.hi,
        ]
        self.problem = cp.Problem(cp.Minimize(objective), constraints)
        if data is None and not self.problem.is_dcp(dpp=True):  # pragma: no cover - a bug
            raise RuntimeError("the fit problem is not DPP")

    def set(self, data: dict[str, np.ndarray]) -> None:
        """Give the parameters of a DPP problem their values (``data`` as for the constants)."""
        for name in ("sqrt_w", "target", "lo", "hi", "d1"):
            getattr(self, name).value = data[name]
        for params, bands in ((self.d2c, data["d2c"]), (self.d2e, data["d2e"])):
            for param, band in zip(params, bands, strict=True):
                param.value = band


def _banded(bands: Any, x: cp.Variable) -> cp.Expression:
    """The second-difference operator of three bands applied to ``x``: row i is
    ``bands[0][i] x[i] + bands[1][i] x[i + 1] + bands[2][i] x[i + 2]``."""
    return (
        cp.multiply(bands[0], x[:-2])
        + cp.multiply(bands[1], x[1:-1])
        + cp.multiply(bands[2], x[2:])
    )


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
    """The three bands of rows approximating sqrt(weight ∫ f''² du) at non-uniform knots ``u``.

    Row i is 2 f[u_i, u_i+1, u_i+2] (the second divided difference, ≈ f'') times
    sqrt(weight (u_i+2 − u_i) / 2), so that the squared norm is a Riemann sum of weight ∫ f''².
    Returns a (3, k − 2) array: the coefficients of f(u_i), f(u_i+1) and f(u_i+2) in row i
    (zero where ``linked3`` is False).
    """
    h0 = u[1:-1] - u[:-2]
    h1 = u[2:] - u[1:-1]
    h = u[2:] - u[:-2]
    d = np.stack([2.0 / (h0 * h), -2.0 / (h0 * h1), 2.0 / (h1 * h)])
    d *= np.sqrt(weight * h / 2.0)
    d[:, ~linked3] = 0.0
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
    data = {
        "sqrt_w": np.sqrt(w),
        "target": np.sqrt(w) * centre / scale_y,
        "lo": vmin / scale_y,
        "hi": vmax / scale_y,
        "d1": np.where(linked, float(sense), 0.0),
        "d2c": np.zeros((0, k - 2)),
        "d2e": np.zeros((0, k - 2)),
    }
    if k >= 3:
        linked3 = linked[:-1] & linked[1:] & ~((direction[:-2] < 0) & (direction[2:] > 0))
        data["d2c"] = _curvature(u, linked3, smoothing)
        data["d2e"] = _curvature(u, linked3, envelope_smoothing)
    if k <= MAX_CACHED_KNOTS:
        p = _CACHE.get(k)
        p.set(data)
    else:
        p = _FitProblem(k, data)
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
    when it is 0), since sign conventions come from the data. Each duration of at most
    :data:`MAX_CACHED_KNOTS` knots is one DPP problem, compiled once per number of knots and
    reused (:func:`fit_cache_info`); peak memory is O(knots²) there and O(knots) beyond.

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
