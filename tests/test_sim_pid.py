"""Tests of toolkit.sim.pid: the conventional PID baseline on the bundled rig.

A PID whose integral is capped below static friction stalls tens of counts short of its target
(the paper's ±30 counts, section 4.1); the baseline's own PID (clamping anti-windup at the
saturation, gains searched for a time budget) is not capped so, and on the bundled rig it reaches
the deadzone: a finding about the rig, pinned here so that a change of it is seen."""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import pytest
from scipy import stats

from toolkit.errors import UsageError
from toolkit.sim import Plant, PlantState, Rig, load_rig, run_episodes
from toolkit.sim.pid import PidGains, PidResult, initial_state, run_pid, search, tune


def _episodes(n: int, seed: int = 1, span: int = 100) -> tuple[np.ndarray, np.ndarray]:
    rig = load_rig("paper")
    rng = np.random.default_rng(seed)
    starts = rng.integers(0, rig.counts_per_rev, n)
    return starts, starts + rng.integers(-span, span + 1, n)


@functools.lru_cache(maxsize=1)
def paper_run() -> PidResult:
    starts, targets = _episodes(48)
    rig = load_rig("paper")
    return run_pid(rig, starts, targets, duration=0.3, seed=2, trace=[0, 5], deadzone=2)


def capped(rig: Rig) -> PidGains:
    """The rule's gains with the integral capped at the lower Coulomb level, below static
    friction: the PID the paper's "±30 encoder increments" describes."""
    fc = min(rig.coulomb_friction_positive, rig.coulomb_friction_negative)
    return dataclasses.replace(tune(rig), integral_limit=fc)


def test_tuning_rule_on_the_paper_rig() -> None:
    rig = load_rig("paper")
    g = tune(rig)
    w = 2 * math.pi / (20 * rig.sample_period)  # a twentieth of the sampling rate
    assert g.bandwidth == pytest.approx(w)
    assert g.kp == pytest.approx(3 * rig.inertia * w**2)
    assert g.ki == pytest.approx(rig.inertia * w**3)
    b = min(rig.viscous_friction_positive, rig.viscous_friction_negative)
    assert g.kd == pytest.approx(3 * rig.inertia * w - b)
    # clamping anti-windup at the saturation: nothing caps the integral below static friction
    assert g.integral_limit == rig.max_torque
    assert g.integral_limit > max(rig.static_friction_positive, rig.static_friction_negative)
    assert g.stall_band(rig) == 0.0
    assert tune(rig, integral_scale=0.25).ki == pytest.approx(0.25 * g.ki)
    # about 0.19 N·m per count; capped at the Coulomb level, static friction is broken only
    # (Fs - Fc) / 0.19 ~ 25 counts from the target
    assert g.torque_per_count(rig) == pytest.approx(0.19, abs=0.01)
    cap = capped(rig)
    fs = min(rig.static_friction_positive, rig.static_friction_negative)
    assert cap.stall_band(rig) == pytest.approx((fs - cap.integral_limit) / g.torque_per_count(rig))
    assert 15 < cap.stall_band(rig) < 35
    slow = tune(rig, bandwidth=w / 4)
    assert slow.kd == 0.0  # the viscous friction alone damps more than the rule asks
    assert "triple pole" in g.rule and "anti-windup" in g.rule and g.to_dict()["kp"] == g.kp
    for bad in ({"bandwidth": -1.0}, {"integral_scale": 0.0}, {"integral_scale": math.nan}):
        with pytest.raises(UsageError):
            tune(rig, **bad)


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
    rig = load_rig("paper")
    return run_pid(rig, starts, targets, capped(rig), duration=0.3, seed=2)


@pytest.mark.slow
def test_pid_capped_below_static_friction_stalls_tens_of_counts_short() -> None:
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
        # the time to position from the trace: the first sample from which |e| <= 2 held
        outside = np.flatnonzero(np.abs(r.targets[i] - position) > 2)
        expected = math.nan if outside[-1] == position.size - 1 else (outside[-1] + 1)
        assert r.time_to_position[i] == pytest.approx(expected * rig.sample_period, nan_ok=True)
    assert set(r.torque) == {0, 5}
    assert r.duration == pytest.approx(0.3)
    # both branches checked above: one traced episode ends in position, the other outside
    assert np.isnan(r.time_to_position[[0, 5]]).tolist() == [False, True]


#: The fair PID's stated behaviour on the bundled paper rig, per episode of |d| <= 100 in 0.3 s
#: at the rule's bandwidth doubled (a tenth of the sampling rate, what the search picks).
FAIR_INSIDE = 0.9  # the chance of ending within 4 counts is at least this


@pytest.mark.slow
def test_fair_pid_reaches_the_deadzone_on_the_bundled_rig() -> None:
    """A finding, not a premise: with the integral free to exceed static friction, the PID is
    not stuck at ±30 counts on this rig. Per seed of 48 episodes, the episodes ending within 4
    counts fall below the 1 % quantile of binomial(48, 0.9) at most as often as binomial(20,
    0.01) exceeds with probability 1e-3."""
    rig = load_rig("paper")
    pairs = [_episodes(EPISODES, seed=s) for s in SEEDS]
    starts = np.concatenate([a for a, _ in pairs])
    targets = np.concatenate([b for _, b in pairs])
    gains = tune(rig, bandwidth=2 * math.pi / (10 * rig.sample_period))
    r = run_pid(rig, starts, targets, gains, duration=0.3, seed=2)
    final = np.abs(r.final_errors).reshape(len(SEEDS), EPISODES)
    floor = stats.binom.ppf(RATE, EPISODES, FAIR_INSIDE)
    alarms = [s for s, f in zip(SEEDS, final, strict=True) if (f <= 4).sum() < floor]
    allowed = int(stats.binom.isf(1e-3, len(SEEDS), RATE))
    assert len(alarms) <= allowed, f"seeds {alarms} (at most {allowed} false alarms expected)"
    assert np.mean(final <= 4) > FAIR_INSIDE


@pytest.mark.slow
def test_per_episode_gains_run_as_separate_runs() -> None:
    """One lockstep run with a set of gains per episode gives what a run per set gives."""
    rig = load_rig("paper")
    starts, targets = _episodes(6, seed=5)
    sets = [tune(rig), capped(rig), tune(rig, bandwidth=2 * math.pi / (10 * rig.sample_period))]
    each = [sets[i % 3] for i in range(6)]
    together = run_pid(rig, starts, targets, each, duration=0.1, seed=4, deadzone=2)
    state = initial_state(rig, starts, seed=4)
    for k, g in enumerate(sets):
        rows = np.arange(k, 6, 3)
        alone = run_pid(
            rig,
            starts[rows],
            targets[rows],
            g,
            duration=0.1,
            deadzone=2,
            state=PlantState(*(getattr(state, f.name)[rows] for f in dataclasses.fields(state))),
        )
        assert np.array_equal(together.final_errors[rows], alone.final_errors)
        assert np.array_equal(together.time_to_position[rows], alone.time_to_position, True)
    with pytest.raises(UsageError, match="2 sets of PID gains for 6 episodes"):
        run_pid(rig, starts, targets, sets[:2], duration=0.1)


def test_search_picks_the_best_candidate_by_its_stated_objective() -> None:
    """The search's figures are those of separate runs of each candidate on the same tuning
    episodes, and its choice is the smallest (p95, max, mean, time) of them."""
    rig = load_rig("benchtop")
    fractions, scales = (1 / 40, 1 / 20), (0.5, 1.0)
    found = search(
        rig, 0.05, targets=60, deadzone=1, episodes=8, bandwidths=fractions, integral_scales=scales
    )
    assert [(c["bandwidth_fraction"], c["integral_scale"]) for c in found.candidates] == [
        (f, m) for f in fractions for m in scales
    ]
    for c in found.candidates:
        g = tune(
            rig,
            bandwidth=2 * math.pi * c["bandwidth_fraction"] / rig.sample_period,
            integral_scale=c["integral_scale"],
        )
        rng = np.random.default_rng([0x51D, 0x9D])
        starts = rng.integers(0, rig.counts_per_rev, size=8, dtype=np.int64)
        goals = starts + rng.integers(-60, 61, size=8, dtype=np.int64)
        r = run_pid(rig, starts, goals, g, duration=0.05, seed=0x51D, deadzone=1)
        e = np.abs(r.final_errors)
        assert c["p95"] == np.sort(e)[math.ceil(0.95 * 8) - 1]
        assert (c["max"], c["mean"]) == (e.max(), pytest.approx(e.mean()))
        t = r.time_to_position
        assert c["time_to_position"] == (None if np.isnan(t).any() else pytest.approx(t.mean()))

    def key(c: dict) -> tuple:
        t = c["time_to_position"]
        return (c["p95"], c["max"], c["mean"], t is None, t or 0.0)

    best = min(found.candidates, key=key)
    assert found.gains.bandwidth == pytest.approx(
        2 * math.pi * best["bandwidth_fraction"] / rig.sample_period
    )
    assert found.gains.integral_scale == best["integral_scale"]
    assert found.gains.rule.startswith("searched over 2 bandwidths x 2 integral scales (p95")
    assert found.to_dict()["budget"] == pytest.approx(0.05)


def test_stopping_at_rest_changes_no_result() -> None:
    """The shortcut for stalled joints gives the final errors of integrating to the end."""
    rig = load_rig("paper")
    starts, targets = _episodes(8, seed=4)
    fast = run_pid(rig, starts, targets, capped(rig), duration=0.06, seed=3)
    full = run_pid(rig, starts, targets, capped(rig), duration=0.06, seed=3, stop_at_rest=False)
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


def test_a_dahl_rig_has_no_stall_band_at_the_coulomb_cap() -> None:
    """Without static friction the capped integral reaches the level that slides the joint."""
    rig = dataclasses.replace(load_rig("paper"), friction_law="dahl")
    cap = capped(rig)
    assert cap.stall_band(load_rig("paper")) > 15
    assert cap.stall_band(rig) == 0.0
    lower = dataclasses.replace(cap, integral_limit=cap.integral_limit - 1.0)
    assert lower.stall_band(rig) == pytest.approx(1.0 / cap.torque_per_count(rig))
