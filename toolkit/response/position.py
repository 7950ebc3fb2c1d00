"""The check of the paper's modelling assumption: displacement does not depend on the start.

Equation (1) of the paper is written "under the assumption that the mechanism displacement does
not depend on its initial position" (section 2.1). :func:`position_check` tests it per pulse
duration on the normalised residuals of every experiment about its own shape's centre: Spearman's
rank correlation against the initial position and the Kruskal–Wallis test across quantile bins of
it, Bonferroni-combined, with a seeded random subset beyond ``POSITION_MAX_ROWS`` rows.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats

from toolkit import background

__all__ = [
    "CHECK_COLUMNS",
    "POSITION_ALPHA",
    "POSITION_BINS",
    "POSITION_MAX_ROWS",
    "POSITION_MIN_PER_BIN",
    "POSITION_MIN_ROWS",
    "POSITION_SEED",
    "position_check",
]

POSITION_ALPHA = 0.01
"""Family-wise significance level of the initial-position check (Bonferroni over durations)."""

POSITION_MAX_ROWS = 10_000
"""Rows per duration the initial-position check uses at most (a seeded random subset beyond)."""

POSITION_SEED = 0
"""Seed of the subset drawn for the initial-position check, for reproducible p-values."""

POSITION_BINS = 10
"""Initial-position quantile bins of the Kruskal–Wallis test (fewer when rows are few)."""

POSITION_MIN_PER_BIN = 20
"""Experiments per bin at least: fewer bins when a duration has few rows."""

POSITION_MIN_ROWS = 20
"""Experiments with repeats a duration needs to be tested at all."""

CHECK_COLUMNS = (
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
"""The columns of the check's table, in order."""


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
        frame = pd.DataFrame.from_records(records, columns=list(CHECK_COLUMNS))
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
    rec: dict[str, Any] = dict.fromkeys(CHECK_COLUMNS, math.nan)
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
