"""Benchmark: the sequential rule of a validation against measuring every pulse 20 times.

``toolkit.validation`` stops measuring a pulse after its first stage (10 of 20 repeats) when the
margin of (10) is already clear: the bounds widened by half their spread and one count at least
still satisfy it (``clearly_met``). That rule is not distribution-free; this benchmark measures
its error rate on rigs nobody tuned for.

Rigs: ``rig_families.draw(family, index)`` for the families and indices below. Per rig and alpha
(0.5, 0.8), range 128: the adaptive campaign's certified table; every pulse it emits for a d
outside its deadzone (each distinct pulse once) is measured 20 times afresh (seed 700,000 + the
rig's offset, never a campaign's). Then per pulse:

* the baseline, full: the raw extremes of all 20 repeats; (10) holds or breaks.
* the rule: the first 10 repeats; stopped early when broken already (final) or clearly met.

``errors`` counts the pulses the rule stopped as clearly met whose 20 repeats break (10): the
rule's error, ``error_rate`` that over the pulses it stopped as met. ``ratio`` is the experiments
the full rule spends over those the sequential one spends on the same pulses (20 each, against
10 for a stopped pulse and 20 otherwise). The last line is one JSON object.

Environment: ``BENCH_FAMILIES`` (default ``around,stribeck,rough,dahl``), ``BENCH_RIGS`` (rigs
per family, default 3), ``BENCH_WORKERS`` (default ``os.cpu_count()``).
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

sys.path.insert(0, str(Path(__file__).resolve().parent))

from rig_families import FAMILIES, draw

from toolkit.campaign import RigRunner, campaign
from toolkit.certify import plan_validation
from toolkit.condition import lhs_bounds
from toolkit.errors import InfeasibleDesign
from toolkit.ingest import read_experiments
from toolkit.sim import simulate
from toolkit.validation import clearly_met, first_stage

REPEATS = 20
ALPHAS = (0.5, 0.8)


def _job(family: str, index: int, alpha: float) -> dict:
    rig = draw(family, index)
    offset = 1000 * list(FAMILIES).index(family) + index
    with tempfile.TemporaryDirectory() as tmp:
        try:
            done = campaign([], alpha=alpha, range=128, out=Path(tmp) / "c",
                            runner=RigRunner(rig, 7))  # fmt: skip
        except InfeasibleDesign:
            return {"family": family, "index": index, "alpha": alpha, "certified": False}
        table = done.certified.table
        plan = plan_validation(table, repeats=REPEATS)
        path = Path(tmp) / "plan.parquet"
        plan.write(path)
        log = Path(tmp) / "fresh.parquet"
        pq.write_table(simulate(rig, path, seed=700_000 + offset, trajectories=True), log)
        exp = read_experiments([log])
    disp = exp.displacement.astype(np.float64)
    settled = exp.settled
    stopped = errors = broken_early = 0
    spent = 0
    for row, desired in enumerate(plan.metadata["desired"]):
        x = disp[row * REPEATS : (row + 1) * REPEATS][settled[row * REPEATS : (row + 1) * REPEATS]]
        if x.size < REPEATS:
            spent += REPEATS
            continue
        first = x[: first_stage(REPEATS)]
        for d in desired:  # the verdicts of every d this pulse serves
            full_ok = bool(lhs_bounds(x.min(), x.max(), d) < alpha)
            if lhs_bounds(first.min(), first.max(), d) >= alpha:
                broken_early += 1
            elif clearly_met(float(first.min()), float(first.max()), d, alpha):
                stopped += 1
                errors += not full_ok
        early = all(clearly_met(float(first.min()), float(first.max()), d, alpha) or
                    lhs_bounds(first.min(), first.max(), d) >= alpha for d in desired)  # fmt: skip
        spent += first.size if early else REPEATS
    return {
        "family": family,
        "index": index,
        "alpha": alpha,
        "certified": True,
        "pulses": len(plan.metadata["desired"]),
        "stopped_met": stopped,
        "stopped_broken": broken_early,
        "errors": errors,
        "full_experiments": REPEATS * len(plan.metadata["desired"]),
        "sequential_experiments": spent,
    }


def main() -> None:
    t0 = time.perf_counter()
    families = os.environ.get("BENCH_FAMILIES", "around,stribeck,rough,dahl").split(",")
    rigs = int(os.environ.get("BENCH_RIGS", 3))
    workers = int(os.environ.get("BENCH_WORKERS", os.cpu_count() or 1))
    jobs = [(f, i + 1, a) for f in families for i in range(rigs) for a in ALPHAS]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        rows = list(pool.map(_job, *zip(*jobs, strict=True)))
    for row in rows:
        print(json.dumps(row), flush=True)
    got = [r for r in rows if r["certified"]]
    met = sum(r["stopped_met"] for r in got)
    errors = sum(r["errors"] for r in got)
    full = sum(r["full_experiments"] for r in got)
    seq = sum(r["sequential_experiments"] for r in got)
    print(
        f"{len(got)} certified tables, {met} verdicts stopped early as clearly met, {errors} of "
        f"them broken by all 20 repeats; {seq} experiments against {full} for every pulse 20 times"
    )
    print(
        json.dumps(
            {
                "benchmark": "sequential",
                "tables": len(got),
                "stopped_met": met,
                "errors": errors,
                "error_rate": errors / met if met else None,
                "sequential_experiments": seq,
                "full_experiments": full,
                "ratio": full / seq if seq else None,
                "seconds": round(time.perf_counter() - t0, 1),
            }
        )
    )


if __name__ == "__main__":
    main()
