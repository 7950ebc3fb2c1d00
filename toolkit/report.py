"""The verification report: its figures, an HTML page with them as PNG, and a JSON summary.

The figures of a :class:`toolkit.verify.Verification` (each into a given Axes or a new Agg figure;
:func:`plot` picks one by name, as :meth:`toolkit.verify.Verification.plot` does):

- :func:`episodes_figure`: control action and displacement against time for the traced
  episodes, the pulse controller beside the PID baseline, like the paper's Fig. 8 and Fig. 9;
- :func:`pulses_histogram`: pulses to reach the deadzone, with ``max_pulses`` (Corollary 2.1);
- :func:`final_error_histogram`: final errors of the pulse controller and the PID;
- :func:`contraction_plot`: |e(n+1)| against |e(n)| for every cycle, with the line α|e(n)| of
  Theorem 2.1;
- ``margin``: the design's margin curve (:func:`toolkit.plots.margin_curve`).

``write_report(verification, DIR)`` writes, atomically (the folder appears complete or not at
all):

- ``index.html``: the verdict, and per runtime its success rate beside the threshold; the
  figures per runtime, the agreement between runtimes, the PID baseline, the rigs, the figures
  below, and the controller table: its provenance and its nodes (like the paper's Table 2). One
  column at most 70em wide, which fits a 1280 px window and a 390 px phone: tables scroll
  sideways in their own box when they are wider, images scale down to the column, and words
  never break (only a digest or a path, in ``<code>``, wraps) (:data:`STYLE`);
- ``episodes.png`` (control action and displacement against time, like Fig. 8 and 9),
  ``pulses.png`` (pulses to reach the deadzone, with ``max_pulses``), ``final_error.png``
  (pulse controller and PID), ``contraction.png`` (Theorem 2.1, measured), ``margin.png`` (the
  design's margin curve, condition (10));
- ``summary.json``: :meth:`toolkit.verify.Verification.to_json`.

Deterministic: the same verification gives byte-identical files (no timestamps; PNGs without
the ``Software`` text chunk, fixed size and resolution; JSON with sorted keys).
"""

from __future__ import annotations

import html
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from toolkit import plots
from toolkit.controller import ControllerTable
from toolkit.errors import UsageError
from toolkit.io import atomic_directory, check_output_folder
from toolkit.verify.episodes import settling_pulses

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = [
    "DPI",
    "FIGURES",
    "KINDS",
    "PEERS_FIGURE",
    "PID_COLOUR",
    "PULSE_COLOUR",
    "STYLE",
    "contraction_plot",
    "episodes_figure",
    "final_error_histogram",
    "html_page",
    "peers_figure",
    "plot",
    "pulses_histogram",
    "save_png",
    "write_report",
]

PULSE_COLOUR = "C0"
"""Colour of the pulse controller in every figure."""
PID_COLOUR = "C3"
"""Colour of the PID baseline in every figure."""
KINDS = ("episodes", "pulses", "final_error", "contraction", "margin")
"""The figures :func:`plot` draws, by name."""

DPI = 110
"""Resolution of the PNG figures [dots per inch]."""

FIGURES = (
    (
        "episodes.png",
        "Control action and displacement against time (like the paper's Fig. 8 and "
        "9): the pulse controller and the PID baseline on the same start and target.",
    ),
    (
        "pulses.png",
        "Pulses each episode needed to reach the deadzone, against max_pulses of Corollary 2.1.",
    ),
    ("final_error.png", "Final errors of the pulse controller and of the PID baseline."),
    (
        "contraction.png",
        "Theorem 2.1 measured: |e(n+1)| against |e(n)| for every pulse, with the line α|e(n)|.",
    ),
    (
        "margin.png",
        "The design's margin curve: the left-hand side of condition (10) for every "
        "desired displacement, below α outside the deadzone.",
    ),
)
"""The report's PNG files and their captions."""

PEERS_FIGURE = ("peers.png", "The table beside its baselines on the same episodes: the "
                "fraction of episodes ending within each final |error|, and the pulses each needed "
                "to settle inside the deadzone.")  # fmt: skip
"""The PNG of a run with peer controllers (``verify --baseline``), and its caption."""


class Verification(Protocol):
    """What the report reads of a :class:`toolkit.verify.Verification` (whose ``plot`` and
    ``write_report`` draw through this module, so it is not imported here)."""

    table: ControllerTable
    traces: Sequence[Any]
    runs: Mapping[str, Any]
    pid: Any
    peers: Mapping[str, Any]
    rig: Any

    @property
    def primary(self) -> str: ...

    @property
    def passed(self) -> bool: ...

    @property
    def agreed(self) -> bool: ...

    def to_dict(self) -> dict[str, Any]: ...

    def to_json(self) -> str: ...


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
        fig = plots.new_figure(4.2 * cols, 5.0)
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
    ax = plots.axes(ax)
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
    ax = plots.axes(ax)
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


def peers_figure(verification: Verification, fig: Figure | None = None) -> Figure:
    """The table beside its baselines on the same episodes: the fraction of episodes with a
    final |error| of at most x [counts] (left), and that settled inside the deadzone within n
    pulses (right; the PID has no pulses).

    Parameters
    ----------
    verification : Verification
        The run, with its PID and peers.
    fig : matplotlib Figure, optional
        Where to draw; a new figure when None.
    """
    if fig is None:
        fig = plots.new_figure(9.0, 3.6)
    left, right = fig.subplots(1, 2)
    v = verification
    run, dz = v.runs[v.primary], v.table.deadzone
    reach = settling_pulses(run.errors, dz).astype(float)
    reach[reach < 0] = np.nan  # never inside the deadzone
    series = [(f"table ({run.name})", run.final_errors, reach, PULSE_COLOUR)]
    if v.pid is not None:
        series.append(("PID", v.pid.final_errors, None, PID_COLOUR))
    for colour, p in zip(("C1", "C2", "C4"), v.peers.values(), strict=False):  # C0, C3 taken
        shown = np.where(np.isfinite(p.settle_time), p.pulses, np.nan)
        series.append((p.name, p.final_errors, shown.astype(float), colour))
    for label, final, settle, colour in series:
        e = np.sort(np.abs(final))
        left.step(e, np.arange(1, e.size + 1) / e.size, where="post", color=colour, label=label)
        if settle is not None:
            n = np.sort(settle[np.isfinite(settle)])
            right.step(n, np.arange(1, n.size + 1) / settle.size, where="post", color=colour)
    left.axvline(dz, color="0.5", linestyle=":", label=f"deadzone {dz}")
    left.set(xlabel="final |error| [counts]", ylabel="fraction of episodes")
    left.legend(loc="lower right", fontsize=8)
    right.axvline(v.table.max_pulses, color="0.5", linestyle=":")
    right.set(xlabel="pulses to settle inside the deadzone", ylabel="fraction of episodes")
    return fig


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
    ax = plots.axes(ax)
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


def plot(verification: Verification, kind: str, ax: Axes | None = None) -> Any:
    """One figure of a verification by name (see :data:`KINDS`).

    Parameters
    ----------
    verification : Verification
        The run.
    kind : {"episodes", "pulses", "final_error", "contraction", "margin"}
        The figure: :func:`episodes_figure`, :func:`pulses_histogram`,
        :func:`final_error_histogram`, :func:`contraction_plot`, or the design's margin curve
        (:func:`toolkit.plots.margin_curve`).
    ax : matplotlib Axes, optional
        Where to draw; a new figure when None. Not for ``episodes``, which draws a grid of its
        own.

    Returns
    -------
    matplotlib Figure or Axes
        The Figure for ``episodes``, the Axes otherwise.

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
        return plots.margin_curve(verification.table, ax)
    raise UsageError(f"unknown figure {kind!r} (known: {', '.join(KINDS)})")


def save_png(fig: Figure, path: str | os.PathLike[str]) -> None:
    """Write a figure as a PNG at the report's resolution (:func:`toolkit.plots.save_png`).

    Parameters
    ----------
    fig : matplotlib Figure
        The figure (an Axes of it is accepted too).
    path : path-like
        The PNG file to write, atomically, at :data:`DPI`.
    """
    plots.save_png(fig, path, dpi=DPI)


def _figure(verification: Verification, name: str) -> Figure:
    if name == "episodes.png":
        return episodes_figure(verification)
    if name == PEERS_FIGURE[0]:
        return peers_figure(verification)
    kind = name.removesuffix(".png")
    ax = plot(verification, kind)
    return ax.figure


class _Html(str):
    """Text that is already HTML: :func:`_cell` writes it as it is."""


def _cell(value: Any) -> str:
    if value is None:
        return "–"
    if isinstance(value, _Html):
        return str(value)
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.4g}"
    return html.escape(str(value))


def _table(header: Sequence[str], rows: Sequence[Sequence[Any]], *, kind: str = "") -> str:
    """A table in a box of its own that scrolls sideways when the table is wider than the page."""
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "\n".join(
        "<tr>" + "".join(f"<td>{_cell(v)}</td>" for v in row) + "</tr>" for row in rows
    )
    attr = f' class="{kind}"' if kind else ""
    return f'<div class="scroll">\n<table{attr}>\n<tr>{head}</tr>\n{body}\n</table>\n</div>'


def _fields(rows: Sequence[tuple[str, Any]]) -> str:
    """A two-column table of named values, the names as row headers."""
    body = "\n".join(f"<tr><th>{html.escape(k)}</th><td>{_cell(v)}</td></tr>" for k, v in rows)
    return f'<div class="scroll">\n<table class="fields">\n{body}\n</table>\n</div>'


def _mean_p95_max(figures: Mapping[str, Any]) -> str:
    """Mean / p95 / max of a figure (a time [s], pulses, an error [counts]) as one cell."""
    return " / ".join(_cell(figures[k]) for k in ("mean", "p95", "max"))


def _percent(value: float | None) -> str:
    return "–" if value is None else f"{value:.2%}"


def _percents(value: float | None, threshold: float) -> tuple[str, str]:
    """A rate and its threshold as "99.5 %", with the fewest decimals (one at least) that tell
    them apart: 98.96 % against 99 % is "98.96 %" and "99.00 %", not "99.0 %" twice."""
    if value is None:
        return "–", f"{threshold * 100:.1f} %"
    for k in range(1, 5):
        a, b = f"{value * 100:.{k}f} %", f"{threshold * 100:.{k}f} %"
        if a != b or value == threshold:
            return a, b
    return a, b


def _verdict(passed: bool) -> str:
    word = "PASSED" if passed else "FAILED"
    return f'<strong class="{word.lower()}">{word}</strong>'


def _nodes(table: ControllerTable) -> list[list[Any]]:
    """The rows of the node table: node, Δθ [counts], A [N·m] ("–" for a pulse that is not
    rectangular), τ [ms]."""
    rows = []
    for rec in table.nodes_frame().itertuples(index=False):
        amplitude = None if rec.amplitude is None or np.isnan(rec.amplitude) else rec.amplitude
        if rec.duration is None or np.isnan(rec.duration):
            tau = rec.samples * table.sample_period
        else:
            tau = float(rec.duration)
        rows.append(
            [
                int(rec.node),
                int(rec.displacement),
                "–" if amplitude is None else f"{float(amplitude):.5g}",
                f"{tau * 1e3:.6g}",
            ]
        )
    return rows


STYLE = (
    "*,*::before,*::after{box-sizing:border-box}"
    "body{font-family:sans-serif;max-width:70em;margin:2em auto;padding:0 1em;line-height:1.4}"
    ".scroll{max-width:100%;overflow-x:auto;margin:1em 0}"
    "table{border-collapse:collapse}"
    "td,th{border:1px solid #bbb;padding:0.25em 0.6em;text-align:right;overflow-wrap:normal}"
    "th{background:#eee}td:first-child{text-align:left}"
    "table.fields th{text-align:left}table.fields td{text-align:left}"
    "code{overflow-wrap:anywhere}"
    ".passed{color:#060}.failed{color:#a00}"
    "figure{margin:1em 0;max-width:100%}img{max-width:100%;height:auto}"
)
"""The page's CSS: one column at most 70em wide, which fits a 1280 px window and a 390 px phone
without sideways scrolling of the page. Words never break: a table cell wraps between words only,
so a table too wide for the column scrolls sideways in its own box (``.scroll``) instead of
squeezing its cells; only ``<code>`` (a sha256, a path) may wrap anywhere, when it is longer than
the column. Images scale down to the column."""


def html_page(verification: Verification) -> str:
    """The report's ``index.html``.

    Parameters
    ----------
    verification : Verification
        The run: its summary (:meth:`toolkit.verify.Verification.to_dict`), verdict, rig and
        first runtime.

    Returns
    -------
    str
        The page, UTF-8 text ending in a newline; it links the PNG figures of :data:`FIGURES`
        and ``summary.json`` beside it.
    """
    v = verification
    data = v.to_dict()
    table = data["table"]
    settings = data["settings"]
    need = float(settings["min_success"])
    parts = [
        *_page_start(),
        _verdict_paragraph(v.passed, _failures(v, data, need), table["max_pulses"], need),
        '<ul class="results">',
        *_results(v, data, need),
        "</ul>",
        _setup_paragraph(v.rig.name, settings, table),
        *_runtime_figures(data),
        *_agreement(data, v.primary),
    ]
    if data["pid"] is not None:
        parts += _pid_baseline(data, v.primary)
    if settings["perturb"]:
        parts += _rig_uncertainty(data)
    if data.get("like_for_like"):
        parts += _like_for_like(data)
    parts += _figure_gallery(_figures(v))
    parts += _controller_table(table, v.table)
    parts += [
        '<p>Every figure of this page is in <a href="summary.json">summary.json</a>.</p>',
        "</body>",
        "</html>",
    ]
    return "\n".join(parts) + "\n"


def _page_start() -> list[str]:
    """The lines of the page up to its title: the head, with :data:`STYLE`, and the heading."""
    return [
        "<!DOCTYPE html>",
        '<html lang="en">',
        "<head>",
        '<meta charset="utf-8">',
        "<title>toolkit verify: closed-loop verification</title>",
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<style>{STYLE}</style>",
        "</head>",
        "<body>",
        "<h1>Closed-loop verification of the pulse controller</h1>",
    ]


def _failures(v: Verification, data: Mapping[str, Any], need: float) -> list[str]:
    """Why the verification failed, one phrase per reason (none when it passed), from its
    summary ``data`` and the success rate ``need`` each runtime must reach [-]."""
    low = [n for n, f in data["runtimes"].items() if (f["success_rate"] or 0.0) < need]
    why = []
    if low:
        why.append(f"success below the threshold for {', '.join(low)}")
    if not v.agreed:
        why.append("the runtimes disagree")
    return why


def _verdict_paragraph(passed: bool, why: Sequence[str], max_pulses: int, need: float) -> str:
    """The verdict in a sentence: the reasons ``why`` it failed (:func:`_failures`), or that
    every runtime reached the deadzone within ``max_pulses`` pulses [-] in a fraction ``need``
    [-] of its episodes."""
    verdict = "PASSED" if passed else "FAILED"
    return (
        f'<p class="verdict {verdict.lower()}"><strong>{verdict}</strong>: '
        + (
            "; ".join(why)
            if why
            else "every runtime reached the deadzone within max_pulses = "
            f"{max_pulses} pulses (Corollary 2.1) in at least "
            f"{_percents(need, need)[1]} of its episodes, and the runtimes agree"
        )
        + ".</p>"
    )


def _results(v: Verification, data: Mapping[str, Any], need: float) -> list[str]:
    """The list items of the results, each with its verdict: every runtime's success rate
    beside the threshold ``need`` [-], and the agreement between runtimes."""
    results = []
    for name, f in data["runtimes"].items():
        rate = f["success_rate"]
        shown, limit = _percents(rate, need)
        results.append(
            f"<li><code>{html.escape(name)}</code>: success {shown} (threshold {limit}): "
            f"{_verdict(rate is not None and rate >= need)}</li>"
        )
    agreement = "every runtime emits the reference's pulses"
    agreement = agreement if v.agreed else "the runtimes emit different pulses"
    results.append(f"<li>agreement: {agreement}: {_verdict(v.agreed)}</li>")
    return results


def _setup_paragraph(rig: str, settings: Mapping[str, Any], table: Mapping[str, Any]) -> str:
    """What was run: the episodes, the rigs, the targets, the seed, and what counts as success
    (from the summary's ``settings`` and ``table``, on the rig named ``rig``)."""
    return (
        f"<p>{settings['episodes']} episodes per runtime on rig "
        f"<code>{html.escape(rig)}</code>"
        + (
            f", perturbed within ±{settings['perturb']:g} on {settings['rigs']} rigs"
            if settings["perturb"]
            else ""
        )
        + f"; targets within ±{settings['targets']} counts of a random start; seed "
        f"{settings['seed']}. Each episode applies one pulse per pulse period "
        f"({table['pulse_period']:g} s) and ends inside the deadzone (±{table['deadzone']} "
        f"counts) or after {settings['max_episode_pulses']} pulses. Success: inside the "
        f"deadzone within max_pulses = {table['max_pulses']} pulses (Corollary 2.1).</p>"
    )


def _runtime_figures(data: Mapping[str, Any]) -> list[str]:
    """The section of the figures per runtime: success, pulses, contraction, time, error."""
    rows = []
    for name, f in data["runtimes"].items():
        c = f["contraction"]
        rows.append(
            [
                name,
                f["episodes"],
                _percent(f["success_rate"]),
                _percent(f["reached_rate"]),
                _mean_p95_max(f["pulses"]),
                f["max_pulses"],
                f["corollary_exceeded"],
                f"{_percent(c['fraction'])} of {c['cycles']}",
                _mean_p95_max(f["time_to_position"]),
                _mean_p95_max(f["final_error"]),
            ]
        )
    header = [
        "runtime",
        "episodes",
        "success",
        f"reached (≤ {data['settings']['max_episode_pulses']})",
        "pulses mean / p95 / max",
        "max_pulses",
        "over Corollary 2.1",
        "contraction |e(n+1)| < α|e(n)|",
        "time to position mean / p95 / max [s]",
        "final |e| mean / p95 / max [counts]",
    ]
    return ["<h2>Figures per runtime</h2>", _table(header, rows)]


def _agreement(data: Mapping[str, Any], primary: str) -> list[str]:
    """The section of the agreement between runtimes: the episodes that differ from the first
    runtime's, ``primary``, and the errors where a pulse differs from the reference's."""
    rows = []
    for name, f in data["runtimes"].items():
        if name == "reference":
            source = "toolkit.controller.pulse"
        else:
            export = f["export"]
            source = (
                _Html(f"<code>{html.escape(str(export))}</code>")
                if export
                else "a temporary export of the table"
            )
        rows.append(
            [
                name,
                f["description"],
                source,
                f"{f['agreement']['differing_episodes']} of {f['episodes']}",
                f"{f['agreement']['static_mismatches']} of {f['agreement']['static_checked']}",
            ]
        )
    return [
        "<h2>Agreement between runtimes</h2>",
        f"<p>Episodes whose pulse sequence differs from the first runtime "
        f"(<code>{html.escape(primary)}</code>) on the same seeds, and errors (every integer "
        "around the range and the int32 extremes) where the runtime's pulse differs from the "
        "reference bit for bit.</p>",
        _table(
            ["runtime", "code run", "export", "differing episodes", "differing errors"],
            rows,
        ),
    ]


def _pid_baseline(data: Mapping[str, Any], primary: str) -> list[str]:
    """The section of the PID baseline: its gains, its errors beside those of the pulse
    controller on the runtime ``primary``, its gain search and the ratio of the errors."""
    pid = data["pid"]
    return [
        "<h2>Conventional baseline: PID</h2>",
        _pid_gains(pid),
        _pid_comparison(pid, data["runtimes"][primary], primary),
        "<p>The gain search, on tuning episodes of its own "
        f"({html.escape(pid['search']['objective'])}):</p>",
        _pid_search(pid["search"]),
        f"<p>The PID's final error is {_cell(pid['ratio_to_pulse']['mean'])}× the pulse "
        f"controller's on the mean and {_cell(pid['ratio_to_pulse']['p95'])}× on the 95th "
        "percentile (denominators at least one count).</p>",
    ]


def _like_for_like(data: Mapping[str, Any]) -> list[str]:
    """The section of every controller by the same figures (the summary's ``like_for_like``),
    with the peers' searched parameters."""
    rows = []
    for name, f in data["like_for_like"].items():
        fe, pu, tt = f["final_error"], f["pulses"] or {}, f["time_to_settle"]
        params = data["peers"].get(name, {}).get("parameters", {})
        rows.append(
            [
                {"table": "table", "pid": "PID"}.get(name, name),
                ", ".join(f"{k} {v:.3g}" for k, v in params.items()) or "–",
                f["success_rate"],
                *(fe[k] for k in ("median", "p95", "max")),
                *(pu.get(k) for k in ("median", "p95", "max")),
                *(tt[k] for k in ("median", "p95", "max")),
                f["limit_cycles"],
                f["overshoots"],
            ]
        )
    header = "controller,parameters,success,final |e| median,p95,max [counts],pulses median,p95"
    header += ",max,settle median,p95,max [s],limit cycles,overshoots"
    return [
        "<h2>Beside the baselines</h2><p>Every controller on the same rigs, starts and targets, "
        "with the table's pulse period and torque limit, each baseline tuned on the nominal rig "
        "by the PID's search budget, in episodes as long as the PID's. Success: inside the "
        "deadzone within max_pulses pulse periods.</p>",
        _table(header.split(","), rows),
    ]


def _pid_gains(pid: Mapping[str, Any]) -> str:
    """The PID's rule, gains, sample period and episode length in a paragraph, and whether its
    torque can break static friction near the target (from the summary's ``pid``)."""
    gains = pid["gains"]
    return (
        f"<p>{html.escape(gains['rule'])}. Kp {gains['kp']:.4g} N·m/rad, "
        f"Ki {gains['ki']:.4g} N·m/(rad·s), Kd {gains['kd']:.4g} N·m·s/rad, "
        f"integral limit {gains['integral_limit']:g} N·m, at the sample period "
        f"{gains['sample_period']:g} s; {pid['duration']:g} s per episode, the pulse "
        "controller's budget (max_pulses × pulse period) unless given. "
        + (
            f"Proportional torque and integral limit cannot break static friction within "
            f"{pid['stall_band']:.1f} counts of the target.</p>"
            if pid["stall_band"] > 0
            else "Nothing caps its torque below the static friction.</p>"
        )
    )


def _pid_comparison(pid: Mapping[str, Any], pulse: Mapping[str, Any], primary: str) -> str:
    """The final errors [counts] and times to position [s] of the pulse controller on the
    runtime ``primary`` (its figures ``pulse``) and of the PID, as a table."""
    mine, fe = pulse["final_error"], pid["final_error"]
    return _table(
        [
            "controller",
            "final |e| mean",
            "p95",
            "max",
            "within the deadzone",
            "time to position mean / p95 / max [s]",
        ],
        [
            [
                f"pulse ({primary})",
                mine["mean"],
                mine["p95"],
                mine["max"],
                _percent(mine["within_deadzone"]),
                _mean_p95_max(pulse["time_to_position"]),
            ],
            [
                "PID",
                fe["mean"],
                fe["p95"],
                fe["max"],
                _percent(fe["within_deadzone"]),
                _mean_p95_max(pid["time_to_position"]),
            ],
        ],
    )


def _pid_search(search: Mapping[str, Any]) -> str:
    """The candidates of the PID's gain search (:meth:`toolkit.sim.pid.PidSearch.to_dict`)
    and their figures, as a table."""
    return _table(
        ["bandwidth / sampling rate", "integral scale", "p95", "max", "mean", "time [s]"],
        [
            [
                f"{c['bandwidth_fraction']:.3g}",
                f"{c['integral_scale']:g}",
                c["p95"],
                c["max"],
                c["mean"],
                c["time_to_position"],
            ]
            for c in search["candidates"]
        ],
    )


def _rig_uncertainty(data: Mapping[str, Any]) -> list[str]:
    """The section of the perturbed rigs: each rig's factors and success rate per runtime."""
    rows = [
        [g["name"], g["episodes"]]
        + [f"{g['factors'][k]:.3f}" for k in sorted(g["factors"])]
        + [_percent(g["success_rate"][r]) for r in data["runtimes"]]
        for g in data["rig"]["rigs"]
    ]
    keys = sorted(data["rig"]["rigs"][0]["factors"]) if data["rig"]["rigs"] else []
    return [
        "<h2>Rig uncertainty</h2>",
        "<p>Factors on the preset's inertia and friction levels, and the success rate on "
        "each rig.</p>",
        _table(["rig", "episodes", *keys, *[f"success {r}" for r in data["runtimes"]]], rows),
    ]


def _figures(verification: Verification) -> tuple[tuple[str, str], ...]:
    """:data:`FIGURES`, and :data:`PEERS_FIGURE` for a run with peer controllers."""
    return FIGURES + ((PEERS_FIGURE,) if verification.peers else ())


def _figure_gallery(figures: Sequence[tuple[str, str]]) -> list[str]:
    """The section of the figures: the PNG files with their captions."""
    parts = ["<h2>Figures</h2>"]
    for name, caption in figures:
        parts.append(
            f'<figure><img src="{name}" alt="{html.escape(caption)}">'
            f"<figcaption>{html.escape(caption)}</figcaption></figure>"
        )
    return parts


def _controller_table(table: Mapping[str, Any], controller: ControllerTable) -> list[str]:
    """The section of the controller table: its provenance (the summary's ``table``) and the
    interpolation nodes of ``controller``."""
    return [
        "<h2>Controller table</h2>",
        _fields(
            [
                ("sha256", _Html(f"<code>{html.escape(str(table['sha256']))}</code>")),
                (
                    "designed from (sha256)",
                    _Html(f"<code>{html.escape(str(table['input_sha256']))}</code>"),
                ),
                ("nodes", table["nodes"]),
                ("alpha", table["alpha"]),
                ("range [counts]", table["range"]),
                ("deadzone [counts]", table["deadzone"]),
                ("max_pulses", table["max_pulses"]),
                ("certified", table["certified"]),
            ]
        ),
        "<h3>Interpolation nodes</h3>",
        "<p>The nodes (Δθ<sub>j</sub>, Q<sub>j</sub>) of the table, like the paper's Table 2: "
        "the displacement each node's pulse is meant to produce, and the amplitude and duration "
        "of that pulse (– for a pulse that is not rectangular); between two nodes the controller "
        "blends their pulses (eq. 13).</p>",
        _table(["node", "Δθ [counts]", "A [N·m]", "τ [ms]"], _nodes(controller), kind="nodes"),
    ]


def write_report(
    verification: Verification, out: str | os.PathLike[str], *, force: bool = False
) -> Path:
    """Write the report folder: ``index.html``, the PNG figures and ``summary.json``.

    Parameters
    ----------
    verification : Verification
        The run.
    out : path
        The folder; it must not exist or be empty, unless ``force``.
    force : bool
        Replace a non-empty folder.

    Returns
    -------
    Path
        ``out/index.html``.

    Raises
    ------
    FileExistsError
        ``out`` is not empty (without ``force``) or holds files the toolkit did not write.
    """
    out = Path(out)
    check_output_folder(out, force=force)  # before the figures are drawn
    with atomic_directory(out, force=force) as tmp:
        os.chmod(tmp, 0o755)
        for name, _ in _figures(verification):
            save_png(_figure(verification, name), tmp / name)
        (tmp / "summary.json").write_text(verification.to_json(), encoding="utf-8")
        (tmp / "index.html").write_text(html_page(verification), encoding="utf-8")
    return out / "index.html"
