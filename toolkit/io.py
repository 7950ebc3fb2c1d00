"""Atomic, deterministic writing of the toolkit's artefacts, and hashed reading of its inputs.

Every output is written to a temporary file beside its destination and renamed over it only when
complete, so a failed run leaves nothing half-written. Every input is hashed as it is read (the
file's bytes, or the Arrow IPC stream of a table given in memory) for the provenance of what was
made from it.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
import shutil
import tempfile
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from toolkit.errors import DataError, MissingFileError

__all__ = [
    "atomic_directory",
    "atomic_path",
    "file_sha256",
    "ipc_sha256",
    "json_text",
    "jsonable",
    "read_parquet_hashed",
    "write_json",
    "write_parquet",
]


@contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path to write; it replaces ``path`` only if the block succeeds.

    Parameters
    ----------
    path : path-like
        The destination file; its folder is created if need be.
    """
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
    """Write a table to Parquet atomically and byte-reproducibly (no writer timestamps).

    Parameters
    ----------
    table : pyarrow.Table
        The table, with its schema metadata.
    path : path-like
        The file to write.
    """
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp, compression="zstd", write_statistics=True)


def jsonable(value: Any) -> Any:
    """Plain JSON types: numpy scalars become Python numbers, NaN and infinities None.

    Parameters
    ----------
    value : Any
        Nested mappings, sequences, numpy arrays and scalars.

    Returns
    -------
    Any
        The same structure of dicts (with string keys), lists, numbers, strings and None.
    """
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple | np.ndarray):
        return [jsonable(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def json_text(data: Any) -> str:
    """JSON with sorted keys, two-space indents and a trailing newline, for stable diffs.

    Parameters
    ----------
    data : Any
        Plain JSON types (see :func:`jsonable`).

    Returns
    -------
    str
        The text, ending in a newline.
    """
    return json.dumps(data, indent=2, sort_keys=True, ensure_ascii=False) + "\n"


def write_json(data: Any, path: str | os.PathLike[str]) -> None:
    """Write :func:`json_text` of ``data`` atomically.

    Parameters
    ----------
    data : Any
        Plain JSON types.
    path : path-like
        The file to write.
    """
    with atomic_path(path) as tmp:
        tmp.write_text(json_text(data), encoding="utf-8")


def read_parquet_hashed(path: str | os.PathLike[str]) -> tuple[pa.Table, str]:
    """A Parquet file and the SHA-256 of its bytes (the provenance of what was read).

    Parameters
    ----------
    path : path-like
        The Parquet file.

    Returns
    -------
    table : pyarrow.Table
        Its contents, with the schema metadata.
    sha256 : str
        SHA-256 of the file's bytes, in hexadecimal.

    Raises
    ------
    MissingFileError
        The file does not exist.
    DataError
        It is not Parquet.
    """
    path = Path(path)
    if not path.is_file():
        raise MissingFileError(path)
    raw = path.read_bytes()
    try:
        table = pq.read_table(io.BytesIO(raw))
    except (pa.ArrowInvalid, OSError) as err:
        raise DataError(f"not a Parquet file ({err})", file=str(path)) from None
    return table, hashlib.sha256(raw).hexdigest()


def file_sha256(path: str | os.PathLike[str]) -> str:
    """SHA-256 of a file's bytes, read in blocks of 1 MiB (for files too large to hold twice).

    Parameters
    ----------
    path : path-like
        The file.

    Returns
    -------
    str
        The hash in hexadecimal.
    """
    digest = hashlib.sha256()
    with Path(path).open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def ipc_sha256(table: pa.Table) -> str:
    """SHA-256 of a table's Arrow IPC stream: the hash of a table given in memory, not as a file.

    Parameters
    ----------
    table : pyarrow.Table
        The table (its schema, metadata included, and its data).

    Returns
    -------
    str
        The hash in hexadecimal.
    """
    sink = pa.BufferOutputStream()
    with pa.ipc.new_stream(sink, table.schema) as writer:
        writer.write_table(table)
    return hashlib.sha256(sink.getvalue().to_pybytes()).hexdigest()
