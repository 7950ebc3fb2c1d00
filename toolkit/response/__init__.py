"""The response artefact: displacement statistics per pulse shape (paper, sections 2.1 and 3).

Identification, the first half of section 3 of the paper: for every pulse shape the repeats of
the experiment give the centre Δθctr, the extremes Δθmin and Δθmax and the scatter
|Δθmax − Δθctr| that enter condition (10)::

    (|Δθmax − Δθctr| + |Δθctr − Δθd|) / |Δθd| < alpha < 1                               (10)

:func:`build_response` computes, from the per-experiment displacements that :mod:`toolkit.ingest`
matched to pulse shapes, the statistics and inflated bounds per shape and the estimate of ξ
(:mod:`toolkit.response.statistics`), the check of the modelling assumption that the displacement
does not depend on the initial position (:mod:`toolkit.response.position`) and the
shape-constrained fits per duration (:mod:`toolkit.response.fits`). The result is a
:class:`Response`: the table of ``schemas/response.schema.json`` and its metadata.
:func:`read_response` is the one reader of ``response.parquet``; :func:`as_response` accepts a
table in memory too.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cvxpy as cp
import numpy as np
import pandas as pd
import pyarrow as pa

from toolkit._checks import check_fraction
from toolkit.artefacts import WrongArtefactError, check, table_kind
from toolkit.errors import DataError, UsageError
from toolkit.io import content_sha256, jsonable, read_parquet_hashed, write_parquet
from toolkit.response.fits import (
    DEFAULT_ENVELOPE_SMOOTHING,
    DEFAULT_SMOOTHING,
    clear_fit_cache,
    fit_cache_info,
    fit_curves,
)
from toolkit.response.position import (
    CHECK_COLUMNS,
    POSITION_ALPHA,
    POSITION_BINS,
    POSITION_MAX_ROWS,
    POSITION_SEED,
    _PositionCheck,
    position_check,
)
from toolkit.response.statistics import (
    BOUNDS_RULE,
    CENTRE_RULES,
    DEFAULT_CONFIDENCE,
    DEFAULT_COVERAGE,
    DEFAULT_WINDOW,
    DEFAULT_XI_MIN_CENTRE,
    REGIME_RATIO,
    _runs_by_code,
    _statistics_from_runs,
    estimate_xi,
    inflated_bounds,
    noise_scale,
    shape_statistics,
)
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
    "IN_MEMORY",
    "KINDS",
    "METADATA_KEY",
    "Response",
    "as_response",
    "build_response",
    "clear_fit_cache",
    "estimate_xi",
    "fit_cache_info",
    "fit_curves",
    "from_arrow",
    "inflated_bounds",
    "noise_scale",
    "position_check",
    "read_response",
    "shape_statistics",
]

METADATA_KEY = "toolkit.response"
"""Key of the JSON metadata in the Parquet file's schema metadata."""

KINDS = ("rectangular", "general")
"""The kinds of pulse shape a response table holds."""

IN_MEMORY = "<response table>"
"""The name of a response table given in memory, in error messages."""

_CENTRE_WHY = {
    "midrange": (
        "(min + max) / 2: minimises the scatter term max(max - centre, centre - min) of (10)"
    ),
    "median": "median of the repeats (mean of the two middle values for even n)",
    "mean": "arithmetic mean of the repeats",
}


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
        The initial-position check, one row per pulse duration [s] (see :func:`position_check`):
        the rows used, the Spearman and Kruskal–Wallis statistics, the p_value, whether the
        duration was tested and whether it warns.
    xi : float
        Estimate of the paper's ξ (see :func:`estimate_xi`); NaN when no shape qualifies.
    warnings : list of str
        Findings a user must see (the assumption check failing, bounds below confidence, ...).
    sha256 : str or None
        SHA-256 of its content (:func:`toolkit.io.content_sha256`), read from a file or given
        in memory; None for a response just built (not yet written or hashed).
    source : str or None
        Base name of the file it was read from.
    file : str
        Where it came from, for error messages.
    """

    table: pd.DataFrame
    metadata: dict[str, Any] | None
    position_check: pd.DataFrame
    xi: float
    warnings: list[str] = field(default_factory=list)
    sha256: str | None = None
    source: str | None = None
    file: str = IN_MEMORY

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
        schema = RESPONSE
        if self.metadata is not None:
            text = json.dumps(jsonable(self.metadata), sort_keys=True, ensure_ascii=False)
            schema = RESPONSE.with_metadata({METADATA_KEY: text})
        return pa.Table.from_arrays(arrays, schema=schema)

    def write(self, path: str | os.PathLike[str]) -> None:
        """Write ``response.parquet`` atomically and byte-reproducibly.

        Parameters
        ----------
        path : path-like
            The file to write.
        """
        write_parquet(self.to_arrow(), path)

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict for ``--json``: the shapes, xi, the check, warnings and metadata."""
        shapes = []
        for rec in self.table.to_dict(orient="records"):
            torque = rec["torque"]
            rec["torque"] = None if torque is None else [float(x) for x in torque]
            shapes.append(jsonable(rec))
        meta = self.metadata or {}
        return {
            "schema": "response",
            "schema_version": RESPONSE_VERSION,
            "shapes": shapes,
            "xi": jsonable(meta.get("xi", {})),
            "position_check": jsonable(self.position_check.to_dict(orient="records")),
            "warnings": list(self.warnings),
            "metadata": jsonable(self.metadata),
        }

    def summary(self, verbose: bool = False) -> str:
        """A short readable summary: what was read, the shapes by kind, xi, the checks, warnings.

        The files read and their rows, the experiments used and excluded, the pulse shapes by
        kind (durations, amplitudes and repeats of the rectangular ones; a few blends), xi, the
        initial-position check, the first warnings and the notes of the reading (what later
        stages will need). A general shape (a blend) is named by its samples wherever the text
        names it, ``2 samples: 20, 8 N·m at 1 ms``; its ``shape_id`` is unchanged in the table
        and in :meth:`to_json`.

        Parameters
        ----------
        verbose : bool
            Add the statistics of every shape, a table per kind and duration, and every warning.

        Returns
        -------
        str
        """
        import re

        t = self.table
        meta = self.metadata or {}
        bounds = meta.get("bounds", {})
        general = t[t["kind"] == "general"]
        rect = t[t["kind"] == "rectangular"]

        def label(torque: Sequence[float], period: float) -> str:
            runs: list[list[Any]] = []
            for v in torque:
                if runs and runs[-1][0] == v:
                    runs[-1][1] += 1
                else:
                    runs.append([v, 1])
            parts = [f"{v:.4g}" if k == 1 else f"{v:.4g} ×{k}" for v, k in runs]
            if len(parts) > 5:
                parts = [*parts[:3], "...", parts[-1]]
            n = len(torque)
            at = "" if period is None or math.isnan(period) else f" at {period * 1e3:g} ms"
            return f"{n} sample{'s' if n != 1 else ''}: {', '.join(parts)} N·m{at}"

        labels = {
            rec.shape_id: label(rec.torque or (), rec.sample_period)
            for rec in general.itertuples(index=False)
        }

        def readable(text: str) -> str:
            if "torque:" not in text:
                return text
            return re.sub(r"torque:[0-9a-f]+", lambda m: labels.get(m[0], m[0]), text)

        def span(values: np.ndarray, unit: str, scale: float = 1.0) -> str:
            values = np.unique(values) * scale
            if len(values) <= 6:
                return ", ".join(f"{v:g}" for v in values) + f" {unit}"
            return f"{values[0]:g} to {values[-1]:g} {unit}"

        def repeats(part: pd.DataFrame) -> str:
            lo, hi = int(part["n"].min()), int(part["n"].max())
            return f"{lo} repeats each" if lo == hi else f"{lo} to {hi} repeats"

        lines = []
        files = meta.get("files") or []
        if files:
            shown = [f"{f.get('name')} ({f.get('rows')} rows)" for f in files[:4]]
            if len(files) > 4:
                shown = [*shown[:3], f"... and {len(files) - 3} more"]
                lines.append(f"read {len(files)} files: {', '.join(shown)}")
            else:
                lines.append(f"read {', '.join(shown)}")
        used = int(t["n"].sum())
        excluded = meta.get("excluded", {})
        text = f"experiments: {meta.get('experiments', used)} read, {used} used"
        if excluded.get("count"):
            records = excluded.get("experiments") or []
            reasons = sorted({str(r.get("reason")) for r in records})
            text += f", {excluded['count']} excluded ({'; '.join(reasons)}"
            if records:
                first = records[0]
                text += f"; first {first.get('experiment_id')!r}, {first.get('file')} row "
                text += f"{first.get('row')}"
            text += ")"
        lines.append(text)
        head = f"{len(t)} pulse shapes; centre = {meta.get('centre', {}).get('rule', '?')}"
        if bounds.get("computed"):
            head += (
                f"; bounds at {bounds['coverage']:.0%} coverage, {bounds['confidence']:.0%} "
                f"confidence (window {bounds['window']})"
            )
        lines.append(head)
        if len(rect):
            low, high = float(rect["amplitude"].min()), float(rect["amplitude"].max())
            amplitudes = f"{low:+g}" if low == high else f"{low:+g} to {high:+g}"
            count = rect["duration"].nunique()
            lines.append(
                f"  rectangular: {len(rect)} shapes at {count} duration{'s' if count > 1 else ''} "
                f"({span(rect['duration'].to_numpy(), 'ms', 1e3)}), amplitudes {amplitudes} N·m, "
                f"{repeats(rect)}"
            )
        if len(general):
            sizes = general["torque"].map(lambda v: len(v or ())).to_numpy()
            example = "" if verbose else ", e.g."
            lines.append(
                f"  general (blends): {len(general)} shapes of {span(sizes, 'samples')}, "
                f"{repeats(general)}{example}"
            )
            if not verbose:
                for rec in general.head(2).itertuples(index=False):
                    lines.append(f"    {labels[rec.shape_id]} (n = {rec.n})")
        if verbose:
            for (kind, duration), part in t.groupby(["kind", "duration"], sort=True):
                lines.append("")
                lines.append(f"duration {duration * 1e3:g} ms, {kind} ({len(part)} shapes)")
                if kind == "rectangular":
                    lines.append(_format_block(part, kind))
                    continue
                names = [labels[s] for s in part["shape_id"]]
                width = max(len("shape"), *(len(n) for n in names))
                lines.append(
                    f"  {'shape':<{width}} {'n':>6} {'centre':>9} {'min':>7} {'max':>7} "
                    f"{'scatter':>8} {'rel.':>6} {'lower':>9} {'upper':>9}"
                )
                for name, rec in zip(names, part.itertuples(index=False), strict=True):
                    lines.append(
                        f"  {name:<{width}} {rec.n:>6d} {_fmt(rec.centre, '.1f'):>9} "
                        f"{rec.min:>7d} {rec.max:>7d} {_fmt(rec.scatter, '.1f'):>8} "
                        f"{_fmt(rec.relative_scatter, '.3f'):>6} {_fmt(rec.lower, '.1f'):>9} "
                        f"{_fmt(rec.upper, '.1f'):>9}"
                    )
            lines.append("")
        lines.append(readable(_format_xi(meta.get("xi", {}))))
        lines.append(_format_check(self.position_check))
        shown_warnings = self.warnings if verbose else self.warnings[:5]
        for w in shown_warnings:
            lines.append(f"warning: {readable(w)}")
        if len(self.warnings) > len(shown_warnings):
            lines.append(
                f"... and {len(self.warnings) - len(shown_warnings)} more warnings (in the "
                "metadata, and with verbose)"
            )
        for note in meta.get("notes") or []:
            if excluded.get("count") and str(note).endswith("were excluded"):
                continue  # said on the experiments line, with the first one
            lines.append(f"note: {note}")
        return "\n".join(lines)

    def plot(self, durations: Sequence[float] | None = None, ax: Axes | None = None) -> Axes:
        """Centre, min and max (and the fits) against amplitude, a colour per duration (Fig. 6).

        See :func:`toolkit.plots.response_curves`.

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
        from toolkit.plots import response_curves

        return response_curves(self, durations, ax)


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
    if centre not in CENTRE_RULES:
        raise UsageError(f"centre must be one of {', '.join(CENTRE_RULES)}, not {centre!r}")
    check_fraction(coverage, "coverage")
    check_fraction(confidence, "confidence")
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
            regime_ratio=REGIME_RATIO,
            regime_excluded=int(b["excluded"]),
            rule=BOUNDS_RULE,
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
            f"xi = {xi['value']:.3f} >= 1 (at {xi['shape_id']}): that shape's random scatter "
            "is at least as large as its centre displacement (typically a pulse at breakaway "
            "that sticks in some repeats and slides in others), outside the paper's model "
            "0 < xi < 1; information, not a failure: the design does not use xi (condition "
            "(10) takes the measured bounds of each emitted pulse), such a shape just cannot be "
            "a node for small d"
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
    full = jsonable({**lead, **mine})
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
    """Read ``response.parquet``: the one reader of the response artefact.

    The table must have every column of ``schemas/response.schema.json`` in a type it converts
    to. Its ``toolkit.response`` metadata, written by :meth:`Response.write`, is optional (a table
    written by another tool has none); when present it must be a JSON object, of the response
    schema, no newer than this toolkit's.

    Parameters
    ----------
    path : path-like
        The Parquet file.

    Returns
    -------
    Response
        With ``sha256`` the hash of the file's content and ``source`` its base name.

    Raises
    ------
    MissingFileError
        The file does not exist.
    WrongArtefactError
        The file is another artefact of the pipeline (an experiments log, a plan, a controller
        table, CSV): the message says which, and what to run (:mod:`toolkit.artefacts`).
    DataError
        If the file is not Parquet, or not a response table (missing columns or types, metadata
        that is not the response's, a newer schema version, an unknown kind), naming the file,
        the column and the row.
    """
    path = Path(path)
    try:
        table, sha = read_parquet_hashed(path)
    except DataError:  # not Parquet: a controller table or CSV says so
        check(path, "response")
        raise
    return from_arrow(table, file=str(path), sha256=sha, source=path.name)


def as_response(response: Any) -> Response:
    """A response table from a path, a :class:`Response`, a pandas DataFrame or a pyarrow Table.

    Objects with a ``to_arrow()`` method are accepted too. A table given in memory is checked
    exactly as :func:`read_response` checks a file, and hashed by its content.

    Parameters
    ----------
    response : path-like, Response, pandas.DataFrame or pyarrow.Table
        The response table (``toolkit ingest`` output). A DataFrame may carry the metadata in
        ``attrs["toolkit.response"]``.

    Returns
    -------
    Response
        With ``sha256`` set.

    Raises
    ------
    UsageError
        An object that is no table.
    DataError
        As :func:`read_response`.
    """
    if isinstance(response, str | os.PathLike):
        return read_response(response)
    if isinstance(response, Response) and response.sha256 is not None:
        return response
    metadata = None
    if isinstance(response, pd.DataFrame):
        metadata = response.attrs.get(METADATA_KEY)
        table = pa.Table.from_pandas(response, preserve_index=False)
    elif isinstance(response, pa.Table):
        table = response
    elif callable(getattr(response, "to_arrow", None)):
        table = response.to_arrow()
    else:
        raise UsageError(
            f"a response table is a Parquet path, a DataFrame or a pyarrow Table, "
            f"not {type(response).__name__}"
        )
    return from_arrow(table, file=IN_MEMORY, sha256=None, source=None, metadata=metadata)


def from_arrow(
    raw: pa.Table,
    *,
    file: str,
    sha256: str | None,
    source: str | None,
    metadata: dict[str, Any] | None = None,
) -> Response:
    """A response table already read into Arrow: checked as :func:`read_response` checks a file.

    Parameters
    ----------
    raw : pyarrow.Table
        The table as read, with its schema metadata.
    file : str
        Where it came from, for error messages.
    sha256 : str or None
        Content SHA-256 of the file it was read from; None hashes the table given.
    source : str or None
        Base name of that file.
    metadata : dict, optional
        The ``toolkit.response`` metadata, when not in the schema (a DataFrame's ``attrs``).

    Returns
    -------
    Response

    Raises
    ------
    WrongArtefactError
        The table lacks a response column and is an experiments log or a plan
        (:func:`toolkit.artefacts.table_kind`).
    DataError
        As :func:`read_response`.
    """
    if metadata is None:
        metadata = _schema_metadata(raw.schema, file)
    for column in RESPONSE_COLUMNS:
        if column.required and column.name not in raw.column_names:
            found = table_kind(raw.schema)
            if found is not None and found != "response":
                raise WrongArtefactError(None if file == IN_MEMORY else file, found, "response")
            raise DataError(
                "not a response table: required column is missing", file=file, column=column.name
            )
    table = conform(raw, RESPONSE_COLUMNS, file)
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
    for i, kind in enumerate(frame["kind"]):
        if kind not in KINDS:
            raise DataError(f"unknown kind {kind!r}", file=file, column="kind", row=i)
    meta = metadata or {}
    check_meta = meta.get("position_check", {})
    check = pd.DataFrame.from_records(check_meta.get("durations", []), columns=list(CHECK_COLUMNS))
    check = check.astype({"tested": bool, "warn": bool})
    for col in CHECK_COLUMNS:
        if col not in ("tested", "warn", "note", "rows", "rows_used", "kruskal_bins"):
            check[col] = pd.to_numeric(check[col]).astype(np.float64)
    check.attrs["threshold"] = check_meta.get("threshold", POSITION_ALPHA)
    check.attrs["alpha"] = check_meta.get("alpha", POSITION_ALPHA)
    xi = meta.get("xi", {}).get("value")
    return Response(
        table=frame,
        metadata=metadata,
        position_check=check,
        xi=math.nan if xi is None else float(xi),
        warnings=list(meta.get("warnings", [])),
        sha256=sha256 if sha256 is not None else content_sha256(table),
        source=source,
        file=file,
    )


def _schema_metadata(schema: pa.Schema, file: str) -> dict[str, Any] | None:
    """The ``toolkit.response`` metadata of a table, checked; None when it has none."""
    text = (schema.metadata or {}).get(METADATA_KEY.encode())
    if text is None:
        return None
    try:
        metadata = json.loads(text)
    except ValueError as err:
        raise DataError(f"the '{METADATA_KEY}' metadata is not JSON ({err})", file=file) from None
    if not isinstance(metadata, dict):
        raise DataError(f"the '{METADATA_KEY}' metadata is not a JSON object", file=file)
    kind = metadata.get("schema", "response")
    if kind != "response":
        raise DataError(f"not a response table: its metadata is of schema {kind!r}", file=file)
    version = metadata.get("schema_version")
    if isinstance(version, int) and version > RESPONSE_VERSION:
        raise DataError(
            f"response schema version {version} is newer than this toolkit's {RESPONSE_VERSION}",
            file=file,
        )
    return metadata
