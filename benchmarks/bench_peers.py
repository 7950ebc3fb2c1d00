"""Benchmark: the certified table beside the peer controllers a user would pick instead.

Rigs: the bundled ``paper`` rig and the first ``BENCH_RIGS`` (20 by default) rigs of the
``around`` family of ``benchmarks/rig_families.py`` (the robustness benchmark's population around
the bundled model) that a campaign can certify: a rig whose range of 128 counts is beyond its
reach (the campaign exits 1) is skipped and named, and the next one drawn.

Per rig, one job (in parallel, a process each):

* the table: ``toolkit.campaign.campaign`` from nothing at α 0.5, range 128, on
  ``RigRunner(rig, 7)`` (the robustness benchmark's adaptive loop and seeds);
* the comparison: ``toolkit.verify.verify`` of that table through the Python runtime, with every
  baseline (``pid=True, peers="all"``: the PID, adaptive pulse-width control, pulse-amplitude /
  pulse-width control and the hybrid PID plus impulse controller of ``toolkit.sim.peers``), 1,000
  episodes, targets within ±100 counts, seed 500 + the rig's index (never a campaign's): the
  same episodes, pulse period, torque limit and episode length (``max_pulses`` × pulse period)
  for every controller, each baseline tuned on the rig by the PID's search budget.

Every controller's figures are those of ``Verification.like_for_like``: success (inside the
table's deadzone within ``max_pulses`` pulse periods), final |error|, pulses to settle. Over all
rigs, per controller: ``success_rate`` (episodes of every rig pooled), and the medians over the
rigs of each rig's ``final_error_median``, ``final_error_p95``, ``pulses_median`` and
``pulses_p95`` (the PID has no pulses: None). ``table_wins`` counts the rigs on which the table's
success rate is strictly above every baseline's; ``table_ties`` those where it equals the best;
``peer_wins`` names, per baseline, the rigs where it beat the table on success, on the median
final |error| or on the median pulses (the hybrid's pulses are its impulses: an episode its PID
phase settles alone counts none). The named baseline of the ratio is the best baseline on
success: ``success_ratio`` is the table's pooled success rate over the best baseline's.

The figures depend on the rig model (``toolkit.sim``), the ``around`` family and its seeds, the
campaign's defaults, the peers' laws and their search grids (``toolkit.sim.peers``), and the
seeds above; not on the number of workers.

Environment: ``BENCH_RIGS`` (around rigs, default 20), ``BENCH_WORKERS`` (processes, default
``os.cpu_count()``). A smoke run: ``BENCH_RIGS=1 BENCH_WORKERS=1 python benchmarks/bench_peers.py``.
"""

from __future__ import annotations

import json
import os
import statistics
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from rig_families import draw

from toolkit.campaign import RigRunner, campaign
from toolkit.errors import InfeasibleDesign
from toolkit.sim import Rig, load_rig
from toolkit.verify import verify

ALPHA = 0.5
RANGE = 128
EPISODES = 1000
TARGETS = 100
CAMPAIGN_SEED = 7
VERIFY_SEED = 500
CONTROLLERS = ("table", "pid", "pwc", "papwc", "impulse")
MOST_DRAWS = 60  # around rigs tried at most for BENCH_RIGS certified ones


def job(name: str, rig: Rig, index: int) -> dict[str, Any]:
    """The campaign's table on ``rig`` and every controller's figures beside it.

    Parameters
    ----------
    name : str
        The rig's name in the output.
    rig : Rig
        The rig.
    index : int
        Its seed offset [-].

    Returns
    -------
    dict
        ``rig``, ``certified`` (the deadzone, or None when the campaign certified nothing) and,
        for a table, ``controllers``: name -> like-for-like figures.
    """
    t = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        try:
            c = campaign([], alpha=ALPHA, range=RANGE, out=Path(tmp) / "c",
                         runner=RigRunner(rig, CAMPAIGN_SEED))  # fmt: skip
        except InfeasibleDesign as err:
            return {"rig": name, "certified": None, "why": str(err).splitlines()[0]}
    assert c.certified is not None
    table = c.certified.table
    v = verify(table, rig=rig, runtimes="python", episodes=EPISODES, seed=VERIFY_SEED + index,
               targets=TARGETS, pid=True, peers="all", min_success=0.0)  # fmt: skip
    return {
        "rig": name,
        "certified": table.deadzone,
        "max_pulses": table.max_pulses,
        "controllers": v.like_for_like,
        "seconds": round(time.perf_counter() - t, 1),
    }


def _rigs(count: int) -> list[tuple[str, Rig, int]]:
    """The paper rig, then ``around`` rigs 0, 1, ... (more are drawn as needed)."""
    return [("paper", load_rig("paper"), 0)] + [
        (f"around{i:02d}", draw("around", i), 1 + i) for i in range(count)
    ]


def _summary(results: list[dict[str, Any]]) -> dict[str, Any]:
    """The JSON figures over the certified rigs."""
    done = [r for r in results if r["certified"] is not None]
    out: dict[str, dict[str, Any]] = {}
    for name in CONTROLLERS:
        figs = [r["controllers"][name] for r in done]
        episodes = sum(f["episodes"] for f in figs)
        success = sum(f["success_rate"] * f["episodes"] for f in figs) / episodes

        def median(key: str, stat: str, figs: list[dict[str, Any]] = figs) -> float | None:
            values = [f[key][stat] for f in figs if f[key] and f[key][stat] is not None]
            return statistics.median(values) if values else None

        out[name] = {
            "success_rate": round(success, 4),
            "final_error_median": median("final_error", "median"),
            "final_error_p95": median("final_error", "p95"),
            "pulses_median": median("pulses", "median"),
            "pulses_p95": median("pulses", "p95"),
        }
    wins = ties = 0
    peer_wins: dict[str, list[str]] = {n: [] for n in CONTROLLERS[1:]}
    for r in done:
        f = r["controllers"]
        mine = f["table"]["success_rate"]
        best = max(f[n]["success_rate"] for n in CONTROLLERS[1:])
        wins += mine > best
        ties += mine == best
        for n in CONTROLLERS[1:]:
            better = f[n]["success_rate"] > mine or (
                f[n]["final_error"]["median"] < f["table"]["final_error"]["median"]
            )
            if f[n]["pulses"] is not None:
                better |= f[n]["pulses"]["median"] < f["table"]["pulses"]["median"]
            if better:
                peer_wins[n].append(r["rig"])
    best_name = max(CONTROLLERS[1:], key=lambda n: out[n]["success_rate"])
    return {
        "benchmark": "peers",
        "rigs": len(done),
        "skipped": [r["rig"] for r in results if r["certified"] is None],
        "table_wins": wins,
        "table_ties": ties,
        "controllers": out,
        "peer_wins": peer_wins,
        "best_baseline": best_name,
        "success_ratio": round(out["table"]["success_rate"] / out[best_name]["success_rate"], 4),
    }


def main() -> None:
    count = int(os.environ.get("BENCH_RIGS", 20))
    workers = int(os.environ.get("BENCH_WORKERS") or os.cpu_count() or 1)
    t = time.perf_counter()
    results: list[dict[str, Any]] = []
    drawn = 0
    with ProcessPoolExecutor(workers) as pool:
        batch = _rigs(count)
        drawn = count
        while batch:
            results += list(pool.map(job, *zip(*batch, strict=True)))
            for r in results[-len(batch) :]:
                print(json.dumps(r, sort_keys=True), flush=True)
            tables = [r for r in results if r["certified"] is not None and r["rig"] != "paper"]
            need = count - len(tables)
            batch = [
                (f"around{i:02d}", draw("around", i), 1 + i)
                for i in range(drawn, min(drawn + need, MOST_DRAWS))
            ]
            drawn += len(batch)
    summary = _summary(results)
    print(f"{'controller':<10} {'success':>8} {'final med':>9} {'final p95':>9} "
          f"{'pulses med':>10} {'pulses p95':>10}")  # fmt: skip
    for name, f in summary["controllers"].items():
        cells = [f[k] for k in ("final_error_median", "final_error_p95")]
        cells += [f[k] for k in ("pulses_median", "pulses_p95")]
        print(f"{name:<10} {f['success_rate']:>8.2%} " + " ".join(f"{c!s:>9}" for c in cells))
    print(f"table wins on {summary['table_wins']} of {summary['rigs']} rigs (ties "
          f"{summary['table_ties']}); success {summary['success_ratio']}x the best baseline's "
          f"({summary['best_baseline']})")  # fmt: skip
    summary["seconds"] = round(time.perf_counter() - t, 1)
    summary["workers"] = workers
    print(json.dumps(summary, sort_keys=True))


if __name__ == "__main__":
    main()
