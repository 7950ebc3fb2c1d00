"""One worker thread for work that overlaps with the caller's (numpy and hashlib release the GIL).

Ingest has two cores' worth of work on large logs: the duplicate-id check, the file hashes and the
initial-position check run here while the main thread validates, matches shapes and computes the
statistics. One worker, so queued work runs in the order it was submitted.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any, Generic, TypeVar

__all__ = ["Shared", "submit"]

T = TypeVar("T")

_WORKER: ThreadPoolExecutor | None = None


def submit(fn: Callable[..., T], *args: Any) -> Future[T]:
    """Run ``fn(*args)`` on the background worker; ``.result()`` returns it or raises its error.

    The worker thread is started on the first call; calls run one at a time, in the order they
    were submitted.

    Parameters
    ----------
    fn : callable
        The function to run.
    *args
        Its positional arguments.

    Returns
    -------
    concurrent.futures.Future
        The future of ``fn(*args)``.
    """
    global _WORKER
    if _WORKER is None:
        _WORKER = ThreadPoolExecutor(max_workers=1, thread_name_prefix="toolkit-background")
    return _WORKER.submit(fn, *args)


class Shared(Generic[T]):
    """Calls of one function started on the worker; :meth:`results` runs here the ones it has not
    begun, from the last, so the caller's thread and the worker finish them together.

    Parameters
    ----------
    fn : callable
        A function without side effects (who runs a call does not change its result).
    calls : sequence of tuple
        The arguments of each call.
    """

    def __init__(self, fn: Callable[..., T], calls: Sequence[tuple[Any, ...]]) -> None:
        self._fn = fn
        self._calls = list(calls)
        self._futures = [submit(fn, *args) for args in self._calls]

    def results(self) -> list[T]:
        """The results in the order of the calls (raising the first call's error, if any)."""
        here: dict[int, T] = {}
        for i in reversed(range(len(self._futures))):
            if self._futures[i].cancel():  # not begun: run it on this thread instead
                here[i] = self._fn(*self._calls[i])
        return [here[i] if i in here else f.result() for i, f in enumerate(self._futures)]
