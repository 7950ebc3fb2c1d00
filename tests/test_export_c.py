"""Tests of toolkit.export.c: the C99 runtime compiled with gcc, run on its vectors, loaded with
ctypes and compared bit for bit with the reference pulse; the integer DAC path and its reference.

Also holds the controller-table fixtures the other export tests import: the toy design of
``tests/test_design.py`` and "awkward" tables of general pulses with every kind of float32 value.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import json
import os
import re
import shutil
import subprocess
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import IN_CI, needs_gcc
from tests.toy import sealed, synthetic_response
from toolkit.controller import INT32_MAX, INT32_MIN, MAX_TORQUE, ControllerTable, pulse
from toolkit.design import design
from toolkit.errors import DataError, UsageError
from toolkit.export import export
from toolkit.export.c import (
    _div_round,
    dac_table,
    pulse_dac,
    pulse_table_sources,
    vector_errors,
    vector_span,
)
from toolkit.export.common import c_float, check_c_identifier, f32_bits, provenance

GCC = shutil.which("gcc")
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"]


# ---------------------------------------------------------------------------------------------
# Controller tables shared by the export tests
# ---------------------------------------------------------------------------------------------
@functools.cache
def _toy_document() -> dict:
    return design(synthetic_response(), alpha=0.5, range=128, objective="fewest").table.to_dict()


def toy_table() -> ControllerTable:
    """The toy rig's design (tests/test_design.py): rectangular nodes, deadzone, range 128."""
    return ControllerTable(_toy_document())


def awkward_table(seed: int, *, huge: bool = False, span: int = 300) -> ControllerTable:
    """The toy table's guarantees with general node pulses of awkward float32 values.

    Node displacements are random in ±``span`` counts; pulses have 0 to 12 samples mixing
    full-mantissa values, subnormals, signed zeros and, with ``huge``, values at the schema's
    bound of 2**126 N·m (whose blends come closest to the float32 maximum).
    """
    rng = np.random.default_rng(seed)
    doc = _toy_document()
    k = int(rng.integers(2, 9))
    disp = np.sort(rng.choice(np.arange(-span, span + 1), size=k, replace=False))
    nodes = []
    for d in disp:
        n = int(rng.integers(0, 13))
        kind = rng.integers(0, 5, size=n)
        values = np.where(
            kind == 0,
            rng.standard_normal(n) * 20.0,
            np.where(
                kind == 1,
                rng.standard_normal(n) * 1e-39,  # subnormal in float32
                np.where(kind == 2, -0.0, rng.uniform(-50, 50, n)),
            ),
        )
        if huge:
            values = np.where(kind == 3, rng.choice([-MAX_TORQUE, MAX_TORQUE], n), values)
        t = np.asarray(values, dtype=np.float32)
        nodes.append(
            {
                "displacement": int(d),
                "torque": [float(v) for v in t],
                "amplitude": None,
                "duration": None,
            }
        )
    return ControllerTable(sealed({**doc, "nodes": nodes}))


def bits(samples: np.ndarray) -> list[int]:
    """Float32 samples as their bit patterns."""
    return [int(b) for b in np.asarray(samples, dtype=np.float32).view(np.uint32)]


def reference_bits(table: ControllerTable, errors: list[int]) -> list[list[int]]:
    with np.errstate(all="ignore"):
        return [bits(pulse(table, e)) for e in errors]


# ---------------------------------------------------------------------------------------------
# Building
# ---------------------------------------------------------------------------------------------
def gcc(args: list[str], cwd: Path) -> None:
    result = subprocess.run(
        [GCC, *args], cwd=cwd, capture_output=True, text=True, timeout=120, check=False
    )
    assert result.returncode == 0, f"gcc {' '.join(args)}\n{result.stdout}\n{result.stderr}"


def run(cmd: list[str], cwd: Path, env: dict[str, str] | None = None) -> str:
    result = subprocess.run(
        cmd, cwd=cwd, capture_output=True, text=True, timeout=120, check=False, env=env
    )
    assert result.returncode == 0, f"{' '.join(cmd)}\n{result.stdout}\n{result.stderr}"
    return result.stdout


SOURCES = ["pulse_controller.c", "pulse_table.c"]
TEST = "tests/test_pulse_controller.c"


@pytest.fixture(scope="module")
def toy_c(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The toy table exported to C with a 12-bit DAC table."""
    out = tmp_path_factory.mktemp("c") / "toy"
    export(toy_table(), target="c", uncertified=True, out=out, dac_bits=12, dac_full_scale=20.0)
    return out


@pytest.fixture(scope="module")
def awkward_c(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An awkward table (torques at the schema's bound included) exported to C, symbol renamed."""
    out = tmp_path_factory.mktemp("c") / "awkward"
    export(awkward_table(5, huge=True), target="c", uncertified=True, out=out, name="rig_table")
    return out


def shared_library(folder: Path, name: str, flags: list[str] | None = None) -> ctypes.CDLL:
    lib = folder / f"lib{name}.so"
    gcc([*STRICT, "-O2", "-shared", "-fPIC", *(flags or []), "-o", str(lib), *SOURCES], folder)
    return ctypes.CDLL(str(lib))


class Runtime:
    """The C runtime through ctypes."""

    def __init__(self, lib: ctypes.CDLL, symbol: str, capacity: int) -> None:
        self.lib = lib
        self.capacity = capacity
        self.table = ctypes.c_void_p(ctypes.addressof(ctypes.c_char.in_dll(lib, symbol)))
        lib.pc_pulse.argtypes = [
            ctypes.c_void_p,
            ctypes.c_int32,
            ctypes.POINTER(ctypes.c_float),
            ctypes.c_int32,
        ]
        lib.pc_pulse.restype = ctypes.c_int32
        lib.pc_sample_period.argtypes = [ctypes.c_void_p]
        lib.pc_sample_period.restype = ctypes.c_float
        lib.pc_pulse_period.argtypes = [ctypes.c_void_p]
        lib.pc_pulse_period.restype = ctypes.c_float
        lib.pc_capacity.argtypes = [ctypes.c_void_p]
        lib.pc_capacity.restype = ctypes.c_int32
        self.buffer = np.full(max(capacity, 1) + 4, np.nan, dtype=np.float32)

    def pulse(self, error: int, capacity: int | None = None) -> tuple[int, np.ndarray]:
        cap = self.capacity if capacity is None else capacity
        ptr = self.buffer.ctypes.data_as(ctypes.POINTER(ctypes.c_float))
        n = self.lib.pc_pulse(self.table, error, ptr, cap)
        return n, self.buffer[: max(n, 0)].copy()


# ---------------------------------------------------------------------------------------------
# The export's files
# ---------------------------------------------------------------------------------------------
def test_layout_provenance_and_no_main_beside_the_runtime(toy_c: Path) -> None:
    files = sorted(p.relative_to(toy_c).as_posix() for p in toy_c.rglob("*") if p.is_file())
    assert files == [
        ".toolkit-manifest.json",
        "CMakeLists.txt",
        "Makefile",
        "README.md",
        "examples/main.c",
        "pulse_controller.c",
        "pulse_controller.h",
        "pulse_table.c",
        "pulse_table.h",
        "test_vectors/pulse.txt",
        "test_vectors/pulse_dac.txt",
        "tests/test_pulse_controller.c",
    ]
    for top in ("pulse_controller.c", "pulse_table.c", "pulse_controller.h", "pulse_table.h"):
        assert not re.search(r"\bmain\s*\(", (toy_c / top).read_text())
    assert re.search(r"\bint main\s*\(", (toy_c / "examples/main.c").read_text())
    # The runtime is copied verbatim; the table carries the provenance.
    templates = Path(__file__).resolve().parents[1] / "toolkit/export/templates/c"
    for f in ("pulse_controller.h", "pulse_controller.c"):
        assert (toy_c / f).read_bytes() == (templates / f).read_bytes()
    table = toy_table()
    sha = hashlib.sha256(
        (__import__("json").dumps(table.to_dict(), indent=2, sort_keys=True) + "\n").encode()
    ).hexdigest()
    assert provenance(table).table_sha256 == sha
    for f in ("pulse_table.c", "pulse_table.h", "README.md", "test_vectors/pulse.txt", "Makefile"):
        assert sha in (toy_c / f).read_text(), f
    for line in (
        f"Controller table sha256: {sha}",
        f"Designed from response data sha256: {table.provenance['input_sha256']}",
    ):
        assert line in (toy_c / "pulse_table.c").read_text()  # read back by toolkit.verify
    source = (toy_c / "pulse_table.c").read_text()
    assert "const pc_table PC_TABLE = {" in source
    assert "const pc_dac_table PC_TABLE_DAC = {" in source
    assert not re.search(r"\d{4}-\d{2}-\d{2}", source)  # no dates


def test_reexport_is_byte_identical_and_in_memory_equals_file(tmp_path: Path) -> None:
    table = toy_table()
    path = tmp_path / "controller.json"
    table.write(path)
    a, b = tmp_path / "a", tmp_path / "b"
    export(path, target="c", uncertified=True, out=a, dac_bits=16, dac_full_scale=25.0)
    export(table, target="c", uncertified=True, out=b, dac_bits=16, dac_full_scale=25.0)
    fa = {p.relative_to(a): p.read_bytes() for p in a.rglob("*") if p.is_file()}
    fb = {p.relative_to(b): p.read_bytes() for p in b.rglob("*") if p.is_file()}
    assert fa == fb
    assert hashlib.sha256(path.read_bytes()).hexdigest() in fa[Path("pulse_table.c")].decode()


def test_float_literals_are_exact_hex_floats() -> None:
    rng = np.random.default_rng(0)
    values = np.concatenate(
        [
            rng.standard_normal(2000).astype(np.float32) * np.float32(30),
            np.array([0.0, -0.0, 1e-45, -1e-45, 1.17549435e-38, 3.4028235e38, 0.001, 0.1]),
            (rng.standard_normal(200) * 1e-39).astype(np.float32),
        ]
    ).astype(np.float32)
    for v in values:
        text = c_float(float(v))
        assert text.endswith("f") and "0x" in text
        back = np.float32(float.fromhex(text[:-1]))
        assert f32_bits(float(back)) == f32_bits(float(v)), (v, text)
    assert c_float(24.0) == "0x1.8p+4f"
    assert c_float(-0.0) == "-0x0p+0f"


def test_vectors_cover_the_range_plus_50_and_the_extremes(toy_c: Path) -> None:
    table = toy_table()
    span = vector_span(table)
    assert span == max(table.range, int(np.abs(table.displacements).max())) + 50
    records = []
    for line in (toy_c / "test_vectors/pulse.txt").read_text().splitlines():
        if line.startswith("#"):
            continue
        first, last, n, *samples = line.split()
        assert int(n) == len(samples)
        records.append((int(first), int(last), [int(s, 16) for s in samples]))
    covered = [e for a, b, _ in records for e in range(a, b + 1)]
    assert covered == vector_errors(table)
    assert covered[:2] == [-span, -span + 1] and covered[-2:] == [INT32_MIN, INT32_MAX]
    # Each record is the reference pulse of every error it covers.
    for a, b, samples in records:
        for e in {a, (a + b) // 2, b}:
            assert reference_bits(table, [e])[0] == samples


# ---------------------------------------------------------------------------------------------
# Compiled with gcc: strict, sanitizers, Make, CMake
# ---------------------------------------------------------------------------------------------
@needs_gcc
@pytest.mark.parametrize("fixture", ["toy_c", "awkward_c"])
def test_strict_c99_build_and_test_program_pass(
    fixture: str, request: pytest.FixtureRequest
) -> None:
    folder: Path = request.getfixturevalue(fixture)
    gcc([*STRICT, "-O2", "-I.", "-o", "t", TEST, *SOURCES], folder)
    out = run(["./t", "test_vectors"], folder)
    assert re.search(r"\d+ errors checked, 0 failures", out), out
    checked = int(out.split()[0])
    tab = toy_table() if fixture == "toy_c" else awkward_table(5, huge=True)
    n_errors = len(vector_errors(tab))
    assert checked == n_errors * (2 if fixture == "toy_c" else 1)
    gcc([*STRICT, "-O2", "-I.", "-o", "ex", "examples/main.c", *SOURCES], folder)
    assert "samples" in run(["./ex", "7", "-130"], folder)


@needs_gcc
def test_sanitizers_find_nothing(toy_c: Path) -> None:
    flags = ["-O1", "-g", "-fsanitize=address,undefined", "-fno-sanitize-recover=all"]
    gcc([*STRICT, *flags, "-I.", "-o", "t_asan", TEST, *SOURCES], toy_c)
    env = {**os.environ, "ASAN_OPTIONS": "detect_leaks=1:abort_on_error=0"}
    out = run(["./t_asan", "test_vectors"], toy_c, env=env)
    assert "0 failures" in out


@needs_gcc
def test_test_program_detects_a_wrong_vector(toy_c: Path, tmp_path: Path) -> None:
    bad = tmp_path / "vectors"
    bad.mkdir()
    text = (toy_c / "test_vectors/pulse.txt").read_text().splitlines()
    # Flip the last bit of the first sample of a record with samples.
    for i, line in enumerate(text):
        parts = line.split()
        if not line.startswith("#") and int(parts[2]) > 0:
            parts[3] = f"{int(parts[3], 16) ^ 1:08x}"
            text[i] = " ".join(parts)
            break
    (bad / "pulse.txt").write_text("\n".join(text) + "\n")
    shutil.copy(toy_c / "test_vectors/pulse_dac.txt", bad / "pulse_dac.txt")
    gcc([*STRICT, "-O2", "-I.", "-o", "t_bad", TEST, *SOURCES], toy_c)
    result = subprocess.run(
        ["./t_bad", str(bad)], cwd=toy_c, capture_output=True, text=True, check=False
    )
    assert result.returncode == 1
    assert "sample differs from the vector" in result.stderr


@needs_gcc
def test_gnu_mode_on_an_fma_target_still_matches(toy_c: Path, tmp_path: Path) -> None:
    """-std=gnu99 implies -ffp-contract=fast; with FMA instructions available the runtime's own
    pragma must keep the blend unfused."""
    cpu = Path("/proc/cpuinfo").read_text() if Path("/proc/cpuinfo").exists() else ""
    if not re.search(r"\bfma\b", cpu):
        pytest.skip("this CPU has no FMA instructions")
    folder = tmp_path / "gnu"
    export(awkward_table(11), target="c", uncertified=True, out=folder)
    flags = ["-std=gnu99", "-O3", "-march=haswell", "-ffp-contract=fast", "-Wall", "-Werror"]
    gcc([*flags, "-S", "-o", "runtime.s", "pulse_controller.c"], folder)
    assert "vfmadd" not in (folder / "runtime.s").read_text()
    gcc([*flags, "-I.", "-o", "t", TEST, *SOURCES], folder)
    assert "0 failures" in run(["./t", "test_vectors"], folder)


@needs_gcc
def test_shipped_makefile_and_cmake_build_and_test(toy_c: Path, tmp_path: Path) -> None:
    if (shutil.which("make") is None or shutil.which("cmake") is None) and not IN_CI:
        pytest.skip("make or cmake is not installed (apt-get install make cmake)")
    work = tmp_path / "copy"
    shutil.copytree(toy_c, work)
    run(["make", "CFLAGS=-O2 -Werror"], work)
    assert "0 failures" in run(["make", "test"], work)
    run(["make", "NO_FLOAT=1", "clean", "all"], work)
    assert "0 failures" in run(["make", "NO_FLOAT=1", "test"], work)
    build = tmp_path / "build"
    run(["cmake", "-S", str(toy_c), "-B", str(build), "-DCMAKE_BUILD_TYPE=Release"], tmp_path)
    run(["cmake", "--build", str(build)], tmp_path)
    out = run(["ctest", "--test-dir", str(build), "--output-on-failure"], tmp_path)
    assert "100% tests passed" in out


@needs_gcc
def test_no_float_build_uses_no_floating_point_at_all(toy_c: Path) -> None:
    """-mgeneral-regs-only makes any floating-point operation a compile error on x86-64."""
    import platform

    if platform.machine() not in ("x86_64", "AMD64"):
        pytest.skip("-mgeneral-regs-only is an x86 option")
    flags = [*STRICT, "-O2", "-DPC_NO_FLOAT", "-mgeneral-regs-only", "-I."]
    gcc([*flags, "-c", "pulse_controller.c", "-o", "nf_runtime.o"], toy_c)
    gcc([*flags, "-c", "pulse_table.c", "-o", "nf_table.o"], toy_c)
    gcc([*flags, "-c", TEST, "-o", "nf_test.o"], toy_c)
    gcc(["-o", "t_nofloat", "nf_test.o", "nf_runtime.o", "nf_table.o"], toy_c)
    out = run(["./t_nofloat", "test_vectors"], toy_c)
    assert "0 failures" in out and int(out.split()[0]) == len(vector_errors(toy_table()))
    symbols = run(["nm", "nf_table.o"], toy_c)
    assert "PC_TABLE_DAC" in symbols and " PC_TABLE\n" not in symbols


# ---------------------------------------------------------------------------------------------
# ctypes: bit for bit against the reference
# ---------------------------------------------------------------------------------------------
@needs_gcc
@pytest.mark.parametrize(
    ("fixture", "symbol", "table"),
    [
        ("toy_c", "PC_TABLE", toy_table),
        ("awkward_c", "rig_table", lambda: awkward_table(5, huge=True)),
    ],
)
def test_pc_pulse_equals_the_reference_bitwise_on_every_error(
    fixture: str, symbol: str, table, request: pytest.FixtureRequest
) -> None:
    folder: Path = request.getfixturevalue(fixture)
    tab = table()
    rt = Runtime(shared_library(folder, "pc"), symbol, tab.capacity)
    errors = vector_errors(tab)
    want = reference_bits(tab, errors)
    mismatches = []
    for e, w in zip(errors, want, strict=True):
        n, got = rt.pulse(e)
        if n != len(w) or bits(got) != w:
            mismatches.append(e)
    assert not mismatches, mismatches[:10]
    if fixture == "awkward_c":  # blends of torques at the bound did occur and matched
        assert any(np.abs(pulse(tab, e)).max(initial=0) > MAX_TORQUE / 2 for e in errors)
    assert rt.lib.pc_sample_period(rt.table) == np.float32(tab.sample_period)
    assert rt.lib.pc_pulse_period(rt.table) == np.float32(tab.pulse_period)
    assert rt.lib.pc_capacity(rt.table) == tab.capacity


@needs_gcc
def test_wide_spans_near_the_schema_limit(tmp_path: Path) -> None:
    """Nodes at ±2**23: spans of 2**24 counts, still exact in float32."""
    doc = toy_table().to_dict()
    nodes = [
        {"displacement": -(2**23), "torque": [13.0, 13.0], "amplitude": 13.0, "duration": 0.002},
        {"displacement": -7, "torque": [9.125], "amplitude": 9.125, "duration": 0.001},
        {"displacement": 0, "torque": [], "amplitude": 0.0, "duration": 0.0},
        {"displacement": 2**23, "torque": [-0.1, -7.3, -19.9], "amplitude": None, "duration": None},
    ]
    nodes[3]["torque"] = [float(np.float32(v)) for v in nodes[3]["torque"]]
    table = ControllerTable({**doc, "nodes": nodes})
    source, header = pulse_table_sources(table, "WIDE", None, provenance(table))
    folder = tmp_path / "wide"
    folder.mkdir()
    (folder / "pulse_table.c").write_text(source)
    (folder / "pulse_table.h").write_text(header)
    templates = Path(__file__).resolve().parents[1] / "toolkit/export/templates/c"
    for f in ("pulse_controller.c", "pulse_controller.h"):
        shutil.copy(templates / f, folder / f)
    rt = Runtime(shared_library(folder, "wide"), "WIDE", table.capacity)
    rng = np.random.default_rng(2)
    errors = [
        *rng.integers(-(2**23) - 10, 2**23 + 10, 4000).tolist(),
        *range(-(2**23) - 2, -(2**23) + 3),
        *range(2**23 - 2, 2**23 + 3),
        INT32_MIN,
        INT32_MAX,
    ]
    for e in errors:
        _, got = rt.pulse(int(e))
        assert bits(got) == reference_bits(table, [int(e)])[0], e


@needs_gcc
def test_argument_errors_have_their_codes(toy_c: Path) -> None:
    tab = toy_table()
    rt = Runtime(shared_library(toy_c, "pcarg"), "PC_TABLE", tab.capacity)
    lib = rt.lib
    far = tab.range + 10
    null_f = ctypes.POINTER(ctypes.c_float)()
    assert (
        lib.pc_pulse(None, far, rt.buffer.ctypes.data_as(ctypes.POINTER(ctypes.c_float)), 20) == -1
    )
    assert lib.pc_pulse(rt.table, far, null_f, 20) == -1
    n, _ = rt.pulse(far)
    assert n == len(pulse(tab, far)) > 0
    rt.buffer[:] = 7.0
    assert rt.pulse(far, capacity=n - 1)[0] == -2
    assert np.all(rt.buffer == 7.0)  # nothing written
    assert rt.pulse(far, capacity=-1)[0] == -2
    assert rt.pulse(0, capacity=0)[0] == 0  # inside the deadzone nothing is needed
    assert lib.pc_sample_period(None) == 0.0 and lib.pc_capacity(None) == -1

    class PcTable(ctypes.Structure):
        _fields_ = [
            ("n_nodes", ctypes.c_int32),
            ("deadzone", ctypes.c_int32),
            ("capacity", ctypes.c_int32),
            ("sample_period", ctypes.c_float),
            ("pulse_period", ctypes.c_float),
            ("displacement", ctypes.c_void_p),
            ("offset", ctypes.c_void_p),
            ("torque", ctypes.c_void_p),
        ]

    # The struct layout of the header, read back from the generated table.
    real = PcTable.from_address(rt.table.value)
    assert (real.n_nodes, real.deadzone, real.capacity) == (
        len(tab.torques),
        tab.deadzone,
        tab.capacity,
    )
    empty = PcTable(0, 2, 4, 0.001, 0.1, real.displacement, real.offset, real.torque)
    ptr = rt.buffer.ctypes.data_as(ctypes.POINTER(ctypes.c_float))
    assert lib.pc_pulse(ctypes.byref(empty), far, ptr, 20) == -3
    broken = PcTable(3, 2, 4, 0.001, 0.1, None, real.offset, real.torque)
    assert lib.pc_pulse(ctypes.byref(broken), far, ptr, 20) == -3


# ---------------------------------------------------------------------------------------------
# The integer DAC path
# ---------------------------------------------------------------------------------------------
def test_div_round_halves_away_from_zero() -> None:
    for a in range(-50, 51):
        for b in range(1, 12):
            q = Fraction(a, b)
            want = int(abs(q) + Fraction(1, 2)) * (1 if a >= 0 else -1)
            assert _div_round(a, b) == want, (a, b)
    assert _div_round(5, 2) == 3 and _div_round(-5, 2) == -3 and _div_round(-4, 8) == -1


@pytest.mark.parametrize("bits_", [8, 12, 16, 24])
def test_dac_codes_within_one_code_of_the_float_pulse(bits_: int) -> None:
    table = toy_table()
    full_scale = 12.5
    dac = dac_table(table, bits_, full_scale)
    assert dac.code_max == 2 ** (bits_ - 1) - 1
    lsb = full_scale / dac.code_max
    for e in vector_errors(table):
        codes = np.asarray(pulse_dac(dac, e), dtype=np.float64)
        ref = pulse(table, e).astype(np.float64)
        assert codes.shape == ref.shape
        assert np.all(np.abs(codes) <= dac.code_max)
        assert np.all(np.abs(codes * lsb - ref) <= lsb * (1 + 1e-6)), e
    # Node codes are the exact rational rounding of the node torques.
    for q, c in zip(table.torques, dac.codes, strict=True):
        for v, code in zip(q, c, strict=True):
            exact = Fraction(float(v)) * dac.code_max / Fraction(full_scale)
            assert abs(Fraction(code) - exact) <= Fraction(1, 2)


@needs_gcc
def test_pc_pulse_dac_equals_its_reference(toy_c: Path) -> None:
    table = toy_table()
    dac = dac_table(table, 12, 20.0)
    lib = shared_library(toy_c, "pcdac")
    ptr = ctypes.c_void_p(ctypes.addressof(ctypes.c_char.in_dll(lib, "PC_TABLE_DAC")))
    lib.pc_pulse_dac.argtypes = [
        ctypes.c_void_p,
        ctypes.c_int32,
        ctypes.POINTER(ctypes.c_int32),
        ctypes.c_int32,
    ]
    lib.pc_pulse_dac.restype = ctypes.c_int32
    buf = np.zeros(table.capacity, dtype=np.int32)
    out = buf.ctypes.data_as(ctypes.POINTER(ctypes.c_int32))
    for e in vector_errors(table):
        n = lib.pc_pulse_dac(ptr, e, out, table.capacity)
        assert buf[:n].tolist() == pulse_dac(dac, e), e
    lib.pc_dac_sample_period_ns.argtypes = [ctypes.c_void_p]
    lib.pc_dac_sample_period_ns.restype = ctypes.c_uint32
    assert lib.pc_dac_sample_period_ns(ptr) == round(table.sample_period * 1e9)


def test_dac_options_are_checked(tmp_path: Path) -> None:
    table = toy_table()
    peak = max(float(np.abs(q).max()) for q in table.torques if q.size)
    bad = [
        ({"dac_bits": 12}, "both"),
        ({"dac_full_scale": 20.0}, "both"),
        ({"dac_bits": 1, "dac_full_scale": 20.0}, "between 2 and 24"),
        ({"dac_bits": 25, "dac_full_scale": 20.0}, "between 2 and 24"),
        ({"dac_bits": 12.0, "dac_full_scale": 20.0}, "integer"),
        ({"dac_bits": 12, "dac_full_scale": -1.0}, "positive"),
        ({"dac_bits": 12, "dac_full_scale": float("nan")}, "positive"),
        ({"dac_bits": 12, "dac_full_scale": peak * 0.99}, "beyond the DAC full scale"),
    ]
    for options, message in bad:
        out = tmp_path / "never"
        with pytest.raises(UsageError, match=message):
            export(table, target="c", uncertified=True, out=out, **options)
        assert not out.exists()
    dac = dac_table(table, 12, peak)  # exactly full scale is fine
    assert max(abs(c) for q in dac.codes for c in q) == dac.code_max


# ---------------------------------------------------------------------------------------------
# Names and bad input
# ---------------------------------------------------------------------------------------------
def test_table_symbol_must_be_a_c_identifier(tmp_path: Path) -> None:
    for name in ["9lives", "my-table", "int", "__x", "_Table", "pc_pulse", "a" * 32, "tablé", ""]:
        out = tmp_path / "x"
        with pytest.raises(UsageError):
            export(toy_table(), target="c", uncertified=True, out=out, name=name)
        assert not out.exists()
    assert check_c_identifier("motor_1_table") == "motor_1_table"
    out = tmp_path / "ok"
    export(toy_table(), target="c", uncertified=True, out=out, name="motor_1_table")
    header = (out / "pulse_table.h").read_text()
    assert "extern const pc_table motor_1_table;" in header
    assert "#define MOTOR_1_TABLE_CAPACITY 10" in header


def test_schema_failures_and_unknown_options_write_nothing(tmp_path: Path) -> None:
    doc = toy_table().to_dict()
    doc["deadzone"] = -1
    out = tmp_path / "never"
    with pytest.raises(DataError):
        export(doc, target="c", uncertified=True, out=out)
    with pytest.raises(UsageError, match="unknown option"):
        export(toy_table(), target="c", uncertified=True, out=out, counts_per_rev=4096)
    assert not out.exists()


# ---------------------------------------------------------------------------------------------
# examples/main.c: the control-loop skeleton, run on its simulated joint
# ---------------------------------------------------------------------------------------------
def expected_run(table: ControllerTable, target: int, reach: int) -> tuple[str, list[int], int]:
    """What the example's loop does on its simulated joint (start at rest at 0 counts).

    Returns the outcome (``at``, ``handed`` or ``not``), the error of each pulse applied and the
    error left [counts]. Each pulse moves the joint by reach percent of its error, truncated
    towards zero as C99 divides.
    """
    error, errors = target, []
    while True:
        if abs(error) <= table.deadzone:
            return "at", errors, error
        if abs(error) > table.range:
            return "handed", errors, error
        if len(errors) >= table.max_pulses:
            return "not", errors, error
        errors.append(error)
        moved = abs(error) * reach // 100
        error -= moved if error > 0 else -moved


def run_example(folder: Path, exe: Path, flags: list[str], targets: list[int]) -> tuple[int, str]:
    gcc([*STRICT, "-O2", *flags, "-I.", "-o", str(exe), "examples/main.c", *SOURCES], folder)
    result = subprocess.run(
        [str(exe), *map(str, targets)], capture_output=True, text=True, timeout=60, check=False
    )
    return result.returncode, result.stdout


def check_example_output(table: ControllerTable, out: str, targets: list[int], reach: int) -> None:
    """Every pulse line and every outcome line of the example's output, target by target."""
    lines = out.splitlines()
    assert lines[0].startswith("pulse_example: table "), out
    assert (
        f"deadzone {table.deadzone} counts, range {table.range} counts, at most "
        f"{table.max_pulses} pulses of up to {table.capacity} samples" in lines[0]
    )
    period_ms = round(float(np.float32(table.pulse_period)) * 1000)
    want = []
    for target in targets:
        outcome, errors, left = expected_run(table, target, reach)
        for k, e in enumerate(errors, start=1):
            want.append(
                f"target {target}: pulse {k} for error {e} counts: {len(pulse(table, e))} samples"
            )
        n = len(errors)
        plural = "" if n == 1 else "s"
        if outcome == "at":
            want.append(
                f"target {target}: at target after {n} pulse{plural}, error {left} counts, "
                f"{n * period_ms} ms"
            )
        elif outcome == "handed":
            want.append(
                f"target {target}: error {left} counts beyond the range: handed over to the "
                f"coarse controller after {n} pulse{plural}"
            )
        else:
            want.append(f"target {target}: not at target after {n} pulses, error {left} counts")
    assert lines[1:] == want, out


def test_example_is_a_control_loop_skeleton_from_its_template(toy_c: Path) -> None:
    template = Path(__file__).resolve().parents[1] / "toolkit/export/templates/c/examples/main.c.in"
    assert "static int32_t read_encoder(void)" in template.read_text()
    source = (toy_c / "examples/main.c").read_text()
    assert "@@" not in source
    for stub in ("read_encoder", "apply_torque", "wait_until", "coarse_position"):
        body = re.search(rf"\n(static [^\n]*\b{stub}\([^)]*\)\n\{{.*?\n\}})", source, re.S)
        assert body and "TODO" in body.group(1), stub
    assert "error = target - position" in source
    assert "Here positive torque makes the encoder count down" in source  # the toy's nodes
    assert "wait_until(start + (example_time)k * sample_period);" in source  # absolute deadlines
    assert "pc_pulse(&PC_TABLE, (int32_t)error, pulse, PC_TABLE_CAPACITY)" in source
    header = (toy_c / "pulse_table.h").read_text()
    assert f"#define PC_TABLE_MAX_PULSES {toy_table().max_pulses}\n" in header
    readme = (toy_c / "README.md").read_text()
    assert "## Control loop" in readme and "`PC_TABLE_MAX_PULSES` (7)" in readme


@needs_gcc
@pytest.mark.parametrize(
    ("reach", "flags"),
    [(100, []), (60, ["-DPC_EXAMPLE_SIM_REACH=60"]), (50, ["-DPC_EXAMPLE_SIM_REACH=50"])],
)
def test_example_loop_reaches_the_deadzone_on_the_simulated_joint(
    toy_c: Path, tmp_path: Path, reach: int, flags: list[str]
) -> None:
    table = toy_table()
    r, dz = table.range, table.deadzone
    targets = [r, -r, r // 2, -(dz + 1), dz + 1, dz, 0, -dz, r + 1, -(r + 40), 2**31 - 1]
    code, out = run_example(toy_c, tmp_path / "sim", ["-DPC_EXAMPLE_SIMULATE", *flags], targets)
    assert code == 0, out
    check_example_output(table, out, targets, reach)
    pulses = [int(m) for m in re.findall(r"at target after (\d+) pulse", out)]
    assert max(pulses) > (1 if reach < 100 else 0) and max(pulses) <= table.max_pulses
    # The default targets: every one within the range reaches the deadzone.
    code, out = run_example(toy_c, tmp_path / "sim", ["-DPC_EXAMPLE_SIMULATE", *flags], [])
    assert code == 0 and "handed over" in out and "not at target" not in out, out


@needs_gcc
def test_example_loop_stops_after_max_pulses_and_runs_the_dac_table(
    toy_c: Path, awkward_c: Path, tmp_path: Path
) -> None:
    table = toy_table()
    targets = [50, -3, 1]
    # A joint that pulses do not move: the loop stops after max_pulses and says so (exit 1).
    stuck = ["-DPC_EXAMPLE_SIMULATE", "-DPC_EXAMPLE_SIM_REACH=0"]
    code, out = run_example(toy_c, tmp_path / "stuck", stuck, targets)
    assert code == 1
    check_example_output(table, out, targets, 0)
    assert f"not at target after {table.max_pulses} pulses, error 50 counts" in out
    # The integer DAC table behind PC_NO_FLOAT: the same loop.
    nf = ["-DPC_NO_FLOAT", "-DPC_EXAMPLE_SIMULATE", "-DPC_EXAMPLE_SIM_REACH=50"]
    code, out = run_example(toy_c, tmp_path / "dac", nf, [100, -77])
    assert code == 0 and "(DAC codes)" in out
    dac = dac_table(table, 12, 20.0)
    samples = [len(pulse_dac(dac, e)) for e in expected_run(table, 100, 50)[1]]
    assert [int(n) for n in re.findall(r"target 100: pulse \d+ .*: (\d+) samples", out)] == samples
    # The stubs alone (no simulation) build and run; a renamed table builds too.
    code, out = run_example(awkward_c, tmp_path / "stubs", [], [7, -500])
    assert code == 0 and "table rig_table" in out and "handed over" in out, out
    gcc(
        [*STRICT, "-DPC_NO_FLOAT", "-I.", "-c", "-o", str(tmp_path / "m.o"), "examples/main.c"],
        awkward_c,
    )


@needs_gcc
def test_nodes_far_beyond_the_range_get_sampled_vectors_that_pass(tmp_path: Path) -> None:
    """Found by fuzzing (fuzz/corpus/controller/seed-wide.json, nodes at ±2**23, range 1): the
    vectors listed every error out to the outermost node, 16.8 million records, 540 MB and nine
    minutes of ``toolkit export --target c``; now every error within the range plus 50 and 4096,
    and beyond, the errors near each node and 4096 spread between neighbouring nodes."""
    wide = Path(__file__).resolve().parents[1] / "fuzz" / "corpus" / "controller" / "seed-wide.json"
    table = ControllerTable(json.loads(wide.read_text()))
    out = tmp_path / "wide"
    result = export(table, target="c", uncertified=True, out=out, dac_bits=16, dac_full_scale=100.0)
    errors = vector_errors(table)
    assert len(errors) < 40_000 and errors[-2:] == [INT32_MIN, INT32_MAX]
    assert (out / "test_vectors/pulse.txt").stat().st_size < 2_000_000
    text = (out / "test_vectors/pulse.txt").read_text()
    assert "every integer error from -4147 to 4147 (the range plus 50\n# and 4096)" in text
    assert "out to ±8388658" in result.summary
    gcc([*STRICT, "-O2", "-I.", "-o", "t", TEST, *SOURCES], out)
    assert f"{2 * len(errors)} errors checked, 0 failures" in run(["./t", "test_vectors"], out)
