"""Atomic, deterministic writing of the toolkit's artefacts.

Every output is written to a temporary file beside its destination and renamed over it only when
complete, so a failed run leaves nothing half-written.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq


@contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path to write; it replaces ``path`` only if the block succeeds."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual file mode
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextmanager
def atomic_directory(path: str | os.PathLike[str], *, force: bool = False) -> Iterator[Path]:
    """Yield a temporary directory; it becomes ``path`` only if the block succeeds.

    Parameters
    ----------
    path : path-like
        The destination directory. It must not exist or be empty, unless ``force``.
    force : bool
        Replace an existing, non-empty directory.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    try:
        yield tmp
        if path.exists():
            if any(path.iterdir()) and not force:
                raise FileExistsError(f"{path}: exists and is not empty (use --force)")
            shutil.rmtree(path)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)


def write_parquet(table: pa.Table, path: str | os.PathLike[str]) -> None:
    """Write a table to Parquet atomically and byte-reproducibly (no writer timestamps)."""
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp, compression="zstd", write_statistics=True)


def json_text(data: Any) -> str:
    """JSON with sorted keys, two-space indents and a trailing newline, for stable diffs."""
    return json.dumps(data, indent=2, sort_keys=True, ensure_ascii=False) + "\n"


def write_json(data: Any, path: str | os.PathLike[str]) -> None:
    """Write :func:`json_text` of ``data`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(json_text(data), encoding="utf-8")


def read_parquet_hashed(path: str | os.PathLike[str]) -> tuple[pa.Table, str]:
    """A Parquet file and the SHA-256 of its bytes (the provenance of what was read).

    Raises
    ------
    UsageError
        The file does not exist.
    DataError
        It is not Parquet.
    """
    from toolkit.errors import DataError, UsageError

    path = Path(path)
    if not path.is_file():
        raise UsageError(f"{path}: no such file")
    raw = path.read_bytes()
    try:
        table = pq.read_table(io.BytesIO(raw))
    except (pa.ArrowInvalid, OSError) as err:
        raise DataError(f"not a Parquet file ({err})", file=str(path)) from None
    return table, hashlib.sha256(raw).hexdigest()
