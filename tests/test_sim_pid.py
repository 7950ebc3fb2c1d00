"""Tests of toolkit.sim.pid: the conventional PID baseline on the bundled rig stalls tens of counts
short of its target (the paper's ±30 counts, section 4.1)."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from scipy import stats

from toolkit.errors import UsageError
from toolkit.sim import Plant, load_rig, run_episodes
from toolkit.sim.pid import PidResult, initial_state, run_pid, tune


def _episodes(n: int, seed: int = 1, span: int = 100) -> tuple[np.ndarray, np.ndarray]:
    rig = load_rig("paper")
    rng = np.random.default_rng(seed)
    starts = rng.integers(0, rig.counts_per_rev, n)
    return starts, starts + rng.integers(-span, span + 1, n)


@functools.lru_cache(maxsize=1)
def paper_run() -> PidResult:
    starts, targets = _episodes(48)
    return run_pid(load_rig("paper"), starts, targets, duration=0.3, seed=2, trace=[0, 5])


def test_tuning_rule_on_the_paper_rig() -> None:
    rig = load_rig("paper")
    g = tune(rig)
    w = 2 * math.pi / (20 * rig.sample_period)  # a twentieth of the sampling rate
    assert g.bandwidth == pytest.approx(w)
    assert g.kp == pytest.approx(3 * rig.inertia * w**2)
    assert g.ki == pytest.approx(rig.inertia * w**3)
    b = min(rig.viscous_friction_positive, rig.viscous_friction_negative)
    assert g.kd == pytest.approx(3 * rig.inertia * w - b)
    assert g.integral_limit == min(rig.coulomb_friction_positive, rig.coulomb_friction_negative)
    assert g.integral_limit < min(rig.static_friction_positive, rig.static_friction_negative)
    # about 0.19 N·m per count: static friction is broken only ~25 counts from the target
    assert g.torque_per_count(rig) == pytest.approx(0.19, abs=0.01)
    assert 15 < g.stall_band(rig) < 35
    slow = tune(rig, bandwidth=w / 4)
    assert slow.kd == 0.0  # the viscous friction alone damps more than the rule asks
    assert slow.stall_band(rig) == pytest.approx(16 * g.stall_band(rig))
    assert "triple pole" in g.rule and g.to_dict()["kp"] == g.kp
    with pytest.raises(UsageError):
        tune(rig, bandwidth=-1.0)


#: Seeds of the episode sets of the statistical test, 48 episodes each.
SEEDS = range(20)
EPISODES = 48
#: Stated bounds of the PID's behaviour per episode, and the false-alarm rate of each check.
NEAR_TARGET = 0.3  # the chance of ending within the pulse deadzone (4 counts) is at most this
MEAN_ERROR = 8.0  # the mean final |error| is at least this [counts]
STILL_MOVING = 0.1  # the chance of not having stalled for good after 0.3 s is at most this
RATE = 0.01  # false-alarm rate of each of the three checks per seed


@functools.lru_cache(maxsize=1)
def seeded_runs() -> PidResult:
    """The episode sets of seeds 0..19 (starts and targets of ``_episodes``), in one lockstep run:
    the sub-count start positions and friction drifts are drawn independently per episode."""
    pairs = [_episodes(EPISODES, seed=s) for s in SEEDS]
    starts = np.concatenate([a for a, _ in pairs])
    targets = np.concatenate([b for _, b in pairs])
    return run_pid(load_rig("paper"), starts, targets, duration=0.3, seed=2)


def test_pid_stalls_tens_of_counts_short() -> None:
    """Where the PID stops, episode by episode (physics) and per seed (statistics).

    Per seed of 48 episodes, three checks each at a false-alarm rate of at most 1 % while the
    PID is as stated: the episodes ending within the deadzone of 4 counts exceed the 99 %
    quantile of binomial(48, 0.3); the mean final |error| is below 8 counts by more than the
    one-sided 99 % t bound, 8 − t(0.99, 47) s / √48; the episodes not stalled for good within
    0.3 s exceed the 99 % quantile of binomial(48, 0.1). A seed is a false alarm when any fires,
    at most 3 %; over 20 seeds the test allows the false alarms that a binomial(20, 0.03) exceeds
    with probability below 1e-3.
    """
    r = seeded_runs()
    rig = r.rig
    band = r.gains.stall_band(rig)
    initial = np.abs(r.targets - r.starts)
    final = np.abs(r.final_errors)
    # Episodes that start beyond the stall band move towards the target and stall in it ...
    far = initial > band + 5
    assert far.sum() > 300  # about 70 % of the 960 episodes (|d| uniform on 0..100)
    assert np.all(final[far] < initial[far])
    assert np.all(final <= band + 5)
    assert np.all(final[~far] <= initial[~far])
    # ... and those well inside it cannot break static friction: presliding alone, the bristles
    # deflected at most by the highest friction level over their stiffness, under one count.
    fs = max(rig.static_friction_positive, rig.static_friction_negative)
    presliding = (1 + rig.roughness) * (1 + rig.drift) * fs / rig.bristle_stiffness
    assert presliding / rig.count_angle < 1.0
    near = initial < 0.5 * band
    moved = initial[near] - final[near]
    assert near.sum() > 50  # about 12 % of them
    assert np.all((moved == 0) | (moved == 1))
    # Per seed: not at the target, tens of counts short, and stalled.
    inside = stats.binom.isf(RATE, EPISODES, NEAR_TARGET)
    moving = stats.binom.isf(RATE, EPISODES, STILL_MOVING)
    t = stats.t.isf(RATE, EPISODES - 1)
    alarms = []
    for k, seed in enumerate(SEEDS):
        f = final[k * EPISODES : (k + 1) * EPISODES]
        rest = r.rest_time[k * EPISODES : (k + 1) * EPISODES]
        low_mean = f.mean() < MEAN_ERROR - t * f.std(ddof=1) / math.sqrt(EPISODES)
        if (f <= 4).sum() > inside or low_mean or np.isnan(rest).sum() > moving:
            alarms.append(seed)
    per_seed = 3 * RATE
    allowed = int(stats.binom.isf(1e-3, len(SEEDS), per_seed))
    assert stats.binom.sf(allowed, len(SEEDS), per_seed) <= 1e-3
    assert len(alarms) <= allowed, f"seeds {alarms} (at most {allowed} false alarms expected)"


def test_traces_and_limits() -> None:
    r = paper_run()
    rig = r.rig
    for i in (0, 5):
        torque, position = r.torque[i], r.position[i]
        assert torque.size == round(0.3 / rig.sample_period) == position.size - 1
        assert position[0] == r.starts[i]
        assert position[-1] == r.targets[i] - r.final_errors[i]
        assert np.abs(torque).max() <= rig.max_torque
    assert set(r.torque) == {0, 5}
    assert r.duration == pytest.approx(0.3)


def test_stopping_at_rest_changes_no_result() -> None:
    """The shortcut for stalled joints gives the final errors of integrating to the end."""
    rig = load_rig("paper")
    starts, targets = _episodes(8, seed=4)
    fast = run_pid(rig, starts, targets, duration=0.06, seed=3)
    full = run_pid(rig, starts, targets, duration=0.06, seed=3, stop_at_rest=False)
    assert np.isfinite(fast.rest_time).sum() >= 3
    assert np.isnan(full.rest_time).all()
    assert np.array_equal(fast.final_errors, full.final_errors)


def test_same_initial_state_as_the_closed_loop() -> None:
    """The PID starts each episode from the sub-count position and friction drift that
    run_episodes draws for the same seed: one pulse from either state lands on the same count."""
    rig = load_rig("paper")
    starts, _ = _episodes(12)
    torque = np.full(3, 12.0 * rig.encoder_direction)

    def one_pulse(errors: np.ndarray) -> list[np.ndarray]:
        return [torque if e == 1000 else np.zeros(0) for e in errors]

    loop = run_episodes(rig, starts, starts + 1000, one_pulse, max_pulses=1, seed=9)
    state = initial_state(rig, starts, seed=9)
    lengths = np.full(starts.size, torque.size)
    run = Plant(rig).run_pulses(
        state, np.tile(torque, (starts.size, 1)), lengths, horizon=rig.record_length
    )
    assert np.array_equal(
        1000 - np.array([e.final_error for e in loop.episodes]), run.reading - starts
    )
    other = Plant(rig).run_pulses(
        initial_state(rig, starts, seed=10),
        np.tile(torque, (starts.size, 1)),
        lengths,
        horizon=rig.record_length,
    )
    assert not np.array_equal(other.reading, run.reading)


def test_bad_arguments() -> None:
    rig = load_rig("paper")
    with pytest.raises(UsageError, match="starts"):
        run_pid(rig, [0, 1], [5])
    for duration in (1e-4, math.inf, math.nan):
        with pytest.raises(UsageError, match="at least one sample period"):
            run_pid(rig, [0], [5], duration=duration)
    with pytest.raises(UsageError, match="sample period"):
        run_pid(rig, [0], [5], tune(load_rig("benchtop")))
    with pytest.raises(UsageError, match="traced"):
        run_pid(rig, [0], [5], trace=[3])
