"""The ingest stage: experiment logs in, the displacement statistics per pulse shape out.

The first stage of the pipeline (docs/architecture.md): experiment logs (Parquet or CSV files,
directories of them or tables in memory, one row per pulse applied from rest,
``schemas/experiments.schema.json``; a mapping renames a rig's columns and converts their units)
are read and validated with their steady state (:mod:`toolkit.ingest.experiments`), matched to
pulse shapes (:mod:`toolkit.ingest.matching`), and summarised per shape (:mod:`toolkit.response`)
by :func:`ingest` (:mod:`toolkit.ingest.stage`). ROS bags are cut into experiments by
:mod:`toolkit.ingest.bags`.
"""

from __future__ import annotations

from toolkit._stage import callable_as
from toolkit.ingest.bags import BagLog, BagOptions, read_bag
from toolkit.ingest.experiments import (
    AMPLITUDE_DECIMALS,
    DURATION_DECIMALS,
    IN_MEMORY_FRAME,
    IN_MEMORY_TABLE,
    SETTLE_WINDOW,
    UNITS,
    Experiments,
    SourceFile,
    parse_mapping,
    read_experiments,
)
from toolkit.ingest.matching import Shapes, match_shapes
from toolkit.ingest.stage import ingest

__all__ = [
    "AMPLITUDE_DECIMALS",
    "DURATION_DECIMALS",
    "IN_MEMORY_FRAME",
    "IN_MEMORY_TABLE",
    "SETTLE_WINDOW",
    "UNITS",
    "BagLog",
    "BagOptions",
    "Experiments",
    "Shapes",
    "SourceFile",
    "ingest",
    "match_shapes",
    "parse_mapping",
    "read_bag",
    "read_experiments",
]

callable_as(__name__, ingest)  # toolkit.ingest(...) is toolkit.ingest.ingest(...)
