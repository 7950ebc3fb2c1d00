"""One worker thread for work that overlaps with the caller's (numpy and hashlib release the GIL).

Ingest has two cores' worth of work on large logs: the duplicate-id check, the file hashes and the
initial-position check run here while the main thread validates, matches shapes and computes the
statistics. One worker, so queued work runs in the order it was submitted.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any, TypeVar

T = TypeVar("T")

_WORKER: ThreadPoolExecutor | None = None


def submit(fn: Callable[..., T], *args: Any) -> Future[T]:
    """Run ``fn(*args)`` on the background worker; ``.result()`` returns it or raises its error."""
    global _WORKER
    if _WORKER is None:
        _WORKER = ThreadPoolExecutor(max_workers=1, thread_name_prefix="toolkit-background")
    return _WORKER.submit(fn, *args)
