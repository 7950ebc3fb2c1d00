"""The certified design: its nodes, the certificate of condition (10) and the controller table.

A :class:`Design` is what :func:`toolkit.design.design` returns: the controller table
(``controller.json``), the nodes like the paper's Table 2, the certificate of every error in
range, and the response model, node graphs and chains it was computed from. Its figure of the
margins comes from :class:`toolkit.design.document.MarginPlot`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from toolkit.controller import ControllerTable, TableDocument
from toolkit.design.document import NOT_CERTIFIED, MarginPlot, nodes_text, pulse_period_warning
from toolkit.design.graph import NodeGraph
from toolkit.design.model import ResponseModel
from toolkit.design.paths import Chain

__all__ = ["Design"]


class Design(MarginPlot, TableDocument):
    """A certified controller design: the nodes, the certificate, the table.

    Attributes
    ----------
    table : ControllerTable
        The controller table (``controller.json``).
    nodes : pandas.DataFrame
        node, displacement [counts], amplitude [N·m], duration [s], samples, lower, upper,
        shape_id: like the paper's Table 2.
    certificate : pandas.DataFrame
        displacement d [counts], lhs (left-hand side of (10), NaN inside the deadzone), lower,
        upper [counts], emitted amplitude [N·m] (NaN for two-level blends), duration [s],
        evidence (shape id measured exactly as emitted).
    candidates : int
        Candidate nodes considered.
    segments : int
        Segments evaluated (both directions, terminal edges included).
    model : ResponseModel
        The response model the design was computed from.
    graphs : dict of int to NodeGraph
        The node graph of each direction, keyed by sign (+1, -1).
    paths : dict of int to Chain
        The chosen node chain of each direction, keyed by sign.
    few_repeats : dict of str to int
        Shapes the table rests on whose bounds come from fewer experiments than their coverage
        needs, with the experiments they have (designed with ``allow_few_repeats``) [-].
    """

    def __init__(
        self,
        table: ControllerTable,
        nodes: pd.DataFrame,
        certificate: pd.DataFrame,
        *,
        model: ResponseModel,
        graphs: dict[int, NodeGraph],
        paths: dict[int, Chain],
    ) -> None:
        self.table = table
        self.nodes = nodes
        self.certificate = certificate
        self.model = model
        self.graphs = graphs
        self.paths = paths
        self.candidates = model.n_candidates
        self.segments = int(sum(g.src.size for g in graphs.values()))
        self.few_repeats: dict[str, int] = {}

    alpha = property(lambda self: self.table.alpha, doc="Convergence rate α.")
    range = property(lambda self: self.table.range, doc="Θ* [counts].")
    deadzone = property(lambda self: self.table.deadzone, doc="Δo [counts].")
    max_pulses = property(lambda self: self.table.max_pulses, doc="n_o of Corollary 2.1.")
    statistics = property(lambda self: self.table.statistics, doc="Statistics used.")

    @property
    def worst(self) -> float:
        """Largest left-hand side of (10) outside the deadzone."""
        return float(np.nanmax(self.certificate["lhs"].to_numpy(dtype=np.float64)))

    def to_frame(self) -> pd.DataFrame:
        """The nodes like the paper's Table 2: node, displacement, amplitude, duration."""
        return self.nodes[["node", "displacement", "amplitude", "duration"]].copy()

    def table_text(self) -> str:
        """The nodes as text, like the paper's Table 2 (durations in ms)."""
        return nodes_text(self.nodes)

    @property
    def objective(self) -> dict[str, Any]:
        """What made the node set: name, reserve, design_alpha, max_nodes, ends."""
        return dict(self.table.certificate.get("objective") or {"name": "fewest"})

    def summary(self) -> str:
        """One paragraph: nodes, deadzone, max_pulses, margins, the objective; then a warning
        line for a pulse period given that no settling time could check."""
        o = self.objective
        if o["name"] == "reserve":
            how = (
                f"reserve objective: designed at alpha {o['design_alpha']:.4g} "
                f"(reserve {o['reserve']:g}) with at most {o['max_nodes']} nodes, "
                + (
                    "a node at each end of the range"
                    if o["ends"] == "nodes"
                    else "end nodes' pulses to the range"
                )
            )
        else:
            how = "fewest-nodes objective"
        text = (
            f"{NOT_CERTIFIED}: {len(self.nodes)} nodes at alpha {self.alpha:g}, range "
            f"{self.range}: deadzone "
            f"{self.deadzone} counts, max_pulses {self.max_pulses}, worst left-hand side of (10) "
            f"{self.worst:.4f} ({how}; {self.statistics} statistics, {self.candidates} "
            f"candidates, {self.segments} segments); pulse period {self.table.pulse_period:g} s"
            + (
                f"; {len(self.few_repeats)} shape(s) it rests on have fewer repeats than their "
                "bounds need (allowed)"
                if self.few_repeats
                else ""
            )
        )
        warning = pulse_period_warning(
            self.table.to_dict()["pulse_period_rule"], self.table.pulse_period
        )
        return text if warning is None else f"{text}\n{warning}"

    def __repr__(self) -> str:
        return f"Design({self.summary()})"
