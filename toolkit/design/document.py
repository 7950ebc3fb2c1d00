"""The controller document of a design, computed or given: what both write the same way.

The pulse period rule, the provenance digest of the response metadata, the re-check of condition
(10) through the reference runtime (:func:`recheck`) and the nodes as text like the paper's Table 2.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from toolkit._version import __version__
from toolkit.condition import lhs_bounds, max_pulses
from toolkit.controller import SCHEMA_VERSION, ControllerTable
from toolkit.design.model import ResponseModel
from toolkit.errors import DataError, UsageError
from toolkit.evidence import measured_limits, nodes_sha256

__all__ = [
    "PULSE_PERIOD_STEP",
    "MarginPlot",
    "controller_document",
    "metadata_digest",
    "nodes_text",
    "pulse_period_rule",
    "pulse_period_warning",
    "recheck",
]

PULSE_PERIOD_STEP = 0.01
"""Rounding step of the pulse period derived from the settling times [s]."""


def pulse_period_rule(
    model: ResponseModel, given: float | None, rows: Sequence[int]
) -> tuple[float, dict[str, Any]]:
    """The pulse period and its rule: the longest settling time rounded up, or as given.

    A pulse period given is held against the longest settling time: shorter, the next pulse
    would start while the joint still moves, outside the model of condition (10) (each pulse
    from rest), and it is refused. Without settling times (a log without trajectories) it cannot
    be checked, and the rule says so (``checked``: false; :func:`pulse_period_warning`).

    Parameters
    ----------
    model : ResponseModel
        The response model: the settling times of its rectangular pulses.
    given : float or None
        The pulse period asked for [s]; None derives it.
    rows : sequence of int
        Rows of the general (blend) pulses the design uses, whose settling times count too.

    Returns
    -------
    (float, dict)
        The pulse period [s] and the ``pulse_period_rule`` document: ``source`` (``given`` or
        ``settling_time``), the longest settling time [s] (None where none was measured), the
        rounding step :data:`PULSE_PERIOD_STEP` [s] (None for a period given) and ``checked``
        (whether a period given was held against a settling time).

    Raises
    ------
    UsageError
        No settling times and no pulse period given; a pulse period given shorter than the
        longest settling time.
    DataError
        A settling time beyond any pulse period.
    """
    t = model.settling_time(rows)
    if t is None:
        if given is not None:
            return given, {
                "source": "given",
                "longest_settling_time": None,
                "step": None,
                "checked": False,
            }
        raise UsageError(
            f"{model.data.file}: no settling_time in the response table; give "
            "--pulse-period (pulse_period=, the time between pulses [s])"
        )
    step = PULSE_PERIOD_STEP
    if not math.isfinite(t / step):  # ~1e306 s: no pulse period (math.ceil(inf) raised)
        raise DataError(
            f"settling time {t:g} s is beyond any pulse period (a joint at rest after a pulse "
            "within seconds): check the settling times of the log",
            file=model.data.file,
            column="settling_time",
        )
    period = max(round(math.ceil(t / step - 1e-9) * step, 12), step)
    if given is not None:
        if given < t:
            raise UsageError(
                f"--pulse-period {given:g} s is shorter than the longest settling time of the "
                f"pulses the design emits, {t:g} s: the next pulse would start before the joint "
                "is at rest, outside the model of condition (10) (every pulse from rest); give "
                f"--pulse-period {t:g} or more, or leave it out ({period:g} s: the longest "
                f"settling time rounded up to {step:g} s)"
            )
        return given, {"source": "given", "longest_settling_time": t, "step": None, "checked": True}
    return period, {"source": "settling_time", "longest_settling_time": t, "step": step}


def pulse_period_warning(rule: Mapping[str, Any], pulse_period: float) -> str | None:
    """The warning of a pulse period given that nothing could check (:func:`pulse_period_rule`).

    Parameters
    ----------
    rule : mapping
        The table's ``pulse_period_rule``.
    pulse_period : float
        The table's pulse period [s].

    Returns
    -------
    str or None
        ``warning: pulse period 0.02 s given and not checked: ...``; None when it was checked,
        or derived from the settling times.
    """
    if rule.get("source") != "given" or rule.get("checked", True):
        return None
    return (
        f"warning: pulse period {pulse_period:g} s given and not checked: the response table "
        "has no settling times (the log has no trajectories), so nothing shows the joint at rest "
        "before the next pulse; log the position records (trajectories) to check it"
    )


def metadata_digest(meta: dict[str, Any] | None) -> dict[str, Any] | None:
    """The parts of the response metadata a controller's provenance keeps: the schema version,
    the input files (names, rows, hashes), the centre rule, the bounds' coverage and confidence,
    the matching tolerances and the number of experiments (not the long rule texts, fits,
    checks or exclusion lists).

    Parameters
    ----------
    meta : dict or None
        The response table's ``toolkit.response`` metadata.

    Returns
    -------
    dict or None
        The digest; None without metadata.
    """
    if meta is None:
        return None
    out: dict[str, Any] = {}
    for key in ("schema_version", "files", "matching", "experiments"):
        if key in meta:
            out[key] = meta[key]
    if isinstance(meta.get("centre"), dict) and "rule" in meta["centre"]:
        out["centre"] = {"rule": meta["centre"]["rule"]}
    if isinstance(meta.get("bounds"), dict):
        b = meta["bounds"]
        out["bounds"] = {
            k: b[k] for k in ("coverage", "confidence", "window", "computed") if k in b
        }
    return out


def recheck(table: ControllerTable, model: ResponseModel) -> pd.DataFrame:
    """Condition (10) for every integer d in range, from the emitted pulses of a table.

    Independent of the graph: each pulse comes from the reference runtime
    (:func:`toolkit.controller.pulse`) and is looked up in the response table as a sample vector
    (:meth:`ResponseModel.pulse_bounds`).

    Parameters
    ----------
    table : ControllerTable
        The controller table: its nodes, deadzone and range.
    model : ResponseModel
        The response model the pulses are looked up in (the design's statistics and
        ``between`` rule).

    Returns
    -------
    pandas.DataFrame
        displacement d [counts], lhs (left-hand side of (10); NaN inside the deadzone, inf when
        the pulse is unknown), lower, upper [counts], amplitude [N·m] (NaN for two-level
        pulses), duration [s], evidence (shape id measured exactly as emitted, or None).
    """
    rows = []
    for d in range(-table.range, table.range + 1):
        if abs(d) <= table.deadzone:
            rows.append((d, np.nan, np.nan, np.nan, np.nan, np.nan, None))
            continue
        pb = model.pulse_bounds(table.pulse(d))
        if pb is None:
            rows.append((d, np.inf, np.nan, np.nan, np.nan, np.nan, None))
            continue
        lhs = float(lhs_bounds(pb.lower, pb.upper, d))
        amp = np.nan if pb.amplitude is None else pb.amplitude
        rows.append((d, lhs, pb.lower, pb.upper, amp, pb.duration, pb.evidence))
    return pd.DataFrame(
        rows,
        columns=["displacement", "lhs", "lower", "upper", "amplitude", "duration", "evidence"],
    )


def nodes_text(nodes: pd.DataFrame) -> str:
    """Nodes as text, like the paper's Table 2 (durations in ms).

    Parameters
    ----------
    nodes : pandas.DataFrame
        node, displacement [counts], amplitude [N·m], duration [s].

    Returns
    -------
    str
        Four lines: node, Δθ, A and τ.
    """
    f = nodes
    cells = [
        ["Node"] + [str(n) for n in f["node"]],
        ["Δθ [counts]"] + [str(int(d)) for d in f["displacement"]],
        ["A [N·m]"] + [f"{a:g}" for a in f["amplitude"]],
        ["τ [ms]"] + [f"{t * 1000:g}" for t in f["duration"]],
    ]
    widths = [max(len(r[i]) for r in cells) for i in range(len(cells[0]))]
    lines = [
        "  ".join(
            c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(r, widths, strict=True))
        )
        for r in cells
    ]
    return "\n".join(lines)


def controller_document(
    model: ResponseModel,
    *,
    alpha: float,
    range: int,
    deadzone: int,
    pulse_period: float,
    rule: dict[str, Any],
    nodes: list[dict[str, Any]],
    certificate: dict[str, Any],
    options: dict[str, Any],
) -> dict[str, Any]:
    """The controller document (``controller.json``) of a design on a response model.

    Parameters
    ----------
    model : ResponseModel
        The model the design was computed on: sample period, statistics, provenance.
    alpha : float
        Convergence rate α of condition (10) [-].
    range : int
        Θ* [counts].
    deadzone : int
        Δo [counts].
    pulse_period : float
        Time between pulses [s].
    rule : dict
        How the pulse period was found (:func:`pulse_period_rule`).
    nodes : list of dict
        The node documents, ascending in displacement.
    certificate : dict
        The certificate document.
    options : dict
        The design options, as given.

    Returns
    -------
    dict
        The document; ``max_pulses`` from Corollary 2.1.
    """
    certificate = {
        **certificate,
        "nodes_sha256": nodes_sha256(nodes),
        "measured": measured_pulses(model),
    }
    return {
        "schema_version": SCHEMA_VERSION,
        "alpha": alpha,
        "range": range,
        "deadzone": deadzone,
        "max_pulses": max_pulses(alpha, deadzone, range),
        "sample_period": model.period,
        "pulse_period": pulse_period,
        "pulse_period_rule": rule,
        "statistics": model.statistics,
        "nodes": nodes,
        "certificate": certificate,
        "provenance": {
            "input_sha256": model.data.sha256,
            "input": model.data.source,
            "toolkit_version": __version__,
            "options": options,
            "response_metadata": metadata_digest(model.data.metadata),
        },
    }


NOT_CERTIFIED = "Design only — not certified"
"""How a design's summary starts: nothing has checked it on fresh experiments yet (``toolkit
certify`` does; ``toolkit export`` of it needs ``--uncertified``)."""


def measured_pulses(model: ResponseModel) -> dict[str, float]:
    """The strongest and the longest pulse of the response table (``certificate.measured``).

    Parameters
    ----------
    model : ResponseModel
        The model of the design: its response table and sample period [s].

    Returns
    -------
    dict
        ``torque`` [N·m] and ``duration`` [s] (:func:`toolkit.evidence.measured_limits`).
    """
    df = model.data.table
    rect = (df["kind"] == "rectangular").to_numpy()
    amplitudes = df["amplitude"].to_numpy(dtype=np.float64, na_value=np.nan)[rect].tolist()
    durations = df["duration"].to_numpy(dtype=np.float64, na_value=np.nan)[rect].tolist()
    if "torque" in df.columns:
        for samples in df.loc[~rect, "torque"]:
            if samples is None or (isinstance(samples, float) and math.isnan(samples)):
                continue
            values = np.asarray(samples, dtype=np.float64)
            amplitudes.append(float(np.max(np.abs(values))) if values.size else 0.0)
            durations.append(values.size * model.period)
    return measured_limits(np.asarray(amplitudes), np.asarray(durations))


class MarginPlot:
    """The margin curve of a design's table (``self.table``), computed or given."""

    table: ControllerTable

    def plot(self, ax: Any = None) -> Any:
        """The margin curve like the paper's Fig. 7b: (10) against d, the α line, the nodes.

        Parameters
        ----------
        ax : matplotlib Axes, optional
            Where to draw; a new Agg figure when None.

        Returns
        -------
        matplotlib Axes
        """
        from toolkit.plots import margin_curve

        return margin_curve(self.table, ax)

    def save_plot(self, path: str | os.PathLike[str]) -> None:
        """Write the margin curve as PNG, atomically and without a timestamp.

        Parameters
        ----------
        path : path-like
            The PNG file to write (120 dots per inch).
        """
        from toolkit.plots import save_png

        save_png(self.plot(), path, dpi=120)
