"""Stage modules that can be called: ``toolkit.ingest(...)`` is ``toolkit.ingest.ingest(...)``.

The library API mirrors the commands (DESIGN.md: ``toolkit.ingest(...)``, ``toolkit.design(...)``)
while each stage is also a module with more in it (``toolkit.ingest.read_experiments``). A stage's
module is therefore made callable as its stage function; ``toolkit/__init__.py`` imports a stage
only when it is first used, so ``import toolkit`` (and every CLI start) stays light.
"""

from __future__ import annotations

import inspect
import sys
import types
from collections.abc import Callable
from typing import Any

__all__ = ["StageModule", "callable_as"]


class StageModule(types.ModuleType):
    """A module whose call is its stage function."""

    _stage: Callable[..., Any]

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        return self._stage(*args, **kwargs)


def callable_as(module_name: str, stage: Callable[..., Any]) -> None:
    """Make the module ``module_name`` callable as ``stage`` (with its signature, for help).

    Parameters
    ----------
    module_name : str
        Name of an imported module in ``sys.modules``, usually the caller's ``__name__``; its
        class becomes :class:`StageModule`.
    stage : callable
        The stage function a call of the module runs, with the same arguments.
    """
    module = sys.modules[module_name]
    module.__class__ = StageModule
    module._stage = stage  # type: ignore[attr-defined]
    module.__signature__ = inspect.signature(stage)  # type: ignore[attr-defined]
