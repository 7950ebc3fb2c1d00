"""The bundled rig: a stick-slip friction simulator that logs experiments like a real rig.

``load_rig`` reads a preset (``paper``, calibrated to the paper's direct-drive joint, or
``benchtop``, a deliberately different one); ``grid_shapes`` and ``read_plan`` give pulse shapes;
``simulate_campaign`` runs an identification campaign and returns an experiments table
(``toolkit.schemas.EXPERIMENTS``), and ``simulate`` takes the command's names for the rig and the
shapes; ``run_episodes`` runs the closed loop of pulse control that
``toolkit verify`` uses. The physics lives in ``toolkit.sim.plant``.
"""

from __future__ import annotations

from toolkit.sim.campaign import simulate, simulate_campaign
from toolkit.sim.closed_loop import ClosedLoopResult, Controller, Episode, run_episodes
from toolkit.sim.plant import Plant, PlantState, PulseRun, encoder_reading
from toolkit.sim.rig import Rig, bundled_rigs, load_rig
from toolkit.sim.shapes import PulseShape, check_shapes, grid_shapes, read_plan, rectangular

__all__ = [
    "ClosedLoopResult",
    "Controller",
    "Episode",
    "Plant",
    "PlantState",
    "PulseRun",
    "PulseShape",
    "Rig",
    "bundled_rigs",
    "check_shapes",
    "encoder_reading",
    "grid_shapes",
    "load_rig",
    "read_plan",
    "rectangular",
    "run_episodes",
    "simulate",
    "simulate_campaign",
]
