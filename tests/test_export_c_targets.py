"""Cross-target tests of the C export: the runtime built for the processors it is shipped to.

A firmware engineer takes ``pulse_controller.c`` and the generated ``pulse_table.c`` to an ARM
board and relies on three things this file checks with the real cross toolchains:

* The arithmetic is the reference's on ARM too. The export's own test program, cross-compiled
  with ``-std=c99`` at ``-O0`` and ``-O2`` for armhf (32-bit, VFP) and aarch64 and run under
  qemu-user, checks every golden vector (float32 bit patterns and DAC codes) of the toy table and
  of awkward tables (subnormals, signed zeros, 24-bit DAC codes, torques at the schema's
  bound of 2**126 N·m, whose blends come closest to the float32 maximum). The same
  with clang natively, and with the flags a Cortex-A build may use (NEON, ``-O3``, GNU mode with
  ``-ffp-contract=fast`` on aarch64, where fused multiply-add is always available).
* On a Cortex-M0 without an FPU, ``-DPC_NO_FLOAT`` leaves no floating point at all: no soft-float
  helper among the undefined symbols, no float type in the debug information, and the runtime's
  code stays small (a stated bound on its text size); it links into a program with libgcc alone.
* On a Cortex-M4F the float path runs on the single-precision FPU (vadd.f32, vmul.f32, ...),
  never fused (no vfma: the header says contraction must be off), with no double-precision
  soft-float helper.

Also that ``-ffast-math`` and ``-Ofast`` are refused by ``pulse_controller.h`` on the float path
(they would change the pulses silently) and allowed on the integer DAC path, which they cannot
affect, and that clang's ``-ffp-contract=fast``, which ignores the runtime's pragma, still leaves
the blend unfused.

Each tool is looked up on PATH; without it a test skips naming the Debian package to install,
except under CI=true, where ``.ci/run`` installs it and the test fails instead.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import NoReturn

import pytest

from tests.conftest import IN_CI
from tests.test_export_c import SOURCES, STRICT, TEST, awkward_table, toy_table
from toolkit.controller import ControllerTable
from toolkit.export import export

pytestmark = pytest.mark.cross

# ---------------------------------------------------------------------------------------------
# Tools
# ---------------------------------------------------------------------------------------------
PACKAGES = {
    "gcc": "gcc",
    "clang": "clang",
    "arm-linux-gnueabihf-gcc": "gcc-arm-linux-gnueabihf",
    "aarch64-linux-gnu-gcc": "gcc-aarch64-linux-gnu",
    "qemu-arm": "qemu-user",
    "qemu-aarch64": "qemu-user",
    "arm-none-eabi-gcc": "gcc-arm-none-eabi",
    "arm-none-eabi-nm": "binutils-arm-none-eabi",
    "arm-none-eabi-objdump": "binutils-arm-none-eabi",
    "arm-none-eabi-size": "binutils-arm-none-eabi",
}
"""Each tool and the Debian package that installs it."""

NEWLIB_HEADER = Path("/usr/include/newlib/stdint.h")
"""newlib's <stdint.h>, which arm-none-eabi-gcc's own <stdint.h> includes in hosted mode; it comes
with libnewlib-arm-none-eabi (from its dependency libnewlib-dev)."""


def unavailable(reason: str) -> NoReturn:
    """Skip for a missing tool, or fail under CI=true, where .ci/run installs every tool."""
    if IN_CI:
        pytest.fail(f"CI=true but {reason}")
    pytest.skip(reason)


def tool(name: str) -> str:
    """The path of a tool, or skip (fail under CI) naming its Debian package."""
    path = shutil.which(name)
    if path is None:
        unavailable(f"{name} is not installed (apt-get install {PACKAGES[name]})")
    return str(path)


def arm_none_eabi(*names: str) -> list[str]:
    """Paths of arm-none-eabi tools (and the newlib headers they compile against)."""
    paths = [tool(f"arm-none-eabi-{n}") for n in names]
    if not NEWLIB_HEADER.exists():
        unavailable(f"{NEWLIB_HEADER} is missing (apt-get install libnewlib-arm-none-eabi)")
    return paths


def sh(cmd: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    """Run a command (no shell), capturing its output."""
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=120, check=False)


def ok(cmd: list[str], cwd: Path) -> str:
    """Run a command that must succeed; its standard output."""
    result = sh(cmd, cwd)
    assert result.returncode == 0, f"{' '.join(cmd)}\n{result.stdout}\n{result.stderr}"
    return result.stdout


# ---------------------------------------------------------------------------------------------
# The exports
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Export:
    """A C export and what its test program must report.

    Attributes
    ----------
    folder : Path
        The export folder.
    vectors : int
        Errors listed by ``test_vectors/pulse.txt`` plus ``pulse_dac.txt`` (when it has DAC codes):
        the "N errors checked" the test program prints.
    """

    folder: Path
    vectors: int


def count_vectors_in(path: Path) -> int:
    """Errors covered by the records of one vector file."""
    lines = [ln for ln in path.read_text().splitlines() if ln and not ln.startswith("#")]
    return sum(int(ln.split()[1]) - int(ln.split()[0]) + 1 for ln in lines)


def count_vectors(folder: Path) -> int:
    """Errors covered by the records of the vector files in ``folder`` (pulse_dac.txt if any)."""
    files = [folder / "pulse.txt", folder / "pulse_dac.txt"]
    return sum(count_vectors_in(f) for f in files if f.exists())


def make_export(root: Path, table: ControllerTable, **options: object) -> Export:
    """Export ``table`` to C under ``root`` with ``options`` and count its vectors."""
    folder = root / "export"
    export(table, target="c", uncertified=True, out=folder, **options)
    return Export(folder, count_vectors(folder / "test_vectors"))


TABLES = {
    # The toy rig's design with a 12-bit DAC table: float and DAC vectors.
    "toy": lambda: (toy_table(), {"dac_bits": 12, "dac_full_scale": 20.0}),
    # General pulses with subnormals and signed zeros (peak 46.8 N*m), renamed symbol, 24-bit
    # codes: the DAC blend's products need the full 64 bits (__aeabi_lmul on 32-bit ARM).
    "awkward": lambda: (
        awkward_table(2),
        {"name": "rig_table", "dac_bits": 24, "dac_full_scale": 50.0},
    ),
    # Torques at the schema's bound, 2**126 N*m: the largest blends, finite on every target.
    "bound": lambda: (awkward_table(5, huge=True), {"name": "rig_table"}),
}


@pytest.fixture(scope="module")
def exports(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Export]:
    """Each table of TABLES exported to C once for the module."""
    out = {}
    for key, make in TABLES.items():
        table, options = make()
        out[key] = make_export(tmp_path_factory.mktemp(key), table, **options)
    return out


def build_and_check(
    compiler: list[str],
    flags: list[str],
    exp: Export,
    exe: Path,
    run: list[str] | None = None,
) -> str:
    """Build the export's test program with ``compiler`` and ``flags``, run it (under ``run``, a
    qemu command) on its vectors and check that every vector was checked without a failure."""
    ok([*compiler, *flags, "-I.", "-o", str(exe), TEST, *SOURCES], exp.folder)
    result = sh([*(run or []), str(exe), str(exp.folder / "test_vectors")], exp.folder)
    out = result.stdout + result.stderr
    assert result.returncode == 0, out
    match = re.fullmatch(r"(\d+) errors checked, 0 failures\n", result.stdout)
    assert match, out
    assert int(match.group(1)) == exp.vectors
    return out


# ---------------------------------------------------------------------------------------------
# ARM Linux under qemu-user: the arithmetic on the target
# ---------------------------------------------------------------------------------------------
FUSED_ASM = r"^\s+(vfn?m[as]|fn?m(?:add|sub)|fml[as])\b"
"""Fused multiply-add in assembler output (one rounding): ARM's vfma, vfms, vfnma, vfnms; AArch64's
fmadd, fmsub, fnmadd, fnmsub and the vector fmla, fmls. ARM's vmla and vmls are chained (rounded
after the multiply and after the add), so they keep the reference's roundings."""

ARCHES = {
    "armhf": ("arm-linux-gnueabihf-gcc", "qemu-arm", "/usr/arm-linux-gnueabihf", "armhf"),
    "aarch64": ("aarch64-linux-gnu-gcc", "qemu-aarch64", "/usr/aarch64-linux-gnu", "arm64"),
}
"""Cross compiler, qemu-user emulator, sysroot and Debian architecture of each ARM Linux target."""


def cross(arch: str) -> tuple[list[str], list[str]]:
    """The cross compiler of ``arch`` and the qemu-user command that runs its programs."""
    cc, qemu, sysroot, debian = ARCHES[arch]
    compiler, emulator = tool(cc), tool(qemu)
    if not Path(sysroot, "include/stdio.h").exists():  # only recommended by the compiler
        unavailable(f"the {arch} C library is missing (apt-get install libc6-dev-{debian}-cross)")
    return [compiler], [emulator, "-L", sysroot]


@pytest.mark.parametrize("table", list(TABLES))
@pytest.mark.parametrize("opt", ["-O0", "-O2"])
@pytest.mark.parametrize("arch", list(ARCHES))
def test_golden_vectors_on_arm_linux_under_qemu(
    arch: str, opt: str, table: str, exports: dict[str, Export], tmp_path: Path
) -> None:
    exp = exports[table]
    compiler, run = cross(arch)
    build_and_check(compiler, [*STRICT, opt], exp, tmp_path / "t", run)


@pytest.mark.parametrize(
    ("arch", "flags"),
    [
        # Cortex-A with NEON at -O3: no vectorisation into NEON's flush-to-zero arithmetic.
        ("armhf", [*STRICT, "-O3", "-mfpu=neon-vfpv4"]),
        # GNU mode implies -ffp-contract=fast; fmadd is always there: the GCC pragma must hold.
        ("aarch64", ["-std=gnu99", "-Wall", "-Wextra", "-Werror", "-O3", "-ffp-contract=fast"]),
    ],
)
def test_cortex_a_build_flags_keep_the_arithmetic(
    arch: str, flags: list[str], exports: dict[str, Export], tmp_path: Path
) -> None:
    exp = exports["awkward"]
    compiler, run = cross(arch)
    asm = ok([*compiler, *flags, "-S", "-o", "-", "pulse_controller.c"], exp.folder)
    assert not re.findall(FUSED_ASM, asm, re.M)
    # The blend's multiply, alone or chained (armhf's vmla rounds after the multiply too).
    assert re.search(r"^\s+(vmul|vmla|fmul)\b", asm, re.M), "no float multiply: wrong file?"
    build_and_check(compiler, flags, exp, tmp_path / "t", run)


# ---------------------------------------------------------------------------------------------
# clang, natively
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("table", list(TABLES))
@pytest.mark.parametrize("opt", ["-O0", "-O2"])
def test_golden_vectors_with_clang(
    opt: str, table: str, exports: dict[str, Export], tmp_path: Path
) -> None:
    build_and_check([tool("clang")], [*STRICT, opt], exports[table], tmp_path / "t")


def has_fma() -> bool:
    """Whether this x86 CPU has FMA instructions (so -march=haswell code runs)."""
    cpu = Path("/proc/cpuinfo")
    return cpu.exists() and re.search(r"\bfma\b", cpu.read_text()) is not None


def test_clang_contract_fast_keeps_the_blend_unfused(
    exports: dict[str, Export], tmp_path: Path
) -> None:
    """clang's -ffp-contract=fast contracts across statements and ignores ``#pragma STDC
    FP_CONTRACT OFF`` (and ``#pragma clang fp contract(off)``): the blend was fused, and the
    vectors failed. The product now passes through a volatile, which nothing may fuse."""
    clang = tool("clang")
    if not has_fma():
        pytest.skip("this CPU has no FMA instructions")
    flags = [*STRICT, "-O2", "-march=haswell", "-ffp-contract=fast"]
    exp = exports["awkward"]
    asm = ok([clang, *flags, "-S", "-o", "-", "pulse_controller.c"], exp.folder)
    assert "vfmadd" not in asm and "vfmsub" not in asm and "vfnm" not in asm
    build_and_check([clang], flags, exp, tmp_path / "t")


# ---------------------------------------------------------------------------------------------
# -ffast-math: refused on the float path, harmless on the DAC path
# ---------------------------------------------------------------------------------------------
FAST_MATH_MESSAGE = (
    "pulse_controller.h: do not compile with -ffast-math (or -Ofast): it reorders and contracts "
    "the float arithmetic, so pulses would differ from the toolkit's reference and its test vectors"
)


@pytest.mark.parametrize("flags", [["-O3", "-ffast-math"], ["-Ofast"]])
@pytest.mark.parametrize("compiler", ["gcc", "clang"])
def test_fast_math_is_refused_on_the_float_path(
    compiler: str, flags: list[str], exports: dict[str, Export], tmp_path: Path
) -> None:
    cc = tool(compiler)
    folder = exports["toy"].folder
    for source in ("pulse_controller.c", TEST):  # the runtime, and any file using the header
        result = sh([cc, *STRICT, *flags, "-I.", "-c", "-o", str(tmp_path / "x.o"), source], folder)
        assert result.returncode != 0, source
        assert FAST_MATH_MESSAGE in result.stderr, result.stderr
        assert not (tmp_path / "x.o").exists()
    # At -O3 without fast math it builds: the refusal is the guard's.
    ok([cc, *STRICT, "-O3", "-c", "-o", str(tmp_path / "x.o"), "pulse_controller.c"], folder)


@pytest.mark.parametrize("flags", [["-O3", "-ffast-math"], ["-Ofast"]])
@pytest.mark.parametrize("compiler", ["gcc", "clang"])
def test_fast_math_is_allowed_on_the_dac_path(
    compiler: str, flags: list[str], exports: dict[str, Export], tmp_path: Path
) -> None:
    """Under PC_NO_FLOAT there is no floating point to reorder: the DAC vectors still match."""
    exp = exports["toy"]
    cc = tool(compiler)
    if compiler == "clang":  # clang 19 and later deprecate -Ofast (a warning, an error here)
        flags = [*flags, "-Wno-unknown-warning-option", "-Wno-deprecated-ofast"]
    exe = str(tmp_path / "t")
    ok([cc, *STRICT, *flags, "-DPC_NO_FLOAT", "-I.", "-o", exe, TEST, *SOURCES], exp.folder)
    out = ok([str(tmp_path / "t"), "test_vectors"], exp.folder)
    dac = count_vectors_in(exp.folder / "test_vectors/pulse_dac.txt")
    assert dac > 0 and out == f"{dac} errors checked, 0 failures\n"


# ---------------------------------------------------------------------------------------------
# Cortex-M: no floating point on the M0, the single-precision FPU unfused on the M4F
# ---------------------------------------------------------------------------------------------
ALLOWED_UNDEFINED = frozenset(
    {
        "__aeabi_ldivmod",  # int64 / int64 (pc_div_round)
        "__aeabi_uldivmod",
        "__aeabi_lmul",  # int64 * int64 (the DAC blend)
        "__aeabi_llsl",
        "__aeabi_llsr",
        "__aeabi_lasr",
        "__aeabi_lcmp",
        "__aeabi_ulcmp",
    }
)
"""The only undefined symbols the runtime's objects may have: the 64-bit integer helpers of the
ARM run-time ABI (libgcc). No libc, no libm, no soft-float."""

FLOAT_HELPER = re.compile(
    r"^__aeabi_(?:[fd][a-z0-9]+|[a-z0-9]+2[fd]|c[fd]r?cmp[a-z]*)$"  # __aeabi_fadd, __aeabi_i2f
    r"|^__[a-z]*(?:sf|df)[a-z0-9]*$"  # __addsf3, __floatsisf, __fixdfsi, __extendsfdf2
)
"""Soft-float helpers of the ARM run-time ABI and of libgcc."""

M0 = ["-mcpu=cortex-m0", "-mthumb"]
M0_FLAGS = [*M0, "-Os", *STRICT, "-g"]
M4F = ["-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard"]

# Text of the runtime object [bytes]; measured with arm-none-eabi-gcc 12.2.1: M0 DAC path at -Os
# 516, M4F float and DAC paths at -O2 912 (both -std=c99 and -std=gnu99 -ffp-contract=fast); the
# M0 program (main, runtime, toy DAC table, libgcc's 64-bit division) 1692. Bounds: rounded up to
# the next 256 bytes.
M0_RUNTIME_TEXT = 768
M4F_RUNTIME_TEXT = 1024
M0_PROGRAM_TEXT = 1792

M0_MAIN = """\
#include "pulse_table.h"

volatile int32_t sink;

int main(void)
{
    int32_t codes[PC_TABLE_CAPACITY];
    volatile int32_t error = 77;
    const int32_t n = pc_pulse_dac(&PC_TABLE_DAC, error, codes, PC_TABLE_CAPACITY);
    sink = n > 0 ? codes[0] : n;
    return 0;
}
"""


def symbols(nm: str, obj: Path) -> tuple[set[str], set[str]]:
    """The undefined and the defined symbols of an object or program."""
    undefined, defined = set(), set()
    for line in ok([nm, str(obj)], obj.parent).splitlines():
        parts = line.split()
        if len(parts) == 2 and parts[0] == "U":
            undefined.add(parts[1])
        elif len(parts) == 3:
            defined.add(parts[2])
    return undefined, defined


def float_helpers(names: set[str]) -> list[str]:
    """The soft-float helpers among symbol names."""
    return sorted(n for n in names if FLOAT_HELPER.match(n))


def float_types(objdump: str, obj: Path) -> int:
    """Base types with DW_ATE_float encoding in an object's debug information."""
    info = ok([objdump, "--dwarf=info", str(obj)], obj.parent)
    assert "DW_TAG_base_type" in info, "no debug information: build with -g"
    return len(re.findall(r"DW_AT_encoding\s*:\s*4\s*\(float\)", info))


def text_size(size: str, obj: Path) -> int:
    """The text bytes (code and read-only data) of an object, as arm-none-eabi-size reports."""
    lines = ok([size, str(obj)], obj.parent).splitlines()
    assert lines[0].split()[:3] == ["text", "data", "bss"], lines
    return int(lines[1].split()[0])


def instructions(objdump: str, obj: Path) -> set[str]:
    """The mnemonics of an object's disassembly."""
    out = set()
    for line in ok([objdump, "-d", str(obj)], obj.parent).splitlines():
        parts = line.split("\t")
        if len(parts) >= 3 and re.fullmatch(r"\s*[0-9a-f]+:", parts[0]):
            out.add(parts[2].strip())
    return out


FUSED = re.compile(r"^v(?:fma|fms|fnma|fnms)")
"""Fused multiply-add mnemonics of the Cortex-M4F (see FUSED_ASM)."""


@pytest.fixture(scope="module")
def m0_build(exports: dict[str, Export]) -> Path:
    """The toy export's runtime and DAC table built for a Cortex-M0 with -DPC_NO_FLOAT."""
    (gcc,) = arm_none_eabi("gcc")
    folder = exports["toy"].folder
    for src, obj in (("pulse_controller.c", "m0_runtime.o"), ("pulse_table.c", "m0_table.o")):
        ok([gcc, *M0_FLAGS, "-DPC_NO_FLOAT", "-c", "-o", obj, src], folder)
    return folder


def test_cortex_m0_dac_path_has_no_floating_point(m0_build: Path) -> None:
    nm, objdump = arm_none_eabi("nm", "objdump")
    for obj in ("m0_runtime.o", "m0_table.o"):
        undefined, defined = symbols(nm, m0_build / obj)
        assert undefined <= ALLOWED_UNDEFINED, (obj, sorted(undefined - ALLOWED_UNDEFINED))
        assert not float_helpers(undefined | defined), obj
        assert float_types(objdump, m0_build / obj) == 0, obj
    undefined, defined = symbols(nm, m0_build / "m0_runtime.o")
    assert "pc_pulse_dac" in defined and "pc_pulse" not in defined
    assert "__aeabi_ldivmod" in undefined  # the M0 has no divider: the 64-bit division is libgcc's
    _, table = symbols(nm, m0_build / "m0_table.o")
    assert "PC_TABLE_DAC" in table and "PC_TABLE" not in table


def test_the_no_float_checks_see_the_float_path(exports: dict[str, Export], tmp_path: Path) -> None:
    """The same checks on the float path built for the M0: its soft-float calls and float type."""
    gcc, nm, objdump = arm_none_eabi("gcc", "nm", "objdump")
    obj = tmp_path / "m0_float.o"
    ok([gcc, *M0_FLAGS, "-c", "-o", str(obj), "pulse_controller.c"], exports["toy"].folder)
    undefined, _ = symbols(nm, obj)
    helpers = float_helpers(undefined)
    assert {"__aeabi_fadd", "__aeabi_fmul", "__aeabi_fdiv", "__aeabi_i2f"} <= set(helpers)
    assert not undefined <= ALLOWED_UNDEFINED
    assert float_types(objdump, obj) > 0


def test_cortex_m0_dac_program_links_and_fits(m0_build: Path) -> None:
    gcc, nm, size = arm_none_eabi("gcc", "nm", "size")
    (m0_build / "m0_main.c").write_text(M0_MAIN)
    ok([gcc, *M0_FLAGS, "-DPC_NO_FLOAT", "-I.", "-c", "-o", "m0_main.o", "m0_main.c"], m0_build)
    # No start files, no libc: only libgcc, for the 64-bit helpers.
    link = [gcc, *M0, "-nostdlib", "-nostartfiles", "-Wl,-e,main", "-o", "m0.elf"]
    ok([*link, "m0_main.o", "m0_runtime.o", "m0_table.o", "-lgcc"], m0_build)
    undefined, defined = symbols(nm, m0_build / "m0.elf")
    assert not undefined
    assert {"main", "pc_pulse_dac", "PC_TABLE_DAC", "__aeabi_ldivmod"} <= defined
    assert not float_helpers(defined)
    runtime = text_size(size, m0_build / "m0_runtime.o")
    assert 0 < runtime <= M0_RUNTIME_TEXT, runtime
    assert text_size(size, m0_build / "m0.elf") <= M0_PROGRAM_TEXT


@pytest.mark.parametrize(
    "std", [["-std=c99"], ["-std=gnu99", "-ffp-contract=fast"]], ids=["c99", "gnu99-contract-fast"]
)
def test_cortex_m4f_float_path_uses_the_fpu_unfused(
    std: list[str], exports: dict[str, Export], tmp_path: Path
) -> None:
    gcc, nm, objdump, size = arm_none_eabi("gcc", "nm", "objdump", "size")
    obj = tmp_path / "m4f_runtime.o"
    flags = [*M4F, "-O2", *std, "-Wall", "-Wextra", "-Werror", "-pedantic"]
    ok([gcc, *flags, "-c", "-o", str(obj), "pulse_controller.c"], exports["awkward"].folder)
    ops = instructions(objdump, obj)
    assert {"vsub.f32", "vmul.f32", "vadd.f32", "vdiv.f32"} <= ops, sorted(ops)
    assert not [op for op in ops if FUSED.match(op)], sorted(ops)
    assert not [op for op in ops if ".f64" in op]
    undefined, _ = symbols(nm, obj)
    assert undefined <= ALLOWED_UNDEFINED and not float_helpers(undefined), sorted(undefined)
    assert 0 < text_size(size, obj) <= M4F_RUNTIME_TEXT


FMA_SNIPPET = "float f(float a, float b, float c) { return a + b * c; }\n"


@pytest.mark.parametrize(
    ("target", "flags"),
    [
        ("armhf", ["-mfpu=neon-vfpv4"]),
        ("aarch64", []),
        ("cortex-m4f", M4F),
    ],
)
def test_the_fma_checks_see_a_fused_multiply_add(
    target: str, flags: list[str], tmp_path: Path
) -> None:
    """The checks for fused multiply-add above, on a contracted a + b * c: they find it."""
    (tmp_path / "fma.c").write_text(FMA_SNIPPET)
    contract = ["-O2", "-std=gnu99", "-ffp-contract=fast", *flags]
    if target == "cortex-m4f":
        gcc, objdump = arm_none_eabi("gcc", "objdump")
        ok([gcc, *contract, "-c", "-o", "fma.o", "fma.c"], tmp_path)
        assert [op for op in instructions(objdump, tmp_path / "fma.o") if FUSED.match(op)]
        compiler = [gcc]
    else:
        compiler, _ = cross(target)
    asm = ok([*compiler, *contract, "-S", "-o", "-", "fma.c"], tmp_path)
    assert re.findall(FUSED_ASM, asm, re.M), asm
