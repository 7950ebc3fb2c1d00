"""Build the libFuzzer harness of the C runtime: export the tables, compile with clang.

The tables of :data:`fuzz.make_seeds.C_TABLES` (the controller seeds ``seed-toy.json``,
``seed-awkward.json`` and ``seed-wide.json``) are exported with ``toolkit export --target c``
(the library call), each with its DAC table, under the symbols ``toy``, ``awkward`` and
``wide``; ``fuzz/fuzz_pulse.c`` is compiled with the exported ``pulse_controller.c`` and the
three ``pulse_table.c`` with ``-fsanitize=fuzzer,address,undefined``.

Usage::

    python fuzz/build_pulse.py [--out fuzz/build] [--clang clang]
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from fuzz.make_seeds import C_TABLES, CORPUS  # noqa: E402

FUZZ = ROOT / "fuzz"
SANITIZE = ("-fsanitize=fuzzer,address,undefined", "-fno-sanitize-recover=all")
FLAGS = ("-std=c99", "-g", "-O1", "-Wall", "-Wextra", "-Werror", *SANITIZE)

__all__ = ["FLAGS", "build", "find_clang", "libfuzzer_missing"]


def find_clang(clang: str | None = None) -> str | None:
    """The clang to use: ``clang`` given, else ``$CLANG``, else ``clang`` or ``clang-14`` on PATH.

    Parameters
    ----------
    clang : str, optional
        A compiler name or path.

    Returns
    -------
    str or None
        Its path, or None when there is none.
    """
    names = [clang] if clang else [os.environ.get("CLANG") or "clang", "clang-14"]
    for name in names:
        found = shutil.which(name)
        if found:
            return found
    return None


def libfuzzer_missing(clang: str) -> str | None:
    """Why ``clang`` cannot build a libFuzzer harness with ASan and UBSan, or None if it can.

    Parameters
    ----------
    clang : str
        The compiler.

    Returns
    -------
    str or None
        The compiler's complaint (e.g. libclang_rt.fuzzer missing), or None.
    """
    source = "#include <stdint.h>\n#include <stddef.h>\nint LLVMFuzzerTestOneInput(const uint8_t *d, size_t n) { (void)d; (void)n; return 0; }\n"  # noqa: E501
    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / "probe.c").write_text(source)
        result = subprocess.run(
            [clang, *SANITIZE, "-o", "probe", "probe.c"],
            cwd=tmp,
            capture_output=True,
            text=True,
            check=False,
            timeout=120,
        )
    if result.returncode != 0:
        return (result.stderr.strip().splitlines() or ["clang failed"])[-1]
    return None


def build(out: Path, clang: str | None = None) -> Path:
    """Export the harness's tables and compile ``fuzz_pulse``.

    Parameters
    ----------
    out : path
        The build folder (created; the exports are replaced).
    clang : str, optional
        The compiler (:func:`find_clang`).

    Returns
    -------
    path
        The harness executable, ``out/fuzz_pulse``.

    Raises
    ------
    RuntimeError
        No clang, or the compilation failed (with clang's output).
    """
    from toolkit.export import export

    compiler = find_clang(clang)
    if compiler is None:
        raise RuntimeError("clang is not installed (apt-get install clang)")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for name, (seed, bits, full_scale) in C_TABLES.items():
        export(
            CORPUS / "controller" / seed,
            target="c",
            out=out / name,
            name=name,
            dac_bits=bits,
            dac_full_scale=full_scale,
            force=True,
            uncertified=True,  # the seeds are designs, and hand-made tables
        )
    exe = out / "fuzz_pulse"
    sources = [
        FUZZ / "fuzz_pulse.c",
        out / "toy" / "pulse_controller.c",
        *(out / name / "pulse_table.c" for name in C_TABLES),
    ]
    command = [compiler, *FLAGS, "-I", str(out / "toy"), "-o", str(exe), *map(str, sources)]
    result = subprocess.run(command, capture_output=True, text=True, check=False, timeout=300)
    if result.returncode != 0:
        raise RuntimeError(f"{' '.join(command)}\n{result.stdout}{result.stderr}")
    return exe


def main(argv: list[str] | None = None) -> int:
    """Build, print the executable's path."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--out", type=Path, default=FUZZ / "build")
    parser.add_argument("--clang", default=None)
    args = parser.parse_args(argv)
    print(build(args.out, args.clang))
    return 0


if __name__ == "__main__":
    sys.exit(main())
