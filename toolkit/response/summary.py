"""The readable summary of a response: what was read, the shapes by kind, xi, the checks, warnings.

:func:`summary_text` is :meth:`toolkit.response.Response.summary`. It reads in the order of the
identification: the reading (files, experiments used and excluded), the pulse shapes by kind
(with ``verbose``, a table per kind and duration), then the findings (ξ, the initial-position
check, the warnings, the notes of the reading). A general shape (a blend) is named by its samples
wherever the text names it, ``2 samples: 20, 8 N·m at 1 ms``.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from toolkit.response.position import POSITION_ALPHA

__all__ = ["summary_text"]


def summary_text(
    table: pd.DataFrame,
    metadata: Mapping[str, Any] | None,
    position_check: pd.DataFrame,
    warnings: Sequence[str],
    verbose: bool = False,
) -> str:
    """A short readable summary of a response (:meth:`toolkit.response.Response.summary`).

    Parameters
    ----------
    table : pandas.DataFrame
        The response table, one row per pulse shape.
    metadata : mapping or None
        Its metadata (what was read, xi, the notes).
    position_check : pandas.DataFrame
        The initial-position check, one row per pulse duration [s].
    warnings : sequence of str
        The warnings of the reading.
    verbose : bool
        Add the statistics of every shape, a table per kind and duration, and every warning.

    Returns
    -------
    str
    """
    t = table
    meta = metadata or {}
    labels = _blend_labels(t[t["kind"] == "general"])
    lines = _reading_lines(t, meta)
    lines += _shape_lines(t, meta, labels, verbose)
    if verbose:
        lines += _shape_tables(t, labels)
    lines += _finding_lines(position_check, warnings, meta, labels, verbose)
    return "\n".join(lines)


def _reading_lines(t: pd.DataFrame, meta: Mapping[str, Any]) -> list[str]:
    """The files read and their rows, then the experiments read, used and excluded."""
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
    return lines


def _shape_lines(
    t: pd.DataFrame, meta: Mapping[str, Any], labels: Mapping[str, str], verbose: bool
) -> list[str]:
    """The pulse shapes, the centre rule and the bounds, then a line per kind of shape."""
    bounds = meta.get("bounds", {})
    general = t[t["kind"] == "general"]
    rect = t[t["kind"] == "rectangular"]
    head = f"{len(t)} pulse shapes; centre = {meta.get('centre', {}).get('rule', '?')}"
    if bounds.get("computed"):
        head += (
            f"; bounds at {bounds['coverage']:.0%} coverage, {bounds['confidence']:.0%} "
            f"confidence (window {bounds['window']})"
        )
    lines = [head]
    if len(rect):
        low, high = float(rect["amplitude"].min()), float(rect["amplitude"].max())
        amplitudes = f"{low:+g}" if low == high else f"{low:+g} to {high:+g}"
        count = rect["duration"].nunique()
        lines.append(
            f"  rectangular: {len(rect)} shapes at {count} duration{'s' if count > 1 else ''} "
            f"({_span(rect['duration'].to_numpy(), 'ms', 1e3)}), amplitudes {amplitudes} N·m, "
            f"{_repeats(rect)}"
        )
    if len(general):
        sizes = general["torque"].map(lambda v: len(v or ())).to_numpy()
        example = "" if verbose else ", e.g."
        lines.append(
            f"  general (blends): {len(general)} shapes of {_span(sizes, 'samples')}, "
            f"{_repeats(general)}{example}"
        )
        if not verbose:
            for rec in general.head(2).itertuples(index=False):
                lines.append(f"    {labels[rec.shape_id]} (n = {rec.n})")
    return lines


def _shape_tables(t: pd.DataFrame, labels: Mapping[str, str]) -> list[str]:
    """The statistics of every shape: a table per kind and duration, then a blank line."""
    lines = []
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
    return lines


def _finding_lines(
    position_check: pd.DataFrame,
    warnings: Sequence[str],
    meta: Mapping[str, Any],
    labels: Mapping[str, str],
    verbose: bool,
) -> list[str]:
    """Xi, the initial-position check, the (first) warnings and the notes of the reading."""
    lines = [_readable(_format_xi(meta.get("xi", {})), labels)]
    lines.append(_format_check(position_check))
    shown_warnings = warnings if verbose else warnings[:5]
    for w in shown_warnings:
        lines.append(f"warning: {_readable(w, labels)}")
    if len(warnings) > len(shown_warnings):
        lines.append(
            f"... and {len(warnings) - len(shown_warnings)} more warnings (in the "
            "metadata, and with verbose)"
        )
    excluded = meta.get("excluded", {})
    for note in meta.get("notes") or []:
        if excluded.get("count") and str(note).endswith("were excluded"):
            continue  # said on the experiments line, with the first one
        lines.append(f"note: {note}")
    return lines


def _shape_label(torque: Sequence[float], period: float) -> str:
    """A general shape named by its samples: ``2 samples: 20, 8 N·m at 1 ms``."""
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


def _blend_labels(general: pd.DataFrame) -> dict[str, str]:
    """The label of each general shape, by its ``shape_id``."""
    return {
        rec.shape_id: _shape_label(rec.torque or (), rec.sample_period)
        for rec in general.itertuples(index=False)
    }


def _readable(text: str, labels: Mapping[str, str]) -> str:
    """``text`` with each general shape's ``torque:...`` id replaced by its label."""
    if "torque:" not in text:
        return text
    return re.sub(r"torque:[0-9a-f]+", lambda m: labels.get(m[0], m[0]), text)


def _span(values: np.ndarray, unit: str, scale: float = 1.0) -> str:
    """The distinct values (a few), or their range (many)."""
    values = np.unique(values) * scale
    if len(values) <= 6:
        return ", ".join(f"{v:g}" for v in values) + f" {unit}"
    return f"{values[0]:g} to {values[-1]:g} {unit}"


def _repeats(part: pd.DataFrame) -> str:
    """The repeats per shape: one count, or their range."""
    lo, hi = int(part["n"].min()), int(part["n"].max())
    return f"{lo} repeats each" if lo == hi else f"{lo} to {hi} repeats"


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
