"""The response artefact: displacement statistics per pulse shape (paper, sections 2.1 and 3).

Identification, the first half of section 3 of the paper: for every pulse shape the repeats of
the experiment give the centre Δθctr, the extremes Δθmin and Δθmax and the scatter
|Δθmax − Δθctr| that enter condition (10)::

    (|Δθmax − Δθctr| + |Δθctr − Δθd|) / |Δθd| < alpha < 1                               (10)

:func:`build_response` (:mod:`toolkit.response.build`) computes, from the per-experiment
displacements that :mod:`toolkit.ingest` matched to pulse shapes, the statistics and inflated
bounds per shape and the estimate of ξ (:mod:`toolkit.response.statistics`), the check of the
modelling assumption that the displacement does not depend on the initial position
(:mod:`toolkit.response.position`) and the shape-constrained fits per duration
(:mod:`toolkit.response.fits`). The result is a :class:`Response`
(:mod:`toolkit.response.artefact`): the table of ``schemas/response.schema.json`` and its
metadata, with its readable summary (:mod:`toolkit.response.summary`). :func:`read_response` is
the one reader of ``response.parquet``; :func:`as_response` accepts a table in memory too.
"""

from __future__ import annotations

from toolkit.response.artefact import (
    IN_MEMORY,
    KINDS,
    METADATA_KEY,
    Response,
    as_response,
    from_arrow,
    read_response,
)
from toolkit.response.build import build_response
from toolkit.response.fits import (
    DEFAULT_ENVELOPE_SMOOTHING,
    DEFAULT_SMOOTHING,
    clear_fit_cache,
    fit_cache_info,
    fit_curves,
)
from toolkit.response.position import position_check
from toolkit.response.statistics import (
    CENTRE_RULES,
    DEFAULT_CONFIDENCE,
    DEFAULT_COVERAGE,
    DEFAULT_WINDOW,
    DEFAULT_XI_MIN_CENTRE,
    estimate_xi,
    inflated_bounds,
    noise_scale,
    shape_statistics,
)

__all__ = [
    "CENTRE_RULES",
    "DEFAULT_CONFIDENCE",
    "DEFAULT_COVERAGE",
    "DEFAULT_ENVELOPE_SMOOTHING",
    "DEFAULT_SMOOTHING",
    "DEFAULT_WINDOW",
    "DEFAULT_XI_MIN_CENTRE",
    "IN_MEMORY",
    "KINDS",
    "METADATA_KEY",
    "Response",
    "as_response",
    "build_response",
    "clear_fit_cache",
    "estimate_xi",
    "fit_cache_info",
    "fit_curves",
    "from_arrow",
    "inflated_bounds",
    "noise_scale",
    "position_check",
    "read_response",
    "shape_statistics",
]
