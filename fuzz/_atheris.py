"""Running a harness under atheris: the toolkit instrumented for coverage, libFuzzer's options.

``python -m fuzz.fuzz_plan [libFuzzer options] [corpus folders]`` calls :func:`fuzz` with the
harness's check and mutator. Only this module and :mod:`fuzz._mutate` import atheris.
"""

from __future__ import annotations

import importlib
import os
import pkgutil
import sys
from collections.abc import Callable

__all__ = ["fuzz"]


def _import_toolkit() -> None:
    """Import every module of the package, so that all of it is instrumented (the commands
    import their stages lazily, which would be after instrumentation)."""
    import toolkit

    for module in pkgutil.walk_packages(toolkit.__path__, "toolkit."):
        if module.name == "toolkit.__main__":  # runs the command line
            continue
        try:
            importlib.import_module(module.name)
        except ImportError:  # an optional dependency (none is needed by the readers)
            continue


def suppressed(check: Callable[[bytes], None], names: str) -> Callable[[bytes], None]:
    """``check``, but for the exceptions ``names`` match, which it lets pass.

    A known finding that cannot be fixed yet would stop every run at once; ``FUZZ_IGNORE`` names
    it, by text found in ``ClassName: message`` (``FUZZ_IGNORE=ArrowNotImplementedError,
    experiments.py:1026``: the class, or the file and line of a warning), so the fuzzer goes on
    looking for others. The replay of the corpora never suppresses anything.

    Parameters
    ----------
    check : callable(bytes)
        The harness.
    names : str
        Comma-separated texts.

    Returns
    -------
    callable(bytes)
    """
    ignore = {n.strip() for n in names.split(",") if n.strip()}
    if not ignore:
        return check

    def run(data: bytes) -> None:
        try:
            check(data)
        except Exception as err:
            text = f"{type(err).__name__}: {err}"
            if not any(name in text for name in ignore):
                raise

    return run


def fuzz(
    check: Callable[[bytes], None], mutator: Callable[[bytes, int, int], bytes] | None
) -> None:
    """Fuzz ``check`` with libFuzzer's options from ``sys.argv`` (``-max_total_time=60`` ...).

    Parameters
    ----------
    check : callable(bytes)
        The harness: raises on a finding.
    mutator : callable(data, max_size, seed) -> bytes, optional
        The structure-aware mutator (:mod:`fuzz._mutate`).
    """
    import atheris

    with atheris.instrument_imports(include=["toolkit"]):
        _import_toolkit()
    target = suppressed(check, os.environ.get("FUZZ_IGNORE", ""))
    if mutator is None:
        atheris.Setup(sys.argv, target)
    else:
        atheris.Setup(sys.argv, target, custom_mutator=mutator)
    atheris.Fuzz()
