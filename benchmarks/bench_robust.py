"""Benchmark: the campaign loop on rigs nobody tuned for, against the loop before issue 27.

Rigs: every family of ``benchmarks/rig_families.py`` (its ``FAMILIES``, in that order).
``around`` is the old population of this benchmark (everything varied at once, moderately, around
the bundled ``paper`` model: inertia ×0.6..1.6, static friction ×0.6..1.5 per direction, Coulomb
0.35..0.85 of static, viscous ×0.5..2, Stribeck velocity ×0.5..2, breakaway fraction 0.5..0.95,
roughness 0.05..0.25, drift 0.01..0.06, a new surface), rigs 0..``BENCH_AROUND``-1 (20 by
default, the same rigs as before, so that its figures stay comparable). Every other family varies
mainly its own physics far from the preset (Stribeck curve, presliding, amplifier, encoder,
inertia, asymmetric friction, roughness, drift, the Dahl law: see ``rig_families``), rigs
0..``BENCH_RIGS``-1 (4 by default). A rig is ``rig_families.draw(family, index)``, seeded by both.

Per rig and alpha (0.5 and 0.8), range 128 counts, one job (the jobs run in parallel, a process
each, in a temporary folder of their own):

* the loop: ``toolkit.campaign.campaign`` from nothing, ``strategy="adaptive"`` (a coarse and a
  focused identification, blends, sequential validation passes), the default budget, on
  ``RigRunner(rig, 7)`` (round k measures with seed 7,000 + k).
* the baseline: the same call with ``strategy="grid"``, the campaign loop as it was before issue
  27 (the paper's identification grid, every shape a node candidate, every emitted pulse
  validated 20 times afresh each round), on the same rig, runner seed and alpha, in its own
  folder. Its figures are named ``baseline_*``.
* for each campaign that certifies a table:

  - the promise: the certified table in closed loop on its rig (``toolkit.verify.verify``, the
    Python runtime, 1,000 episodes, targets within ±100 counts, no PID baseline, seed 500 + the
    rig's offset, never a campaign's): the success rate (inside the deadzone within
    max_pulses); the promise held when it is >= 0.99.
  - the holdout: 100 fresh repeats of every pulse the table emits
    (``plan_validation(table, repeats=100)``), simulated with seed 900,000 + the rig's offset
    (never a campaign's), with trajectories, so that an experiment not at rest by the end of its
    record is left out as ``ingest`` leaves it out. For each d the table serves (deadzone <
    |d| <= range of the certified table), Δ the settled holdout displacements of its pulse and
    [p5, p95] their 5th-95th percentile band (``numpy.percentile``, linear): d is broken where
    max(p95 − d, d − p5) / |d| >= alpha (condition (10) on the band), or where any repeat
    leaves the joint strictly further from the target than it started (|d − Δ| > |d|), or where
    no repeat settled. ``holdout_broken`` counts the broken d of a table.

  The rig's offset is 1,000 × the family's position in ``FAMILIES`` + the rig's index (around's
  rigs keep the seeds 500 + index of the old benchmark's closed loop).
* a campaign that certifies nothing must end in ``InfeasibleDesign`` (its exit code and the first
  line of its diagnosis are recorded) and leave no ``certified.json``.

Output: one JSON line per job as it finishes (the adaptive campaign's rounds, validation passes
(rounds of kind "validate") and experiments per kind, then the same with ``baseline_``), a table
per family (jobs sorted by family, rig index, alpha), and last one JSON object: the overall
figures, the same per family under ``families``, and the target. "Experiments" are every
experiment a campaign measured, identification included; medians and p90 are over the certified
campaigns (both alphas together, and per alpha); ``speedup_experiments`` is
``baseline_median_experiments / median_experiments``, the loop against the named baseline
measured in the same run; ``campaigns`` counts the jobs (one campaign per strategy each),
``certified``, ``promise_held`` and ``holdout_broken`` the loop's tables (``baseline_*`` the
grid's), ``no_table_without_certificate`` whether every campaign of either strategy that certified
nothing left no ``certified.json``. A crash (a campaign's exception other than InfeasibleDesign,
or any in its promise or holdout) is recorded with its traceback, leaves that campaign out of the
figures and is counted in ``errors``; the benchmark then exits 1 after its last line. The holdout
relies on ``simulate`` keeping the plan's order, repeats consecutive (as it documents), and checks
every experiment's torque against its plan row.

The figures depend on the rig model (``toolkit.sim``), the rig families and their seeds, the
campaign strategies and their defaults (budget, repeats, design options), ``certify``, and the
seeds above; not on the number of workers (each job is seeded by its rig alone).

Environment: ``BENCH_AROUND`` (rigs of ``around``, default 20), ``BENCH_RIGS`` (rigs of every other
family, default 4), ``BENCH_FAMILIES`` (comma-separated family names, default all),
``BENCH_ALPHAS`` (default ``0.5,0.8``), ``BENCH_WORKERS`` (processes, default ``os.cpu_count()``).
A smoke run: ``BENCH_AROUND=1 BENCH_RIGS=0 BENCH_WORKERS=1 python benchmarks/bench_robust.py``.
"""

from __future__ import annotations

import json
import os
import statistics
import sys
import tempfile
import time
import traceback
from collections.abc import Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from rig_families import FAMILIES, draw

from toolkit.campaign import MANIFEST, Campaign, RigRunner, campaign
from toolkit.certify import plan_validation
from toolkit.controller import ControllerTable
from toolkit.errors import InfeasibleDesign, ToolkitError
from toolkit.ingest import read_experiments
from toolkit.sim import Rig, simulate
from toolkit.verify import verify

ALPHAS = (0.5, 0.8)
RANGE = 128
EPISODES = 1000
TARGETS = 100  # largest |target − start| of the closed loop [counts]
MIN_SUCCESS = 0.99
HOLDOUT_REPEATS = 100
CAMPAIGN_SEED = 7  # RigRunner: round k measures with seed 1000 * 7 + k
VERIFY_SEED = 500
HOLDOUT_SEED = 900_000
STRATEGIES = (("adaptive", ""), ("grid", "baseline_"))  # strategy, prefix of its figures
KINDS = ("identify", "blends", "validate")
TARGET_MEDIAN_EXPERIMENTS = 4510  # the paper's identification grid alone


def draw_rig(index: int) -> Rig:
    """Rig ``index`` of the ``around`` family: this benchmark's population before the families.

    Parameters
    ----------
    index : int
        The rig's number [-].
    """
    return draw("around", index)


def _offset(family: str, index: int) -> int:
    """The rig's seed offset: 1,000 × its family's position in ``FAMILIES`` + its index [-]."""
    return 1000 * list(FAMILIES).index(family) + index


def _spent(folder: Path) -> int | None:
    """Experiments a campaign folder's manifest records [-] (None without a manifest)."""
    manifest = folder / MANIFEST
    if not manifest.exists():
        return None
    rounds = json.loads(manifest.read_text(encoding="utf-8")).get("rounds", [])
    return int(sum(r.get("experiments", 0) for r in rounds))


def holdout(table: ControllerTable, rig: Rig, alpha: float, seed: int) -> dict[str, Any]:
    """Fresh repeats of every pulse ``table`` emits, and the d where they break the promise.

    Parameters
    ----------
    table : ControllerTable
        The certified table.
    rig : Rig
        Its rig.
    alpha : float
        Convergence rate of condition (10) [-].
    seed : int
        Seed of the fresh experiments, never a campaign's [-].

    Returns
    -------
    dict
        ``holdout_broken`` (the broken d, see the module docstring), ``holdout_worst`` (largest
        max(p95 − d, d − p5) / |d| over the d), ``holdout_overshoot`` (d where a repeat left the
        joint further from the target), ``holdout_experiments`` and ``holdout_unsettled`` [-].
    """
    plan = plan_validation(table, repeats=HOLDOUT_REPEATS)
    with tempfile.TemporaryDirectory(prefix="holdout_") as tmp:
        path = Path(tmp) / "holdout_plan.parquet"
        plan.write(path)
        fresh = simulate(rig, path, seed=seed, trajectories=True)
    exp = read_experiments([fresh])
    # simulate: "rows come in the order of shapes, repeats consecutive"; checked on the torque.
    repeats = plan.frame["repeats"].to_numpy(np.int64)
    row_of = np.repeat(np.arange(len(plan.frame)), repeats)
    if exp.table.num_rows != row_of.size:
        raise RuntimeError(f"holdout: {exp.table.num_rows} experiments of a plan of {row_of.size}")
    wanted = [np.asarray(t, dtype=np.float64) for t in plan.frame["torque"]]
    for i, got in enumerate(exp.table.column("torque").to_pylist()):
        want = wanted[row_of[i]]
        got = np.trim_zeros(np.asarray(got, dtype=np.float64), "b")
        if got.size != want.size or not np.allclose(got, want, rtol=0.0, atol=1e-6):
            raise RuntimeError(f"holdout: experiment {i} is not plan row {row_of[i]}'s pulse")
    broken = overshoot = 0
    worst = 0.0
    for k, served in enumerate(plan.metadata["desired"]):
        mine = (row_of == k) & exp.settled
        disp = exp.displacement[mine].astype(np.float64)
        for d in served:
            if disp.size == 0:
                broken += 1
                worst = float("inf")
                continue
            p5, p95 = np.percentile(disp, [5.0, 95.0])
            lhs = max(p95 - d, d - p5) / abs(d)
            worst = max(worst, float(lhs))
            away = bool(np.any(np.abs(d - disp) > abs(d)))
            overshoot += away
            broken += bool(lhs >= alpha or away)
    return {
        "holdout_broken": broken,
        "holdout_worst": round(worst, 4),
        "holdout_overshoot": overshoot,
        "holdout_experiments": int(row_of.size),
        "holdout_unsettled": int(np.count_nonzero(~exp.settled)),
    }


def promise(table: ControllerTable, rig: Rig, seed: int) -> dict[str, Any]:
    """The certified table in closed loop on its rig: the success rate and whether it held.

    Parameters
    ----------
    table : ControllerTable
        The certified table.
    rig : Rig
        Its rig.
    seed : int
        Seed of the episodes, never a campaign's [-].

    Returns
    -------
    dict
        ``success_rate`` (None when verify refused the table, ``verify_error`` then says why)
        and ``promise_held`` (success rate >= 0.99).
    """
    try:
        v = verify(
            table,
            rig=rig,
            runtimes="python",
            episodes=EPISODES,
            seed=seed,
            targets=TARGETS,
            pid=False,
        )
    except ToolkitError as err:  # e.g. a table whose pulses cannot move the rig
        return {"success_rate": None, "promise_held": False, "verify_error": str(err)}
    rate = v.runs["python"].figures["success_rate"]
    success = None if rate is None else float(rate)
    return {
        "success_rate": success,
        "promise_held": success is not None and success >= MIN_SUCCESS,
    }


def _crash(err: Exception) -> dict[str, str]:
    """An unexpected exception as figures: its first line and the traceback."""
    text = str(err)
    return {
        "error": f"{type(err).__name__}: {text.splitlines()[0] if text else ''}",
        "traceback": traceback.format_exc(),
    }


def _certified(c: Campaign) -> dict[str, Any]:
    """The figures of a campaign that certified a table."""
    by_kind = dict.fromkeys(KINDS, 0)
    for r in c.rounds:
        by_kind[r.kind] = by_kind.get(r.kind, 0) + r.experiments
    designs = [r.design_deadzone for r in c.rounds if r.design_deadzone is not None]
    assert c.certified is not None
    return {
        "certified": c.certified.deadzone,
        "design_deadzone": designs[-1] if designs else None,
        "range": c.certified.range,
        "max_pulses": c.certified.max_pulses,
        "converged": c.converged,
        "rounds": len(c.rounds),
        "validation_passes": sum(r.kind == "validate" for r in c.rounds),
        "experiments": c.experiments,
        "experiments_by_kind": by_kind,
    }


def run_strategy(
    rig: Rig, alpha: float, strategy: str, folder: Path, offset: int
) -> dict[str, Any]:
    """One campaign of a job and, when it certifies, its promise and its holdout.

    Parameters
    ----------
    rig : Rig
        The rig.
    alpha : float
        Convergence rate of condition (10) [-].
    strategy : {"adaptive", "grid"}
        The campaign's strategy.
    folder : pathlib.Path
        The campaign folder (does not exist yet).
    offset : int
        The rig's seed offset [-].

    Returns
    -------
    dict
        The campaign's figures (unprefixed); ``certified`` None when it certified nothing.
    """
    t = time.perf_counter()
    out: dict[str, Any] = {}
    try:
        c = campaign(
            [],
            alpha=alpha,
            range=RANGE,
            out=folder,
            runner=RigRunner(rig, CAMPAIGN_SEED),
            strategy=strategy,
        )
    except InfeasibleDesign as err:
        out.update(
            certified=None,
            exit="InfeasibleDesign",
            exit_code=err.exit_code,
            diagnosis=str(err).splitlines()[0],
            experiments=_spent(folder),
        )
    except Exception as err:  # a crash inside the toolkit: recorded, counted in "errors"
        out.update(certified=None, exit=type(err).__name__, experiments=_spent(folder))
        out.update(_crash(err))
    else:
        out.update(_certified(c))
    out["table_written"] = (folder / "certified.json").exists()
    out["seconds_campaign"] = round(time.perf_counter() - t, 2)
    if out["certified"] is None:
        return out
    assert c.certified is not None
    table = c.certified.table
    try:
        t = time.perf_counter()
        out.update(promise(table, rig, VERIFY_SEED + offset))
        out["seconds_promise"] = round(time.perf_counter() - t, 2)
        t = time.perf_counter()
        out.update(holdout(table, rig, alpha, HOLDOUT_SEED + offset))
        out["seconds_holdout"] = round(time.perf_counter() - t, 2)
    except Exception as err:  # recorded, counted in "errors"
        out.update(_crash(err))
    return out


def job(family: str, index: int, alpha: float) -> dict[str, Any]:
    """Both campaigns of one rig and alpha, in a temporary folder of their own; the job's row.

    Parameters
    ----------
    family : str
        The rig's family.
    index : int
        Its index in the family [-].
    alpha : float
        Convergence rate of condition (10) [-].
    """
    t = time.perf_counter()
    rig = draw(family, index)
    offset = _offset(family, index)
    row: dict[str, Any] = {"family": family, "rig": rig.name, "index": index, "alpha": alpha}
    with tempfile.TemporaryDirectory(prefix=f"bench_robust_{rig.name}_{alpha:g}_") as tmp:
        for strategy, prefix in STRATEGIES:
            got = run_strategy(rig, alpha, strategy, Path(tmp) / strategy, offset)
            row.update({prefix + k: v for k, v in got.items()})
    row["seconds"] = round(time.perf_counter() - t, 1)
    return row


def _median(values: Sequence[float]) -> float | None:
    return statistics.median(values) if values else None


def figures(rows: Sequence[dict[str, Any]], alphas: Iterable[float]) -> dict[str, Any]:
    """The figures of a set of jobs: both strategies, medians over their certified campaigns.

    Parameters
    ----------
    rows : sequence of dict
        Rows of :func:`job`.
    alphas : iterable of float
        The alphas of the run [-].
    """
    out: dict[str, Any] = {"rigs": len({(r["family"], r["index"]) for r in rows})}
    out["campaigns"] = len(rows)
    for _, p in STRATEGIES:
        got = [r for r in rows if r[p + "certified"] is not None and p + "error" not in r]
        exps = [r[p + "experiments"] for r in got]
        out[p + "median_experiments"] = _median(exps)
        if not p:
            out["p90_experiments"] = float(np.percentile(exps, 90)) if exps else None
        for a in alphas:
            out[f"{p}median_experiments_alpha_{a:g}"] = _median(
                [r[p + "experiments"] for r in got if r["alpha"] == a]
            )
        out[p + "certified"] = len(got)
        out[p + "promise_held"] = sum(bool(r[p + "promise_held"]) for r in got)
        out[p + "holdout_broken"] = sum(r[p + "holdout_broken"] for r in got)
        out[p + "median_certified_deadzone"] = _median([r[p + "certified"] for r in got])
    failed = [
        r[p + "table_written"] for r in rows for _, p in STRATEGIES if r[p + "certified"] is None
    ]
    out["no_table_without_certificate"] = not any(failed)
    out["errors"] = sum(p + "error" in r for r in rows for _, p in STRATEGIES)
    base, mine = out["baseline_median_experiments"], out["median_experiments"]
    out["speedup_experiments"] = round(base / mine, 3) if base and mine else None
    return out


def _cell(row: dict[str, Any], p: str) -> str:
    """A strategy's columns of the human table."""
    if row[p + "certified"] is None:
        return f"{'no table: ' + str(row[p + 'exit']):>26}"
    if p + "error" in row:
        return f"{'error after certificate':>26}"
    success = row[p + "success_rate"]
    rate = "   -" if success is None else f"{success:.3f}"
    return (
        f"{row[p + 'experiments']:>6} {row[p + 'certified']:>3} {row[p + 'validation_passes']:>3}"
        f" {rate:>6} {row[p + 'holdout_broken']:>4}"
    )


def table(family: str, rows: Sequence[dict[str, Any]]) -> str:
    """The human table of a family's jobs: per strategy the experiments, the certified
    deadzone, the validation passes, the closed loop's success rate and the broken holdout d."""
    lines = [
        f"== {family}: adaptive loop | baseline (grid)",
        f"{'rig':<14} alpha  {'exp':>6} {'dz':>3} {'val':>3} {'succ':>6} {'brk':>4} |"
        f" {'exp':>6} {'dz':>3} {'val':>3} {'succ':>6} {'brk':>4}",
    ]
    for r in rows:
        lines.append(f"{r['rig']:<14} {r['alpha']:<5g}  {_cell(r, '')} | {_cell(r, 'baseline_')}")
    return "\n".join(lines)


def _settings() -> tuple[list[str], dict[str, int], tuple[float, ...], int]:
    """Families, rigs per family, alphas and workers from the environment."""
    chosen = os.environ.get("BENCH_FAMILIES", "")
    families = [f.strip() for f in chosen.split(",") if f.strip()] or list(FAMILIES)
    unknown = [f for f in families if f not in FAMILIES]
    if unknown:
        raise SystemExit(f"BENCH_FAMILIES: unknown {unknown} (known: {', '.join(FAMILIES)})")
    families = [f for f in FAMILIES if f in families]  # the module's order
    around = int(os.environ.get("BENCH_AROUND", 20))
    others = int(os.environ.get("BENCH_RIGS", 4))
    counts = {f: around if f == "around" else others for f in families}
    text = os.environ.get("BENCH_ALPHAS", "")
    alphas = tuple(float(a) for a in text.split(",") if a.strip()) or ALPHAS
    workers = int(os.environ.get("BENCH_WORKERS") or os.cpu_count() or 1)
    return families, counts, alphas, workers


def main() -> None:
    t0 = time.perf_counter()
    families, counts, alphas, workers = _settings()
    specs = [(f, i, a) for f in families for i in range(counts[f]) for a in alphas]
    order = {f: k for k, f in enumerate(FAMILIES)}
    rows: list[dict[str, Any]] = []
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = [pool.submit(job, *spec) for spec in specs]
        for future in as_completed(futures):
            row = future.result()
            rows.append(row)
            print(json.dumps(row), flush=True)
    rows.sort(key=lambda r: (order[r["family"]], r["index"], r["alpha"]))
    for f in families:
        mine = [r for r in rows if r["family"] == f]
        if mine:
            print(table(f, mine), flush=True)
    overall = figures(rows, alphas)
    print(
        f"{overall['campaigns']} jobs on {overall['rigs']} rigs: the loop certified "
        f"{overall['certified']} (promise held on {overall['promise_held']}, holdout broken at "
        f"{overall['holdout_broken']} d) with median {overall['median_experiments']} experiments; "
        f"the grid baseline certified {overall['baseline_certified']} with median "
        f"{overall['baseline_median_experiments']}; speed-up {overall['speedup_experiments']}",
        flush=True,
    )
    summary = {
        "benchmark": "robust",
        **overall,
        "workers": workers,
        "seconds": round(time.perf_counter() - t0, 1),
        "target_median_experiments": TARGET_MEDIAN_EXPERIMENTS,
        "target_promise_held": "all certified",
        "families": {
            f: figures([r for r in rows if r["family"] == f], alphas) for f in families if counts[f]
        },
    }
    print(json.dumps(summary), flush=True)
    if overall["errors"]:
        sys.exit(1)


if __name__ == "__main__":
    main()
