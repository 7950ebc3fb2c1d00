"""Tests of toolkit.io: atomic files and folders, the output manifest, and what ``--force`` may
replace.

The promise to a user: ``--force`` never deletes a file the toolkit did not write. A folder is
replaced only when everything in it is listed, unchanged, in the manifest the toolkit wrote there;
otherwise nothing is touched and the message names the first foreign file.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from decimal import Decimal
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest

from tests.test_export_c import awkward_table, toy_table
from toolkit.cli import app
from toolkit.errors import UsageError
from toolkit.export import export
from toolkit.io import (
    MANIFEST,
    _exchange,
    atomic_directory,
    check_replaceable,
    content_sha256,
    data_sha256,
    file_sha256,
    parquet_sha256,
    read_parquet_hashed,
)


def tree(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` by relative POSIX path."""
    return {
        p.relative_to(folder).as_posix(): p.read_bytes() for p in folder.rglob("*") if p.is_file()
    }


def test_every_output_folder_lists_its_files_and_hashes(tmp_path: Path) -> None:
    for target in ("c", "python"):
        out = tmp_path / target
        export(toy_table(), target=target, uncertified=True, out=out)
        files = tree(out)
        manifest = json.loads(files.pop(MANIFEST))
        assert manifest == {
            "files": {rel: hashlib.sha256(data).hexdigest() for rel, data in files.items()},
            "written_by": "pulse-toolkit",
        }
        assert list(manifest["files"]) == sorted(files)
        assert (out / MANIFEST).stat().st_mode & 0o777 == 0o644


def test_force_replaces_the_toolkits_own_folder(tmp_path: Path) -> None:
    out = tmp_path / "c"
    export(toy_table(), target="c", uncertified=True, out=out)
    (out / "README.md").unlink()  # a listed file the user removed: fine
    pycache = out / "__pycache__"
    pycache.mkdir()
    (pycache / "x.cpython-311.pyc").write_bytes(b"cache")  # Python's cache: fine
    export(awkward_table(2), target="c", uncertified=True, out=out, force=True)
    assert tree(out) == tree_of_fresh(tmp_path / "fresh", awkward_table(2))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c", "fresh"]  # nothing left aside


def tree_of_fresh(out: Path, table: object) -> dict[str, bytes]:
    export(table, target="c", uncertified=True, out=out)  # type: ignore[arg-type]
    return tree(out)


@pytest.mark.parametrize(
    ("make", "says"),
    [
        (lambda out: (out / "important.txt").write_text("mine"), "holds important.txt"),
        (
            lambda out: ((out / "sub").mkdir(), (out / "sub" / "y.txt").write_text("mine")),
            "holds sub/y.txt",
        ),
        (
            lambda out: (out / "tests" / "extra.c").write_text("mine"),
            "holds tests/extra.c, which the toolkit did not write",
        ),
        (
            lambda out: (out / "README.md").write_text("my notes"),
            "README.md was changed since the toolkit wrote it",
        ),
        (lambda out: (out / MANIFEST).write_text("{"), f"its {MANIFEST} is unreadable"),
        (lambda out: (out / MANIFEST).unlink(), "not a folder the toolkit wrote"),
        (
            lambda out: os.symlink("/etc", out / "etc"),
            "holds etc, which the toolkit did not write",
        ),
    ],
)
def test_force_refuses_a_folder_with_anything_else(tmp_path: Path, make, says: str) -> None:
    out = tmp_path / "c"
    export(toy_table(), target="c", uncertified=True, out=out)
    make(out)
    before = tree(out)
    with pytest.raises(UsageError, match=re.escape(says)):
        export(awkward_table(2), target="c", uncertified=True, out=out, force=True)
    assert tree(out) == before  # nothing deleted, nothing written
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c"]


def test_a_folder_the_toolkit_did_not_write_is_refused_by_name(tmp_path: Path) -> None:
    ws = tmp_path / "catkin_ws" / "src"
    (ws / "my_robot").mkdir(parents=True)
    (ws / "my_robot" / "package.xml").write_text("<package/>")
    (ws / "CMakeLists.txt").write_text("# catkin")
    with pytest.raises(FileExistsError, match=r"not a folder the toolkit wrote .* CMakeLists.txt"):
        check_replaceable(ws)
    result = _cli(
        ["export", _table_file(tmp_path), "--uncertified", "--target", "python", "--out", str(ws)]
    )
    assert result.exit_code == 2
    assert "not empty (use --force" in result.stderr
    result = _cli(
        [
            "export",
            _table_file(tmp_path),
            "--uncertified",
            "--target",
            "python",
            "--out",
            str(ws),
            "--force",
        ]
    )
    assert result.exit_code == 2
    (line,) = result.stderr.splitlines()
    assert line.startswith("error: ") and "holds CMakeLists.txt;" in line
    assert "--force replaces only the toolkit's own output, nothing was replaced" in line
    assert (ws / "my_robot" / "package.xml").read_text() == "<package/>"


def test_verify_report_force_keeps_a_users_files(tmp_path: Path) -> None:
    report = tmp_path / "report"
    report.mkdir()
    (report / "important.txt").write_text("mine")
    args = ["verify", _table_file(tmp_path), "--rig", "paper", "--runtime", "reference"]
    args += ["--episodes", "5", "--report", str(report), "--force"]
    result = _cli(args)
    assert result.exit_code == 2, result.output
    assert "holds important.txt" in result.stderr
    assert tree(report) == {"important.txt": b"mine"}


def test_empty_and_missing_folders_are_written(tmp_path: Path) -> None:
    check_replaceable(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    check_replaceable(tmp_path / "empty")
    with atomic_directory(tmp_path / "empty") as tmp:
        (tmp / "a.txt").write_text("a")
    assert tree(tmp_path / "empty").keys() == {"a.txt", MANIFEST}


def test_a_failed_block_leaves_the_old_folder(tmp_path: Path) -> None:
    out = tmp_path / "out"
    with atomic_directory(out) as tmp:
        (tmp / "a.txt").write_text("old")
    before = tree(out)
    with pytest.raises(RuntimeError), atomic_directory(out, force=True) as tmp:
        (tmp / "a.txt").write_text("new")
        raise RuntimeError("generation failed")
    assert tree(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_exchange_swaps_two_folders(tmp_path: Path) -> None:
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    (tmp_path / "a" / "x.txt").write_text("in a")
    assert _exchange(tmp_path / "a", tmp_path / "b")  # Linux: ext4, tmpfs, btrfs, overlayfs have it
    assert tree(tmp_path / "b") == {"x.txt": b"in a"}
    assert tree(tmp_path / "a") == {}
    with pytest.raises(FileNotFoundError):
        _exchange(tmp_path / "a", tmp_path / "missing")


def test_a_replaced_folder_is_never_missing(tmp_path: Path) -> None:
    """Another process watching the folder while it is replaced 300 times never finds it gone.

    With the folder renamed aside and the new one renamed in (two renames), this probe sees the
    folder missing a few hundred times in 300 replacements."""
    out = tmp_path / "out"
    with atomic_directory(out) as tmp:
        (tmp / "a.txt").write_text("start")
    child = (
        "import sys\nfrom pathlib import Path\nfrom toolkit.io import atomic_directory\n"
        "for i in range(300):\n"
        "    with atomic_directory(Path(sys.argv[1]), force=True) as tmp:\n"
        "        (tmp / 'a.txt').write_text(str(i))\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", child, str(out)])
    polls = missing = 0
    while proc.poll() is None:
        polls += 1
        missing += not out.is_dir()
    assert proc.returncode == 0
    assert missing == 0, f"missing in {missing} of {polls} looks"
    assert polls > 1000, polls  # the watch ran all along the replacements
    assert tree(out) == {"a.txt": b"299", MANIFEST: (out / MANIFEST).read_bytes()}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def _table_file(tmp_path: Path) -> str:
    path = tmp_path / "table.json"
    if not path.exists():
        path.write_text(json.dumps(toy_table().to_dict()))
    return str(path)


def _cli(args: list[str]):
    from typer.testing import CliRunner

    return CliRunner().invoke(app, args)


# --- killed while writing --------------------------------------------------------------------
#
# Each writing command is killed (SIGKILL: no handler runs, no clean-up) at the moments that
# matter: as soon as its temporary output appears beside the destination (the write under way),
# and a few milliseconds later. (The swap of a folder is one atomic exchange, so there is no moment
# between its steps to kill; test_a_replaced_folder_is_never_missing watches it instead.)
# After every kill the destination holds the previous output, byte for byte, or the complete new
# one: never a mix, never a half-written file.

TOOLKIT = str(Path(sys.executable).with_name("toolkit"))
SAMPLE = Path(__file__).resolve().parents[1] / "sample_data"


def _state(path: Path) -> dict[str, bytes] | bytes | None:
    if path.is_dir():
        return tree(path)
    return path.read_bytes() if path.exists() else None


def _kill_when(cmd: list[str], dest: Path, marker: str, delay: float) -> bool:
    """Start ``cmd``; SIGKILL it ``delay`` [s] after an entry ``.<dest name>.*<marker>`` appears
    beside ``dest``. False when the command ended before the marker was seen."""
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    prefix = f".{dest.name}."
    try:
        while proc.poll() is None:
            time.sleep(0.0002)  # a look every 0.2 ms, not a core spinning beside the command
            if any(n.startswith(prefix) and n.endswith(marker) for n in os.listdir(dest.parent)):
                if delay:
                    time.sleep(delay)
                proc.send_signal(signal.SIGKILL)
                proc.wait()
                return True
        return False
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def _writing_commands(tmp: Path) -> list[tuple[str, Path, list[str], list[str], str]]:
    """(name, destination, command writing the old output, command writing the new, marker)."""
    response, table = tmp / "response.parquet", tmp / "table.json"
    subprocess.run(
        [TOOLKIT, "ingest", str(SAMPLE / "paper_campaign.parquet"), "--out", str(response)],
        check=True,
        capture_output=True,
    )
    subprocess.run(
        [TOOLKIT, "design", str(response), "--alpha", "0.5", "--range", "128", "--out", str(table)],
        check=True,
        capture_output=True,
    )
    other = tmp / "other.json"
    subprocess.run(
        [TOOLKIT, "design", str(response), "--alpha", "0.6", "--range", "128", "--out", str(other)],
        check=True,
        capture_output=True,
    )
    sim, resp, des = tmp / "sim.parquet", tmp / "resp.parquet", tmp / "des.json"
    exp, rep = tmp / "export", tmp / "report"
    simulate = [TOOLKIT, "simulate", "--rig", "paper", "--grid", "paper", "--reps", "1"]
    verify = [
        TOOLKIT,
        "verify",
        "--rig",
        "paper",
        "--runtime",
        "python",
        "--episodes",
        "10",
        "--baseline",
        "none",
    ]
    return [
        ("simulate", sim, [*simulate, "--seed", "1", "--out", str(sim)],
         [*simulate, "--seed", "2", "--trajectories", "--out", str(sim)], ".tmp"),
        ("ingest", resp, [TOOLKIT, "ingest", str(SAMPLE / "fine_campaign.parquet"), "--out",
                          str(resp)],
         [TOOLKIT, "ingest", str(SAMPLE / "paper_campaign.parquet"), "--out", str(resp)], ".tmp"),
        ("design", des, [TOOLKIT, "design", str(response), "--alpha", "0.6", "--range", "128",
                         "--out", str(des)],
         [TOOLKIT, "design", str(response), "--alpha", "0.5", "--range", "128", "--out",
          str(des)], ".tmp"),
        ("export", exp,
         [TOOLKIT, "export", str(other), "--uncertified", "--target", "c", "--out", str(exp)],
         [TOOLKIT, "export", str(table), "--uncertified", "--target", "c", "--out", str(exp),
          "--force"], ".tmp"),
        ("verify", rep, [*verify, str(other), "--seed", "1", "--report", str(rep)],
         [*verify, str(table), "--seed", "2", "--report", str(rep), "--force"], ".tmp"),
    ]  # fmt: skip


@pytest.mark.slow
def test_commands_killed_while_writing_leave_the_old_output_or_the_new(tmp_path: Path) -> None:
    inputs = tmp_path / "inputs"
    inputs.mkdir()
    commands = _writing_commands(inputs)
    kills = 0
    for index, (name, dest, old_cmd, new_cmd, marker) in enumerate(commands):
        work = tmp_path / name
        work.mkdir()
        dest = work / dest.name
        old_cmd = [str(dest) if a == str(inputs / dest.name) else a for a in old_cmd]
        new_cmd = [str(dest) if a == str(inputs / dest.name) else a for a in new_cmd]
        subprocess.run(new_cmd[: new_cmd.index("--force")] if "--force" in new_cmd else new_cmd,
                       check=True, capture_output=True)  # fmt: skip
        new = _state(dest)
        shutil.rmtree(dest) if dest.is_dir() else dest.unlink()
        subprocess.run(old_cmd, check=True, capture_output=True)
        old = _state(dest)
        assert old != new, name
        delay = (0.0, 0.01)[index % 2]  # killed at once after the marker, or a moment later
        killed = _kill_when(new_cmd, dest, marker, delay)
        state = _state(dest)
        assert state == old or state == new, (name, delay, killed)
        kills += killed
    # most kills landed inside the write (a fast command may finish within a delay)
    assert kills > len(commands) // 2, kills


def test_a_link_to_a_folder_is_replaced_and_its_target_kept(tmp_path: Path) -> None:
    """--out naming a symbolic link to a folder the toolkit wrote: the link is replaced by the new
    folder (as a rename would), the folder it pointed to is left as it was, nothing left over."""
    with atomic_directory(tmp_path / "real") as tmp:
        (tmp / "a.txt").write_text("old")
    (tmp_path / "link").symlink_to("real")
    with atomic_directory(tmp_path / "link", force=True) as tmp:
        (tmp / "a.txt").write_text("new")
    assert not (tmp_path / "link").is_symlink()
    assert (tmp_path / "link" / "a.txt").read_text() == "new"
    assert (tmp_path / "real" / "a.txt").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link", "real"]


# ---------------------------------------------------------------------------------------------
# Content hashes: a table names its data, whatever wrote the file
# ---------------------------------------------------------------------------------------------
def _log(rows: int) -> pa.Table:
    rng = np.random.default_rng(0)
    return pa.table(
        {
            "experiment_id": pa.array([f"e{i}" for i in range(rows)]),
            "amplitude": pa.array(rng.normal(size=rows)),
            "final_position": pa.array(
                rng.integers(-9, 9, size=rows), mask=np.arange(rows) % 7 == 3
            ),
            "torque": pa.array([[0.5] * (i % 4) for i in range(rows)], pa.list_(pa.float64())),
            "note": pa.nulls(rows),  # hashed a value at a time, like any type without buffers
            "step": pa.array([Decimal(i % 5) for i in range(rows)], pa.decimal128(5, 1)),
            "at": pa.array(np.arange(rows), pa.timestamp("ms")),
        }
    ).replace_schema_metadata({"toolkit.x": "{}"})


def test_content_hash_ignores_chunks_row_groups_and_the_writer(tmp_path: Path) -> None:
    """The same rows chunked in memory three ways, and in files of other row groups, other
    compressions and with pandas' writer metadata (which names its own version), hash alike."""
    table = _log(70_000)
    sha = content_sha256(table)
    rechunked = pa.Table.from_batches(table.to_batches(max_chunksize=333))
    assert rechunked.column(0).num_chunks > 1 and content_sha256(rechunked) == sha
    assert content_sha256(table.combine_chunks()) == sha
    files = []
    for i, (group, codec) in enumerate(((1000, "zstd"), (50_000, "snappy"), (None, "none"))):
        files.append(tmp_path / f"{i}.parquet")
        pq.write_table(table, files[-1], row_group_size=group, compression=codec)
    assert len({f.read_bytes() for f in files}) == 3  # three different files
    for f in files:
        assert parquet_sha256(f) == data_sha256(f) == sha, f
        assert read_parquet_hashed(f)[1] == sha
    by_pandas = table.replace_schema_metadata(
        {**table.schema.metadata, b"pandas": b'{"pandas_version": "0.0"}'}
    )
    assert content_sha256(by_pandas) == sha
    assert content_sha256(table.replace_schema_metadata({})) == content_sha256(
        table.replace_schema_metadata(None)
    )
    empty = tmp_path / "empty.parquet"
    pq.write_table(table.slice(0, 0), empty)
    assert parquet_sha256(empty) == content_sha256(table.slice(0, 0)) != sha


@pytest.mark.parametrize(
    "change",
    [
        lambda t: t.slice(1),  # a row fewer
        lambda t: t.set_column(1, "amplitude", pc.multiply(t["amplitude"], 1.0000001)),
        lambda t: t.rename_columns(["amp" if n == "amplitude" else n for n in t.column_names]),
        lambda t: t.replace_schema_metadata({"toolkit.x": '{"a": 1}'}),
        lambda t: t.set_column(2, "final_position", pc.fill_null(t["final_position"], 0)),
    ],
    ids=["rows", "value", "name", "metadata", "nulls"],
)
def test_content_hash_changes_with_the_content(change) -> None:
    table = _log(50)
    assert content_sha256(change(table)) != content_sha256(table)


def test_data_hash_of_a_text_file_is_its_bytes(tmp_path: Path) -> None:
    csv = tmp_path / "log.csv"
    csv.write_bytes(b"experiment_id,amplitude\ne1,0.5\n")
    assert data_sha256(csv) == file_sha256(csv) == hashlib.sha256(csv.read_bytes()).hexdigest()
    broken = tmp_path / "broken.parquet"
    broken.write_bytes(b"PAR1 and nothing else")
    assert data_sha256(broken) == file_sha256(broken)


def _ipc(table: pa.Table) -> bytes:
    sink = pa.BufferOutputStream()
    with pa.ipc.new_stream(sink, table.schema) as writer:
        writer.write_table(table)
    return sink.getvalue().to_pybytes()


def test_content_hash_ignores_offsets_width_dictionaries_item_names_and_null_slots() -> None:
    """What one writer or reader gives back otherwise for the same data (pandas 3 writes strings
    as large_string, Parquet names a list's item ``element``, a label column may be read as a
    dictionary, and the values under null slots are whatever the producer left there)."""
    ids = pa.array(["a", "bb", None, "a"])
    lists = pa.array([[1.0], None, [], [2.0, None]], pa.list_(pa.float64()))
    plain = pa.table({"id": ids, "t": lists, "n": pa.array([1, None, 3, 4])})
    sha = content_sha256(plain)
    garbage = pa.Array.from_buffers(  # 99 under the null slot instead of what pyarrow put there
        pa.int64(), 4, [plain["n"].chunk(0).buffers()[0], pa.py_buffer(np.int64([1, 99, 3, 4]))]
    )
    item = pa.list_(pa.field("element", pa.float64()))
    for other in (
        plain.set_column(0, "id", ids.cast(pa.large_string())),
        plain.set_column(0, "id", ids.dictionary_encode()),
        plain.set_column(1, "t", lists.cast(pa.large_list(pa.float64()))),
        plain.set_column(1, "t", lists.cast(item)),
        plain.set_column(2, "n", garbage),
    ):
        assert _ipc(other) != _ipc(plain)  # other bytes in memory and on the wire
        assert content_sha256(other) == sha
    assert content_sha256(plain.set_column(2, "n", plain["n"].cast(pa.int32()))) != sha
