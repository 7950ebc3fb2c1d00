"""The toolkit's figures: the paper's Fig. 1, 7a, 7b, 8 and 9 from the toolkit's own artefacts.

Response and design: :func:`centre_map` (the centre displacement Φ(A, τ) of eq. (2) as a heat map,
Fig. 1), :func:`node_curve` (a duration's centre curve with the design's nodes and the eq. (13)
model between them, Fig. 7a), :func:`margin_curve` (condition (10) against d, Fig. 7b; also
:meth:`toolkit.design.Design.plot`). :meth:`toolkit.response.Response.plot` draws Fig. 6.

A verification:

Every function draws with matplotlib's Agg backend (no pyplot, no display): into the Axes it is
given, or into a new figure, and returns the Axes (or the Figure for the multi-panel episode
figure). :func:`plot` picks one by name, as :meth:`toolkit.verify.Verification.plot` does.

- :func:`episodes_figure`: control action and displacement against time for the traced
  episodes, the pulse controller beside the PID baseline, like the paper's Fig. 8 and Fig. 9;
- :func:`pulses_histogram`: pulses to reach the deadzone, with ``max_pulses`` (Corollary 2.1);
- :func:`final_error_histogram`: final errors of the pulse controller and the PID;
- :func:`contraction_plot`: |e(n+1)| against |e(n)| for every cycle, with the line α|e(n)| of
  Theorem 2.1;
- :func:`margin_curve`: the design's margin curve, the left-hand side of condition (10) against
  the desired displacement (Fig. 7b), with the out-of-sample curve of ``toolkit certify``.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from toolkit.controller import ControllerTable
from toolkit.errors import UsageError
from toolkit.io import atomic_path

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from toolkit.response import Response
    from toolkit.verify import Verification

PULSE_COLOUR = "C0"
PID_COLOUR = "C3"
KINDS = ("episodes", "pulses", "final_error", "contraction", "margin")
"""The figures :func:`plot` draws, by name."""


def new_figure(width: float = 7.0, height: float = 3.6) -> Figure:
    """A figure on the Agg canvas, constrained layout [inches]."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _axes(ax: Axes | None, width: float = 7.0, height: float = 3.6) -> Axes:
    if ax is not None:
        return ax
    return new_figure(width, height).add_subplot(1, 1, 1)


def episodes_figure(verification: Verification, fig: Figure | None = None) -> Figure:
    """Control action and displacement against time for the traced episodes (Fig. 8 and 9).

    One column per traced episode: the torque [N·m] on top, the displacement from the start
    [counts] below, the pulse controller and the PID baseline on the same start and target, the
    target and the deadzone around it shaded.

    Parameters
    ----------
    verification : Verification
        The run (its ``traces``).
    fig : matplotlib Figure, optional
        Where to draw; a new figure when None.

    Returns
    -------
    matplotlib Figure
    """
    traces = verification.traces
    cols = max(len(traces), 1)
    if fig is None:
        fig = new_figure(4.2 * cols, 5.0)
    axes = fig.subplots(2, cols, squeeze=False, sharex="col")
    dz = verification.table.deadzone
    for c, tr in enumerate(traces):
        top, bottom = axes[0, c], axes[1, c]
        ts = tr.sample_period
        pulse_end = tr.pulse_position.size * ts
        # Show the pulse controller's episode and the PID until it stalls (or to its end).
        end = pulse_end
        if tr.pid_torque is not None and tr.pid_position is not None:
            pid_end = tr.pid_position.size * ts
            rest = tr.pid_rest_time
            shown = pid_end if rest is None or not np.isfinite(rest) else min(1.25 * rest, pid_end)
            end = max(end, shown)
        end = max(end, 10 * ts)
        d = tr.target - tr.start
        if tr.pid_torque is not None and tr.pid_position is not None:
            _hold(top, tr.pid_torque, ts, end, PID_COLOUR, 0.9, "PID")
            _hold(bottom, tr.pid_position - tr.start, ts, end, PID_COLOUR, 0.9, "PID")
        _hold(top, tr.pulse_torque, ts, end, PULSE_COLOUR, 1.1, "pulses")
        _hold(bottom, tr.pulse_position - tr.start, ts, end, PULSE_COLOUR, 1.3, "pulses")
        bottom.axhspan(d - dz - 0.5, d + dz + 0.5, color="0.9", zorder=0, label="deadzone")
        bottom.axhline(d, color="0.4", lw=0.8, ls="--", label=f"target {d:+d}")
        top.set_title(f"episode {tr.episode}: desired displacement {d:+d} counts", fontsize=9)
        top.set_ylabel("torque [N·m]")
        bottom.set_ylabel("displacement [counts]")
        bottom.set_xlabel("time [s]")
        bottom.set_xlim(0, end)
        top.legend(loc="upper right", fontsize=7)
        bottom.legend(loc="best", fontsize=7)
    if not traces:
        axes[0, 0].text(0.5, 0.5, "no traced episodes", ha="center", transform=axes[0, 0].transAxes)
    return fig


def _hold(
    ax: Axes, values: np.ndarray, ts: float, end: float, colour: str, lw: float, label: str
) -> None:
    """A sampled signal as a zero-order-hold staircase, its last value held until ``end``."""
    y = np.asarray(values, dtype=np.float64)
    if y.size == 0:
        return
    t = np.arange(y.size) * ts
    keep = t <= end
    t, y = np.append(t[keep], end), np.append(y[keep], y[keep][-1])
    ax.step(t, y, where="post", color=colour, lw=lw, label=label)


def pulses_histogram(verification: Verification, ax: Axes | None = None) -> Axes:
    """Pulses each episode needed to reach the deadzone, with ``max_pulses`` marked.

    Parameters
    ----------
    verification : Verification
        The run (its first runtime; the runtimes agree when the run passed).
    ax : matplotlib Axes, optional
        Where to draw.

    Returns
    -------
    matplotlib Axes
    """
    ax = _axes(ax)
    run = verification.runs[verification.primary]
    table = verification.table
    reach = []
    missed = 0
    for seq in run.errors:
        inside = np.flatnonzero(np.abs(np.asarray(seq)) <= table.deadzone)
        if inside.size:
            reach.append(int(inside[0]))
        else:
            missed += 1
    values = np.asarray(reach, dtype=np.int64)
    top = int(max(values.max() if values.size else 0, table.max_pulses)) + 1
    counts = np.bincount(values, minlength=top + 1) if values.size else np.zeros(top + 1)
    ax.bar(np.arange(counts.size), counts, color=PULSE_COLOUR, width=0.8, label="episodes")
    ax.axvline(
        table.max_pulses + 0.5,
        color="C3",
        ls="--",
        lw=1.0,
        label=f"max_pulses = {table.max_pulses} (Corollary 2.1)",
    )
    if missed:
        ax.text(
            0.98,
            0.7,
            f"{missed} episodes never reached the deadzone",
            ha="right",
            transform=ax.transAxes,
            fontsize=8,
        )
    ax.set_xlabel("pulses to reach the deadzone")
    ax.set_ylabel("episodes")
    ax.set_title(f"{run.name}: {len(run.errors)} episodes", fontsize=9)
    ax.set_xticks(np.arange(counts.size))
    ax.legend(loc="upper center", fontsize=8)
    return ax


def final_error_histogram(verification: Verification, ax: Axes | None = None) -> Axes:
    """Final errors of the pulse controller and of the PID baseline, one bar per count.

    Parameters
    ----------
    verification : Verification
        The run.
    ax : matplotlib Axes, optional
        Where to draw.

    Returns
    -------
    matplotlib Axes
    """
    ax = _axes(ax)
    run = verification.runs[verification.primary]
    dz = verification.table.deadzone
    series = [(f"pulse controller ({run.name})", run.final_errors, PULSE_COLOUR)]
    if verification.pid is not None:
        series.append(("PID baseline", verification.pid.final_errors, PID_COLOUR))
    lo = min(int(s.min()) for _, s, _ in series)
    hi = max(int(s.max()) for _, s, _ in series)
    edges = np.arange(lo, hi + 2) - 0.5
    ax.axvspan(-dz - 0.5, dz + 0.5, color="0.9", zorder=0, label=f"deadzone ±{dz}")
    for label, values, colour in series:
        ax.hist(values, bins=edges, histtype="stepfilled", alpha=0.55, color=colour, label=label)
    ax.set_xlabel("final error [counts]")
    ax.set_ylabel("episodes")
    ax.legend(loc="upper left", fontsize=8)
    return ax


def contraction_plot(verification: Verification, ax: Axes | None = None) -> Axes:
    """|e(n+1)| against |e(n)| for every pulse, with α|e(n)| (Theorem 2.1, eq. 8).

    Parameters
    ----------
    verification : Verification
        The run (its first runtime).
    ax : matplotlib Axes, optional
        Where to draw.

    Returns
    -------
    matplotlib Axes
    """
    ax = _axes(ax)
    run = verification.runs[verification.primary]
    table = verification.table
    before, after = [], []
    for seq, p in zip(run.errors, run.pulses, strict=True):
        a = np.abs(np.asarray(seq[: int(p) + 1]))
        before.append(a[:-1])
        after.append(a[1:])
    x = np.concatenate(before) if before else np.zeros(0)
    y = np.concatenate(after) if after else np.zeros(0)
    top = max(float(x.max()) if x.size else 1.0, table.deadzone + 1.0)
    ok = y < table.alpha * x
    ax.plot(x[ok], y[ok], ".", ms=3, color=PULSE_COLOUR, alpha=0.5, label="contracting")
    ax.plot(x[~ok], y[~ok], ".", ms=4, color="C3", alpha=0.8, label="not contracting")
    line = np.array([0.0, top])
    ax.plot(
        line,
        table.alpha * line,
        color="0.3",
        ls="--",
        lw=1.0,
        label=f"α|e(n)|, α = {table.alpha:g}",
    )
    ax.axhspan(0, table.deadzone + 0.5, color="0.9", zorder=0, label="deadzone")
    ax.set_xlabel("|e(n)| [counts]")
    ax.set_ylabel("|e(n+1)| [counts]")
    ax.set_xlim(0, top * 1.02)
    ax.set_ylim(0, max(float(y.max()) if y.size else 1.0, table.alpha * top) * 1.05)
    ax.legend(loc="upper left", fontsize=8)
    return ax


def margin_curve(table: ControllerTable, ax: Axes | None = None) -> Axes:
    """The left-hand side of condition (10) against the desired displacement (Fig. 7b).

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
    ax = _axes(ax)
    curves = [("design", table.certificate, "C0")]
    if table.out_of_sample is not None:
        curves.append(("out of sample (certify)", table.out_of_sample, "C2"))
    for label, cert, colour in curves:
        d = np.asarray(cert["displacement"], dtype=np.int64)
        lhs = np.array([np.nan if v is None else v for v in cert["lhs"]], dtype=np.float64)
        for k, side in enumerate((d < 0, d > 0)):
            ax.plot(d[side], lhs[side], color=colour, lw=1.1, label=label if k == 0 else None)
    ax.axhline(table.alpha, color="C3", ls="--", lw=1.0, label=f"α = {table.alpha:g}")
    ax.axvspan(-table.deadzone - 0.5, table.deadzone + 0.5, color="0.9", label="deadzone")
    d = np.asarray(table.certificate["displacement"], dtype=np.int64)
    lhs = np.array([np.nan if v is None else v for v in table.certificate["lhs"]], dtype=float)
    nodes = np.array([n["displacement"] for n in table.to_dict()["nodes"]], dtype=np.int64)
    on = (np.abs(nodes) <= table.range) & (np.abs(nodes) > table.deadzone)
    ax.plot(nodes[on], lhs[np.searchsorted(d, nodes[on])], "o", color="C1", ms=4, label="nodes")
    inside = np.abs(nodes) <= table.deadzone
    ax.plot(nodes[inside], np.zeros(int(inside.sum())), "o", mfc="none", color="C1", ms=4)
    ax.set_xlabel("desired displacement d [counts]")
    ax.set_ylabel("left-hand side of (10)")
    ax.set_xlim(-table.range - 1, table.range + 1)
    ax.set_ylim(0, max(1.0, table.alpha * 1.2))
    ax.legend(loc="upper right", fontsize=8)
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
    from toolkit.controller import pulse

    ax = _axes(ax)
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


def plot(verification: Verification, kind: str, ax: Axes | None = None) -> Any:
    """One figure of a verification by name (see :data:`KINDS`).

    Raises
    ------
    UsageError
        For an unknown kind.
    """
    if kind == "episodes":
        if ax is not None:
            raise UsageError("the episodes figure draws a grid of its own: call it without ax")
        return episodes_figure(verification)
    if kind == "pulses":
        return pulses_histogram(verification, ax)
    if kind == "final_error":
        return final_error_histogram(verification, ax)
    if kind == "contraction":
        return contraction_plot(verification, ax)
    if kind == "margin":
        return margin_curve(verification.table, ax)
    raise UsageError(f"unknown figure {kind!r} (known: {', '.join(KINDS)})")


SCALES = ("symlog", "linear")
"""Colour scales of :func:`centre_map`."""


def _response_table(response: Response | pd.DataFrame | str | os.PathLike[str]) -> pd.DataFrame:
    """The response table of a Response, a frame of one, or a ``response.parquet`` path."""
    if isinstance(response, pd.DataFrame):
        table = response
    elif hasattr(response, "table") and isinstance(response.table, pd.DataFrame):
        table = response.table
    elif isinstance(response, str | os.PathLike):
        from toolkit.response import read_response

        table = read_response(response).table
    else:
        raise UsageError(
            f"expected a Response, a response table or a path, not {type(response).__name__}"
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
    response: Response | pd.DataFrame | str | os.PathLike[str],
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
    response : Response, pandas.DataFrame or path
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
    """The pulse durations of a design's nodes, the zero pulse left out, ascending [s]."""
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
    response: Response | pd.DataFrame | str | os.PathLike[str],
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
    response : Response, pandas.DataFrame or path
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
