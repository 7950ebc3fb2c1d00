"""Benchmark: the paper's 4510-experiment campaign on the bundled rig, against solve_ivp.

Measured in one run:

* ``seconds``: ``toolkit.sim.simulate_campaign`` on the ``paper`` preset, grid ``paper``
  (A = -20..20 N·m x tau = 0..10 ms, 10 repeats), the lockstep fixed-step integrator.
* ``baseline_seconds``: the baseline a user would write: the same model
  (``Plant.derivatives``, the same initial states and drifts) integrated one experiment at a
  time with ``scipy.integrate.solve_ivp`` (LSODA, piecewise over the pulse and the 0.1 s settling
  period). Its tolerance is the loosest of a ladder that reproduces the lockstep displacements
  within 0.5 count on the sample; its time for the whole campaign is extrapolated from a
  stratified sample of experiments (every ~100th of the campaign).

The last line is one JSON object with the figures.
"""

from __future__ import annotations

import json
import time

import numpy as np
from scipy.integrate import solve_ivp

from toolkit.sim import Plant, PlantState, grid_shapes, load_rig, simulate_campaign
from toolkit.sim.campaign import initial_states
from toolkit.sim.shapes import check_shapes

SEED = 1
REPS = 10
SAMPLE = 45
TOLERANCES = (1e-3, 1e-4, 1e-5, 1e-6, 1e-7)


def baseline_one(
    plant: Plant, theta0: float, scale: float, amplitude: float, duration: float, rtol: float
) -> float:
    """Final angle of one experiment integrated with solve_ivp [rad]."""
    rig = plant.rig
    y = np.array([theta0, 0.0, 0.0, 0.0])
    spans = [((0.0, duration), amplitude), ((duration, rig.record_length), 0.0)]
    for (t0, t1), command in spans:
        if t1 <= t0:
            continue
        sol = solve_ivp(
            lambda _t, q, c=command: plant.derivatives(q, c, scale),
            (t0, t1),
            y,
            method="LSODA",
            rtol=rtol,
            atol=rtol * 1e-6,
        )
        if not sol.success:
            raise RuntimeError(sol.message)
        y = sol.y[:, -1]
    return float(y[0])


def main() -> None:
    rig = load_rig("paper")
    shapes = grid_shapes("paper")
    n = len(shapes) * REPS

    simulate_campaign(rig, shapes[:20], reps=1, seed=SEED)  # warm the caches (surface field)
    start = time.perf_counter()
    table = simulate_campaign(rig, shapes, reps=REPS, seed=SEED)
    seconds = time.perf_counter() - start
    assert table.num_rows == n
    print(f"lockstep campaign: {n} experiments in {seconds:.2f} s")

    # The sample: the same experiments (shape, initial state, drift) as in the campaign.
    index = np.linspace(0, n - 1, SAMPLE).round().astype(int)
    initial, fraction, scale = initial_states(rig, n, SEED)
    samples = check_shapes(rig, shapes)
    shape_of = np.repeat(np.arange(len(shapes)), REPS)[index]
    plant = Plant(rig)
    state = PlantState.at_rest(rig, initial[index], fraction[index], scale[index])
    width = max(1, max(s.size for s in samples))
    torque = np.zeros((SAMPLE, width))
    lengths = np.array([samples[k].size for k in shape_of])
    for row, k in enumerate(shape_of):
        torque[row, : samples[k].size] = samples[k]
    fixed = plant.run_pulses(state, torque, lengths, horizon=10 * rig.record_length)
    reading = table.column("final_position").to_numpy()[index]
    assert np.array_equal(fixed.reading, reading), "the sample must be the campaign's experiments"
    to_counts = rig.encoder_direction / rig.count_angle
    lockstep = (fixed.state.theta - state.theta) * to_counts

    chosen = None
    for rtol in TOLERANCES:
        start = time.perf_counter()
        final = np.array(
            [
                baseline_one(
                    plant,
                    float(state.theta[i]),
                    float(state.friction_scale[i]),
                    float(shapes[k].amplitude),
                    float(shapes[k].duration),
                    rtol,
                )
                for i, k in enumerate(shape_of)
            ]
        )
        elapsed = time.perf_counter() - start
        difference = float(np.abs((final - state.theta) * to_counts - lockstep).max())
        print(
            f"solve_ivp LSODA rtol={rtol:g}: {elapsed / SAMPLE * 1000:.1f} ms per experiment, "
            f"largest difference from the lockstep integrator {difference:.3f} counts"
        )
        if difference < 0.5:
            chosen = (rtol, elapsed, difference)
            break
    if chosen is None:
        raise SystemExit("no tolerance of the ladder reproduces the displacements within 0.5 count")
    rtol, elapsed, difference = chosen
    baseline_seconds = elapsed / SAMPLE * n
    speedup = baseline_seconds / seconds
    print(
        f"baseline extrapolated to {n} experiments: {baseline_seconds:.0f} s; "
        f"speedup {speedup:.0f}x"
    )
    print(
        json.dumps(
            {
                "benchmark": "simulate",
                "experiments": n,
                "seconds": round(seconds, 3),
                "baseline": f"solve_ivp LSODA rtol={rtol:g}, one experiment at a time",
                "baseline_sample": SAMPLE,
                "baseline_seconds": round(baseline_seconds, 1),
                "max_difference_counts": round(difference, 3),
                "speedup": round(speedup, 1),
            }
        )
    )


if __name__ == "__main__":
    main()
