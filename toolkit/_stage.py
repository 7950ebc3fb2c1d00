"""Stage modules that can be called: ``toolkit.ingest(...)`` is ``toolkit.ingest.ingest(...)``.

The library API mirrors the commands (docs/architecture.md: ``toolkit.ingest(...)``,
``toolkit.design(...)``) while each stage is also a module with more in it
(``toolkit.ingest.read_experiments``). A stage's module is therefore made callable as its stage
function, and its help (``help(toolkit.ingest)``) starts with what a call needs: the function's
summary, its call signature and the rest of its docstring, then the module's own text.
``toolkit/__init__.py`` imports a stage only when it is first used, so ``import toolkit`` (and
every CLI start) stays light.
"""

from __future__ import annotations

import inspect
import sys
import textwrap
import types
from collections.abc import Callable
from typing import Any

__all__ = ["StageModule", "callable_as", "stage_doc"]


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
    module.__doc__ = stage_doc(module_name, stage, module.__doc__)


def _call_lines(call: str, stage: Callable[..., Any], width: int) -> list[str]:
    """``call(parameters) -> return``: the stage's signature without the parameters' types (its
    docstring gives them), wrapped to ``width`` columns."""
    signature = inspect.signature(stage)
    plain = signature.replace(
        parameters=[
            p.replace(annotation=inspect.Parameter.empty) for p in signature.parameters.values()
        ],
        return_annotation=inspect.Signature.empty,
    )
    text = f"{call}{plain}"
    returns = signature.return_annotation
    if returns is not inspect.Signature.empty:
        text += f" -> {returns if isinstance(returns, str) else inspect.formatannotation(returns)}"
    return textwrap.wrap(
        text, width=width, subsequent_indent="    ", break_long_words=False, break_on_hyphens=False
    )


def stage_doc(module_name: str, stage: Callable[..., Any], module_doc: str | None) -> str:
    """The docstring of a stage module: its stage function's documentation first.

    The function's summary line (the module's synopsis in ``help()``), the call with its
    parameters, the rest of the function's docstring, then the module's own docstring under the
    heading ``Module <name>``.

    Parameters
    ----------
    module_name : str
        The module's name, which is also how it is called (``toolkit.ingest``).
    stage : callable
        The stage function.
    module_doc : str or None
        The module's own docstring.

    Returns
    -------
    str
        The combined docstring, without common indentation.
    """
    summary, _, details = (inspect.getdoc(stage) or "").partition("\n")
    parts = [
        summary.strip() or f"Call {module_name}(...).",
        "\n".join(_call_lines(module_name, stage, 96)),
    ]
    if details.strip():
        parts.append(details.strip("\n"))
    if module_doc and module_doc.strip():
        heading = f"Module {module_name}"
        parts.append(f"{heading}\n{'-' * len(heading)}\n{inspect.cleandoc(module_doc)}")
    return "\n\n".join(parts) + "\n"
