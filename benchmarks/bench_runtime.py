"""Benchmark: one pulse of the exported runtimes, C (``pc_pulse``) against standalone Python.

Ours: the C runtime of ``toolkit export --target c``, compiled with ``gcc -std=c99 -O2`` (the
runtime and the table as separate objects, as firmware links them), timed by a compiled C loop
over every integer error in the test-vector range (±(range + 50) counts), many times over, and
over the errors between the outermost nodes alone (every call a bracket search and a blend).
Baseline: the standalone Python runtime of ``toolkit export --target python`` on the same errors
(``time.perf_counter`` around the loop, the module imported from its file). The toolkit's
reference (:func:`toolkit.controller.pulse`, numpy) is timed too, for scale. Both runtimes'
checksums (sum of the last sample of every pulse) are compared: they compute the same pulses.

The table is the toy rig's design of the tests (7 nodes, pulses of 9-10 samples, deadzone 2,
range 128). Targets: C under 100 ns per call, Python under 10 µs per call.

Run: ``.venv/bin/python benchmarks/bench_runtime.py``. The last line is JSON.
"""

from __future__ import annotations

import importlib.util
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from tests.toy import synthetic_response
from toolkit.controller import pulse
from toolkit.design import design
from toolkit.export import export
from toolkit.export.c import vector_span

C_TARGET_NS = 100.0
PYTHON_TARGET_US = 10.0

BENCH_C = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "pulse_table.h"

int main(int argc, char **argv)
{
    const long reps = argc > 1 ? atol(argv[1]) : 1000;
    const int32_t lo = (int32_t)atol(argv[2]);
    const int32_t hi = (int32_t)atol(argv[3]);
    float buffer[PC_TABLE_CAPACITY];
    double checksum = 0.0;
    long long calls = 0;
    struct timespec t0, t1;
    long r;
    int32_t e;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (r = 0; r < reps; ++r) {
        for (e = lo; e <= hi; ++e) {
            const int32_t n = pc_pulse(&PC_TABLE, e, buffer, PC_TABLE_CAPACITY);
            if (n > 0) {
                checksum += buffer[n - 1];
            }
            ++calls;
        }
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    printf("%lld %.9f %.17g\n", calls,
           (double)(t1.tv_sec - t0.tv_sec) + 1e-9 * (double)(t1.tv_nsec - t0.tv_nsec),
           checksum / (double)reps);
    return 0;
}
"""


def build_c(folder: Path) -> None:
    """Compile the benchmark loop against the exported runtime (gcc -std=c99 -O2)."""
    gcc = shutil.which("gcc")
    if gcc is None:
        raise SystemExit("gcc is not installed")
    (folder / "bench.c").write_text(BENCH_C)
    flags = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic", "-I."]
    for src in ("pulse_controller.c", "pulse_table.c"):
        subprocess.run([gcc, *flags, "-c", src], cwd=folder, check=True)
    subprocess.run(
        [gcc, *flags, "-o", "bench", "bench.c", "pulse_controller.o", "pulse_table.o"],
        cwd=folder,
        check=True,
    )


def time_c(folder: Path, lo: int, hi: int, reps: int) -> tuple[float, float]:
    """ns per pc_pulse call over the errors lo..hi (the best of 5 runs), and the checksum of
    one pass."""
    best = None
    for _ in range(5):
        out = subprocess.run(
            ["./bench", str(reps), str(lo), str(hi)],
            cwd=folder,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.split()
        calls, seconds, checksum = int(out[0]), float(out[1]), float(out[2])
        ns = seconds / calls * 1e9
        best = ns if best is None else min(best, ns)
    return float(best), checksum


def time_python(module_file: Path, errors: list[int], reps: int) -> tuple[float, float]:
    """µs per pulse() call of the standalone module and the checksum of one pass."""
    spec = importlib.util.spec_from_file_location("bench_pulse_controller", module_file)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    f = module.pulse
    checksum = sum(p[-1] for p in map(f, errors) if p)
    best = None
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(reps):
            for e in errors:
                f(e)
        us = (time.perf_counter() - t0) / (reps * len(errors)) * 1e6
        best = us if best is None else min(best, us)
    return float(best), float(checksum)


def time_reference(table, errors: list[int]) -> float:
    """µs per call of the numpy reference."""
    t0 = time.perf_counter()
    for e in errors:
        pulse(table, e)
    return (time.perf_counter() - t0) / len(errors) * 1e6


def main() -> None:
    table = design(synthetic_response(), alpha=0.5, range=128).table
    span = vector_span(table)
    errors = list(range(-span, span + 1))
    # Errors between the outermost nodes: every call searches a bracket and blends two pulses.
    first, last = int(table.displacements[0]), int(table.displacements[-1])
    bracket = list(range(first, last))
    with tempfile.TemporaryDirectory(prefix="bench-runtime-") as tmp:
        root = Path(tmp)
        export(table, target="c", out=root / "c")
        export(table, target="python", out=root / "py")
        build_c(root / "c")
        module = root / "py" / "pulse_controller.py"
        c_ns, c_sum = time_c(root / "c", -span, span, reps=20000)
        c_br_ns, c_br_sum = time_c(root / "c", first, last - 1, reps=20000)
        py_us, py_sum = time_python(module, errors, reps=30)
        py_br_us, py_br_sum = time_python(module, bracket, reps=30)
    ref_us = time_reference(table, errors)
    for c, p in ((c_sum, py_sum), (c_br_sum, py_br_sum)):
        if not np.isclose(c, p, rtol=0, atol=1e-9 * max(1.0, abs(c))):
            raise SystemExit(f"checksums differ: C {c!r}, Python {p!r}")
    speedup = py_us * 1000.0 / c_ns
    print(f"table: {len(table.torques)} nodes, up to {table.capacity} samples, errors ±{span}")
    print(f"C runtime (gcc -O2, compiled loop)   {c_ns:8.1f} ns per pc_pulse call", end="")
    print(f" (target < {C_TARGET_NS:g}); {c_br_ns:.1f} ns on blended errors only")
    print(f"Python runtime (standalone module)   {py_us:8.2f} µs per pulse call", end="")
    print(f" (target < {PYTHON_TARGET_US:g}); {py_br_us:.2f} µs on blended errors only")
    print(f"reference (toolkit.controller.pulse) {ref_us:8.2f} µs per call")
    print(f"C is {speedup:.0f}x faster than the standalone Python runtime (the baseline)")
    print(
        json.dumps(
            {
                "benchmark": "runtime",
                "c_ns_per_call": round(c_ns, 2),
                "python_us_per_call": round(py_us, 3),
                "speedup": round(speedup, 1),
                "c_blend_ns_per_call": round(c_br_ns, 2),
                "python_blend_us_per_call": round(py_br_us, 3),
                "reference_us_per_call": round(ref_us, 2),
                "baseline": "standalone Python runtime",
                "c_under_target": c_ns < C_TARGET_NS and c_br_ns < C_TARGET_NS,
                "python_under_target": py_us < PYTHON_TARGET_US and py_br_us < PYTHON_TARGET_US,
                "errors": len(errors),
            }
        )
    )


if __name__ == "__main__":
    main()
