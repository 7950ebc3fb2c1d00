"""Precise positioning of mechanisms with stick-slip friction by fuzzy-logic torque pulses.

The method is Popović, Gorinevsky and Goldenberg, "High precision positioning of a mechanism with
nonlinear friction using a fuzzy logic pulse controller". The library mirrors the pipeline of
commands: ``toolkit.simulate`` (rig -> experiments), ``toolkit.ingest`` (experiments -> response
statistics), ``toolkit.design`` (response -> controller table), ``toolkit.certify``,
``toolkit.export`` and ``toolkit.verify``. Each stage is a module too (``toolkit.ingest.
read_experiments``, ...), callable as its stage function; stages load on first use.
"""

from __future__ import annotations

import importlib
from typing import Any

_STAGES = ("ingest", "design", "certify", "export", "verify")

__all__ = ["__version__", "simulate", *_STAGES]


def __getattr__(name: str) -> Any:
    """Import a stage on first use (PEP 562): ``import toolkit`` stays light (no cvxpy)."""
    if name == "__version__":
        from toolkit._version import __version__

        return __version__
    if name in _STAGES:
        return importlib.import_module(f"toolkit.{name}")
    if name == "simulate":
        from toolkit.sim import simulate

        return simulate
    raise AttributeError(f"module 'toolkit' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
