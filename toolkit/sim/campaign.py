"""Identification campaigns on the bundled rig: pulse shapes in, an experiments table out.

The table is exactly what a real rig's logger writes (``toolkit.schemas.EXPERIMENTS``): one row
per pulse applied from rest at a random initial position, with the encoder reading at rest after
it. Nothing downstream can tell it from a real rig's log.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pyarrow as pa

from toolkit.errors import UsageError
from toolkit.schemas import EXPERIMENTS_COLUMNS, conform
from toolkit.sim.plant import Plant, PlantState
from toolkit.sim.rig import Rig, load_rig
from toolkit.sim.shapes import GRIDS, PulseShape, check_shapes, grid_shapes, read_plan

__all__ = [
    "CHUNK",
    "campaign_shapes",
    "experiment_ids",
    "initial_states",
    "simulate",
    "simulate_campaign",
]

# Experiments integrated together; bounds memory, not results (each experiment is independent).
CHUNK = 8192


def experiment_ids(rig: Rig, seed: int, n: int) -> list[str]:
    """Deterministic experiment identifiers ``<rig>-s<seed>-<index>``, index from 1.

    Parameters
    ----------
    rig : Rig
        The rig; its name begins every identifier.
    seed : int
        The campaign's seed.
    n : int
        Number of experiments [-].

    Returns
    -------
    list of str
        One identifier per experiment, the index zero-padded to at least six digits so that the
        identifiers sort in row order.
    """
    width = max(6, len(str(n)))
    return [f"{rig.name}-s{seed}-{i:0{width}d}" for i in range(1, n + 1)]


def initial_states(rig: Rig, n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The seeded random start of ``n`` experiments of a campaign.

    Parameters
    ----------
    rig : Rig
        The rig: its encoder resolution and friction drift.
    n : int
        Number of experiments [-].
    seed : int
        The campaign's seed; the same seed gives the same starts.

    Returns
    -------
    initial : ndarray of int64
        Encoder reading at rest before the pulse, uniform over one revolution [counts].
    fraction : ndarray
        Where within that count the joint rests, uniform in [0, 1) [counts].
    scale : ndarray
        Friction drift factor of each experiment, uniform in 1 ± ``rig.drift`` [-].
    """
    rng = np.random.default_rng([int(seed), 0xE4])
    initial = rng.integers(0, rig.counts_per_rev, size=n, dtype=np.int64)
    fraction = rng.uniform(0.0, 1.0, size=n)
    scale = 1.0 + rig.drift * rng.uniform(-1.0, 1.0, size=n)
    return initial, fraction, scale


def simulate_campaign(
    rig: Rig,
    shapes: Sequence[PulseShape],
    *,
    reps: int = 10,
    seed: int = 1,
    trajectories: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> pa.Table:
    """Run an identification campaign on the simulated rig.

    Each shape is applied ``reps`` times (or its own ``repeats``), each time from rest at a random
    initial position with its own small friction drift. Rows come in the order of ``shapes``,
    repeats consecutive.

    Parameters
    ----------
    rig : Rig
        The rig preset (``load_rig``).
    shapes : sequence of PulseShape
        From ``grid_shapes`` or ``read_plan``.
    reps : int
        Experiments per shape when the shape does not say [-].
    seed : int
        Seed of the initial positions and drifts; the same seed gives the same table.
    trajectories : bool
        Also record ``position``: the encoder reading every sample period from the pulse start
        for ``rig.record_length`` (element 0 at t = 0).
    progress : callable(done, total), optional
        Called as experiments finish, e.g. to drive a progress bar.

    Returns
    -------
    pyarrow.Table
        Conforming to ``toolkit.schemas.EXPERIMENTS``. Rectangular shapes are logged as
        ``amplitude`` and ``duration`` (``torque`` null); general shapes as ``torque`` at the rig's
        ``sample_period`` (``amplitude`` and ``duration`` null).

    Raises
    ------
    UsageError
        For bad ``reps`` or ``seed``, or a grid shape the rig cannot apply.
    DataError
        For a plan's shape the rig cannot apply (names the file, column and row).
    """
    if isinstance(reps, bool) or not isinstance(reps, int | np.integer) or reps < 1:
        raise UsageError(f"reps must be a positive integer, got {reps!r}")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise UsageError(f"seed must be a non-negative integer, got {seed!r}")
    if len(shapes) == 0:
        raise UsageError("no pulse shapes to simulate")
    samples = check_shapes(rig, shapes)
    counts = np.array([s.repeats if s.repeats is not None else reps for s in shapes])
    shape_of = np.repeat(np.arange(len(shapes)), counts)
    n = int(shape_of.size)

    initial, fraction, scale = initial_states(rig, n, seed)

    width = max(1, max(s.size for s in samples))
    shape_torque = np.zeros((len(shapes), width))
    shape_length = np.zeros(len(shapes), dtype=np.int64)
    for i, s in enumerate(samples):
        shape_torque[i, : s.size] = s
        shape_length[i] = s.size

    plant = Plant(rig)
    record = rig.record_samples if trajectories else 0
    final = np.empty(n, dtype=np.int64)
    position = np.empty((n, record + 1), dtype=np.int64) if trajectories else None
    # Integrate until rest, long after the record if need be (a preset that does not settle
    # within its record length is visible in the trajectories).
    horizon = 10.0 * rig.record_length
    done_before = 0
    for start in range(0, n, CHUNK):
        stop = min(n, start + CHUNK)
        sl = slice(start, stop)
        state = PlantState.at_rest(rig, initial[sl], fraction[sl], scale[sl])
        idx = shape_of[sl]

        def report(done: int, _total: int, offset: int = done_before) -> None:
            if progress is not None:
                progress(offset + done, n)

        run = plant.run_pulses(
            state,
            shape_torque[idx],
            shape_length[idx],
            horizon=horizon,
            record_samples=record,
            progress=report,
        )
        final[sl] = run.reading
        if position is not None and run.position is not None:
            position[sl] = run.position
        done_before = stop

    return _table(rig, seed, shapes, samples, shape_of, initial, final, position)


def _table(
    rig: Rig,
    seed: int,
    shapes: Sequence[PulseShape],
    samples: list[np.ndarray],
    shape_of: np.ndarray,
    initial: np.ndarray,
    final: np.ndarray,
    position: np.ndarray | None,
) -> pa.Table:
    n = int(shape_of.size)
    rect = np.array([s.rectangular for s in shapes])[shape_of]
    amp = np.array([s.amplitude if s.rectangular else np.nan for s in shapes])[shape_of]
    dur = np.array([s.duration if s.rectangular else np.nan for s in shapes])[shape_of]
    torque_lists = [None if s.rectangular else samples[i].tolist() for i, s in enumerate(shapes)]
    torque = pa.array([torque_lists[i] for i in shape_of], type=pa.list_(pa.float64()))
    if position is not None:
        offsets = np.arange(0, (n + 1) * position.shape[1], position.shape[1], dtype=np.int32)
        pos = pa.ListArray.from_arrays(pa.array(offsets), pa.array(position.reshape(-1)))
    else:
        pos = pa.nulls(n, pa.list_(pa.int64()))
    has_period = (~rect) | (position is not None)
    period = pa.array(np.full(n, rig.sample_period), mask=~has_period)
    table = pa.table(
        {
            "experiment_id": pa.array(experiment_ids(rig, seed, n), type=pa.string()),
            "amplitude": pa.array(amp, mask=~rect),
            "duration": pa.array(dur, mask=~rect),
            "initial_position": pa.array(initial),
            "final_position": pa.array(final),
            "torque": torque,
            "position": pos,
            "sample_period": period,
            "rig": pa.array([rig.name] * n, type=pa.string()),
        }
    )
    return conform(table, EXPERIMENTS_COLUMNS, file=f"simulated rig '{rig.name}'")


def simulate(
    rig: Rig | str | Path = "paper",
    shapes: Sequence[PulseShape] | str | Path = "paper",
    *,
    durations: Sequence[float] | None = None,
    reps: int = 10,
    seed: int = 1,
    trajectories: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> pa.Table:
    """An identification campaign as ``toolkit simulate`` runs it.

    Parameters
    ----------
    rig : Rig, str or path
        A rig, a preset name (``paper``, ``benchtop``) or a TOML file (:func:`load_rig`).
    shapes : sequence of PulseShape, str or path
        Pulse shapes, a grid name (``paper``, ``fine``: :func:`grid_shapes`) or a Parquet plan
        (``toolkit plan`` output: :func:`read_plan`).
    durations : sequence of float, optional
        Of a grid only: the pulse durations to keep [s].
    reps, seed, trajectories, progress
        As for :func:`simulate_campaign`.

    Returns
    -------
    pyarrow.Table
        The experiments (``toolkit.schemas.EXPERIMENTS``).
    """
    preset = rig if isinstance(rig, Rig) else load_rig(rig)
    return simulate_campaign(
        preset,
        campaign_shapes(shapes, durations=durations),
        reps=reps,
        seed=seed,
        trajectories=trajectories,
        progress=progress,
    )


def campaign_shapes(
    shapes: Sequence[PulseShape] | str | Path, *, durations: Sequence[float] | None = None
) -> list[PulseShape]:
    """The pulse shapes of a grid name (``paper``, ``fine``) or a Parquet plan, or those given.

    A ``str`` that names a grid is the grid, one that names an existing file a plan; every
    ``Path`` is a plan. ``durations`` [s] selects from a grid; given with a plan, it is refused.

    Parameters
    ----------
    shapes : sequence of PulseShape, str or path
        Pulse shapes (returned as a list), a grid name (:func:`grid_shapes`) or a Parquet plan
        (:func:`read_plan`).
    durations : sequence of float, optional
        Of a grid only: the pulse durations to keep [s]; ignored when ``shapes`` are given.

    Raises
    ------
    UsageError
        For a ``str`` that is neither a grid nor an existing file (``unknown grid 'coarse'
        (paper, fine), or a plan file``), or ``durations`` given with a plan or with the
        ``paper`` grid (its durations are fixed).
    MissingFileError
        For a ``Path`` that does not exist.
    WrongArtefactError
        For a file that is another artefact than a plan (:func:`toolkit.plans.read_plan`).
    """
    if not isinstance(shapes, (str, Path)):
        return list(shapes)
    if isinstance(shapes, str) and shapes in GRIDS:
        return grid_shapes(shapes, durations=durations)
    if isinstance(shapes, str) and not Path(shapes).is_file():
        raise UsageError(f"unknown grid '{shapes}' ({', '.join(GRIDS)}), or a plan file")
    if durations is not None:
        raise UsageError("durations select from a grid, not from a plan")
    return read_plan(shapes)
