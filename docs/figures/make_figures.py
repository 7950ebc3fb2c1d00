"""Render one figure of each kind the analysis notebook draws, from the sample campaign.

The pipeline of ``notebooks/analysis.ipynb`` on ``sample_data/`` with the paper's settings
(alpha 0.5, range 128 counts, deadzone 4 counts), through the same library calls and the same
plotting functions, written as PNG into this folder (or ``--out DIR``). Deterministic: the same
inputs give byte-identical files (fixed seeds, no timestamps in the PNGs).

    .venv/bin/python docs/figures/make_figures.py
"""

from __future__ import annotations

import argparse
import math
import tempfile
from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from toolkit import plots
from toolkit.certify import certify, plan_validation
from toolkit.design import design
from toolkit.design.blends import plan_blends
from toolkit.ingest import ingest
from toolkit.io import write_parquet
from toolkit.sim import load_rig, read_plan, simulate_campaign
from toolkit.verify import verify

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent
CAMPAIGNS = (
    ROOT / "sample_data" / "paper_campaign.parquet",
    ROOT / "sample_data" / "fine_campaign.parquet",
)
ALPHA, RANGE, DEADZONE = 0.5, 128, 4
EPISODES = 300
"""Closed-loop episodes of the verification figures [-]."""


def _figure(width: float, height: float) -> Figure:
    """A figure on the Agg canvas [inches]."""
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def render(out: Path, *, episodes: int = EPISODES) -> list[Path]:
    """Run the pipeline on the sample campaign and write the figures into ``out``.

    Parameters
    ----------
    out : Path
        Folder of the PNG files (created if need be).
    episodes : int
        Closed-loop episodes of the verification figures [-].

    Returns
    -------
    list of Path
        The files written, in the order drawn.
    """
    rig = load_rig("paper")
    written: list[Path] = []

    def save(fig: Figure, name: str) -> None:
        path = out / name
        plots.save_png(fig, path)
        written.append(path)

    with tempfile.TemporaryDirectory(prefix="toolkit-figures-") as tmp:
        work = Path(tmp)
        response_rect = ingest(list(CAMPAIGNS))
        blend_plan = plan_blends(response_rect, alpha=ALPHA, range=RANGE, deadzone=DEADZONE)
        blend_plan.write(work / "blend_plan.parquet")
        blends = simulate_campaign(
            rig, read_plan(work / "blend_plan.parquet"), seed=3, trajectories=True
        )
        write_parquet(blends, work / "blends.parquet")
        response = ingest([*CAMPAIGNS, work / "blends.parquet"])
        controller = design(response, alpha=ALPHA, range=RANGE, deadzone=DEADZONE)
        validation_plan = plan_validation(controller.table, repeats=20)
        validation_plan.write(work / "validation_plan.parquet")
        fresh = simulate_campaign(rig, read_plan(work / "validation_plan.parquet"), seed=4)
        write_parquet(fresh, work / "validation.parquet")
        certified = certify(controller.table, work / "validation.parquet")
        verification = verify(
            certified.table, rig=rig, runtimes=["python"], episodes=episodes, seed=1, targets=100
        )

    fig = _figure(7.5, 4.2)
    plots.centre_map(response_rect, ax=fig.add_subplot(1, 1, 1))
    save(fig, "fig1_centre_map.png")

    used = plots.node_durations(controller)
    fig = _figure(8.0, 4.8)
    response.plot(durations=used, ax=fig.add_subplot(1, 1, 1))
    save(fig, "fig6_response.png")

    rows = math.ceil(len(used) / 2)
    fig = _figure(10.0, 3.6 * rows)
    axes = fig.subplots(rows, 2, squeeze=False)
    for ax, tau in zip(axes.flat, used, strict=False):
        plots.node_curve(response, controller, tau, ax=ax)
    for ax in axes.flat[len(used) :]:
        ax.set_visible(False)
    save(fig, "fig7a_node_curves.png")

    fig = _figure(8.0, 3.6)
    controller.plot(ax=fig.add_subplot(1, 1, 1))
    save(fig, "fig7b_margin.png")

    fig = _figure(8.0, 3.6)
    plots.margin_curve(certified.table, ax=fig.add_subplot(1, 1, 1))
    save(fig, "certified_margin.png")

    save(verification.plot("episodes"), "fig8_9_episodes.png")

    for kind in ("pulses", "contraction", "final_error"):
        fig = _figure(8.0, 3.8)
        verification.plot(kind, ax=fig.add_subplot(1, 1, 1))
        save(fig, f"verify_{kind}.png")
    return written


def main(argv: list[str] | None = None) -> None:
    """Command line: ``make_figures.py [--out DIR]``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out", type=Path, default=HERE, help="folder of the PNG files (default: this folder)"
    )
    args = parser.parse_args(argv)
    for path in render(args.out):
        print(path)


if __name__ == "__main__":
    main()
