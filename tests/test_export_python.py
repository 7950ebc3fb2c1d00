"""Tests of toolkit.export.python (the standalone runtime, run in an isolated interpreter) and of
the export entry point shared by every target (toolkit.export.export)."""

from __future__ import annotations

import hashlib
import importlib.util
import json
import math
import shutil
import stat
import struct
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from tests.test_export_c import awkward_table, toy_table
from toolkit.controller import INT32_MAX, INT32_MIN, ControllerTable, pulse
from toolkit.errors import DataError, UsageError
from toolkit.export import TARGETS, ExportResult, export
from toolkit.export.c import vector_errors
from toolkit.export.common import yaml_float

DRIVER = r"""
import importlib.util, json, struct, sys
for banned in ("numpy", "toolkit"):
    try:
        __import__(banned)
    except ImportError:
        pass
    else:
        raise SystemExit(banned + " is importable: the interpreter is not isolated")
spec = importlib.util.spec_from_file_location("runtime", sys.argv[1])
module = importlib.util.module_from_spec(spec)
spec.loader.exec_module(module)
errors = json.load(sys.stdin)
pulses = [[struct.unpack("<Q", struct.pack("<d", v))[0] for v in module.pulse(e)] for e in errors]
json.dump(
    {
        "pulses": pulses,
        "SAMPLE_PERIOD": module.SAMPLE_PERIOD,
        "PULSE_PERIOD": module.PULSE_PERIOD,
        "DEADZONE": module.DEADZONE,
        "modules": sorted(m for m in sys.modules if m.split(".")[0] in ("numpy", "toolkit")),
    },
    sys.stdout,
)
"""


def double_bits(samples: np.ndarray) -> list[int]:
    """Float32 samples widened to binary64, as bit patterns (NaN payloads included)."""
    return [
        int(b) for b in np.asarray(samples, dtype=np.float32).astype(np.float64).view(np.uint64)
    ]


def load(path: Path) -> ModuleType:
    spec = importlib.util.spec_from_file_location(f"exported_{path.stem}_{id(path)}", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize(
    "make",
    [toy_table, lambda: awkward_table(5, huge=True), lambda: awkward_table(8)],
    ids=["toy", "awkward-overflow", "awkward"],
)
def test_isolated_interpreter_matches_the_reference_on_every_error(make, tmp_path: Path) -> None:
    table: ControllerTable = make()
    result = export(table, target="python", uncertified=True, out=tmp_path / "py")
    module_file = tmp_path / "py" / "pulse_controller.py"
    assert result.files == (tmp_path / "py" / "README.md", module_file)
    errors = vector_errors(table)
    extra = [INT32_MIN - 5, INT32_MAX + 5, 2**70, -(2**70)]
    proc = subprocess.run(
        [sys.executable, "-I", "-S", "-c", DRIVER, str(module_file)],
        input=json.dumps(errors + extra),
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    got = json.loads(proc.stdout)
    assert got["modules"] == []
    with np.errstate(all="ignore"):
        want = [double_bits(pulse(table, e)) for e in errors + extra]
    mismatches = [e for e, g, w in zip(errors + extra, got["pulses"], want, strict=True) if g != w]
    assert not mismatches, mismatches[:10]
    assert got["SAMPLE_PERIOD"] == table.sample_period
    assert got["PULSE_PERIOD"] == table.pulse_period
    assert got["DEADZONE"] == table.deadzone


def test_module_constants_provenance_and_lint(tmp_path: Path) -> None:
    table = toy_table()
    path = tmp_path / "controller.json"
    table.write(path)
    export(path, target="python", uncertified=True, out=tmp_path / "py", name="motor_pulse")
    module_file = tmp_path / "py" / "motor_pulse.py"
    m = load(module_file)
    assert m.TABLE_SHA256 == hashlib.sha256(path.read_bytes()).hexdigest()
    assert m.TABLE_SHA256 in (tmp_path / "py" / "README.md").read_text()
    assert table.provenance["input_sha256"] in module_file.read_text()
    # The provenance lines toolkit.verify reads back from every export.
    assert f"Controller table sha256: {m.TABLE_SHA256}" in m.__doc__
    assert f"Designed from response data sha256: {table.provenance['input_sha256']}" in m.__doc__
    assert m.DISPLACEMENTS == tuple(int(d) for d in table.displacements)
    assert m.TORQUES == tuple(tuple(float(v) for v in q) for q in table.torques)
    assert (m.RANGE, m.ALPHA, m.MAX_PULSES) == (table.range, table.alpha, table.max_pulses)
    assert "import numpy" not in module_file.read_text()
    ruff = Path(sys.executable).with_name("ruff")
    if ruff.exists():
        lint = subprocess.run(
            [
                str(ruff),
                "check",
                "--isolated",
                "--select",
                "E,F,W,B",
                "--target-version",
                "py38",
                "--line-length",
                "100",
                str(module_file),
            ],
            capture_output=True,
            text=True,
            check=False,
        )
        assert lint.returncode == 0, lint.stdout


def test_argument_types_saturation_and_the_class(tmp_path: Path) -> None:
    table = toy_table()
    export(table, target="python", uncertified=True, out=tmp_path / "py")
    m = load(tmp_path / "py" / "pulse_controller.py")
    for bad in (1.5, "3", None, True):
        with pytest.raises(TypeError):
            m.pulse(bad)
    assert m.pulse(np.int64(40)) == m.pulse(40)
    assert m.pulse(10**30) == m.pulse(INT32_MAX) == [float(v) for v in table.torques[-1]]
    assert m.pulse(0) == []
    other = m.PulseController([-10, 10], [[4.0, 4.0], [-2.5]], 3, 0.002, 0.05)
    assert other.pulse(0) == [] and other.pulse(-11) == [4.0, 4.0]
    w = float(np.float32(np.float32(5) / np.float32(20)))
    assert other.pulse(-5) == [
        float(np.float32(4.0 + np.float32(w * np.float32(-2.5 - 4.0)))),
        float(np.float32(4.0 + np.float32(w * np.float32(0.0 - 4.0)))),
    ]
    short = m.PulseController([-10, -5, 5, 10], [[], [], [3.0], [-1.0]], 1)
    assert short.pulse(-7) == []  # a bracket of two empty pulses
    w = np.float32(np.float32(2) / np.float32(5))
    assert short.pulse(7) == [float(np.float32(3.0 + np.float32(w * np.float32(-4.0))))]
    assert short.pulse(0) == [] and short.pulse(-2) == [float(np.float32(np.float32(0.3) * 3))]
    for args in (
        ([0, 0], [[1.0], [2.0]], 1),  # not increasing
        ([0], [[1.0], [2.0]], 1),  # counts differ
        ([0, 2**24], [[1.0], [2.0]], 1),  # beyond 2**23
        ([0, 5], [[0.1], [2.0]], 1),  # 0.1 is not a binary32 value
        ([0, 5], [[math.inf], [2.0]], 1),
        ([0, 5], [[math.nan], [2.0]], 1),
        ([0, 5], [[1.0], [-float(np.nextafter(np.float32(2**126), np.float32(np.inf)))]], 1),
        ([0, 5], [[1.0], [2.0]], -1),
    ):
        with pytest.raises(ValueError):
            m.PulseController(*args)
    edge = m.PulseController([0, 5], [[2.0**126], [-(2.0**126)]], 1)  # the bound: no overflow
    assert edge.pulse(2) == [float(np.float32(2.0**126 - np.float32(0.4) * 2.0**127))]


# ---------------------------------------------------------------------------------------------
# The export entry point (every target)
# ---------------------------------------------------------------------------------------------
def test_targets_and_their_options() -> None:
    assert set(TARGETS) == {"c", "python", "ros1", "ros2"}
    assert set(TARGETS["c"].options) == {"dac_bits", "dac_full_scale"}
    assert "counts_per_rev" in TARGETS["ros1"].options
    assert TARGETS["ros2"].options == TARGETS["ros1"].options


def test_unknown_target_bad_name_and_schema_failure_write_nothing(tmp_path: Path) -> None:
    out = tmp_path / "never"
    with pytest.raises(UsageError, match="unknown target 'matlab'"):
        export(toy_table(), target="matlab", uncertified=True, out=out)
    for name in ("class", "my-module", "2x", "modulé"):
        with pytest.raises(UsageError, match="not a valid Python module name"):
            export(toy_table(), target="python", uncertified=True, out=out, name=name)
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(DataError, match="not JSON"):
        export(bad, target="python", uncertified=True, out=out)
    doc = toy_table().to_dict()
    doc["nodes"][0]["displacement"] = doc["nodes"][1]["displacement"]
    path = tmp_path / "unsorted.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(DataError, match="increase strictly"):
        export(path, target="python", uncertified=True, out=out)
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.json", "unsorted.json"]


def test_existing_output_needs_force(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    export(toy_table(), target="python", uncertified=True, out=out)  # an empty folder is fine
    before = (out / "pulse_controller.py").read_bytes()
    (out / "notes.txt").write_text("keep me")
    with pytest.raises(UsageError, match="not empty"):
        export(awkward_table(3), target="python", uncertified=True, out=out)
    assert (out / "pulse_controller.py").read_bytes() == before
    assert (out / "notes.txt").exists()
    # --force replaces only what the toolkit wrote: the user's notes stop it, naming them
    with pytest.raises(UsageError, match=r"holds notes\.txt, which the toolkit did not write"):
        export(awkward_table(3), target="python", uncertified=True, out=out, force=True)
    assert (out / "pulse_controller.py").read_bytes() == before
    assert (out / "notes.txt").read_text() == "keep me"
    (out / "notes.txt").unlink()
    result = export(awkward_table(3), target="python", uncertified=True, out=out, force=True)
    assert isinstance(result, ExportResult) and result.target == "python"
    assert (out / "pulse_controller.py").read_bytes() != before
    assert "python runtime" in result.summary and str(out) in result.summary
    file = tmp_path / "file"
    file.write_text("x")
    with pytest.raises(UsageError, match="not a directory"):
        export(toy_table(), target="python", uncertified=True, out=file, force=True)
    assert not any(p.name.startswith(".out.") for p in tmp_path.iterdir())  # no leftovers


def test_modes_and_determinism_do_not_depend_on_umask(tmp_path: Path) -> None:
    import os

    old = os.umask(0o077)
    try:
        export(toy_table(), target="python", uncertified=True, out=tmp_path / "a")
    finally:
        os.umask(old)
    export(toy_table(), target="python", uncertified=True, out=tmp_path / "b")
    for name in ("pulse_controller.py", "README.md"):
        a, b = tmp_path / "a" / name, tmp_path / "b" / name
        assert a.read_bytes() == b.read_bytes()
        assert stat.S_IMODE(a.stat().st_mode) == stat.S_IMODE(b.stat().st_mode) == 0o644
    assert stat.S_IMODE((tmp_path / "a").stat().st_mode) == 0o755
    shutil.rmtree(tmp_path / "a")


def test_none_options_are_ignored_and_yaml_floats_have_a_dot() -> None:
    from toolkit.export import build_bundle

    bundle = build_bundle(toy_table(), target="python", dac_bits=None, counts_per_rev=None)
    assert set(bundle.files) == {"pulse_controller.py", "README.md"}
    import yaml

    for v in (1e-05, 1.5e20, 0.001, 20.0, -3.0, 1e16, 5e-324, -0.0):
        text = yaml_float(v)
        assert isinstance(yaml.safe_load(text), float) and yaml.safe_load(text) == v, text
    assert struct.pack("<d", yaml.safe_load(yaml_float(-0.0))) == struct.pack("<d", -0.0)


def test_export_result_frame_and_pulse_map(tmp_path: Path) -> None:
    table = toy_table()
    result = export(table, target="python", uncertified=True, out=tmp_path / "py")
    frame = result.to_frame()
    assert frame["path"].tolist() == sorted(frame["path"])
    assert "pulse_controller.py" in set(frame["path"])
    module = tmp_path / "py" / "pulse_controller.py"
    row = frame.set_index("path").loc["pulse_controller.py"]
    assert row["bytes"] == module.stat().st_size
    assert row["sha256"] == hashlib.sha256(module.read_bytes()).hexdigest()
    ax = result.plot()
    image = ax.images[0].get_array()
    errors = np.arange(-table.range - 10, table.range + 11)
    for e in (0, table.deadzone + 1, -table.range):
        samples = pulse(table, int(e))
        column = np.asarray(image[:, int(np.flatnonzero(errors == e)[0])])
        assert np.array_equal(column[: samples.size], samples)
        assert not column[samples.size :].any()
