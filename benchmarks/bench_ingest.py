"""Benchmark: `toolkit.ingest` on 1,000,000 experiments against the bare minimum a user would write.

Baseline: ``pandas.read_parquet`` + the displacement + one ``groupby().agg(min, max, count)``.
Ours: ``toolkit.ingest(..., fit=False)``: reading, the full validation of the experiments contract,
shape matching, the statistics per shape, the inflated bounds and the initial-position check.
Targets: at most 1.5x the baseline's time; peak memory at most 3x the table's in-memory size.
Each side runs in a fresh subprocess (best of three) so neither warms the other's caches or heap.
Peak memory is the rise of the child's resident-set high-water mark (``VmHWM``, reset after the
imports through ``/proc/self/clear_refs``) over its size then. ``ru_maxrss`` would not do: Linux
carries the parent's peak across ``exec``, so this parent's copy of the table would hide the
child's.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

N = 1_000_000
REPEATS = 3

CHILD = r"""
import sys, time
import numpy as np
which, path = sys.argv[1], sys.argv[2]
import pandas as pd
import toolkit, toolkit.ingest, toolkit.response


def status(key):
    with open("/proc/self/status") as f:
        line = next(l for l in f if l.startswith(key + ":"))
    return int(line.split()[1]) * 1024


base = status("VmRSS")
with open("/proc/self/clear_refs", "w") as f:
    f.write("5")  # reset the peak (VmHWM) to the resident size now, after the imports
t0 = time.perf_counter()
if which == "baseline":
    df = pd.read_parquet(path)
    df["displacement"] = df["final_position"] - df["initial_position"]
    out = df.groupby(["amplitude", "duration"])["displacement"].agg(["min", "max", "count"])
    shapes = len(out)
else:
    response = toolkit.ingest(path, fit=False)
    shapes = len(response.to_frame())
seconds = time.perf_counter() - t0
print(seconds, status("VmHWM") - base, shapes)
"""


def write_campaign(path: Path) -> int:
    """A million rectangular-pulse experiments over the paper's 451 shapes; returns table bytes."""
    rng = np.random.default_rng(0)
    amplitude = rng.integers(-20, 21, N).astype(float)
    duration = rng.integers(0, 11, N) * 1e-3
    initial = rng.integers(-(2**40), 2**40, N)
    mean = -np.sign(amplitude) * np.maximum(np.abs(amplitude) - 5, 0) * np.abs(amplitude)
    mean = mean * (duration * 1e3) ** 2 * 0.35
    disp = np.rint(mean * rng.uniform(0.9, 1.1, N)).astype(np.int64)
    table = pa.table(
        {
            "experiment_id": pa.array([f"bench-{i:07d}" for i in range(N)]),
            "amplitude": amplitude,
            "duration": duration,
            "initial_position": initial,
            "final_position": initial + disp,
            "sample_period": np.full(N, 1e-3),
            "rig": pa.array(["bench"] * N),
        }
    )
    pq.write_table(table, path)
    return table.nbytes


def run(which: str, path: Path) -> tuple[float, float, int]:
    out = subprocess.run(
        [sys.executable, "-c", CHILD, which, str(path)],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.split()
    return float(out[0]), float(out[1]), int(out[2])


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "experiments.parquet"
        table_bytes = write_campaign(path)
        ours, baseline = [], []
        for _ in range(REPEATS):
            baseline.append(run("baseline", path))
            ours.append(run("ours", path))
    seconds = min(r[0] for r in ours)
    baseline_seconds = min(r[0] for r in baseline)
    peak = max(r[1] for r in ours)
    baseline_peak = max(r[1] for r in baseline)
    assert ours[0][2] == baseline[0][2], "both sides must find the same shapes"
    ratio = seconds / baseline_seconds
    print(f"experiments:            {N:,} ({table_bytes / 1e6:.1f} MB in memory)")
    print(f"baseline (read+groupby): {baseline_seconds:.3f} s")
    print(f"toolkit.ingest:          {seconds:.3f} s  ({ratio:.2f}x the baseline; target <= 1.5x)")
    print(f"peak memory:             {peak / 1e6:.1f} MB ({peak / table_bytes:.2f}x the table; "
          "target <= 3x; the baseline's: "
          f"{baseline_peak / table_bytes:.2f}x)")  # fmt: skip
    print(
        json.dumps(
            {
                "benchmark": "ingest",
                "experiments": N,
                "seconds": round(seconds, 4),
                "baseline_seconds": round(baseline_seconds, 4),
                "speedup": round(baseline_seconds / seconds, 3),
                "time_ratio": round(ratio, 3),
                "target_time_ratio": 1.5,
                "peak_memory_ratio": round(peak / table_bytes, 3),
                "baseline_peak_memory_ratio": round(baseline_peak / table_bytes, 3),
                "target_peak_memory_ratio": 3.0,
            }
        )
    )


if __name__ == "__main__":
    main()
