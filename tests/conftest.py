"""Shared fixtures: small synthetic experiment logs written as real Parquet files."""

from __future__ import annotations

import importlib
import math
import os
import shutil
from fractions import Fraction
from pathlib import Path
from types import ModuleType

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from toolkit.schemas import EXPERIMENTS

IN_CI = os.environ.get("CI", "").lower() == "true"
#: Tests that compile C skip without gcc, except under CI=true, where .ci/run installs it.
needs_gcc = pytest.mark.skipif(
    shutil.which("gcc") is None and not IN_CI, reason="gcc is not installed (apt-get install gcc)"
)


def import_or_skip(module: str, reason: str) -> ModuleType:
    """Import ``module``; outside CI a test skips with ``reason`` when it cannot be imported, under
    CI=true (where every test extra is installed) the import error fails the test instead."""
    if IN_CI:
        return importlib.import_module(module)
    return pytest.importorskip(module, reason=reason)


def corollary_2_1(alpha: float, deadzone: int, range: int) -> int:
    """n_o of Corollary 2.1 by hand, Integer[(ln Δo − ln Θ*)/ln α] + 1 with Δo = max(deadzone, 1).

    Where α^k · Θ* = Δo for a whole k the quotient is k (α 0.5, Θ* 128, Δo 4: exactly 5, so
    n_o = 6) but floating-point logarithms give 4.999999999999999; there the strict inequality
    of the corollary's proof, α^n_o · Θ* < Δo, decides between k and k + 1, in exact rational
    arithmetic on the binary value of α. The result is checked against the inequality that
    defines n_o, α^n_o · Θ* < Δo <= α^(n_o − 1) · Θ*.

    Parameters
    ----------
    alpha : float
        Convergence rate α of condition (10) [-].
    deadzone : int
        Δo [counts] (0 is read as 1: the errors are integers).
    range : int
        Θ*, the largest initial error [counts].

    Returns
    -------
    int
        n_o [pulses].
    """
    dz = max(int(deadzone), 1)
    a = Fraction(alpha)
    x = (math.log(dz) - math.log(range)) / math.log(alpha)
    k = round(x)
    if abs(x - k) < 1e-9:  # a tie: α^k · Θ* is Δo up to the rounding of α
        n = k if a**k * range < dz else k + 1
    else:
        n = math.floor(x) + 1
    assert a**n * range < dz <= a ** (n - 1) * range, (alpha, deadzone, range, n)
    return n


def synthetic_experiments(
    amplitudes: np.ndarray | None = None,
    durations: np.ndarray | None = None,
    reps: int = 10,
    seed: int = 0,
    trajectories: bool = False,
    sample_period: float = 0.001,
) -> pa.Table:
    """A rectangular-pulse campaign on a toy response model (not the bundled rig).

    Displacement grows like A·(|A| − 5)·τ² above a 5 N·m breakaway, with scatter proportional to it
    plus up to a count; positive torque moves in negative counts, as in the paper's Table 2.
    """
    rng = np.random.default_rng(seed)
    amplitudes = np.arange(-20.0, 21.0, 1.0) if amplitudes is None else amplitudes
    durations = np.arange(0, 11) * 1e-3 if durations is None else durations
    a, d = np.meshgrid(amplitudes, durations, indexing="ij")
    a = np.repeat(a.ravel(), reps)
    d = np.repeat(d.ravel(), reps)
    mean = -np.sign(a) * np.maximum(np.abs(a) - 5.0, 0.0) * np.abs(a) * (d * 1e3) ** 2 * 0.35
    noise = rng.uniform(-1, 1, len(a)) * (0.12 * np.abs(mean) + 1.0)
    disp = np.rint(mean + noise).astype(np.int64)
    disp[(a == 0) | (d == 0)] = 0
    initial = rng.integers(-500_000, 500_000, len(a))
    n = len(a)
    columns: dict[str, pa.Array] = {
        "experiment_id": pa.array([f"syn-{seed}-{i:06d}" for i in range(n)]),
        "amplitude": pa.array(a),
        "duration": pa.array(d),
        "initial_position": pa.array(initial),
        "final_position": pa.array(initial + disp),
        "torque": pa.nulls(n, pa.list_(pa.float64())),
        "position": pa.nulls(n, pa.list_(pa.int64())),
        "sample_period": pa.array(np.full(n, sample_period)),
        "rig": pa.array(["synthetic"] * n),
    }
    if trajectories:
        steps = 100
        frac = np.minimum(np.arange(steps) / 30.0, 1.0)
        traj = initial[:, None] + np.rint(frac[None, :] * disp[:, None]).astype(np.int64)
        columns["position"] = pa.array(list(traj), type=pa.list_(pa.int64()))
        columns["final_position"] = pa.nulls(n, pa.int64())
    return pa.Table.from_pydict(columns, schema=EXPERIMENTS)


def _shares_a_module_fixture(item: pytest.Item) -> bool:
    """Whether a test uses a fixture of its own module built once for many tests (module or
    session scope): such tests go to one worker, which builds it once."""
    module = getattr(getattr(item, "module", None), "__name__", None)
    info = getattr(item, "_fixtureinfo", None)
    if module is None or info is None:
        return False
    for defs in info.name2fixturedefs.values():
        fixture = defs[-1]
        if fixture.scope in ("module", "session") and fixture.func.__module__ == module:
            return True
    return False


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Under pytest-xdist (``--dist loadgroup``) the ROS tests run in one worker, one after
    another (each starts its own roscore and real-time nodes); the tests that share a fixture of
    their module run in one worker, which builds it once; and the long ones are handed out
    first: the modules with ROS tests, then those with slow ones, then the rest, in collection
    order within each."""
    for item in items:
        if item.get_closest_marker("ros"):
            item.add_marker(pytest.mark.xdist_group("ros"))
        elif _shares_a_module_fixture(item):
            item.add_marker(pytest.mark.xdist_group(item.path.stem))

    def rank(item: pytest.Item) -> int:
        return 0 if item.get_closest_marker("ros") else 1 if item.get_closest_marker("slow") else 2

    # a module's tests stay together (its module-scoped fixtures are built once per worker)
    module_rank: dict[Path, int] = {}
    for item in items:
        module_rank[item.path] = min(module_rank.get(item.path, 2), rank(item))
    order = {id(item): k for k, item in enumerate(items)}
    items.sort(key=lambda item: (module_rank[item.path], order[id(item)]))


@pytest.fixture
def experiments_file(tmp_path: Path) -> Path:
    """A small valid campaign (durations 0..5 ms, amplitudes -12..12 N·m, 10 repeats)."""
    path = tmp_path / "experiments.parquet"
    table = synthetic_experiments(np.arange(-12.0, 13.0, 1.0), np.arange(0, 6) * 1e-3)
    pq.write_table(table, path)
    return path
