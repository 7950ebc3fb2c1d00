"""Benchmark: the campaign loop on rigs nobody tuned for, against the one-shot minimal design.

Rigs: ``RIGS`` rigs drawn (seeded) from physical ranges around the bundled ``paper`` model, none
of them a preset: inertia ×0.6..1.6; static friction ×0.6..1.5 per direction; Coulomb friction
0.35..0.85 of static; viscous friction ×0.5..2; Stribeck velocity ×0.5..2; breakaway fraction
0.5..0.95; roughness 0.05..0.25; drift 0.01..0.06; a new random surface.

Per rig and alpha (0.5 and 0.8), range 128:

* the loop: ``toolkit.campaign.campaign`` from nothing (it measures the paper's identification
  grid first) on the rig, with the default budget; the certified deadzone, the rounds and the
  experiments it used; a rig without a certificate must end in ``InfeasibleDesign`` and no
  ``certified.json``.
* the promise: the certified table in closed loop on that rig (``toolkit.verify.verify``, the
  Python runtime, 1,000 episodes, targets within ±100 counts, seeds the campaign never used):
  the fraction of episodes inside the deadzone within max_pulses; it must be >= 99 % on every
  rig that got a table.
* the baseline, on the same identification and blend logs: the one-shot minimal design
  (``objective="fewest"``, deadzone auto) validated once on fresh experiments and certified;
  ``baseline_taken_back`` counts the designs whose certificate raised the deadzone or failed.

The last line is one JSON object with the figures.
"""

from __future__ import annotations

import json
import statistics
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from toolkit.campaign import RigRunner, campaign
from toolkit.certify import certify, plan_validation
from toolkit.design import design
from toolkit.errors import InfeasibleDesign, ToolkitError
from toolkit.ingest import ingest
from toolkit.sim import Rig, load_rig, simulate
from toolkit.verify import verify

RIGS = int(__import__("os").environ.get("BENCH_RIGS", 20))
ALPHAS = (0.5, 0.8)
RANGE = 128
EPISODES = 1000


def draw_rig(index: int) -> Rig:
    """A rig from physical ranges around the paper model (seeded by its index)."""
    base = load_rig("paper")
    rng = np.random.default_rng([index, 0xB0B])
    u = rng.uniform
    sp, sn = (
        base.static_friction_positive * u(0.6, 1.5),
        base.static_friction_negative * u(0.6, 1.5),
    )
    return replace(
        base,
        name=f"drawn{index:02d}",
        description="a rig drawn for bench_robust",
        inertia=base.inertia * u(0.6, 1.6),
        static_friction_positive=sp,
        static_friction_negative=sn,
        coulomb_friction_positive=sp * u(0.35, 0.85),
        coulomb_friction_negative=sn * u(0.35, 0.85),
        viscous_friction_positive=base.viscous_friction_positive * u(0.5, 2.0),
        viscous_friction_negative=base.viscous_friction_negative * u(0.5, 2.0),
        stribeck_velocity=base.stribeck_velocity * u(0.5, 2.0),
        breakaway_fraction=u(0.5, 0.95),
        roughness=u(0.05, 0.25),
        drift=u(0.01, 0.06),
        surface_seed=int(rng.integers(0, 2**31 - 1)),
    )


def baseline(rig: Rig, folder: Path, alpha: float, seed: int) -> str:
    """The one-shot minimal design on the loop's first logs, validated once: what certify says."""
    logs = sorted(folder.glob("round0[01]_identify.parquet")) + sorted(
        folder.glob("round0[01]_blends.parquet")
    )
    try:
        d = design(ingest(logs), alpha=alpha, range=RANGE, objective="fewest")
    except ToolkitError:
        return "no design"
    plan_path = folder / "baseline_plan.parquet"
    plan_validation(d.table).write(plan_path)
    fresh = simulate(rig, plan_path, seed=seed)
    log = folder / "baseline_validation.parquet"
    pq.write_table(fresh, log)
    try:
        c = certify(d.table, log)
    except InfeasibleDesign:
        return f"taken back: design {d.deadzone}, no certificate"
    if c.deadzone != d.deadzone:
        return f"taken back: design {d.deadzone}, certified {c.deadzone}"
    return f"held: {d.deadzone}"


def main() -> None:
    t0 = time.perf_counter()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(RIGS):
            rig = draw_rig(i)
            for alpha in ALPHAS:
                folder = Path(tmp) / f"{rig.name}_{alpha:g}"
                t = time.perf_counter()
                row = {"rig": rig.name, "alpha": alpha}
                try:
                    c = campaign([], alpha=alpha, range=RANGE, out=folder, runner=RigRunner(rig, 7))
                except InfeasibleDesign as err:  # no design, or a range beyond the rig's reach
                    row.update(
                        exit_code=err.exit_code,
                        certified=None,
                        table_written=(folder / "certified.json").exists(),
                        diagnosis=str(err).splitlines()[0][:160],
                    )
                else:
                    v = verify(
                        c.certified.table,
                        rig=rig,
                        runtimes="python",
                        episodes=EPISODES,
                        seed=500 + i,
                        pid=False,
                    )
                    success = float(v.runs["python"].figures["success_rate"])
                    row.update(
                        certified=c.certified.deadzone,
                        converged=c.converged,
                        rounds=len(c.rounds),
                        experiments=c.experiments,
                        max_pulses=c.certified.max_pulses,
                        success=success,
                    )
                row["baseline"] = baseline(rig, folder, alpha, seed=900 + i)
                row["seconds"] = round(time.perf_counter() - t, 1)
                rows.append(row)
                print(json.dumps(row), flush=True)
    got = [r for r in rows if r["certified"] is not None]
    held = [r for r in got if r["success"] >= 0.99]
    none_ok = all(not r["table_written"] for r in rows if r["certified"] is None)
    taken = sum(r["baseline"].startswith("taken back") for r in rows)
    seconds = time.perf_counter() - t0
    print(
        f"{len(rows)} campaigns on {RIGS} drawn rigs: {len(got)} certified, the promise held on "
        f"{len(held)} of them; the one-shot minimal design was taken back by certify on {taken}"
    )
    print(
        json.dumps(
            {
                "benchmark": "robust",
                "rigs": RIGS,
                "campaigns": len(rows),
                "certified": len(got),
                "promise_held": len(held),
                "no_table_without_certificate": none_ok,
                "median_certified_deadzone": statistics.median(r["certified"] for r in got)
                if got
                else None,
                "median_experiments": statistics.median(r["experiments"] for r in got)
                if got
                else None,
                "baseline_taken_back": taken,
                "seconds": round(seconds, 1),
                "target_promise_held": "all certified",
            }
        )
    )


if __name__ == "__main__":
    main()
