"""A controller table from given nodes: a hand design (the paper's Table 2) held to the data.

The paper picks its interpolation nodes by hand and checks condition (10) by eye (Fig. 7b). To
hold such a design against a computed one on the same data, :func:`given_nodes` builds the
controller table of a given node list and computes its certificate exactly as for a computed
design: every integer d in range, the pulse the reference runtime emits for it (eq. 13), its
displacement bounds looked up in the response table, and the left-hand side of (10)
(:func:`toolkit.design.recheck`). Nothing is chosen: where (10) fails, or where the emitted pulse
was never measured (a blend of two node pulses of different durations), the certificate says so
(:attr:`GivenTable.failures`, :attr:`GivenTable.unmeasured`), and ``toolkit certify`` then checks
the table on fresh experiments of its emitted pulses (``toolkit plan --validate``).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from toolkit._checks import (
    MAX_PULSE_SAMPLES,
    check_alpha,
    check_count,
    check_deadzone,
    check_positive,
)
from toolkit.condition import worst
from toolkit.controller import ControllerTable, TableDocument, float32_list
from toolkit.design.document import (
    NOT_CERTIFIED,
    MarginPlot,
    controller_document,
    nodes_text,
    pulse_period_rule,
    pulse_period_warning,
    recheck,
)
from toolkit.design.model import BLEND_TOLERANCE, response_model
from toolkit.errors import DataError
from toolkit.io import input_error, one_line

__all__ = ["NODE_COLUMNS", "GivenTable", "given_nodes", "read_nodes"]


class GivenTable(MarginPlot, TableDocument):
    """The controller table of given nodes and its certificate on a response table.

    Attributes
    ----------
    table : ControllerTable
        The controller table (``controller.json``); its certificate's objective is ``given``.
    nodes : pandas.DataFrame
        node, displacement [counts], amplitude [N·m], duration [s], samples, lower, upper
        [counts] (the node pulse's bounds on the data), shape_id.
    certificate : pandas.DataFrame
        :func:`toolkit.design.recheck`: displacement d [counts], lhs (NaN inside the deadzone,
        inf where the emitted pulse is unmeasured), lower, upper [counts], amplitude [N·m],
        duration [s], evidence.
    """

    def __init__(
        self, table: ControllerTable, nodes: pd.DataFrame, certificate: pd.DataFrame
    ) -> None:
        self.table = table
        self.nodes = nodes
        self.certificate = certificate

    @property
    def unmeasured(self) -> list[int]:
        """Errors outside the deadzone whose emitted pulse the response table does not hold
        [counts]."""
        c = self.certificate
        return [int(d) for d in c["displacement"][np.isinf(c["lhs"].to_numpy())]]

    @property
    def failures(self) -> list[int]:
        """Errors outside the deadzone where (10) fails on the data, lhs >= alpha, the
        unmeasured ones included [counts]."""
        c = self.certificate
        lhs = c["lhs"].to_numpy(dtype=np.float64)
        return [int(d) for d in c["displacement"][~np.isnan(lhs) & (lhs >= self.table.alpha)]]

    @property
    def worst(self) -> float:
        """Largest measured left-hand side of (10) outside the deadzone [-]."""
        lhs = self.certificate["lhs"].to_numpy(dtype=np.float64)
        known = lhs[np.isfinite(lhs)]
        return float(known.max()) if known.size else float("nan")

    def table_text(self) -> str:
        """The nodes as text, like the paper's Table 2 (durations in ms)."""
        return nodes_text(self.nodes)

    def summary(self) -> str:
        """One paragraph: nodes, deadzone, max_pulses, where (10) holds and where not; then a
        warning line for a pulse period given that no settling time could check."""
        t = self.table
        unmeasured = set(self.unmeasured)
        broken = [d for d in self.failures if d not in unmeasured]
        text = (
            f"{NOT_CERTIFIED}: {len(self.nodes)} given nodes at alpha {t.alpha:g}, range "
            f"{t.range}: deadzone "
            f"{t.deadzone} counts, max_pulses {t.max_pulses}, worst measured left-hand side of "
            f"(10) {self.worst:.4f} ({t.statistics} statistics)"
        )
        if broken:
            text += f"; (10) fails at {len(broken)} d ({_spans(broken)})"
        if self.unmeasured:
            text += (
                f"; {len(self.unmeasured)} emitted pulses never measured ({_spans(self.unmeasured)}"
                "): measure them with toolkit plan --validate, then toolkit certify"
            )
        text += "" if broken or self.unmeasured else "; (10) holds at every d"
        warning = pulse_period_warning(t.to_dict()["pulse_period_rule"], t.pulse_period)
        return text if warning is None else f"{text}\n{warning}"


def _check_fits(longest: float, pulse_period: float) -> None:
    """Refuse a node pulse of ``longest`` [s] longer than the pulse period [s]."""
    if longest > pulse_period + 1e-12:
        raise DataError(
            f"the longest node pulse, {longest:g} s, does not fit in the pulse period "
            f"{pulse_period:g} s"
        )


def _spans(values: Sequence[int]) -> str:
    """``-21..-14, 9..33`` for a sorted list of integers."""
    out: list[str] = []
    start = prev = values[0]
    for v in [*values[1:], None]:
        if v is not None and v == prev + 1:
            prev = v
            continue
        out.append(str(start) if start == prev else f"{start}..{prev}")
        if v is not None:
            start = prev = v
    return ", ".join(out)


def given_nodes(
    response: Any,
    nodes: Sequence[tuple[float, float, int]],
    *,
    alpha: float = 0.5,
    range: int = 128,
    deadzone: int = 4,
    statistics: str = "raw",
    between: str = "linear",
    pulse_period: float | None = None,
    sample_period: float | None = None,
) -> GivenTable:
    """The controller table of given rectangular nodes, certified on a response table.

    Parameters
    ----------
    response : path, DataFrame or pyarrow Table
        The response table (``toolkit ingest`` output) the certificate is computed on.
    nodes : sequence of (amplitude, duration, displacement)
        The non-zero nodes: amplitude [N·m], duration [s] (a whole number of sample periods),
        displacement Δθ_j [counts], as the paper's Table 2 lists them; the zero node is added.
    alpha : float
        Convergence rate α of condition (10) [-].
    range : int
        Θ*, the largest error the table serves [counts].
    deadzone : int
        Δo: no pulse for |error| <= deadzone [counts].
    statistics : {"raw", "inflated", "fitted"}
        Displacement bounds of the certificate (raw extremes by default, as the paper's Fig. 7b).
    between : {"linear", "hull"}
        Bounds of a rectangular pulse between measured amplitudes.
    pulse_period : float, optional
        Time between pulses [s]; by default from the longest settling time, as ``design``.
    sample_period : float, optional
        Control sample period [s]; by default from the response table.

    Returns
    -------
    GivenTable

    Raises
    ------
    DataError
        A duration that is not a whole number of sample periods, two nodes at one displacement,
        a node pulse the response table does not hold, or one longer than the pulse period.
    UsageError
        A bad alpha, range, deadzone or option.
    """
    alpha = check_alpha(alpha)
    range = check_count(range, "range", minimum=1)
    deadzone = check_count(check_deadzone(deadzone, range), "deadzone")  # "auto" refused
    given_period = check_positive(pulse_period, "pulse_period", "s")
    model = response_model(
        response,
        range=range,
        statistics=statistics,
        between=between,
        sample_period=sample_period,
        durations=None,
        max_amplitude=None,
        amplitude_step=None,
        blend_tolerance=BLEND_TOLERANCE,
    )
    period = model.period
    rows: list[dict[str, Any]] = [
        {"displacement": 0, "amplitude": 0.0, "duration": 0.0, "samples": 0, "shape_id": None}
    ]
    for amplitude, duration, displacement in nodes:
        samples = round(duration / period)
        if samples > MAX_PULSE_SAMPLES:  # before a pulse of them is built
            raise DataError(
                f"node {displacement}: duration {duration:g} s is {samples:.6g} sample periods "
                f"of {period:g} s, beyond the {MAX_PULSE_SAMPLES} samples a pulse may last "
                "(MAX_PULSE_SAMPLES)"
            )
        if samples < 1 or abs(samples * period - duration) > 1e-9 * period:
            raise DataError(
                f"node {displacement}: duration {duration:g} s is not a whole number of sample "
                f"periods ({period:g} s)"
            )
        amp32 = float(np.float32(amplitude))
        bounds = model.pulse_bounds(np.full(samples, amp32, dtype=np.float32))
        if bounds is None:
            raise DataError(
                f"node {displacement} ({amplitude:g} N·m, {duration * 1e3:g} ms) is not in the "
                "response table"
            )
        rows.append(
            {
                "displacement": int(displacement),
                "amplitude": amp32,
                "duration": round(samples * period, 12),
                "samples": samples,
                "shape_id": bounds.evidence,
                "lower": bounds.lower,
                "upper": bounds.upper,
            }
        )
    rows.sort(key=lambda r: r["displacement"])
    rows[[r["displacement"] for r in rows].index(0)].update(lower=0.0, upper=0.0)
    shown = [r["displacement"] for r in rows]
    if len(set(shown)) != len(shown):
        raise DataError(f"two nodes at one displacement: {shown}")
    nodes_doc = [
        {
            "displacement": r["displacement"],
            "amplitude": r["amplitude"],
            "duration": r["duration"],
            "torque": float32_list(np.full(r["samples"], r["amplitude"], dtype=np.float32)),
            "shape_id": r["shape_id"],
            "lower": r["lower"],
            "upper": r["upper"],
        }
        for r in rows
    ]
    longest = max(r["samples"] for r in rows) * period
    if given_period is not None:  # a node pulse longer than the period is said first
        _check_fits(longest, given_period)
    pp, rule = pulse_period_rule(model, given_period, [])
    _check_fits(longest, pp)
    span = [*np.arange(-range, range + 1).tolist()]
    empty: list[None] = [None] * len(span)
    doc = controller_document(
        model,
        alpha=alpha,
        range=range,
        deadzone=deadzone,
        pulse_period=pp,
        rule=rule,
        nodes=nodes_doc,
        certificate={
            "statistics": model.statistics,
            "between": model.between,
            "alpha": alpha,
            "deadzone": deadzone,
            "displacement": span,
            **{k: empty for k in ("lhs", "lower", "upper", "amplitude", "duration", "evidence")},
            "worst": None,
            "worst_displacement": None,
            "objective": {"name": "given"},
        },
        options={
            "nodes": [[float(a), float(t), int(d)] for a, t, d in nodes],
            "alpha": alpha,
            "range": range,
            "deadzone": deadzone,
            "statistics": statistics,
            "between": between,
            "pulse_period": given_period,
            "sample_period": sample_period,
        },
    )

    frame = recheck(ControllerTable(doc), model)
    cert = doc["certificate"]
    known = np.isfinite(frame["lhs"].to_numpy(dtype=np.float64))

    def column(name: str) -> list[Any]:
        values = frame[name].tolist()
        return [v if k and v == v else None for v, k in zip(values, known, strict=True)]

    cert["lhs"], cert["lower"], cert["upper"] = column("lhs"), column("lower"), column("upper")
    cert["amplitude"], cert["duration"] = column("amplitude"), column("duration")
    cert["evidence"] = [
        e if k and isinstance(e, str) else None
        for e, k in zip(frame["evidence"], known, strict=True)
    ]
    cert["worst"], worst_d = worst(cert["lhs"], span)
    cert["worst_displacement"] = None if worst_d is None else int(worst_d)
    table = ControllerTable(doc)
    nodes_frame = pd.DataFrame(rows)
    nodes_frame["shape_id"] = pd.Series([r["shape_id"] for r in rows], dtype=object)
    nodes_frame.insert(0, "node", np.arange(1, len(rows) + 1))
    return GivenTable(table, nodes_frame, frame)


NODE_COLUMNS = ("amplitude", "duration", "displacement")
"""Columns of a node file: amplitude [N·m], duration [s], displacement [counts]."""


def read_nodes(path: str | os.PathLike[str]) -> list[tuple[float, float, int]]:
    """Read a node file: CSV with the columns of :data:`NODE_COLUMNS`, one non-zero node a row.

    Parameters
    ----------
    path : path-like
        The CSV file (``amplitude,duration,displacement``, durations in seconds).

    Returns
    -------
    list of (amplitude, duration, displacement)
        Amplitude [N·m], duration [s], displacement [counts].

    Raises
    ------
    MissingFileError
        The file does not exist.
    DataError
        Not CSV, a column missing, or a cell that is not a finite number (the displacement an
        integer), naming the file, column and row.
    """
    file = str(path)
    if not Path(path).is_file():
        raise input_error(file, "node file")
    try:
        frame = pd.read_csv(path, dtype=str, keep_default_na=False)
    except (ValueError, UnicodeDecodeError, pd.errors.ParserError) as err:
        raise DataError(f"not a CSV node file ({one_line(err)})", file=file) from None
    frame.columns = [str(c).strip() for c in frame.columns]
    for column in NODE_COLUMNS:
        if column not in frame.columns:
            raise DataError(
                f"missing (a node file has the columns {', '.join(NODE_COLUMNS)})",
                file=file,
                column=column,
            )
    if frame.empty:
        raise DataError("no nodes", file=file)
    out = []
    for row, record in enumerate(frame[list(NODE_COLUMNS)].itertuples(index=False)):
        values = []
        for column, text in zip(NODE_COLUMNS, record, strict=True):
            try:
                value = float(text)
            except ValueError:
                value = math.nan
            if not math.isfinite(value) or (column == "displacement" and value != int(value)):
                kind = "an integer count" if column == "displacement" else "a finite number"
                raise DataError(f"{text!r} is not {kind}", file=file, column=column, row=row)
            values.append(value)
        out.append((values[0], values[1], int(values[2])))
    return out
