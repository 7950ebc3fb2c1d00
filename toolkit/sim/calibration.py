"""Calibration of a rig preset against the paper's figures (section 4, Tables 1 and 2).

``python -m toolkit.sim.calibration [rig]`` prints the preset's figures beside the paper's: the
displacement of every Table 2 node pulse (centre, min and max of repeated experiments from random
initial positions), and the figures of the identification grid (range of displacements, settling
time, scatter of 1 ms pulses). ``docs/rig.md`` carries the table for the ``paper`` preset.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

import numpy as np
import pyarrow as pa

from toolkit.sim.campaign import simulate_campaign
from toolkit.sim.rig import Rig, load_rig
from toolkit.sim.shapes import grid_shapes, rectangular

__all__ = [
    "TABLE_2",
    "GridFigures",
    "NodeFigure",
    "figures_from_campaign",
    "grid_figures",
    "main",
    "markdown",
    "node_figures",
]

# Table 2 of the paper: (amplitude [N·m], duration [s], displacement [counts]) of each non-zero
# node, in the paper's sign convention (positive torque gives negative counts).
TABLE_2: tuple[tuple[float, float, int], ...] = (
    (20.0, 0.005, -135),
    (8.0, 0.005, -21),
    (13.0, 0.001, -13),
    (9.0, 0.001, -3),
    (8.0, 0.001, -1),
    (-8.0, 0.003, 1),
    (-9.0, 0.003, 5),
    (-11.0, 0.003, 8),
    (-9.0, 0.009, 34),
    (-20.0, 0.009, 151),
)


@dataclass(frozen=True)
class NodeFigure:
    """A Table 2 pulse on the preset beside the paper's figure.

    Parameters
    ----------
    amplitude : float
        Pulse amplitude [N·m].
    duration : float
        Pulse duration [s].
    paper : int
        The paper's centre displacement, signed as in the paper [counts].
    centre, low, high : float
        Mid-range, minimum and maximum displacement of the repeats on the preset [counts].
    mean : float
        Mean displacement of the repeats on the preset [counts].
    """

    amplitude: float
    duration: float
    paper: int
    centre: float
    low: float
    high: float
    mean: float


@dataclass(frozen=True)
class GridFigures:
    """Figures of the paper's identification grid (|A| <= 20 N·m, tau <= 10 ms) on a preset.

    Parameters
    ----------
    smallest_positive, largest_positive : float
        Smallest non-zero and largest centre displacement with the encoder counting up [counts].
    smallest_negative, largest_negative : float
        The same counting down, as magnitudes [counts].
    settle_time : float
        Longest time from a pulse's start until the reading stops changing [s].
    worst_short_scatter : float
        Largest half-range / centre among 1 ms pulses with |centre| in [5, 20] [-].
    """

    smallest_positive: float
    largest_positive: float
    smallest_negative: float
    largest_negative: float
    settle_time: float
    worst_short_scatter: float


def _stats(table: pa.Table) -> dict[tuple[float, float], np.ndarray]:
    amp = table.column("amplitude").to_numpy()
    dur = np.round(table.column("duration").to_numpy(), 9)
    disp = table.column("final_position").to_numpy() - table.column("initial_position").to_numpy()
    out: dict[tuple[float, float], list[int]] = {}
    for a, d, x in zip(amp, dur, disp, strict=True):
        out.setdefault((float(a), float(d)), []).append(int(x))
    return {k: np.array(v) for k, v in out.items()}


def node_figures(rig: Rig, *, reps: int = 10, seed: int = 1) -> list[NodeFigure]:
    """The Table 2 node pulses on ``rig``, each repeated ``reps`` times from random positions.

    Parameters
    ----------
    rig : Rig
        The rig preset.
    reps : int
        Experiments per node pulse [-].
    seed : int
        Seed of the campaign's initial positions and drifts (:func:`simulate_campaign`).

    Returns
    -------
    list of NodeFigure
        One per pulse of :data:`TABLE_2`, in its order.
    """
    shapes = [s for a, d, _ in TABLE_2 for s in rectangular([a], [d])]
    stats = _stats(simulate_campaign(rig, shapes, reps=reps, seed=seed))
    rows = []
    for a, d, paper in TABLE_2:
        x = stats[(a, round(d, 9))]
        rows.append(
            NodeFigure(
                amplitude=a,
                duration=d,
                paper=paper,
                centre=float(x.max() + x.min()) / 2.0,
                low=float(x.min()),
                high=float(x.max()),
                mean=float(x.mean()),
            )
        )
    return rows


def grid_figures(rig: Rig, *, reps: int = 10, seed: int = 1) -> GridFigures:
    """Range, settling and scatter figures of the paper's grid on ``rig``.

    Parameters
    ----------
    rig : Rig
        The rig preset.
    reps : int
        Experiments per shape of the ``paper`` grid [-].
    seed : int
        Seed of the campaign's initial positions and drifts (:func:`simulate_campaign`).
    """
    table = simulate_campaign(rig, grid_shapes("paper"), reps=reps, seed=seed, trajectories=True)
    return figures_from_campaign(rig, table)


def figures_from_campaign(rig: Rig, table: pa.Table) -> GridFigures:
    """Grid figures from a campaign table with trajectories (``simulate_campaign``).

    Parameters
    ----------
    rig : Rig
        The rig the campaign ran on (its sample period converts the settling to seconds).
    table : pyarrow.Table
        The experiments, with ``position`` recorded (``trajectories=True``).
    """
    stats = _stats(table)
    centres = {k: (v.max() + v.min()) / 2.0 for k, v in stats.items()}
    values = np.array(list(centres.values()))
    up = values[values > 0]
    down = -values[values < 0]
    worst = 0.0
    for (_a, d), x in stats.items():
        c = abs(centres[(_a, d)])
        if abs(d - 0.001) < 1e-9 and 5 <= c <= 20:
            worst = max(worst, (x.max() - x.min()) / 2.0 / c)
    position = np.array(table.column("position").to_pylist())
    final = position[:, -1:]
    moving = position != final
    last_change = np.where(
        moving.any(axis=1), moving.shape[1] - np.argmax(moving[:, ::-1], axis=1), 0
    )
    return GridFigures(
        smallest_positive=float(up.min()) if up.size else 0.0,
        largest_positive=float(up.max()) if up.size else 0.0,
        smallest_negative=float(down.min()) if down.size else 0.0,
        largest_negative=float(down.max()) if down.size else 0.0,
        settle_time=float(last_change.max()) * rig.sample_period,
        worst_short_scatter=float(worst),
    )


def markdown(rig: Rig, nodes: list[NodeFigure], grid: GridFigures) -> str:
    """The side-by-side table of the preset's figures and the paper's, in Markdown.

    Parameters
    ----------
    rig : Rig
        The rig preset (its name heads the table).
    nodes : list of NodeFigure
        The Table 2 node pulses on the preset (:func:`node_figures`).
    grid : GridFigures
        The figures of the identification grid on the preset (:func:`grid_figures`).
    """
    lines = [
        f"Rig `{rig.name}`: Table 2 node pulses, 10 repeats each from random initial positions.",
        "",
        "| A [N·m] | τ [ms] | paper Δθ [counts] | preset centre | preset min..max | preset mean |",
        "| ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in nodes:
        lines.append(
            f"| {r.amplitude:g} | {r.duration * 1000:g} | {r.paper} | {r.centre:g} | "
            f"{r.low:g}..{r.high:g} | {r.mean:.1f} |"
        )
    lines += [
        "",
        "| figure | paper | preset |",
        "| --- | --- | --- |",
        f"| smallest / largest displacement, counting up | 1 / 140 | "
        f"{grid.smallest_positive:g} / {grid.largest_positive:g} |",
        f"| smallest / largest displacement, counting down | 1 / 140 | "
        f"{grid.smallest_negative:g} / {grid.largest_negative:g} |",
        f"| settling time of any grid pulse | < 0.1 s | {grid.settle_time:.3f} s |",
        f"| worst half-range / centre, 1 ms pulses at 5-20 counts | ≤ ~1/3 (needed for (10)) | "
        f"{grid.worst_short_scatter:.2f} |",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    """Print the calibration table of a preset (default ``paper``).

    Parameters
    ----------
    argv : list of str, optional
        The command-line arguments, ``[rig]``: a preset name or TOML file; by default
        ``sys.argv[1:]``.
    """
    args = sys.argv[1:] if argv is None else argv
    rig = load_rig(args[0] if args else "paper")
    print(markdown(rig, node_figures(rig), grid_figures(rig)))


if __name__ == "__main__":
    main()
