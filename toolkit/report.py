"""The verification report: an HTML page with PNG figures and a JSON summary of every figure.

``write_report(verification, DIR)`` writes, atomically (the folder appears complete or not at
all):

- ``index.html``: the verdict, the figures per runtime, the agreement between runtimes, the PID
  baseline, the rigs, the table's provenance, and the figures below;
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
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from toolkit import plots
from toolkit.io import atomic_directory

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from toolkit.verify import Verification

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


def save_png(fig: Figure, path: str | os.PathLike[str]) -> None:
    """Write a figure as a PNG at the report's resolution (:func:`toolkit.plots.save_png`)."""
    plots.save_png(fig, path, dpi=DPI)


def _figure(verification: Verification, name: str) -> Figure:
    if name == "episodes.png":
        return plots.episodes_figure(verification)
    kind = name.removesuffix(".png")
    ax = plots.plot(verification, kind)
    return ax.figure


def _cell(value: Any) -> str:
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.4g}"
    return html.escape(str(value))


def _table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "\n".join(
        "<tr>" + "".join(f"<td>{_cell(v)}</td>" for v in row) + "</tr>" for row in rows
    )
    return f"<table>\n<tr>{head}</tr>\n{body}\n</table>"


def _percent(value: float | None) -> str:
    return "–" if value is None else f"{value:.2%}"


def html_page(verification: Verification) -> str:
    """The report's ``index.html``."""
    v = verification
    data = v.to_dict()
    table = data["table"]
    settings = data["settings"]
    verdict = "PASSED" if v.passed else "FAILED"
    runtime_rows = []
    for name, f in data["runtimes"].items():
        p, t, fe, c = f["pulses"], f["time_to_position"], f["final_error"], f["contraction"]
        runtime_rows.append(
            [
                name,
                f["episodes"],
                _percent(f["success_rate"]),
                _percent(f["reached_rate"]),
                f"{_cell(p['mean'])} / {_cell(p['p95'])} / {_cell(p['max'])}",
                f["max_pulses"],
                f["corollary_exceeded"],
                f"{_percent(c['fraction'])} of {c['cycles']}",
                f"{_cell(t['mean'])} / {_cell(t['p95'])} / {_cell(t['max'])}",
                f"{_cell(fe['mean'])} / {_cell(fe['p95'])} / {_cell(fe['max'])}",
            ]
        )
    agreement_rows = []
    for name, f in data["runtimes"].items():
        if name == "reference":
            source = "toolkit.controller.pulse"
        else:
            source = f["export"] or "a temporary export of the table"
        agreement_rows.append(
            [
                name,
                f["description"],
                source,
                f"{f['agreement']['differing_episodes']} of {f['episodes']}",
                f"{f['agreement']['static_mismatches']} of {f['agreement']['static_checked']}",
            ]
        )
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en">',
        "<head>",
        '<meta charset="utf-8">',
        "<title>toolkit verify: closed-loop verification</title>",
        "<style>body{font-family:sans-serif;max-width:70em;margin:2em auto;padding:0 1em}"
        "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;padding:"
        "0.25em 0.6em;text-align:right}th{background:#eee}td:first-child{text-align:left}"
        ".passed{color:#060}.failed{color:#a00}img{max-width:100%}</style>",
        "</head>",
        "<body>",
        "<h1>Closed-loop verification of the pulse controller</h1>",
        f'<p class="{verdict.lower()}"><strong>{verdict}</strong>: minimum success '
        f"{_percent(settings['min_success'])}; runtimes "
        f"{'agree' if v.agreed else 'DISAGREE'}.</p>",
        f"<p>{settings['episodes']} episodes per runtime on rig "
        f"<code>{html.escape(v.rig.name)}</code>"
        + (
            f", perturbed within ±{settings['perturb']:g} on {settings['rigs']} rigs"
            if settings["perturb"]
            else ""
        )
        + f"; targets within ±{settings['targets']} counts of a random start; seed "
        f"{settings['seed']}. Each episode applies one pulse per pulse period "
        f"({table['pulse_period']:g} s) and ends inside the deadzone (±{table['deadzone']} "
        f"counts) or after {settings['max_episode_pulses']} pulses. Success: inside the "
        f"deadzone within max_pulses = {table['max_pulses']} pulses (Corollary 2.1).</p>",
        "<h2>Figures per runtime</h2>",
        _table(
            [
                "runtime",
                "episodes",
                "success",
                f"reached (≤ {settings['max_episode_pulses']})",
                "pulses mean / p95 / max",
                "max_pulses",
                "over Corollary 2.1",
                "contraction |e(n+1)| < α|e(n)|",
                "time to position mean / p95 / max [s]",
                "final |e| mean / p95 / max [counts]",
            ],
            runtime_rows,
        ),
        "<h2>Agreement between runtimes</h2>",
        f"<p>Episodes whose pulse sequence differs from the first runtime "
        f"(<code>{html.escape(v.primary)}</code>) on the same seeds, and errors (every integer "
        "around the range and the int32 extremes) where the runtime's pulse differs from the "
        "reference bit for bit.</p>",
        _table(
            ["runtime", "code run", "export", "differing episodes", "differing errors"],
            agreement_rows,
        ),
    ]
    if data["pid"] is not None:
        pid = data["pid"]
        fe = pid["final_error"]
        mine = data["runtimes"][v.primary]["final_error"]
        parts += [
            "<h2>Conventional baseline: PID</h2>",
            f"<p>{html.escape(pid['gains']['rule'])}; Kp {pid['gains']['kp']:.4g} N·m/rad, "
            f"Ki {pid['gains']['ki']:.4g} N·m/(rad·s), Kd {pid['gains']['kd']:.4g} N·m·s/rad at "
            f"the sample period {pid['gains']['sample_period']:g} s, {pid['duration']:g} s per "
            f"episode. Proportional torque and integral limit cannot break static friction "
            f"within {pid['stall_band']:.1f} counts of the target: the loop stalls there.</p>",
            _table(
                ["controller", "final |e| mean", "p95", "max", "within the deadzone"],
                [
                    [
                        f"pulse ({v.primary})",
                        mine["mean"],
                        mine["p95"],
                        mine["max"],
                        _percent(mine["within_deadzone"]),
                    ],
                    ["PID", fe["mean"], fe["p95"], fe["max"], _percent(fe["within_deadzone"])],
                ],
            ),
            f"<p>The PID's final error is {_cell(pid['ratio_to_pulse']['mean'])}× the pulse "
            f"controller's on the mean and {_cell(pid['ratio_to_pulse']['p95'])}× on the 95th "
            "percentile (denominators at least one count).</p>",
        ]
    if settings["perturb"]:
        rows = [
            [g["name"], g["episodes"]]
            + [f"{g['factors'][k]:.3f}" for k in sorted(g["factors"])]
            + [_percent(g["success_rate"][r]) for r in data["runtimes"]]
            for g in data["rig"]["rigs"]
        ]
        keys = sorted(data["rig"]["rigs"][0]["factors"]) if data["rig"]["rigs"] else []
        parts += [
            "<h2>Rig uncertainty</h2>",
            "<p>Factors on the preset's inertia and friction levels, and the success rate on "
            "each rig.</p>",
            _table(["rig", "episodes", *keys, *[f"success {r}" for r in data["runtimes"]]], rows),
        ]
    parts += ["<h2>Figures</h2>"]
    for name, caption in FIGURES:
        parts.append(
            f'<figure><img src="{name}" alt="{html.escape(caption)}">'
            f"<figcaption>{html.escape(caption)}</figcaption></figure>"
        )
    parts += [
        "<h2>Controller table</h2>",
        _table(
            [
                "sha256",
                "designed from (sha256)",
                "nodes",
                "alpha",
                "range",
                "deadzone",
                "max_pulses",
                "certified",
            ],
            [
                [
                    table["sha256"],
                    table["input_sha256"],
                    table["nodes"],
                    table["alpha"],
                    table["range"],
                    table["deadzone"],
                    table["max_pulses"],
                    table["certified"],
                ]
            ],
        ),
        '<p>Every figure of this page is in <a href="summary.json">summary.json</a>.</p>',
        "</body>",
        "</html>",
    ]
    return "\n".join(parts) + "\n"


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
        ``out`` exists and is not empty (without ``force``).
    """
    out = Path(out)
    if out.is_dir() and any(out.iterdir()) and not force:
        raise FileExistsError(f"{out}: exists and is not empty (use --force)")
    with atomic_directory(out, force=force) as tmp:
        os.chmod(tmp, 0o755)
        for name, _ in FIGURES:
            save_png(_figure(verification, name), tmp / name)
        (tmp / "summary.json").write_text(verification.to_json(), encoding="utf-8")
        (tmp / "index.html").write_text(html_page(verification), encoding="utf-8")
    return out / "index.html"
