"""The friction plant: convergence in the time step, agreement with an adaptive reference
integrator, encoder quantisation, saturation and rest."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from toolkit.errors import UsageError
from toolkit.sim.plant import Plant, PlantState, encoder_reading
from toolkit.sim.rig import Rig, load_rig


def _batch(
    rig: Rig, amplitudes: np.ndarray, samples: np.ndarray, seed: int = 0
) -> tuple[PlantState, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    n = amplitudes.size
    state = PlantState.at_rest(
        rig,
        rng.integers(0, rig.counts_per_rev, n),
        rng.uniform(0, 1, n),
        1.0 + rig.drift * rng.uniform(-1, 1, n),
    )
    width = max(1, int(samples.max()))
    return state, np.repeat(amplitudes[:, None], width, axis=1), samples


def _displacement(rig: Rig, run_state: PlantState, start: PlantState) -> np.ndarray:
    """Continuous displacement in the encoder's sense [counts]."""
    return rig.encoder_direction * (run_state.theta - start.theta) / rig.count_angle


FAMILIES = {
    # (amplitudes [N·m], duration [ms]): the paper's Table 1 families, and the benchtop's own.
    "paper": [
        (np.arange(8.0, 20.5, 1.0), 1),
        (np.arange(-20.0, -7.5, 1.0), 3),
        (np.arange(7.0, 20.5, 1.0), 5),
    ],
    "benchtop": [
        (np.arange(10.0, 20.5, 1.0), 3),
        (np.arange(-20.0, -7.5, 1.0), 2),
        (np.arange(-20.0, 20.5, 2.0), 8),
    ],
}


@pytest.mark.parametrize("name", sorted(FAMILIES))
def test_halving_the_step_changes_family_means_by_under_one_percent(name: str) -> None:
    rig = load_rig(name)
    per_ms = round(0.001 / rig.sample_period)
    families = [(amplitudes, ms * per_ms) for amplitudes, ms in FAMILIES[name]]
    for amplitudes, length in families:
        amps = np.repeat(amplitudes, 4)
        state, torque, lengths = _batch(rig, amps, np.full(amps.size, length))
        means = []
        for step in (rig.integration_step, rig.integration_step / 2):
            fine = dataclasses.replace(rig, integration_step=step)
            run = Plant(fine).run_pulses(state, torque, lengths, horizon=0.3)
            means.append(np.abs(_displacement(fine, run.state, state)).mean())
        assert means[0] > 1.0
        assert abs(means[1] - means[0]) / means[1] < 0.01, (name, length, means)


def test_agrees_with_an_adaptive_stiff_integrator_within_half_a_count() -> None:
    rig = load_rig("paper")
    plant = Plant(rig)
    cases = [(8.0, 1), (13.0, 1), (20.0, 5), (-11.0, 3), (-20.0, 9)]
    amps = np.array([a for a, _ in cases])
    lengths = np.array([n for _, n in cases])
    state, torque, lengths = _batch(rig, amps, lengths, seed=5)
    run = plant.run_pulses(state, torque, lengths, horizon=0.2)
    fixed = _displacement(rig, run.state, state)
    for i, (a, n) in enumerate(cases):
        y = np.array([state.theta[i], 0.0, 0.0, 0.0])
        scale = float(state.friction_scale[i])
        tau = n * rig.sample_period
        for span, command in (((0.0, tau), a), ((tau, 0.1), 0.0)):
            sol = solve_ivp(
                lambda _t, q, c=command, s=scale: plant.derivatives(q, c, s),
                span,
                y,
                method="LSODA",
                rtol=1e-8,
                atol=1e-13,
            )
            assert sol.success
            y = sol.y[:, -1]
        reference = rig.encoder_direction * (y[0] - state.theta[i]) / rig.count_angle
        assert abs(reference - fixed[i]) < 0.5, (a, n, reference, fixed[i])


def test_encoder_quantises_every_reading() -> None:
    rig = load_rig("paper")
    positions = np.array([0, 17, 1_023_999, -5])
    state = PlantState.at_rest(rig, positions, np.array([0.0, 0.5, 0.999, 0.25]), np.ones(4))
    assert encoder_reading(rig, state.theta).tolist() == positions.tolist()
    # A quarter count short of the next count still reads the same count, in either direction.
    for direction in (-1, 1):
        r = dataclasses.replace(rig, encoder_direction=direction)
        theta = direction * (np.array([3.0, 3.75, 4.0]) * r.count_angle + 1e-15)
        assert encoder_reading(r, theta).tolist() == [3, 3, 4]


def test_no_pulse_no_motion_and_rest_is_detected() -> None:
    rig = load_rig("paper")
    state, torque, lengths = _batch(rig, np.zeros(5), np.array([0, 0, 3, 3, 10]))
    run = Plant(rig).run_pulses(state, torque, lengths, horizon=0.1, record_samples=20)
    assert (run.reading == encoder_reading(rig, state.theta)).all()
    assert np.isfinite(run.rest_time).all()
    assert run.position is not None
    assert (run.position == run.reading[:, None]).all()


def test_saturation_clips_commands_at_the_motor_maximum() -> None:
    rig = load_rig("paper")
    state, _, _ = _batch(rig, np.zeros(2), np.array([2, 2]))
    plant = Plant(rig)
    at_max = plant.run_pulses(state, np.full((2, 2), rig.max_torque), np.array([2, 2]), horizon=0.3)
    beyond = plant.run_pulses(
        state, np.full((2, 2), 4 * rig.max_torque), np.array([2, 2]), horizon=0.3
    )
    assert np.array_equal(at_max.reading, beyond.reading)
    assert (np.abs(at_max.reading - encoder_reading(rig, state.theta)) > 10).all()


def test_lockstep_batch_matches_single_runs() -> None:
    rig = load_rig("paper")
    plant = Plant(rig)
    amps = np.array([9.0, -12.0, 20.0, 0.0, 15.0])
    state, torque, lengths = _batch(rig, amps, np.array([1, 3, 10, 2, 5]))
    batch = plant.run_pulses(state, torque, lengths, horizon=0.2)
    for i in range(amps.size):
        idx = np.array([i])
        alone = plant.run_pulses(state.subset(idx), torque[idx], lengths[idx], horizon=0.2)
        assert alone.state.theta[0] == pytest.approx(
            batch.state.theta[i], abs=1e-6 * rig.count_angle
        )


def test_bad_arguments_are_usage_errors() -> None:
    rig = load_rig("paper")
    plant = Plant(rig)
    state, torque, lengths = _batch(rig, np.ones(3), np.array([1, 1, 1]))
    with pytest.raises(UsageError):
        plant.run_pulses(state, torque[:2], lengths, horizon=0.1)
    with pytest.raises(UsageError):
        plant.run_pulses(state, torque, np.array([1, 1, 5]), horizon=0.1)
