"""Benchmark: ``toolkit verify`` on 10,000 episodes, the Python and C runtimes, against one episode
at a time.

Measured in one run, on the certified design from ``sample_data/`` (built first, not timed):

* ``seconds``: ``toolkit.verify.verify(..., runtimes="python,c", episodes=10000, pid=False)``
  end to end: exporting both runtimes, compiling the C one, 10,000 closed-loop episodes per
  runtime on the ``paper`` rig (all episodes of a runtime in lockstep), the static agreement
  check and the figures.
* per runtime, ``episodes_per_second``: 10,000 over the wall time of that runtime's episodes.
* ``baseline``: the same runtime (the same adapter object) and rig, the same starts and
  targets, simulated one episode at a time (``run_episodes`` with one episode per call), timed
  on the first ``SAMPLE`` episodes and extrapolated to 10,000. ``speedup`` is the baseline's
  time per episode over the lockstep's.
* ``verify_1000_seconds``: the default command, 1,000 episodes of the python, c and ros1
  runtimes with the PID baseline, for scale.

The last line is one JSON object with the figures.
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

import numpy as np

from toolkit.certify import certify, plan_validation
from toolkit.controller import ControllerTable
from toolkit.design import design
from toolkit.ingest import ingest
from toolkit.sim import Rig, load_rig, read_plan, run_episodes, simulate_campaign
from toolkit.verify import draw_episodes, open_runtime, verify

EPISODES = 10_000
SAMPLE = 40
SEED = 1
SAMPLE_DATA = Path(__file__).resolve().parent.parent / "sample_data"


def certified_table() -> ControllerTable:
    """The sample data's design, certified on a fresh simulated validation log."""
    response = ingest(
        [SAMPLE_DATA / "paper_campaign.parquet", SAMPLE_DATA / "fine_campaign.parquet"]
    )
    table = design(response.to_arrow(), alpha=0.5, range=128).table
    with tempfile.TemporaryDirectory() as tmp:
        plan = Path(tmp) / "plan.parquet"
        plan_validation(table, repeats=20).write(plan)
        log = simulate_campaign(load_rig("paper"), read_plan(plan), reps=20, seed=7)
    return certify(table, log).table


def one_at_a_time(
    name: str, table: ControllerTable, rig: Rig, starts: np.ndarray, targets: np.ndarray
) -> float:
    """Seconds per episode, simulating the episodes one by one with the runtime ``name``."""
    with tempfile.TemporaryDirectory() as tmp:
        runtime = open_runtime(name, table, rig=rig, workdir=tmp)
        t0 = time.perf_counter()
        for k in range(starts.size):
            run_episodes(
                rig,
                starts[k : k + 1],
                targets[k : k + 1],
                runtime,
                max_pulses=20,
                pulse_period=table.pulse_period,
                seed=SEED + k,
            )
        return (time.perf_counter() - t0) / starts.size


def main() -> None:
    table = certified_table()
    rig = load_rig("paper")

    t0 = time.perf_counter()
    v = verify(table, rig=rig, runtimes="python,c", episodes=EPISODES, seed=SEED, pid=False)
    seconds = time.perf_counter() - t0
    print(v.summary())

    starts, targets = draw_episodes(rig, EPISODES, 100, SEED)
    figures: dict[str, dict[str, float]] = {}
    for name in ("python", "c"):
        run = v.runs[name]
        per_episode = run.seconds / EPISODES
        base = one_at_a_time(name, table, rig, starts[:SAMPLE], targets[:SAMPLE])
        figures[name] = {
            "seconds": round(run.seconds, 3),
            "episodes_per_second": round(EPISODES / run.seconds, 1),
            "baseline_seconds_per_episode": round(base, 5),
            "baseline_seconds": round(base * EPISODES, 1),
            "speedup": round(base / per_episode, 1),
        }
        print(
            f"{name:>6}: {EPISODES} episodes in lockstep {run.seconds:.2f} s "
            f"({EPISODES / run.seconds:.0f} episodes/s); one at a time {base * 1e3:.1f} ms per "
            f"episode ({SAMPLE} sampled) = {base * EPISODES:.0f} s for {EPISODES}: "
            f"{base / per_episode:.1f}x"
        )
    print(f"verify python,c on {EPISODES} episodes, end to end: {seconds:.2f} s")

    t0 = time.perf_counter()
    default = verify(table, rig=rig, runtimes="python,c,ros1", episodes=1000, seed=SEED)
    default_seconds = time.perf_counter() - t0
    print(f"verify python,c,ros1 on 1000 episodes with the PID baseline: {default_seconds:.2f} s")
    print(default.summary())

    slower = min(figures.values(), key=lambda f: f["episodes_per_second"])
    print(
        json.dumps(
            {
                "benchmark": "verify",
                "episodes": EPISODES,
                "seconds": round(seconds, 3),
                "episodes_per_second": slower["episodes_per_second"],
                "baseline_seconds": slower["baseline_seconds"],
                "speedup": slower["speedup"],
                "python": figures["python"],
                "c": figures["c"],
                "baseline_sampled_episodes": SAMPLE,
                "verify_1000_seconds": round(default_seconds, 3),
                "passed": v.passed and default.passed,
            }
        )
    )


if __name__ == "__main__":
    main()
