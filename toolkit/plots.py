"""Figures of the toolkit's artefacts: the paper's Fig. 1, 6, 7a and 7b from response and design.

- :func:`centre_map`: the centre displacement Φ(A, τ) of eq. (2) as a heat map (Fig. 1);
- :func:`response_curves`: centre, min and max against amplitude per duration, with the fits
  (Fig. 6; also :meth:`toolkit.response.Response.plot`);
- :func:`node_curve`: a duration's centre curve with the design's nodes and the eq. (13) model
  between them (Fig. 7a);
- :func:`margin_curve`: the left-hand side of condition (10) against the desired displacement
  (Fig. 7b; also :meth:`toolkit.design.Design.plot`), with the out-of-sample curve of
  ``toolkit certify``;
- :func:`pulse_map`: the pulses a controller table emits for every error.

The figures of a verification are in :mod:`toolkit.report`. Every function draws with
matplotlib's Agg backend (no pyplot, no display) into the Axes it is given, or into a new figure,
and returns the Axes. They take objects and frames, never files: read an artefact with its reader
(:func:`toolkit.response.read_response`, :func:`toolkit.controller.load_controller`) first.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import pandas as pd

from toolkit.controller import ControllerTable, pulse
from toolkit.errors import UsageError
from toolkit.io import atomic_path

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = [
    "SCALES",
    "HasTable",
    "axes",
    "centre_map",
    "margin_curve",
    "new_figure",
    "node_curve",
    "node_durations",
    "nodes_frame",
    "pulse_map",
    "response_curves",
    "save_png",
    "worst_text",
]


class HasTable(Protocol):
    """What the figures take of a :class:`toolkit.response.Response`: its ``table`` (the
    response module is not imported here, since ``Response.plot`` draws through this one).

    Attributes
    ----------
    table : pandas.DataFrame
        The response table: one row per pulse shape, with at least ``kind``, ``amplitude``
        [N·m], ``duration`` [s], ``centre``, ``min`` and ``max`` [counts].
    """

    table: pd.DataFrame


def new_figure(width: float = 7.0, height: float = 3.6) -> Figure:
    """A figure on the Agg canvas, constrained layout.

    Parameters
    ----------
    width : float
        Width [in].
    height : float
        Height [in].

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def axes(ax: Axes | None = None, width: float = 7.0, height: float = 3.6) -> Axes:
    """``ax``, or the Axes of a new Agg figure when None [inches].

    Parameters
    ----------
    ax : matplotlib.axes.Axes, optional
        Where to draw.
    width : float
        Width of a new figure [in].
    height : float
        Height of a new figure [in].

    Returns
    -------
    matplotlib.axes.Axes
    """
    if ax is not None:
        return ax
    return new_figure(width, height).add_subplot(1, 1, 1)


def _lhs(cert: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """A certificate's displacements [counts] and left-hand sides of (10), NaN where unmeasured."""
    d = np.asarray(cert["displacement"], dtype=np.int64)
    lhs = np.array([np.nan if v is None else v for v in cert["lhs"]], dtype=np.float64)
    return d, lhs


def _runs(d: np.ndarray) -> list[tuple[int, int]]:
    """The runs of consecutive integers in ascending ``d``, as (first, last)."""
    if not len(d):
        return []
    cut = np.flatnonzero(np.diff(d) != 1) + 1
    return [(int(r[0]), int(r[-1])) for r in np.split(d, cut)]


def _apart(value: float, threshold: float) -> tuple[str, str]:
    """``value`` and ``threshold`` with the fewest decimals (three at least) that tell them apart:
    0.4996 against 0.5 is "0.4996" and "0.5000", not "0.500" twice."""
    for k in range(3, 9):
        a, b = f"{value:.{k}f}", f"{threshold:.{k}f}"
        if a != b:
            return a, f"{threshold:g}"
    return f"{value:.3f}", f"{threshold:g}"


def worst_text(cert: dict[str, Any], alpha: float, deadzone: int) -> tuple[str, bool | None]:
    """Pass or fail of condition (10) in one line: the worst left-hand side against α, and where.

    Parameters
    ----------
    cert : dict
        A certificate of a controller table (``certificate`` or ``out_of_sample``): its
        ``displacement`` [counts] and ``lhs``, and ``worst`` and ``worst_displacement`` when it
        states them.
    alpha : float
        Convergence rate α of condition (10).
    deadzone : int
        The deadzone outside which (10) must hold, when the certificate states none [counts].

    Returns
    -------
    text : str
        "worst 0.436 < α 0.5 at d = −3 counts", "worst 0.520 ≥ α 0.5 at d = 4 counts: fails", or
        "no left-hand side measured outside the deadzone".
    passed : bool or None
        Whether the worst is below α; None when nothing outside the deadzone was measured.
    """
    worst, at = cert.get("worst"), cert.get("worst_displacement")
    if worst is None or at is None:
        d, lhs = _lhs(cert)
        dz = int(cert.get("deadzone", deadzone))
        outside = (np.abs(d) > dz) & ~np.isnan(lhs)
        if not outside.any():
            return "no left-hand side measured outside the deadzone", None
        i = int(np.flatnonzero(outside)[np.argmax(lhs[outside])])
        worst, at = float(lhs[i]), int(d[i])
    worst, at = float(worst), int(at)
    shown, limit = _apart(worst, alpha)
    where = f"at d = {at:d} counts".replace("-", "\N{MINUS SIGN}")
    own = cert.get("deadzone")
    if own is not None and int(own) != deadzone:
        where += f" (outside its deadzone ±{int(own)})"
    if worst < alpha:
        return f"worst {shown} < α {limit} {where}", True
    return f"worst {shown} ≥ α {limit} {where}: fails", False


def margin_curve(table: ControllerTable, ax: Axes | None = None) -> Axes:
    """The left-hand side of condition (10) against the desired displacement (Fig. 7b).

    The left-hand side bounds the contraction of one pulse, |e(n+1)| / |e(n)|; the figure writes
    the verdict on itself: the worst value outside the deadzone against α, and the d where it is
    reached (marked ×), for the design and, when certified, for the out-of-sample curve, in red
    with "fails" where the worst is not below α. The d outside the deadzone whose pulse has no
    measured bound (a given table's blends that no experiment measured) are hatched.

    Parameters
    ----------
    table : ControllerTable
        The table: its design-time certificate, and its out-of-sample one when certified.
    ax : matplotlib Axes, optional
        Where to draw.

    Returns
    -------
    matplotlib Axes
    """
    ax = axes(ax)
    curves = [("design", table.certificate, "C0")]
    if table.out_of_sample is not None:
        curves.append(("out of sample (certify)", table.out_of_sample, "C2"))
    verdicts = []
    for label, cert, colour in curves:
        d, lhs = _lhs(cert)
        for k, side in enumerate((d < 0, d > 0)):
            ax.plot(d[side], lhs[side], color=colour, lw=1.1, label=label if k == 0 else None)
        text, passed = worst_text(cert, table.alpha, table.deadzone)
        verdicts.append((f"{label}: {text}", passed))
        at = cert.get("worst_displacement")
        if passed is not None and at is not None and cert.get("worst") is not None:
            ax.plot([at], [cert["worst"]], "x", color="C3" if not passed else colour, ms=7, mew=1.5)
    ax.axhline(table.alpha, color="C3", ls="--", lw=1.0, label=f"α = {table.alpha:g}")
    ax.axvspan(-table.deadzone - 0.5, table.deadzone + 0.5, color="0.9", label="deadzone")
    d, lhs = _lhs(table.certificate)
    for k, (lo, hi) in enumerate(_runs(d[np.isnan(lhs) & (np.abs(d) > table.deadzone)])):
        ax.axvspan(lo - 0.5, hi + 0.5, facecolor="none", edgecolor="0.55", hatch="///", lw=0,
                   label="not measured: no bound" if k == 0 else None)  # fmt: skip
    nodes = np.array([n["displacement"] for n in table.to_dict()["nodes"]], dtype=np.int64)
    on = (np.abs(nodes) <= table.range) & (np.abs(nodes) > table.deadzone)
    ax.plot(nodes[on], lhs[np.searchsorted(d, nodes[on])], "o", color="C1", ms=4, label="nodes")
    inside = np.abs(nodes) <= table.deadzone
    ax.plot(nodes[inside], np.zeros(int(inside.sum())), "o", mfc="none", color="C1", ms=4)
    for i, (text, passed) in enumerate(verdicts):
        ax.text(
            0.01,
            0.98 - 0.075 * i,
            text,
            transform=ax.transAxes,
            ha="left",
            va="top",
            fontsize=8,
            color="C3" if passed is False else "0.1",
            fontweight="bold" if passed is False else "normal",
            bbox={"facecolor": "white", "edgecolor": "none", "alpha": 0.85, "pad": 1.5},
        )
    ax.set_xlabel("desired displacement d [counts]")
    ax.set_ylabel("contraction per pulse\n(bound on |error after| / |error before|)")
    ax.set_title("margin of condition (10): converges where below α (paper's Fig. 7b)", fontsize=10)
    ax.set_xlim(-table.range - 1, table.range + 1)
    ax.set_ylim(0, max(1.0, table.alpha * 1.2))
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0.0)
    return ax


def pulse_map(table: ControllerTable, ax: Axes | None = None, *, margin: int = 10) -> Axes:
    """The controller's pulses as an image: torque [N·m] against the error and the sample.

    Every column is the pulse the reference runtime emits for one integer error (eq. 13: the
    blend of the two bracketing nodes' samples, zero inside the deadzone), from −(range + margin)
    to range + margin counts; rows are the samples, one per sample period.

    Parameters
    ----------
    table : ControllerTable
        The controller table.
    ax : matplotlib Axes, optional
        Where to draw.
    margin : int
        Errors beyond the range shown on each side [counts].

    Returns
    -------
    matplotlib Axes
    """
    ax = axes(ax)
    errors = np.arange(-table.range - margin, table.range + margin + 1)
    image = np.zeros((table.capacity, errors.size))
    for k, e in enumerate(errors):
        samples = pulse(table, int(e))
        image[: samples.size, k] = samples
    limit = float(np.max(np.abs(image))) or 1.0
    ms = table.sample_period * 1e3
    mesh = ax.imshow(
        image,
        aspect="auto",
        origin="lower",
        cmap="RdBu_r",
        vmin=-limit,
        vmax=limit,
        extent=(errors[0] - 0.5, errors[-1] + 0.5, 0, table.capacity * ms),
        interpolation="nearest",
    )
    ax.figure.colorbar(mesh, ax=ax, label="torque [N·m]")
    for n in table.to_dict()["nodes"]:
        ax.axvline(n["displacement"], color="0.3", lw=0.6, ls=":")
    ax.set_xlabel("error = desired − measured [counts] (dotted: nodes)")
    ax.set_ylabel("time in the pulse [ms]")
    ax.set_title(f"pulses of the controller (deadzone ±{table.deadzone} counts)")
    return ax


SCALES = ("symlog", "linear")
"""Colour scales of :func:`centre_map`."""


def _response_table(response: HasTable | pd.DataFrame) -> pd.DataFrame:
    """The response table of a Response, or a frame of one."""
    if isinstance(response, pd.DataFrame):
        table = response
    elif hasattr(response, "table") and isinstance(response.table, pd.DataFrame):
        table = response.table
    else:
        raise UsageError(
            f"expected a Response or a response table (read a file with "
            f"toolkit.response.read_response), not {type(response).__name__}"
        )
    missing = [
        c for c in ("kind", "amplitude", "duration", "centre", "min", "max") if c not in table
    ]
    if missing:
        raise UsageError(f"not a response table: no column {', '.join(missing)}")
    return table


def _edges(values: np.ndarray, outer: tuple[float, float] | None = None) -> np.ndarray:
    """Cell edges around sorted centres: the midpoints between them, and at each end half the
    neighbouring gap, or ``outer`` where the end value is the extreme that ``outer`` pads."""
    if values.size == 1:
        first, last = values[0] - 0.5, values[0] + 0.5
        mid = np.zeros(0)
    else:
        mid = (values[1:] + values[:-1]) / 2.0
        first, last = 2 * values[0] - mid[0], 2 * values[-1] - mid[-1]
    if outer is not None:
        first, last = min(first, outer[0]), max(last, outer[1])
    return np.concatenate(([first], mid, [last]))


def centre_map(
    response: HasTable | pd.DataFrame,
    ax: Axes | None = None,
    *,
    scale: str = "symlog",
    colorbar: bool = True,
) -> Axes:
    """Centre displacement over pulse amplitude and duration, a heat map like the paper's Fig. 1.

    One cell per measured rectangular pulse shape, coloured by its centre displacement Δθ_ctr
    (``centre``), the function Φ(A, τ) of eq. (2). Each duration is a row of cells; a row's
    amplitudes need not match the other rows' (a fine campaign adds amplitudes to some
    durations), each cell reaching halfway to its neighbours. General (torque-sample) shapes are
    not drawn.

    Parameters
    ----------
    response : Response or pandas.DataFrame
        The response table (``toolkit ingest`` output).
    ax : matplotlib.axes.Axes, optional
        Where to draw; a new Agg figure otherwise.
    scale : {"symlog", "linear"}
        Colour scale: ``symlog`` (linear within ±1 count, logarithmic beyond) shows the few-count
        displacements the pulse controller finishes with beside the hundred-count ones.
    colorbar : bool
        Add a colour bar labelled in counts.

    Returns
    -------
    matplotlib.axes.Axes
    """
    from matplotlib.colors import Normalize, SymLogNorm

    if scale not in SCALES:
        raise UsageError(f"scale must be one of {', '.join(SCALES)}, not {scale!r}")
    table = _response_table(response)
    rect = table[table["kind"] == "rectangular"]
    if rect.empty:
        raise UsageError("the response table has no rectangular pulse shapes to map")
    if ax is None:
        ax = new_figure(7.0, 4.2).add_subplot(1, 1, 1)
    centre = rect["centre"].to_numpy(dtype=np.float64)
    reach = max(float(np.nanmax(np.abs(centre))), 1.0)
    norm: Normalize = (
        SymLogNorm(linthresh=1.0, linscale=0.5, vmin=-reach, vmax=reach, base=10)
        if scale == "symlog"
        else Normalize(vmin=-reach, vmax=reach)
    )
    durations = np.sort(rect["duration"].unique())
    y_edges = _edges(durations * 1e3)
    rows = [rect[rect["duration"] == tau].sort_values("amplitude") for tau in durations]
    amplitudes = [row["amplitude"].to_numpy(dtype=np.float64) for row in rows]
    # Rows that reach the extreme amplitudes end on one common edge, padded like the coarsest row.
    low = min(float(a[0]) for a in amplitudes)
    high = max(float(a[-1]) for a in amplitudes)
    pad = max(float(e[1] - e[0]) for e in (_edges(a) for a in amplitudes)) / 2.0
    mesh = None
    for i, (row, amplitude) in enumerate(zip(rows, amplitudes, strict=True)):
        values = row["centre"].to_numpy(dtype=np.float64)[None, :]
        outer = (
            low - pad if amplitude[0] == low else np.inf,
            high + pad if amplitude[-1] == high else -np.inf,
        )
        mesh = ax.pcolormesh(
            _edges(amplitude, outer),
            y_edges[i : i + 2],
            values,
            cmap="RdBu_r",
            norm=norm,
            shading="flat",
            rasterized=True,
        )
    ax.set_xlabel("pulse amplitude A [N·m]")
    ax.set_ylabel("pulse duration τ [ms]")
    ax.set_title("centre displacement Δθ_ctr = Φ(A, τ), eq. (2)")
    ax.set_ylim(y_edges[0], y_edges[-1])
    if colorbar and mesh is not None:
        bar = ax.figure.colorbar(mesh, ax=ax)
        bar.set_label("Δθ_ctr [counts]")
    return ax


def nodes_frame(design: Any) -> pd.DataFrame:
    """The interpolation nodes of a design, sorted by displacement.

    Parameters
    ----------
    design : Design, ControllerTable, Certified or pandas.DataFrame
        Anything holding nodes: a :class:`toolkit.design.Design` (``.nodes``), a
        :class:`toolkit.controller.ControllerTable` (``.nodes_frame()``), a
        :class:`toolkit.certify.Certified` (``.table``), or a frame with the columns
        ``displacement`` [counts], ``amplitude`` [N·m] and ``duration`` [s].

    Returns
    -------
    pandas.DataFrame
        ``node``, ``displacement`` [counts], ``amplitude`` [N·m] (NaN for a node that is not a
        rectangular pulse), ``duration`` [s].
    """
    if isinstance(design, pd.DataFrame):
        frame = design
    elif isinstance(getattr(design, "nodes", None), pd.DataFrame):
        frame = design.nodes
    elif hasattr(design, "nodes_frame"):
        frame = design.nodes_frame()
    elif hasattr(getattr(design, "table", None), "nodes_frame"):
        frame = design.table.nodes_frame()
    else:
        raise UsageError(f"expected a design or a controller table, not {type(design).__name__}")
    missing = [c for c in ("displacement", "amplitude", "duration") if c not in frame]
    if missing:
        raise UsageError(f"the nodes have no column {', '.join(missing)}")
    out = frame.sort_values("displacement", kind="stable").reset_index(drop=True)
    out = out.assign(
        amplitude=pd.to_numeric(out["amplitude"], errors="coerce").astype(np.float64),
        duration=pd.to_numeric(out["duration"], errors="coerce").astype(np.float64),
    )
    if "node" not in out:
        out.insert(0, "node", np.arange(1, len(out) + 1))
    return out[["node", "displacement", "amplitude", "duration"]]


def node_durations(design: Any) -> list[float]:
    """The pulse durations of a design's nodes, the zero pulse left out, ascending [s].

    Parameters
    ----------
    design : Design, ControllerTable, Certified or pandas.DataFrame
        The nodes (see :func:`nodes_frame`).

    Returns
    -------
    list of float
        The distinct positive durations [s].
    """
    nodes = nodes_frame(design)
    tau = nodes["duration"].dropna().to_numpy(dtype=np.float64)
    return [float(t) for t in np.unique(tau[tau > 0])]


def _on_curve(nodes: pd.DataFrame, duration: float) -> np.ndarray:
    """Nodes that lie on the rectangular-pulse curve of ``duration``: its own, and the zero pulse
    (amplitude 0 is a point of every duration's curve)."""
    amp = nodes["amplitude"].to_numpy(dtype=np.float64)
    tau = nodes["duration"].to_numpy(dtype=np.float64)
    zero = (nodes["displacement"].to_numpy() == 0) & ((amp == 0) | (tau == 0))
    return (np.isclose(tau, duration, rtol=0, atol=1e-9) & ~np.isnan(amp)) | zero


def node_curve(
    response: HasTable | pd.DataFrame,
    design: Any,
    duration: float,
    ax: Axes | None = None,
) -> Axes:
    """One duration's centre curve, the design's nodes on it and the fuzzy-logic model (Fig. 7a).

    Draws, against the pulse amplitude A: the measured centre displacement Δθ_ctr of every
    rectangular pulse of ``duration`` (solid) with the band from its min to its max (the random
    displacement of eq. (3)); the interpolation nodes (Δθ_j, Q_j) of the design that are pulses of
    this duration, and the zero pulse (circles, numbered as in the design's table); and, dashed,
    the fuzzy-logic model between neighbouring nodes that both lie on this curve: there the Sugeno
    blend of eq. (13) emits a rectangular pulse of this duration whose amplitude is linear in the
    desired displacement, so the model is the straight line joining the two nodes. Segments that
    join nodes of different durations emit two-level pulses that are not on this curve, and are
    not drawn.

    Parameters
    ----------
    response : Response or pandas.DataFrame
        The response table the design was made from.
    design : Design, ControllerTable, Certified or pandas.DataFrame
        The nodes (see :func:`nodes_frame`).
    duration : float
        Pulse duration τ of the curve [s].
    ax : matplotlib.axes.Axes, optional
        Where to draw; a new Agg figure otherwise.

    Returns
    -------
    matplotlib.axes.Axes
    """
    table = _response_table(response)
    tau = float(duration)
    rect = table[table["kind"] == "rectangular"]
    curve = rect[np.isclose(rect["duration"], tau, rtol=0, atol=1e-9)].sort_values("amplitude")
    if curve.empty:
        have = ", ".join(f"{t * 1e3:g}" for t in sorted(rect["duration"].unique()))
        raise UsageError(
            f"no rectangular pulses of duration {tau * 1e3:g} ms in the response table "
            f"(durations: {have} ms)"
        )
    nodes = nodes_frame(design)
    on = _on_curve(nodes, tau)
    if ax is None:
        ax = new_figure(6.0, 4.0).add_subplot(1, 1, 1)
    a = curve["amplitude"].to_numpy(dtype=np.float64)
    ax.fill_between(
        a,
        curve["min"].to_numpy(dtype=np.float64),
        curve["max"].to_numpy(dtype=np.float64),
        color="C0",
        alpha=0.2,
        lw=0,
        label="min..max of the repeats",
    )
    ax.plot(a, curve["centre"], "-", color="C0", lw=1.4, label="centre Δθ_ctr (measured)")
    labelled = False
    for j in range(len(nodes) - 1):
        if on[j] and on[j + 1]:
            ax.plot(
                nodes["amplitude"].iloc[j : j + 2].fillna(0.0),
                nodes["displacement"].iloc[j : j + 2],
                "--",
                color="C1",
                lw=1.4,
                label=None if labelled else "fuzzy-logic model, eq. (13)",
            )
            labelled = True
    mine = nodes[on]
    ax.plot(
        mine["amplitude"].fillna(0.0),
        mine["displacement"],
        "o",
        mfc="none",
        mec="C3",
        mew=1.5,
        ms=7,
        label="interpolation nodes",
    )
    for rec in mine.itertuples(index=False):
        ax.annotate(
            str(rec.node),
            (0.0 if np.isnan(rec.amplitude) else rec.amplitude, rec.displacement),
            textcoords="offset points",
            xytext=(5, 5),
            fontsize=8,
            color="C3",
        )
    ax.axhline(0.0, color="0.8", lw=0.5, zorder=0)
    ax.set_xlabel("pulse amplitude A [N·m]")
    ax.set_ylabel("displacement Δθ [counts]")
    ax.set_title(f"τ = {tau * 1e3:g} ms")
    ax.legend(fontsize="small")
    return ax


def response_curves(
    response: HasTable | pd.DataFrame,
    durations: Sequence[float] | None = None,
    ax: Axes | None = None,
) -> Axes:
    """Centre, min and max (and the fits) against amplitude, a colour per duration (Fig. 6).

    Parameters
    ----------
    response : Response or pandas.DataFrame
        The response table (``toolkit ingest`` output).
    durations : sequence of float, optional
        Durations to draw [s]; all rectangular durations by default.
    ax : matplotlib.axes.Axes, optional
        Where to draw; a new Agg figure otherwise (never through pyplot).

    Returns
    -------
    matplotlib.axes.Axes
    """
    table = _response_table(response)
    if ax is None:
        ax = new_figure(7.0, 4.5).add_subplot(1, 1, 1)
    t = table[table["kind"] == "rectangular"]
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


def save_png(figure: Figure | Axes, path: str | os.PathLike[str], *, dpi: int = 110) -> None:
    """Write a figure as PNG, atomically and byte-reproducibly (no software or date metadata).

    Parameters
    ----------
    figure : matplotlib.figure.Figure or matplotlib.axes.Axes
        The figure, or an Axes of it.
    path : path-like
        The PNG file to write.
    dpi : int
        Resolution [dots per inch].
    """
    fig = figure if hasattr(figure, "savefig") else figure.figure
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi, metadata={"Software": None})
