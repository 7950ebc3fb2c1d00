"""The closed-loop runner: episodes in lockstep with a controller callback, the rig settling
between pulses (paper, section 2.2 and equation (6))."""

from __future__ import annotations

import numpy as np
import pytest

from toolkit.errors import UsageError
from toolkit.sim.closed_loop import run_episodes
from toolkit.sim.plant import Plant, PlantState
from toolkit.sim.rig import load_rig

DEADZONE = 4


def proportional(direction: int, samples: int = 3):
    """A trivial pulse controller: a rectangular pulse of ``samples`` control samples whose
    amplitude grows with the error above a breakaway offset, towards the error's sign."""

    def controller(errors: np.ndarray) -> list[np.ndarray]:
        out = []
        for e in errors:
            if abs(e) <= DEADZONE:
                out.append(np.zeros(0))
                continue
            amplitude = min(20.0, 8.5 + 0.08 * abs(int(e)))
            out.append(np.full(samples, direction * np.sign(e) * amplitude))
        return out

    return controller


def _episodes(rig_name: str = "paper", n: int = 24, seed: int = 11):
    rig = load_rig(rig_name)
    rng = np.random.default_rng(seed)
    starts = rng.integers(0, rig.counts_per_rev, n)
    targets = starts + rng.integers(-100, 101, n)
    return rig, starts, targets


def test_proportional_pulses_bring_most_episodes_into_the_deadzone() -> None:
    rig, starts, targets = _episodes()
    result = run_episodes(
        rig, starts, targets, proportional(rig.encoder_direction), max_pulses=15, seed=3
    )
    assert len(result.episodes) == starts.size
    for ep, s, t in zip(result.episodes, starts, targets, strict=True):
        assert ep.start == s and ep.target == t
        assert ep.errors[0] == t - s
        assert len(ep.errors) == ep.pulses + 1
        assert ep.final_error == ep.errors[-1]
        assert ep.pulses <= 15
        if ep.converged:
            assert abs(ep.final_error) <= DEADZONE
        else:
            assert ep.pulses == 15
        assert ep.torque is None and ep.position is None
    initial = np.abs(targets - starts)
    assert np.abs(result.final_errors).mean() < 0.25 * initial.mean()
    assert result.converged.mean() >= 0.75
    # Episodes starting inside the deadzone take no pulse.
    assert all(ep.pulses == 0 for ep in result.episodes if abs(ep.errors[0]) <= DEADZONE)


def test_closed_loop_is_deterministic_and_seeded() -> None:
    rig, starts, targets = _episodes(n=8)
    control = proportional(rig.encoder_direction)
    a = run_episodes(rig, starts, targets, control, max_pulses=6, seed=5)
    b = run_episodes(rig, starts, targets, control, max_pulses=6, seed=5)
    c = run_episodes(rig, starts, targets, control, max_pulses=6, seed=6)
    assert [e.errors for e in a.episodes] == [e.errors for e in b.episodes]
    assert [e.errors for e in a.episodes] != [e.errors for e in c.episodes]


def test_traces_cover_every_pulse_period() -> None:
    rig, starts, targets = _episodes("benchtop", n=6)
    result = run_episodes(
        rig,
        starts,
        targets,
        proportional(rig.encoder_direction, samples=6),
        max_pulses=4,
        traces=True,
    )
    per_period = rig.record_samples
    for ep in result.episodes:
        assert ep.torque is not None and ep.position is not None
        assert ep.torque.size == ep.pulses * per_period
        assert ep.position.size == ep.pulses * per_period + 1
        assert ep.position[0] == ep.start
        assert ep.target - ep.position[-1] == ep.final_error
        # The reading after each pulse period is the error record's.
        after = ep.position[per_period::per_period]
        assert list(ep.target - after) == list(ep.errors[1:])
        if ep.pulses:
            assert np.count_nonzero(ep.torque[:per_period]) == 6


def test_one_pulse_matches_the_plant_directly() -> None:
    # Same code path: a single pulse in the loop moves the joint as Plant.run_pulses does.
    rig = load_rig("paper")
    starts = np.array([1000, 50_000, 900_000])
    pulse = np.full(3, -12.0)
    calls = []

    def once(errors: np.ndarray) -> list[np.ndarray]:
        calls.append(errors.size)
        return [pulse if len(calls) == 1 else np.zeros(0) for _ in errors]

    result = run_episodes(rig, starts, starts + 50, once, seed=9)
    rng = np.random.default_rng([9, 0xC1])
    fraction = rng.uniform(0.0, 1.0, size=3)
    scale = 1.0 + rig.drift * rng.uniform(-1.0, 1.0, size=3)
    state = PlantState.at_rest(rig, starts, fraction, scale)
    run = Plant(rig).run_pulses(
        state, np.tile(pulse, (3, 1)), np.full(3, 3), horizon=rig.record_length
    )
    assert [ep.start + 50 - ep.final_error for ep in result.episodes] == run.reading.tolist()
    assert all(ep.pulses == 1 and ep.converged for ep in result.episodes)


def test_controller_contract_is_checked() -> None:
    rig, starts, targets = _episodes(n=3)
    targets = starts + 50
    with pytest.raises(UsageError, match="returned 1 pulses for 3 errors"):
        run_episodes(rig, starts, targets, lambda e: [np.ones(2)])
    with pytest.raises(UsageError, match="longer than the pulse period"):
        run_episodes(rig, starts, targets, lambda e: [np.ones(200)] * len(e))
    with pytest.raises(UsageError, match="non-finite"):
        run_episodes(rig, starts, targets, lambda e: [np.array([np.nan])] * len(e))
    with pytest.raises(UsageError, match="starts"):
        run_episodes(rig, starts, targets[:2], lambda e: [])
    with pytest.raises(UsageError, match="pulse period"):
        run_episodes(rig, starts, targets, lambda e: [], pulse_period=0.0105)


def test_perturbed_rig_runs_the_same_loop() -> None:
    rig, starts, targets = _episodes(n=10)
    perturbed = rig.with_perturbation(0.1, seed=2)
    result = run_episodes(
        perturbed, starts, targets, proportional(rig.encoder_direction), max_pulses=15
    )
    assert np.abs(result.final_errors).mean() < 0.25 * np.abs(targets - starts).mean()
