"""The design: the node set that satisfies condition (10), its certificate and Corollary 2.1.

The paper (section 3) picks the interpolation nodes of the fuzzy-logic controller by hand and checks
the stability margin by eye (Fig. 7b). Here the node set is computed, and proved:

* **Condition (10).** For a desired displacement d the controller emits the weighted sum of the two
  bracketing nodes' pulses (eq. 13). With displacement bounds [lower, upper] of that emitted pulse
  and the midrange centre, the left-hand side of (10) is
  ``(scatter + |centre − d|)/|d| = max(upper − d, d − lower)/|d|`` (:mod:`toolkit.condition`);
  (10) holds where it is below α. The bounds of every pulse the runtime can emit come from the
  response table (:mod:`toolkit.design.model`).
* **The node graph** (:mod:`toolkit.design.graph`): valid segments between candidate nodes, per
  direction; blends across durations only on measured evidence, and :mod:`toolkit.design.blends`
  plans the ones worth measuring (``toolkit plan``).
* **The node set** (:mod:`toolkit.design.paths`): paths from the zero node to the sink, exact
  dynamic programmes. The promise is checked later on fresh data (:mod:`toolkit.certify`), and a
  node costs nearly nothing in any runtime, so the default objective (``reserve``) aims at that
  check: condition (10) at ``(1 - reserve) alpha`` (:func:`toolkit.condition.design_alpha`),
  the smallest deadzone at which that holds within a node budget, then the largest worst-case
  margin within the budget, then the fewest nodes; with a node at or beyond each end of the range
  where the candidates reach it (as the paper's Table 2 covers ±Θ* by its end nodes), so that no
  error in range is served by an end node's pulse alone. ``objective="fewest"`` is the minimal
  node set at alpha itself (lexicographic: node count, then the bottleneck max of the left-hand
  side, then its sum). Where none exists, :mod:`toolkit.design.diagnosis` says why.
* **Deadzone.** No pulse for ``|e| <= deadzone``; (10) is checked for ``|d| > deadzone``.
  ``deadzone="auto"`` is the smallest deadzone at which a design exists at the design alpha
  (a minimax path; under a node budget, a bisection).
* **Corollary 2.1.** ``max_pulses = Integer[(ln Δo − ln Θ*)/ln α] + 1`` (floor), with
  Δo = max(deadzone, 1): errors are integers, so |e| < 1 means e = 0.

The certificate of every design is checked again through the reference runtime before anything is
written (:func:`recheck`). The stage itself is :mod:`toolkit.design.stage` (:func:`design`), the
certificate of the chosen nodes :mod:`toolkit.design.certificate`, and the :class:`Design` it
returns :mod:`toolkit.design.result`.
"""

from __future__ import annotations

from toolkit._stage import callable_as
from toolkit.design.document import PULSE_PERIOD_STEP, nodes_text, recheck
from toolkit.design.given import GivenTable, given_nodes
from toolkit.design.paths import OBJECTIVES
from toolkit.design.result import Design
from toolkit.design.stage import DEFAULT_NODE_BUDGET, TIE_BREAKS, design

__all__ = [
    "DEFAULT_NODE_BUDGET",
    "OBJECTIVES",
    "PULSE_PERIOD_STEP",
    "TIE_BREAKS",
    "Design",
    "GivenTable",
    "design",
    "given_nodes",
    "nodes_text",
    "recheck",
]

callable_as(__name__, design)  # toolkit.design(...) is toolkit.design.design(...)
