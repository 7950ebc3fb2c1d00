"""The peer controllers (toolkit.sim.peers) against their papers' own closed-form predictions.

Each law is checked on an ideal Coulomb body: the bundled plant with its friction flat (static
level = Coulomb level, no viscous friction, no roughness or drift), stiff bristles and an
amplifier without lag. On it a pulse of height u and width w moves the joint by
θ = u (u − T_c) w² / (2 J T_c), (P1), within a count or two.
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest

from toolkit.sim.peers import (
    PEERS,
    STUCK_SAMPLES,
    coulomb_amplitude,
    coulomb_displacement,
    coulomb_width,
    limit_cycles,
    overshoots,
    run_peer,
    search,
)
from toolkit.sim.pid import PidGains
from toolkit.sim.plant import Plant, PlantState
from toolkit.sim.rig import load_rig

COULOMB = 3.0  # N·m, static and sliding alike
TS = 0.001  # s


def _coulomb_body():
    """The ``paper`` rig turned into an ideal Coulomb body, at ten times its encoder resolution."""
    return dataclasses.replace(
        load_rig("paper"),
        static_friction_positive=COULOMB,
        coulomb_friction_positive=COULOMB,
        static_friction_negative=COULOMB,
        coulomb_friction_negative=COULOMB,
        viscous_friction_positive=0.0,
        viscous_friction_negative=0.0,
        roughness=0.0,
        drift=0.0,
        amplifier_time_constant=1e-6,
        counts_per_rev=10_240_000,
        bristle_stiffness=3.81e8,
        bristle_damping=9070.0,
        integration_step=1e-6,
    )


@pytest.fixture(scope="module")
def body():
    return _coulomb_body()


def _predicted_counts(rig, amplitude: float, samples: int) -> float:
    """(P1) in counts for a pulse of ``samples`` control samples."""
    theta = coulomb_displacement(amplitude, samples * TS, rig.inertia, COULOMB)
    return abs(theta) / rig.count_angle


def test_the_plant_as_a_coulomb_body_moves_as_p1_predicts(body) -> None:
    plant = Plant(body)
    for amplitude, samples in [(10.0, 1), (10.0, 3), (20.0, 2), (6.0, 5)]:
        state = PlantState.at_rest(body, np.array([0]), np.array([0.5]), np.array([1.0]))
        torque = np.full((1, samples), amplitude)
        run = plant.run_pulses(state, torque, np.array([samples]), horizon=body.record_length)
        moved = abs(int(run.reading[0]))
        assert moved == pytest.approx(_predicted_counts(body, amplitude, samples), rel=0.02)


def test_the_closed_forms_invert_each_other() -> None:
    j, c = 0.105, 3.0
    theta = coulomb_displacement(12.0, 0.004, j, c)
    assert theta == pytest.approx(12.0 * 9.0 * 0.004**2 / (2 * j * c))
    assert coulomb_width(theta, 12.0, j, c) == pytest.approx(0.004)
    assert coulomb_amplitude(theta, 0.004, j, c) == pytest.approx(12.0)
    assert coulomb_displacement(-12.0, 0.004, j, c) == pytest.approx(-theta)
    assert coulomb_displacement(2.9, 0.004, j, c) == 0.0  # below breakaway: no motion


def _first_moves(result) -> np.ndarray:
    return np.array([abs(seq[0] - seq[1]) for seq in result.errors])


def test_pwc_pulses_at_fixed_amplitude_with_the_width_of_p2(body) -> None:
    # U = 10 N·m: k = U (U − T_c) / (2 J T_c) counts/s²; a pulse of n samples moves k (n Ts)²
    u = 10.0
    k = u * (u - COULOMB) / (2 * body.inertia * COULOMB) / body.count_angle
    errors = np.array([180, 700, 1600, 2900, -1600, -400])  # near k·(n Ts)² for n = 1..4
    starts = np.full(errors.size, 50_000)
    res = run_peer(body, "pwc", {"amplitude": u, "scale": 1.0}, starts, starts + errors,
                   deadzone=2, pulse_period=0.05, max_pulses=1)  # fmt: skip
    for e, moved in zip(errors, _first_moves(res), strict=True):
        n = max(1, round(math.sqrt(abs(e) / k) / TS))
        assert moved == pytest.approx(k * (n * TS) ** 2, rel=0.02, abs=2)


def test_pwc_adapts_its_coefficient_from_each_pulse(body) -> None:
    # started from a coefficient 4 times too large, its first pulse moves a quarter of the error;
    # (P3) moves the estimate halfway to what it saw each time, and the error shrinks pulse by
    # pulse (U = 4 N·m: a one-sample pulse moves about 10 counts, within the deadzone)
    starts = np.full(3, 10_000)
    res = run_peer(body, "pwc", {"amplitude": 4.0, "scale": 4.0}, starts, starts + 5000,
                   deadzone=20, pulse_period=0.05, max_pulses=12)  # fmt: skip
    for seq in res.errors:
        assert abs(seq[1]) == pytest.approx(0.75 * abs(seq[0]), rel=0.05)
        assert abs(seq[-1]) <= 20 and len(seq) >= 3
        assert all(abs(b) < abs(a) for a, b in itertools.pairwise(seq))


def test_papwc_corrects_the_amplitude_for_the_rounded_width(body) -> None:
    # the width rounded up to whole samples, the amplitude from (P4): one pulse lands on target
    errors = np.array([60, 250, 900, 2300, -700, -3100])
    starts = np.full(errors.size, 20_000)
    res = run_peer(body, "papwc", {"amplitude": 20.0, "scale": 1.0}, starts, starts + errors,
                   deadzone=2, pulse_period=0.05, max_pulses=1)  # fmt: skip
    for e, moved in zip(errors, _first_moves(res), strict=True):
        assert moved == pytest.approx(abs(e), rel=0.02, abs=2)


def _idle_pid(rig) -> PidGains:
    """A PID that does nothing: the hybrid controller's impulses alone."""
    return PidGains(0.0, 0.0, 0.0, 0.0, 1e-3, rig.sample_period, 1.0, "idle")


def test_impulse_heights_follow_the_error_by_p5(body) -> None:
    # h = T_s·base + K (T_max − T_s·base) |e| / 100 for one sample: its displacement is (P1)'s
    base, gain = 1.5, 0.05
    errors = np.array([300, 1200, -800])
    starts = np.full(errors.size, 30_000)
    res = run_peer(body, "impulse", {"base_scale": base, "height_gain": gain}, starts,
                   starts + errors, deadzone=2, pulse_period=0.05, max_pulses=1,
                   gains=_idle_pid(body))  # fmt: skip
    assert (res.pulses >= 1).all()
    low = base * COULOMB
    for e, moved in zip(errors, _first_moves(res), strict=True):
        h = min(body.max_torque, low + gain * (body.max_torque - low) * abs(e) / 100)
        assert moved == pytest.approx(_predicted_counts(body, h, 1), rel=0.02, abs=2)


def test_impulse_control_has_its_known_limit_cycle(body) -> None:
    # the weakest impulse (4.5 N·m, one sample) moves about 17 counts, more than twice the
    # deadzone of 2: the error hops across the target and never settles
    weakest = _predicted_counts(body, 1.5 * COULOMB, 1)
    assert weakest > 2 * 2 + 2
    starts = np.full(4, 40_000)
    res = run_peer(body, "impulse", {"base_scale": 1.5, "height_gain": 0.0}, starts,
                   starts + np.array([10, -9, 7, 12]), deadzone=2, pulse_period=0.02,
                   max_pulses=8, gains=_idle_pid(body))  # fmt: skip
    assert limit_cycles(res.errors, 2) == 4
    assert overshoots(res.errors, 2) == 4
    assert (np.abs(res.final_errors) > 2).all()
    assert (res.pulses >= 160 // (3 * STUCK_SAMPLES)).all()  # it fired all along its 0.16 s


def test_the_figures_of_episodes_that_settle_without_cycles() -> None:
    from toolkit.sim.peers import PeerResult

    settled = PeerResult("pwc", {}, np.array([0, 1]), np.array([2, 3]),
                         ((30, 4, 0), (-25, 6, -3, 1)), np.array([0.04, 0.06]), 0.1)  # fmt: skip
    assert overshoots(settled.errors, 2) == 1  # the second crossed to -3
    assert limit_cycles(settled.errors, 2) == 0


def test_a_search_tunes_each_peer_on_the_pid_episodes_and_is_deterministic(body) -> None:
    rig = load_rig("paper")
    for name in ("pwc", "papwc"):
        found = search(rig, name, targets=100, deadzone=4, pulse_period=0.05, max_pulses=6,
                       episodes=6)  # fmt: skip
        assert len(found.candidates) == 28  # as many as the PID's search
        best = min(found.candidates, key=lambda c: (c["p95"], c["max"], c["mean"]))
        assert {k: best[k] for k in found.parameters} == found.parameters
        again = search(rig, name, targets=100, deadzone=4, pulse_period=0.05, max_pulses=6,
                       episodes=6)  # fmt: skip
        assert again == found
    assert set(PEERS) == {"pwc", "papwc", "impulse"}
