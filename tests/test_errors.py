"""What the file system refuses, through the commands: one line naming the path and what
happened, exit 2, nothing half-written (issue 26).

The errors are real where this machine can make them: a symbolic link loop, a folder where a
file is expected (and a file where a folder is), a name too long, and, where a tmpfs can be
mounted (root with CAP_SYS_ADMIN), a full disk and a read-only file system. Permission denied
cannot be made for root (it reads and writes whatever the mode says), so it is injected into the
write in-process, as are a full disk and a read-only file system for machines that cannot mount
(:func:`test_an_injected_error_of_the_write_is_one_line_and_the_old_output_stays`).
"""

from __future__ import annotations

import errno
import json
import os
import shutil
import subprocess
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from tests.conftest import synthetic_experiments
from tests.test_export_c import toy_table
from tests.toy import synthetic_response
from toolkit.cli import app
from toolkit.errors import (
    FILE_SYSTEM_ERRORS,
    DataError,
    FileSystemError,
    MissingFileError,
    file_system_error,
)
from toolkit.schemas import RESPONSE

runner = CliRunner()


@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """An experiments log, a response table and a controller table, as the commands read them."""
    folder = tmp_path_factory.mktemp("inputs")
    log = folder / "log.parquet"
    pq.write_table(synthetic_experiments(np.array([-9.0, 0.0, 9.0]), np.array([1e-3, 2e-3])), log)
    response = folder / "response.parquet"
    frame = synthetic_response(amplitudes=np.arange(-20.0, 20.1, 1.0))
    pq.write_table(pa.Table.from_pandas(frame, schema=RESPONSE), response)
    controller = folder / "controller.json"
    controller.write_text(json.dumps(toy_table().to_dict()), encoding="utf-8")
    return {"log": log, "response": response, "controller": controller}


def _writes(inputs: dict[str, Path], out: Path) -> dict[str, list[str]]:
    """Each writing command of issue 26, writing ``out`` (a file; a folder for export)."""
    return {
        "ingest": ["ingest", str(inputs["log"]), "--no-fit", "--out", str(out)],
        "design": ["design", str(inputs["response"]), "--range", "60", "--out", str(out)],
        "export": [
            "export",
            str(inputs["controller"]),
            "--uncertified",
            "--target",
            "c",
            "--out",
            str(out),
        ],
    }


def _one_line(result: Any) -> str:
    """The one error line of a refused command (exit 2)."""
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


def _state(path: Path) -> dict[str, bytes] | bytes | None:
    """A file's bytes, a folder's files and their bytes, or None when absent."""
    if path.is_dir():
        return {
            p.relative_to(path).as_posix(): p.read_bytes() for p in path.rglob("*") if p.is_file()
        }
    return path.read_bytes() if path.exists() else None


# --- the words -------------------------------------------------------------------------------


def test_file_system_error_names_the_path_and_says_what_happened() -> None:
    err = file_system_error(
        OSError(errno.ENOSPC, "No space left on device"), "out.parquet", "write"
    )
    assert isinstance(err, FileSystemError) and isinstance(err, OSError)
    assert (err.errno, err.filename, err.exit_code) == (errno.ENOSPC, "out.parquet", 2)
    assert str(err) == "cannot write out.parquet: no space left on device"
    # a rename names its destination; without an action the path alone
    moved = OSError(errno.EISDIR, "Is a directory", ".out.x.tmp", None, "out")
    assert str(file_system_error(moved)) == "out: is a directory, not a file"
    # an errno without words of its own is said in the system's
    assert str(file_system_error(OSError(errno.EIO, "x", "f"))) == "f: input/output error"
    # the toolkit's own errors, and an OSError without an errno, are left as they are
    missing = MissingFileError("log.parquet")
    assert file_system_error(missing) is missing
    mine = FileExistsError("out: exists and is not empty (use --force to replace it)")
    assert file_system_error(mine) is mine
    assert set(FILE_SYSTEM_ERRORS) >= {
        errno.ELOOP,
        errno.EROFS,
        errno.ENOSPC,
        errno.EACCES,
        errno.EISDIR,
        errno.ENOTDIR,
        errno.ENAMETOOLONG,
    }


# --- inputs: real errors ---------------------------------------------------------------------


@pytest.mark.parametrize(
    "command",
    [
        ["ingest", "{input}", "--out", "{tmp}/r.parquet"],
        ["design", "{input}", "--out", "{tmp}/c.json"],
        ["export", "{input}", "--uncertified", "--target", "c", "--out", "{tmp}/e"],
        ["plan", "{input}", "--out", "{tmp}/p.parquet"],
        ["plan", "{input}", "--validate", "--out", "{tmp}/p.parquet"],
        ["certify", "{input}", "{input}", "--out", "{tmp}/c.json"],
        ["simulate", "--plan", "{input}", "--out", "{tmp}/s.parquet"],
        ["campaign", "{input}", "--out", "{tmp}/campaign"],
    ],
    ids=["ingest", "design", "export", "plan", "plan-validate", "certify", "simulate", "campaign"],
)
def test_a_symbolic_link_loop_given_as_input_is_one_line(
    tmp_path: Path, command: list[str]
) -> None:
    """A loop was a RuntimeError traceback (Path.resolve on Python 3.11) or "no such file"."""
    loop = tmp_path / "loop.parquet"
    loop.symlink_to(tmp_path / "other.parquet")
    (tmp_path / "other.parquet").symlink_to(loop)
    args = [a.format(input=loop, tmp=tmp_path) for a in command]
    line = _one_line(runner.invoke(app, args))
    assert line == (
        f"error: cannot read {loop}: a symbolic link loop (too many levels of symbolic links)"
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["loop.parquet", "other.parquet"]


def test_a_folder_or_a_file_in_the_wrong_place_is_one_line(
    inputs: dict[str, Path], tmp_path: Path
) -> None:
    folder, file = tmp_path / "folder", tmp_path / "file"
    folder.mkdir()
    file.write_text("a file\n")
    cases = [  # (arguments, the error line)
        (["design", str(folder), "--out", str(tmp_path / "c.json")],
         f"cannot read {folder}: is a directory, not a file"),
        (["design", str(inputs["response"]), "--out", str(folder)],
         f"cannot write {folder}: is a directory, not a file"),
        (["ingest", str(inputs["log"]), "--out", str(folder)],
         f"cannot write {folder}: is a directory, not a file"),
        (["ingest", str(file / "log.parquet"), "--out", str(tmp_path / "r.parquet")],
         f"cannot read {file / 'log.parquet'}: a part of the path is not a directory"),
        (["design", str(inputs["response"]), "--out", str(file / "c.json")],
         f"cannot write {file / 'c.json'}: a part of the path is not a directory"),
        (["export", str(inputs["controller"]), "--uncertified", "--target", "c", "--out",
          str(file / "e")],
         f"cannot write {file / 'e'}: a part of the path is not a directory"),
        (["export", str(inputs["controller"]), "--uncertified", "--target", "c", "--out",
          str(file)],
         f"{file}: exists and is not a directory"),
        (["verify", str(inputs["controller"]), "--export", str(file), "--runtime", "python"],
         f"cannot read {file}: is a file, not a directory"),
    ]  # fmt: skip
    for args, message in cases:
        assert _one_line(runner.invoke(app, args)) == f"error: {message}", args
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file", "folder"]
    assert list(folder.iterdir()) == [] and file.read_text() == "a file\n"


def test_a_name_too_long_is_one_line(inputs: dict[str, Path], tmp_path: Path) -> None:
    long = tmp_path / ("x" * 300 + ".parquet")
    line = _one_line(runner.invoke(app, ["design", str(long), "--out", str(tmp_path / "c.json")]))
    assert line == f"error: {long}: file name too long"
    out = tmp_path / ("c" * 300 + ".json")
    line = _one_line(runner.invoke(app, ["design", str(inputs["response"]), "--out", str(out)]))
    assert line == f"error: {out}: file name too long"
    assert list(tmp_path.iterdir()) == []


def test_the_library_names_a_loop_as_the_command_does(tmp_path: Path) -> None:
    from toolkit.controller import load_controller
    from toolkit.ingest import read_experiments
    from toolkit.io import read_parquet_hashed

    loop = tmp_path / "loop"
    loop.symlink_to(loop)
    for read in (read_experiments, read_parquet_hashed, load_controller):
        with pytest.raises(FileSystemError) as err:
            read(loop)
        assert (err.value.errno, err.value.filename, err.value.action) == (
            errno.ELOOP,
            str(loop),
            "read",
        )
    dangling = tmp_path / "dangling"
    dangling.symlink_to(tmp_path / "absent")
    with pytest.raises(MissingFileError):  # a link to nothing is a missing file
        read_parquet_hashed(dangling)
    (tmp_path / "empty").mkdir()
    with pytest.raises(DataError, match="directory holds no"):  # a folder of no logs is data
        read_experiments(tmp_path / "empty")


# --- outputs: a full disk, a read-only file system (a real tmpfs) ----------------------------


@pytest.fixture
def tmpfs(tmp_path: Path) -> Iterator[Path]:
    """A tmpfs of 4 MiB at ``tmp_path / "mnt"``; skipped where it cannot be mounted."""
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    if shutil.which("mount") is None:
        pytest.skip("no mount command: the injected errors cover this path")
    made = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(mnt)], capture_output=True
    )
    if made.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs (root with CAP_SYS_ADMIN): {made.stderr.decode()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", str(mnt)], check=True)


def _fill(folder: Path) -> None:
    """Write zeros into ``folder`` until its file system has no space left."""
    with (folder / "filler").open("wb") as f:
        try:
            while True:
                f.write(b"\0" * (1 << 16))
                f.flush()
        except OSError as err:
            assert err.errno == errno.ENOSPC
    assert (folder / "filler").stat().st_size > 0


def _earlier_outputs(inputs: dict[str, Path], mnt: Path) -> dict[str, tuple[Path, object]]:
    """Each command's output written once, successfully: command -> (output, its state)."""
    earlier = {}
    for name, ext in (("ingest", ".parquet"), ("design", ".json"), ("export", "")):
        out = mnt / f"{name}{ext}"
        result = runner.invoke(app, _writes(inputs, out)[name])
        assert result.exit_code == 0, result.output
        earlier[name] = (out, _state(out))
    return earlier


def test_a_full_disk_is_one_line_and_the_old_output_stays(
    inputs: dict[str, Path], tmpfs: Path
) -> None:
    earlier = _earlier_outputs(inputs, tmpfs)
    _fill(tmpfs)
    for name, (out, state) in earlier.items():
        args = _writes(inputs, out)[name] + (["--force"] if name == "export" else [])
        line = _one_line(runner.invoke(app, args))
        assert line == f"error: cannot write {out}: no space left on device", name
        assert _state(out) == state, name
    names = sorted(p.name for p in tmpfs.iterdir())  # no temporary file or folder left
    assert names == ["design.json", "export", "filler", "ingest.parquet"]


def test_a_read_only_file_system_is_one_line_and_the_old_output_stays(
    inputs: dict[str, Path], tmpfs: Path
) -> None:
    earlier = _earlier_outputs(inputs, tmpfs)
    subprocess.run(["mount", "-o", "remount,ro", str(tmpfs)], check=True)
    for name, (out, state) in earlier.items():
        args = _writes(inputs, out)[name] + (["--force"] if name == "export" else [])
        line = _one_line(runner.invoke(app, args))
        assert line == f"error: cannot write {out}: read-only file system", name
        assert _state(out) == state, name
        # a new output, in a folder still to make, is refused the same way
        new = tmpfs / "new" / out.name
        line = _one_line(runner.invoke(app, _writes(inputs, new)[name]))
        assert line == f"error: cannot write {new}: read-only file system", name
    assert sorted(p.name for p in tmpfs.iterdir()) == ["design.json", "export", "ingest.parquet"]


# --- outputs: errors injected into the write --------------------------------------------------


def _failing(original: Callable[..., Any], code: int) -> Callable[..., Any]:
    """``original`` that writes, then fails with ``code`` as the file system would (the data may
    be on the disk, half of it: the temporary file exists when the error comes)."""

    def write(*args: Any, **kwargs: Any) -> Any:
        original(*args, **kwargs)
        raise OSError(code, os.strerror(code))

    return write


#: Where each command's bytes go: the write the error is injected into.
_WRITE_PATH = {
    "ingest": (pq, "write_table"),
    "design": (Path, "write_text"),
    "export": (Path, "write_bytes"),
}


@pytest.mark.parametrize("code", [errno.EACCES, errno.ENOSPC, errno.EROFS, errno.EDQUOT])
@pytest.mark.parametrize("name", sorted(_WRITE_PATH))
def test_an_injected_error_of_the_write_is_one_line_and_the_old_output_stays(
    inputs: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch, name: str, code: int
) -> None:
    out = tmp_path / {"ingest": "r.parquet", "design": "c.json", "export": "e"}[name]
    args = _writes(inputs, out)[name]
    assert runner.invoke(app, args).exit_code == 0
    state = _state(out)
    owner, attribute = _WRITE_PATH[name]
    monkeypatch.setattr(owner, attribute, _failing(getattr(owner, attribute), code))
    line = _one_line(runner.invoke(app, [*args, *(["--force"] if name == "export" else [])]))
    assert line == f"error: cannot write {out}: {FILE_SYSTEM_ERRORS[code]}"
    monkeypatch.undo()
    assert _state(out) == state
    assert [p.name for p in tmp_path.iterdir()] == [out.name]  # no temporary file left
