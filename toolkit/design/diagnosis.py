"""Diagnosis of an infeasible design: which displacements no segment serves, and what would help.

When no node set satisfies condition (10) at the requested alpha and deadzone, the error says
where the graph breaks (the gaps of desired displacements no valid segment serves, with the alpha
each would need), the smallest alpha and deadzone at which a design exists, and hints in words:
a larger deadzone or alpha, more repeats, finer amplitudes, shorter pulses, pulses that reach
farther, or measured blends.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from toolkit.design.graph import NodeGraph, build_graph
from toolkit.design.model import ResponseModel
from toolkit.design.paths import shortest_path, smallest_alpha, smallest_deadzone

__all__ = ["Diagnosis", "Gap", "diagnose"]


@dataclass(frozen=True)
class Gap:
    """Displacements no valid segment serves at alpha.

    Attributes
    ----------
    first, last : int
        Signed interval of desired displacements [counts].
    alpha_needed : float
        Smallest alpha above which some segment serves every d of the interval.
    """

    first: int
    last: int
    alpha_needed: float


@dataclass
class Diagnosis:
    """Why no design exists, and what would help.

    Attributes
    ----------
    alpha : float
        The convergence rate requested [-].
    deadzone : int
        The deadzone Δo examined [counts].
    gaps : list of Gap
        Intervals of desired displacements no valid segment serves, in the failing directions.
    alpha_min : dict of int to float
        Per failing direction (+1, -1), the infimum of the alphas at which a node chain exists
        at this deadzone [-]; inf when none does.
    deadzone_min : int or None
        The smallest deadzone at which both directions have a design at alpha [counts]; None
        when no deadzone below the range gives one.
    hints : list of str
        What would help, in words.
    """

    alpha: float
    deadzone: int
    gaps: list[Gap]
    alpha_min: dict[int, float]
    deadzone_min: int | None
    hints: list[str]

    def text(self) -> str:
        """The diagnosis as lines for a terminal."""
        lines = [
            f"no node set satisfies condition (10) at alpha {self.alpha:g} with deadzone "
            f"{self.deadzone}:"
        ]
        for g in self.gaps:
            span = f"d = {g.first}" if g.first == g.last else f"d in [{g.first}, {g.last}]"
            need = (
                f"any alpha above {g.alpha_needed:.4g} would serve it"
                if math.isfinite(g.alpha_needed) and g.alpha_needed < 1
                else "no alpha below 1 would serve it"
            )
            lines.append(f"  no segment serves {span}; {need}")
        for sign, a in sorted(self.alpha_min.items(), reverse=True):
            word = "positive" if sign > 0 else "negative"
            if math.isfinite(a) and a < 1:
                lines.append(f"  {word} direction: a design exists for alpha above {a:.4g}")
            else:
                lines.append(f"  {word} direction: no alpha below 1 gives a design")
        if self.hints:
            lines.append("what would help:")
            lines.extend(f"  - {h}" for h in self.hints)
        return "\n".join(lines)


def _gaps(graph: NodeGraph, deadzone: int, alpha: float) -> list[Gap]:
    w = graph.weights(deadzone)
    first, last = graph.served()
    best = np.full(graph.range + 1, np.inf)
    for e in np.argsort(-w, kind="stable"):
        a, b = max(int(first[e]), deadzone + 1), int(last[e])
        if a <= b:
            best[a : b + 1] = w[e]
    gaps: list[Gap] = []
    d = deadzone + 1
    while d <= graph.range:
        if best[d] >= alpha:
            start = d
            while d <= graph.range and best[d] >= alpha:
                d += 1
            seg = best[start:d]
            ends = sorted([graph.sign * start, graph.sign * (d - 1)])
            gaps.append(Gap(ends[0], ends[1], float(seg.max())))
        d += 1
    return gaps


def diagnose(
    model: ResponseModel,
    graphs: dict[int, NodeGraph],
    deadzone: int,
    alpha: float,
    failing: Sequence[int],
) -> Diagnosis:
    """Why no node set satisfies condition (10) at alpha and a deadzone, and what would help.

    Parameters
    ----------
    model : ResponseModel
        The response model of the design (its statistics, repeats and candidates).
    graphs : dict of int to NodeGraph
        The node graph of each direction, keyed by sign (+1, -1).
    deadzone : int
        The deadzone Δo examined [counts].
    alpha : float
        The convergence rate requested, 0 < alpha < 1 [-].
    failing : sequence of int
        The directions (+1, -1) without a node chain.

    Returns
    -------
    Diagnosis
        The gaps and smallest alphas of the failing directions, the smallest deadzone at alpha,
        and the hints (with inflated statistics: whether the raw extremes would give a design).
    """
    gaps: list[Gap] = []
    alpha_min: dict[int, float] = {}
    dz_min: list[int | None] = []
    hints: list[str] = []
    for sign in failing:
        g = graphs[sign]
        gaps.extend(_gaps(g, deadzone, alpha))
        alpha_min[sign] = smallest_alpha(g, deadzone)
    for sign in (1, -1):
        dz_min.append(smallest_deadzone(graphs[sign]))
    deadzone_min = (
        None if any(v is None for v in dz_min) else max(v for v in dz_min if v is not None)
    )
    if deadzone_min is not None and deadzone_min > deadzone:
        hints.append(
            f"a larger deadzone: a design exists at alpha {alpha:g} with deadzone {deadzone_min} "
            "(deadzone='auto')"
        )
    elif deadzone_min is None:
        hints.append(
            f"no deadzone below the range {graphs[1].range} gives a design at alpha {alpha:g}"
        )
    finite = [a for a in alpha_min.values() if math.isfinite(a) and a < 1]
    if finite and len(finite) == len(alpha_min):
        hints.append(f"a larger alpha: any alpha above {max(finite):.4g} at this deadzone")
    if model.statistics == "inflated":
        raw = ResponseModel(
            model.data,
            statistics="raw",
            between=model.between,
            sample_period=model.period,
            durations=[n * model.period for n in model.allowed_samples],
            max_amplitude=model.max_amplitude,
            blend_tolerance=model.blend_tolerance,
            exclude_nodes=model.exclude_nodes,
        )
        ok = all(
            shortest_path(build_graph(raw, s, alpha=alpha, range=graphs[s].range), deadzone)
            is not None
            for s in failing
        )
        if ok:
            hints.append(
                f"more repeats: with the raw extremes a design exists, but the inflated bounds of "
                f"{model.median_repeats} repeats per shape are too wide; more repeats tighten them"
            )
        else:
            hints.append(
                "more repeats narrow the inflated bounds, but even the raw extremes give no design "
                "here"
            )
    for gap in gaps:
        sign = 1 if gap.last > 0 else -1
        g = graphs[sign]
        lo_abs, hi_abs = sorted((abs(gap.first), abs(gap.last)))
        dd = np.unique(np.abs(g.displacement))
        below = dd[dd < lo_abs]
        above = dd[dd > hi_abs]
        inside = dd[(dd >= lo_abs) & (dd <= hi_abs)]
        if inside.size == 0 and below.size and above.size:
            hints.append(
                f"finer amplitudes: no candidate pulse has a displacement between "
                f"{sign * int(below.max())} and {sign * int(above.min())} counts"
            )
        scat = (g.upper[1:] - g.lower[1:]) / 2
        near = np.abs(np.abs(g.displacement[1:]) - (lo_abs + hi_abs) / 2) <= max(hi_abs, 2)
        if near.any() and hi_abs <= max(10, g.range // 4):
            rel = float(np.min(scat[near] / np.maximum(np.abs(g.displacement[1:][near]), 1)))
            if rel >= alpha / 2:
                hints.append(
                    f"shorter pulses: near d = {gap.first}..{gap.last} the smallest relative "
                    f"scatter of any candidate is {rel:.2f}; short pulses scatter less at small "
                    "displacements (paper, Fig. 1)"
                )
        far = int(np.abs(g.displacement).max())
        if hi_abs == g.range and far < g.range:
            hints.append(
                f"pulses that reach farther: the largest candidate displacement is {sign * far} "
                f"counts, and beyond its last node the controller emits that node's pulse alone "
                f"up to the range {sign * g.range}"
            )
    hints.append(
        "measured blends: two-level pulses between durations may serve these displacements; "
        "`toolkit plan` writes the ones worth measuring"
    )
    seen: set[str] = set()
    uniq = [h for h in hints if not (h in seen or seen.add(h))]
    return Diagnosis(alpha, deadzone, gaps, alpha_min, deadzone_min, uniq)
