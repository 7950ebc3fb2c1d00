"""Atomic, deterministic writing of the toolkit's artefacts, and hashed reading of its inputs.

Every output is written to a temporary file beside its destination and renamed over it only when
complete, so a failed run leaves nothing half-written. Every input is hashed as it is read for
the provenance of what was made from it. A table is hashed by its content, not by the bytes of the
file that holds it (:func:`content_sha256`): a Parquet file records the library and version that
wrote it and lays out its row groups as that writer chose, so the same data written by another
pyarrow would otherwise name other data. Text files (CSV, JSON) are hashed by their bytes.

Output folders (exports, reports) carry a manifest, :data:`MANIFEST`, listing every file the
toolkit wrote and its sha256. ``--force`` replaces a folder only when everything in it is what
its manifest lists, unchanged: a file the toolkit did not write (or one edited since) stops the
replacement with its name, so a mistyped ``--out`` never deletes a user's files. The new folder
is complete before it takes the old one's place, in one atomic exchange of the two (Linux's
``renameat2(RENAME_EXCHANGE)``), and the old one is deleted only after the swap.
"""

from __future__ import annotations

import ctypes
import errno
import hashlib
import io
import json
import math
import os
import shutil
import stat
import tempfile
from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from toolkit.errors import (
    DataError,
    FileSystemError,
    MissingFileError,
    ToolkitError,
    file_system_error,
)

__all__ = [
    "MANIFEST",
    "atomic_directory",
    "atomic_path",
    "check_column_names",
    "check_output_folder",
    "check_replaceable",
    "content_sha256",
    "data_sha256",
    "file_sha256",
    "input_error",
    "json_text",
    "jsonable",
    "one_line",
    "parquet_sha256",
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

    Raises
    ------
    FileSystemError
        The file system refused the write (no space left, read-only, permission denied, a
        folder at ``path``): ``cannot write PATH: ...``; the temporary file is removed and an
        earlier ``path`` left as it was.
    """
    path = Path(path)
    with _writing(path):
        _make_parent(path)
        fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        os.close(fd)
        tmp = Path(name)
        try:
            yield tmp
            os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual file mode
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)


@contextmanager
def _writing(path: Path) -> Iterator[None]:
    """The file system's errors of writing ``path`` as :class:`toolkit.errors.FileSystemError`:
    ``cannot write PATH: no space left on device`` (the destination named, not the temporary
    file; the toolkit's own errors, and OSErrors without an errno, as they are)."""
    try:
        yield
    except OSError as err:
        converted = file_system_error(err, path, "write")
        if converted is err:
            raise
        raise converted from err


def _make_parent(path: Path) -> None:
    """Create the folder of ``path`` if need be; a file where a folder of the path should be is
    ``cannot write PATH: a part of the path is not a directory``."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except FileExistsError:  # mkdir says EEXIST for a file in the way
        raise FileSystemError(path, errno.ENOTDIR, "write") from None


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


MANIFEST = ".toolkit-manifest.json"
"""Name of the manifest in every output folder: ``{"files": {relpath: sha256}, "written_by":
"pulse-toolkit"}``, relpaths POSIX and sorted, the manifest itself not listed."""


def _tree(folder: Path) -> list[str]:
    """Every file under ``folder`` (symbolic links included, not followed), POSIX, sorted."""
    found = []
    for root, dirs, files in os.walk(folder):
        base = Path(root)
        links = [d for d in dirs if (base / d).is_symlink()]
        dirs[:] = [d for d in dirs if d not in links]
        found += [(base / f).relative_to(folder).as_posix() for f in (*files, *links)]
    return sorted(found)


def _manifest_text(folder: Path) -> str:
    """The manifest of the files under ``folder`` (the manifest itself excluded)."""
    files = {rel: file_sha256(folder / rel) for rel in _tree(folder) if rel != MANIFEST}
    return json_text({"files": files, "written_by": "pulse-toolkit"})


def _derived(rel: str) -> bool:
    """Python's byte-code cache, which running an exported module writes beside it."""
    parts = rel.split("/")
    return len(parts) >= 2 and parts[-2] == "__pycache__" and parts[-1].endswith(".pyc")


def check_replaceable(path: str | os.PathLike[str]) -> None:
    """Refuse to replace a folder holding anything the toolkit did not write there.

    A folder that does not exist or is empty may be written. Otherwise it must hold the
    toolkit's :data:`MANIFEST`, and every other file in it must be listed there with its sha256
    unchanged (files it lists may be missing; Python's ``__pycache__/*.pyc`` are allowed).

    Parameters
    ----------
    path : path-like
        The folder that would be replaced.

    Raises
    ------
    FileExistsError
        With the first file (in sorted order) the toolkit did not write, or changed since, and
        what to do about it.
    """
    path = Path(path)
    if not path.is_dir() or not any(path.iterdir()):
        return
    files = _tree(path)
    keep = "remove it yourself or choose another output folder"
    manifest = path / MANIFEST
    listed: dict[str, str] = {}
    if MANIFEST in files and manifest.is_file() and not manifest.is_symlink():
        try:
            listed = json.loads(manifest.read_text(encoding="utf-8"))["files"]
        except (ValueError, KeyError, TypeError, UnicodeDecodeError):
            raise FileExistsError(
                f"{path}: its {MANIFEST} is unreadable, so what the toolkit wrote there is "
                f"unknown; nothing was replaced ({keep})"
            ) from None
        if not isinstance(listed, dict):
            listed = {}
    else:
        raise FileExistsError(
            f"{path}: not a folder the toolkit wrote (no {MANIFEST}), it holds {files[0]}; "
            f"--force replaces only the toolkit's own output, nothing was replaced ({keep})"
        )
    for rel in files:
        if rel == MANIFEST or _derived(rel):
            continue
        if rel not in listed or (path / rel).is_symlink():
            raise FileExistsError(
                f"{path}: holds {rel}, which the toolkit did not write; nothing was replaced "
                f"({keep})"
            )
        if file_sha256(path / rel) != listed[rel]:
            raise FileExistsError(
                f"{path}: {rel} was changed since the toolkit wrote it; nothing was replaced "
                f"({keep})"
            )


def check_output_folder(path: str | os.PathLike[str], *, force: bool) -> None:
    """Refuse, before anything is generated, an output folder that may not be written.

    Parameters
    ----------
    path : path-like
        The output folder.
    force : bool
        Accept a non-empty folder the toolkit wrote (:func:`check_replaceable`).

    Raises
    ------
    FileExistsError
        ``path`` is a file, a non-empty folder without ``force``, or with ``force`` a folder
        holding anything the toolkit did not write.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise FileExistsError(f"{path}: exists and is not a directory")
    if path.is_dir() and any(path.iterdir()) and not force:
        raise FileExistsError(f"{path}: exists and is not empty (use --force to replace it)")
    if force:
        check_replaceable(path)


_RENAME_EXCHANGE = 2  # <linux/fs.h>
_AT_FDCWD = -100


def _exchange(a: Path, b: Path) -> bool:
    """Swap two existing paths in one atomic rename (Linux ``renameat2`` with RENAME_EXCHANGE).

    Returns
    -------
    bool
        True when swapped; False, with nothing changed, where the system or the file system does
        not support the exchange.
    """
    try:
        renameat2 = ctypes.CDLL(None, use_errno=True).renameat2
    except (AttributeError, OSError):  # not glibc >= 2.28, or not Linux
        return False
    if renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    code = ctypes.get_errno()
    if code in (errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP):
        return False
    raise OSError(code, os.strerror(code), str(b))


@contextmanager
def atomic_directory(path: str | os.PathLike[str], *, force: bool = False) -> Iterator[Path]:
    """Yield a temporary directory; it becomes ``path``, with its manifest, only if the block
    succeeds.

    The manifest (:data:`MANIFEST`) is written into the directory after the block. An existing
    ``path`` is then exchanged with the new directory in one atomic rename (:func:`_exchange`) and
    the old one deleted last: a crash at any point leaves the old folder or the new one at
    ``path``, never a mix and never neither. Where the exchange is not supported (not Linux, or a
    file system without it) the old folder is renamed aside and the new one renamed into place;
    a crash between those two renames leaves ``path`` missing, with the old folder kept beside it
    in ``.<name>.*.old``.

    Parameters
    ----------
    path : path-like
        The destination directory. It must not exist or be empty, unless ``force``, and with
        ``force`` it may hold only what the toolkit wrote there (:func:`check_replaceable`).
    force : bool
        Replace an existing, non-empty directory the toolkit wrote.

    Raises
    ------
    FileExistsError
        ``path`` is not empty (without ``force``) or holds files the toolkit did not write.
    FileSystemError
        The file system refused a write (no space left, read-only, permission denied):
        ``cannot write PATH: ...``; the temporary directory is removed and an earlier ``path``
        left as it was.
    """
    path = Path(path)
    with _writing(path):
        _make_parent(path)
        tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
        aside: Path | None = None
        try:
            yield tmp
            (tmp / MANIFEST).write_text(_manifest_text(tmp), encoding="utf-8")
            os.chmod(tmp / MANIFEST, 0o644)
            if path.exists():
                if any(path.iterdir()) and not force:
                    raise FileExistsError(f"{path}: exists and is not empty (use --force)")
                check_replaceable(path)
                if _exchange(tmp, path):
                    return  # tmp now holds the old folder; it is deleted below
                aside = Path(
                    tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".old", dir=path.parent)
                )
                os.replace(path, aside / path.name)
            os.replace(tmp, path)
            if aside is not None:
                shutil.rmtree(aside)
                aside = None
        finally:
            if tmp.is_symlink():  # path was a link to a folder: the exchange left the link here
                tmp.unlink()
            elif tmp.exists():
                shutil.rmtree(tmp)
            if aside is not None and not path.exists() and (aside / path.name).exists():
                os.replace(aside / path.name, path)  # the swap failed half-way: put the old back
            if aside is not None and aside.exists():
                shutil.rmtree(aside)


def input_error(
    path: str | os.PathLike[str], what: str = "file", *, folder: bool = False
) -> ToolkitError:
    """The error for an input that is not there as a readable file (or folder): why not.

    ``Path.exists()`` and ``Path.is_file()`` say False for a symbolic link loop as for a missing
    file; this asks the file system (``os.stat``) which it is.

    Parameters
    ----------
    path : path-like
        The input asked for.
    what : str
        What it should have been, for :class:`toolkit.errors.MissingFileError` (``file``,
        ``file or directory``, ``export folder``).
    folder : bool
        A folder was expected (a file there is ``not a directory``); else a file (a folder there
        is ``is a directory, not a file``). Where either would do, the error is only raised
        when neither is there, and this says which error of the file system that was.

    Returns
    -------
    ToolkitError
        :class:`toolkit.errors.MissingFileError` when nothing is there (a dangling link too);
        :class:`toolkit.errors.FileSystemError` (``cannot read PATH: ...``) for a symbolic link
        loop, a part of the path that is a file, a name too long, a permission refused, or a
        folder where a file was expected (and the other way round).
    """
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        return MissingFileError(path, what)
    except OSError as err:
        converted = file_system_error(err, path, "read")
        return converted if isinstance(converted, ToolkitError) else MissingFileError(path, what)
    if stat.S_ISDIR(mode) and not folder:
        return FileSystemError(path, errno.EISDIR, "read")
    if folder and not stat.S_ISDIR(mode):
        return FileSystemError(path, errno.ENOTDIR, "read", words="is a file, not a directory")
    return MissingFileError(path, what)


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
    """A Parquet file and the SHA-256 of its content (the provenance of what was read).

    Parameters
    ----------
    path : path-like
        The Parquet file.

    Returns
    -------
    table : pyarrow.Table
        Its contents, with the schema metadata.
    sha256 : str
        :func:`content_sha256` of the table, in hexadecimal: the same whatever library wrote the
        file, and the same as the hash of the table given in memory.

    Raises
    ------
    MissingFileError
        The file does not exist.
    FileSystemError
        It cannot be read (a symbolic link loop, a folder, permission denied).
    DataError
        It is not Parquet.
    """
    path = Path(path)
    if not path.is_file():
        raise input_error(path)
    try:
        data = path.read_bytes()
    except OSError as err:
        raise file_system_error(err, path, "read") from err
    try:
        table = pq.read_table(io.BytesIO(data))
    except (pa.ArrowException, OSError) as err:  # ArrowNotImplementedError too (int128 ...)
        raise DataError(f"not a Parquet file ({one_line(err)})", file=str(path)) from None
    check_column_names(table.schema, str(path))
    return table, content_sha256(table)


def check_column_names(schema: pa.Schema, file: str) -> None:
    """Refuse a table whose column names are not UTF-8 text.

    Parquet stores names as bytes; pyarrow reads any, and raises UnicodeDecodeError only when a
    name is asked for.

    Parameters
    ----------
    schema : pyarrow.Schema
        The schema read.
    file : str
        The file, for the message.

    Raises
    ------
    DataError
        ``a column name is not UTF-8 text``.
    """
    try:
        schema.names  # noqa: B018 (decoded on access)
    except UnicodeDecodeError:
        raise DataError("a column name is not UTF-8 text", file=file) from None


def one_line(err: BaseException) -> str:
    """An error's text on one line (Arrow ends some messages with a newline, or splits them).

    Parameters
    ----------
    err : BaseException
        The error.

    Returns
    -------
    str
        Its message, runs of whitespace (newlines included) as one space.
    """
    return " ".join(str(err).split())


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


WRITER_METADATA = (b"pandas", b"ARROW:schema")
"""Schema metadata keys that describe the writer, not the data: pandas records its own version and
pyarrow's there, and pyarrow keeps the serialised schema it wrote."""


def content_sha256(table: pa.Table) -> str:
    """SHA-256 of a table's content: the hash that names its data.

    The content is the schema (column names, their types, the schema metadata less
    :data:`WRITER_METADATA`) and, per column, which rows are null and the values of the others.
    It does not depend on what a file's writer chose and a reader may give back otherwise: the
    chunks in memory or row groups in a file, the compression, the library and version that
    wrote it, the values that happen to lie under null slots, 32- or 64-bit offsets (``string``
    and ``large_string`` are one type here, as are the list types), dictionary encoding (a
    dictionary column hashes as its values), the name of a list's item field, or nullability.

    Parameters
    ----------
    table : pyarrow.Table
        The table.

    Returns
    -------
    str
        The hash in hexadecimal.
    """
    return _content_sha256(table.schema, table.to_batches())


def parquet_sha256(path: str | os.PathLike[str]) -> str:
    """:func:`content_sha256` of a Parquet file's table, read a batch at a time.

    Parameters
    ----------
    path : path-like
        The Parquet file.

    Returns
    -------
    str
        The hash in hexadecimal; equal to ``content_sha256(pq.read_table(path))``, without
        holding the whole table in memory.
    """
    file = pq.ParquetFile(path)
    return _content_sha256(file.schema_arrow, file.iter_batches())


def _content_sha256(schema: pa.Schema, batches: Iterable[pa.RecordBatch]) -> str:
    meta = sorted((k, v) for k, v in (schema.metadata or {}).items() if k not in WRITER_METADATA)
    columns = [_ColumnDigest(field.type) for field in schema]
    for batch in batches:
        for column, array in zip(columns, batch.columns, strict=True):
            column.update(array)
    head = {
        "columns": [[f.name, _type_name(f.type)] for f in schema],
        "metadata": [[k.hex(), v.hex()] for k, v in meta],
    }
    digest = hashlib.sha256(json.dumps(head, sort_keys=True).encode())
    for column in columns:
        column.finish(digest)
    return digest.hexdigest()


def _plain(type_: pa.DataType) -> pa.DataType:
    """A dictionary type's value type; any other type as it is."""
    return type_.value_type if pa.types.is_dictionary(type_) else type_


def _type_name(type_: pa.DataType) -> str:
    """The type as content: offsets' widths, dictionary encoding and item names left out."""
    type_ = _plain(type_)
    if _is_list(type_):
        return f"list<{_type_name(type_.value_type)}>"
    if pa.types.is_struct(type_):
        fields = (type_.field(i) for i in range(type_.num_fields))
        return (
            "struct<" + ",".join(f"{json.dumps(f.name)}:{_type_name(f.type)}" for f in fields) + ">"
        )
    if pa.types.is_string(type_) or pa.types.is_large_string(type_):
        return "utf8"
    if pa.types.is_binary(type_) or pa.types.is_large_binary(type_):
        return "binary"
    return str(type_)


def _is_list(type_: pa.DataType) -> bool:
    return pa.types.is_list(type_) or pa.types.is_large_list(type_)


class _ColumnDigest:
    """A column's validity and valid values, hashed as streams that chunking does not cut."""

    def __init__(self, type_: pa.DataType) -> None:
        type_ = _plain(type_)
        self.validity, self.lengths, self.values = (hashlib.sha256() for _ in range(3))
        self.kind = _kind(type_)
        self.children: list[_ColumnDigest] = []
        if self.kind == "list":
            self.children = [_ColumnDigest(type_.value_type)]
        elif self.kind == "struct":
            self.children = [_ColumnDigest(type_.field(i).type) for i in range(type_.num_fields)]

    def update(self, array: pa.Array) -> None:
        if pa.types.is_dictionary(array.type):
            array = array.dictionary_decode()
        self.validity.update(array.is_valid().to_numpy(zero_copy_only=False).tobytes())
        if array.null_count:
            array = array.drop_null()
        if not len(array):  # nothing more (an empty array may have no buffers at all)
            return
        if self.kind == "fixed":
            self.values.update(array.to_numpy(zero_copy_only=False).tobytes())
        elif self.kind in ("bytes", "list"):
            wide = pa.types.is_large_string(array.type) or pa.types.is_large_binary(array.type)
            wide = wide or pa.types.is_large_list(array.type)
            offsets = np.frombuffer(array.buffers()[1], np.int64 if wide else np.int32)
            offsets = offsets[array.offset : array.offset + len(array) + 1]
            self.lengths.update(np.diff(offsets).astype(np.int64).tobytes())
            first, last = int(offsets[0]), int(offsets[-1])
            if self.kind == "list":
                self.children[0].update(array.values.slice(first, last - first))
            elif last > first:
                self.values.update(memoryview(array.buffers()[2])[first:last])
        elif self.kind == "struct":
            for i, child in enumerate(self.children):
                child.update(array.field(i))
        else:  # temporal types, decimals, ...: rare here, so through Python, a value at a time
            for value in array.to_pylist():
                text = repr(value).encode()
                self.values.update(len(text).to_bytes(8, "little") + text)

    def finish(self, digest: Any) -> None:
        digest.update(self.validity.digest() + self.lengths.digest() + self.values.digest())
        for child in self.children:
            child.finish(digest)


def _kind(type_: pa.DataType) -> str:
    """How a column of this (plain) type is hashed."""
    if _is_list(type_):
        return "list"
    if pa.types.is_struct(type_):
        return "struct"
    if _type_name(type_) in ("utf8", "binary"):
        return "bytes"
    if pa.types.is_integer(type_) or pa.types.is_floating(type_) or pa.types.is_boolean(type_):
        return "fixed"
    return "other"


def data_sha256(path: str | os.PathLike[str]) -> str:
    """The hash that names a data file: its content for Parquet, its bytes for anything else.

    Parameters
    ----------
    path : path-like
        A Parquet file (told by its first bytes, ``PAR1``), or a text or other file (CSV, a bag).

    Returns
    -------
    str
        :func:`parquet_sha256` of a readable Parquet file, :func:`file_sha256` of any other file
        (a Parquet file that does not read is named by its bytes, all there is of it).
    """
    with Path(path).open("rb") as f:
        parquet = f.read(4) == b"PAR1"
    if parquet:
        try:
            return parquet_sha256(path)
        except (pa.ArrowException, OSError, UnicodeDecodeError):
            pass
    return file_sha256(path)
