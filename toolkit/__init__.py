"""Precise positioning of mechanisms with stick-slip friction by fuzzy-logic torque pulses.

The method is Popović, Gorinevsky and Goldenberg, "High precision positioning of a mechanism with
nonlinear friction using a fuzzy logic pulse controller". The library mirrors the pipeline of
commands: ``toolkit.ingest`` (experiments -> response statistics), ``toolkit.design`` (response ->
controller table), ``toolkit.export`` and ``toolkit.verify``.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("pulse-toolkit")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
