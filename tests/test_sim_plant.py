"""The friction plant: convergence in the time step, agreement with an adaptive reference
integrator, encoder quantisation, saturation and rest; the Dahl law beside the elasto-plastic
one (creep, no breakaway threshold, its rest criterion)."""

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


def _rig(name: str) -> Rig:
    """A bundled preset, or ``<preset>-dahl``: the preset with the Dahl friction law."""
    preset, _, law = name.partition("-")
    rig = load_rig(preset)
    return dataclasses.replace(rig, friction_law=law) if law else rig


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
FAMILIES["paper-dahl"] = FAMILIES["paper"]


@pytest.mark.parametrize("name", sorted(FAMILIES))
def test_halving_the_step_changes_family_means_by_under_one_percent(name: str) -> None:
    rig = _rig(name)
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


CASES = {
    # (amplitude [N·m], samples): the Dahl rig also below its Coulomb levels (2.84, 6.04 N·m)
    "paper": [(8.0, 1), (13.0, 1), (20.0, 5), (-11.0, 3), (-20.0, 9)],
    "paper-dahl": [(2.0, 5), (3.0, 3), (-4.0, 5), (8.0, 1), (20.0, 5), (-20.0, 9)],
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_agrees_with_an_adaptive_stiff_integrator_within_half_a_count(name: str) -> None:
    rig = _rig(name)
    plant = Plant(rig)
    cases = CASES[name]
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


def test_dahl_joint_creeps_where_the_elastoplastic_joint_sticks() -> None:
    """50 ms of a held torque below the static level (7.68 N·m both ways), above and below the
    Coulomb level of its direction (2.84 N·m positive, 6.04 N·m negative)."""
    amps = np.array([5.0, 6.5, 2.0, -5.0])
    n = amps.size
    moved = {}
    for law in ("elastoplastic", "dahl"):
        rig = dataclasses.replace(load_rig("paper"), friction_law=law)
        state = PlantState.at_rest(rig, np.full(n, 1000), np.full(n, 0.5), np.ones(n))
        run = Plant(rig).run_pulses(
            state,
            np.repeat(amps[:, None], 50, axis=1),
            np.full(n, 50),
            horizon=0.3,
            record_samples=50,
        )
        assert np.isfinite(run.rest_time).all()
        assert run.position is not None
        moved[law] = (_displacement(rig, run.state, state), run.position[:, 50] - 1000)
    stuck, under_load = moved["elastoplastic"]
    # Elastic presliding only: not a count under the load, back exactly where it was after it.
    assert (under_load == 0).all()
    assert np.abs(stuck).max() < 1e-6
    crept, under_load = moved["dahl"]
    # Above the Coulomb level the Dahl joint slides; below it, it creeps and keeps the creep.
    assert (np.abs(under_load[:2]) > 100).all() and (np.abs(crept[:2]) > 100).all()
    assert np.abs(crept[2:]).min() > 0.05
    assert np.abs(crept[2:]).max() < 1.0
    assert np.sign(crept).tolist() == (-np.sign(amps)).tolist()  # the paper's encoder counts down


def test_dahl_displacement_grows_continuously_from_zero_with_amplitude() -> None:
    """A 5 ms pulse sweep, 0 to 20 N·m in 0.25 N·m steps, from one initial state."""
    amps = np.arange(0.0, 20.01, 0.25)
    n = amps.size
    for law in ("elastoplastic", "dahl"):
        rig = dataclasses.replace(load_rig("paper"), friction_law=law)
        plant = Plant(rig)
        state = PlantState.at_rest(rig, np.full(n, 1000), np.full(n, 0.5), np.ones(n))
        for sign in (1.0, -1.0):
            torque = np.repeat(sign * amps[:, None], 5, axis=1)
            run = plant.run_pulses(state, torque, np.full(n, 5), horizon=0.3)
            d = np.abs(_displacement(rig, run.state, state))
            assert d[0] == 0.0 and d[-1] > 70
            steps = np.diff(d)
            if law == "elastoplastic":
                # A breakaway threshold: nothing up to 6 N·m, then a jump of counts.
                assert d[amps <= 6.0].max() < 1e-6
                assert steps.max() > 3.0, (sign, steps.max())
            else:
                # Every amplitude moves the joint, more for more, and in small steps.
                assert (d[1:] > 0).all()
                assert (steps > 0).all()
                assert d[amps == 1.0][0] < 0.05
                assert steps.max() < 0.02 * d[-1] + 1.0, (sign, steps.max())


def test_dahl_rest_is_within_a_fiftieth_of_a_count_of_integrating_on() -> None:
    """Without bristle damping and viscous friction (the slowest decay), the rest criterion
    of a Dahl joint (``Plant._dahl_settled``) against integrating on for 0.3 s."""
    rig = dataclasses.replace(
        load_rig("paper"),
        friction_law="dahl",
        bristle_damping=0.0,
        viscous_friction_positive=0.0,
        viscous_friction_negative=0.0,
    )
    plant = Plant(rig)
    amps = np.array([1.0, 4.0, 8.0, 13.0, -5.0, -12.0, -20.0, 20.0])
    lengths = np.array([3, 5, 1, 1, 5, 3, 1, 1])
    state, torque, lengths = _batch(rig, amps, lengths, seed=2)
    run = plant.run_pulses(state, torque, lengths, horizon=1.0)
    assert (run.rest_time < 0.05).all()
    theta, v, z, u = state.theta, state.velocity, state.bristle, state.torque
    for k in range(300):
        r = np.where(lengths > k, torque[:, min(k, torque.shape[1] - 1)], 0.0)
        theta, v, z, u = plant.integrate_sample(theta, v, z, u, state.friction_scale, r)
    assert np.abs(z).max() < 1e-4 * rig.count_angle
    on = rig.encoder_direction * (theta - state.theta) / rig.count_angle
    assert np.abs(_displacement(rig, run.state, state) - on).max() < 0.02
