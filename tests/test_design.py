"""Tests of toolkit.design: the response model, the node graph, the minimal node set, the design."""

from __future__ import annotations

import itertools
import json
import math
import re
import warnings
from pathlib import Path

import jsonschema
import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

import toolkit.design.graph as graph_module
from tests.conftest import corollary_2_1
from tests.toy import (
    PERIOD,
    bounds_from_table,
    exact_response,
    general_rows,
    reference_pulse,
    synthetic_response,
)
from toolkit.controller import SCHEMA_FILE, load_controller
from toolkit.design import design, recheck
from toolkit.design.graph import build_graph
from toolkit.design.model import ResponseModel
from toolkit.design.paths import bottleneck_by_count, flow_path, shortest_path, smallest_deadzone
from toolkit.errors import DataError, InfeasibleDesign, UsageError
from toolkit.response import as_response
from toolkit.schemas import RESPONSE_COLUMNS


def lhs_from_table(resp: pd.DataFrame, d, lo_col: str = "lower", hi_col: str = "upper") -> dict:
    """The left-hand side of (10) for every d with deadzone < |d| <= range, recomputed from the
    response table: the bounds of the pulse the runtime emits (plain Python), straight from the
    table's rows; each is held to the design's certificate on the way."""
    doc = d.table.to_dict()
    nodes = [(n["displacement"], n["torque"]) for n in doc["nodes"]]
    cert = d.certificate.set_index("displacement")
    out = {}
    for e in range(-doc["range"], doc["range"] + 1):
        if abs(e) <= d.deadzone:
            continue
        lo, hi = bounds_from_table(resp, reference_pulse(nodes, d.deadzone, e), lo_col, hi_col)
        out[e] = max(hi - e, e - lo) / abs(e)  # (|Δθmax − Δθctr| + |Δθctr − e|) / |e|
        assert out[e] == pytest.approx(cert.loc[e, "lhs"], rel=1e-9, abs=1e-12), e
    assert len(out) == 2 * (doc["range"] - d.deadzone)
    return out


def fewest(*args, **kwargs):
    """The minimal-node design (``objective="fewest"``), which these hand-checked cases pin."""
    return design(*args, objective="fewest", **kwargs)


@pytest.fixture(scope="module")
def toy() -> pd.DataFrame:
    return synthetic_response()


@pytest.fixture(scope="module")
def toy_design(toy: pd.DataFrame):
    return design(toy, alpha=0.5, range=128)


# ---------------------------------------------------------------------------------------------
# Hand-checked cases
# ---------------------------------------------------------------------------------------------
def _hand_response() -> pd.DataFrame:
    # one duration (1 sample), exact displacements 2, 4, 8, 16 for A = 1, 2, 3, 4 N·m (mirrored)
    pos = {1.0: (2, 2), 2.0: (4, 4), 3.0: (8, 8), 4.0: (16, 16)}
    neg = {-a: (-hi, -lo) for a, (lo, hi) in pos.items()}
    return exact_response({1: {**pos, **neg}})


def test_hand_checked_minimal_chain_and_margin() -> None:
    # Linear interpolation between measured amplitudes. Chains of two nodes per side:
    # 0 -> 2 -> 16 (worst 0.39), 0 -> 4 -> 16 (worst 0.2 at d = 10: w = 1/2, A = 3, moves 8),
    # 0 -> 8 -> 16 (worst 0.25); 0 -> 16 alone fails at d = 1 (A = 0.25 moves 0.5: 0.5).
    d = fewest(_hand_response(), alpha=0.5, range=16, deadzone=0, statistics="raw")
    assert list(d.nodes["displacement"]) == [-16, -4, 0, 4, 16]
    assert list(d.nodes["amplitude"]) == [-4.0, -2.0, 0.0, 2.0, 4.0]
    cert = d.certificate.set_index("displacement")
    assert cert.loc[10, "lhs"] == pytest.approx(0.2, abs=1e-12)
    assert cert.loc[10, "amplitude"] == 3.0
    assert cert.loc[-10, "lhs"] == pytest.approx(0.2, abs=1e-12)
    assert d.worst == pytest.approx(0.2, abs=1e-12)
    assert cert.loc[4, "lhs"] == 0.0 and cert.loc[4, "evidence"] == "rect:A=2:tau=0.001"
    assert math.isnan(cert.loc[0, "lhs"])
    assert d.paths[1].count == 2 and d.paths[1].bottleneck == pytest.approx(0.2)
    # without the margin tie-break: the first minimal chain (lowest node index: 0 -> 2 -> 16)
    first = fewest(
        _hand_response(), alpha=0.5, range=16, deadzone=0, statistics="raw", tie_break="none"
    )
    assert list(first.nodes["displacement"]) == [-16, -2, 0, 2, 16]
    # at alpha 0.2 (strict inequality) 0 -> 4 -> 16 fails: three nodes a side, all exact
    tight = fewest(_hand_response(), alpha=0.2, range=16, deadzone=0, statistics="raw")
    assert list(tight.nodes["displacement"]) == [-16, -8, -4, 0, 4, 8, 16]
    assert tight.worst == 0.0
    assert tight.max_pulses == corollary_2_1(0.2, 0, 16) == 2  # (ln 1 − ln 16) / ln 0.2 = 1.72


def test_an_excluded_shape_is_no_node_but_still_evidence_between_its_neighbours() -> None:
    # A = 3 (moves 8) may not be a node: the chain 0 -> 4 -> 16 still bounds d = 10 by it (its
    # blend of 2 and 4 N·m is A = 3 exactly); at alpha 0.2 the chain that needed it as a node is
    # gone, and the design moves its deadzone out rather than trust a line across A = 3.
    out = ["rect:A=3:tau=0.001", "rect:A=-3:tau=0.001"]
    d = fewest(_hand_response(), alpha=0.5, range=16, deadzone=0, statistics="raw",
               exclude_nodes=out)  # fmt: skip
    assert list(d.nodes["displacement"]) == [-16, -4, 0, 4, 16]
    cert = d.certificate.set_index("displacement")
    assert cert.loc[10, "evidence"] == "rect:A=3:tau=0.001" and cert.loc[10, "lhs"] == 0.2
    assert d.table.provenance["options"]["exclude_nodes"] == sorted(out)
    with pytest.raises(InfeasibleDesign):
        fewest(_hand_response(), alpha=0.2, range=16, deadzone=0, statistics="raw",
               exclude_nodes=out)  # fmt: skip
    tight = fewest(_hand_response(), alpha=0.2, range=16, statistics="raw", exclude_nodes=out)
    assert tight.deadzone == 10 and 8 not in set(tight.nodes["displacement"].abs())
    plain = design(_hand_response(), alpha=0.5, range=16).table
    assert "exclude_nodes" not in plain.provenance["options"]


def test_hand_checked_hull_and_deadzone() -> None:
    # The hull of the two measured neighbours. 0 -> 4: d = 1 has A = 0.5 in [0, 2]: 1.0 (fails),
    # d = 3 has A = 1.5 in [2, 4]: 1/3. 4 -> 16: d = 9 has A = 2.83 in [4, 8]: 5/9 (fails),
    # d = 10 has A = 3 exactly: 0.2, d = 11..15 lie in [8, 16]: at most 5/11. 4 -> 8 fails at
    # d = 5 (3/5), 8 -> 16 at d = 10 (6/10), 0 -> 16 at d = 11 (7/11): the smallest deadzone is 9.
    d = fewest(_hand_response(), alpha=0.5, range=16, statistics="raw", between="hull")
    assert d.deadzone == 9
    assert list(d.nodes["displacement"]) == [-16, -4, 0, 4, 16]
    cert = d.certificate.set_index("displacement")
    assert cert.loc[11, "lhs"] == pytest.approx(5 / 11)
    assert cert.loc[10, "lhs"] == pytest.approx(0.2)
    with pytest.raises(InfeasibleDesign):
        fewest(_hand_response(), alpha=0.5, range=16, deadzone=8, statistics="raw", between="hull")
    # beyond the last node its pulse alone: range 20, node 16 serves 17..20 with (e − 16)/e
    pos = {1.0: (2, 2), 2.0: (4, 4), 3.0: (8, 8), 4.0: (16, 16), 5.0: (20, 20)}
    far = exact_response({1: {**pos, **{-a: (-hi, -lo) for a, (lo, hi) in pos.items()}}})
    d20 = fewest(
        far,
        alpha=0.5,
        range=20,
        deadzone=0,
        statistics="raw",
        durations=[PERIOD],
        max_amplitude=4.0,
    )
    cert = d20.certificate.set_index("displacement")
    assert d20.nodes["displacement"].max() == 16
    assert cert.loc[20, "lhs"] == pytest.approx(4 / 20)
    assert cert.loc[20, "amplitude"] == 4.0


# ---------------------------------------------------------------------------------------------
# The dynamic programme against brute force and the flow model
# ---------------------------------------------------------------------------------------------
def _random_response(seed: int) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    points: dict[int, dict[float, tuple[float, float]]] = {}
    for n in (1, 3):
        table = {}
        for sign in (1.0, -1.0):
            amps = np.sort(rng.choice(np.arange(1, 15), size=7, replace=False)).astype(float)
            disp = np.cumsum(rng.uniform(0.5, 7.0, amps.size))
            for a, c in zip(amps, disp, strict=True):
                half = rng.uniform(0.05, 0.3) * c + rng.uniform(0, 0.8)
                table[sign * a] = (sign * c - half, sign * c + half)
        points[n] = table
    return exact_response(points)


def _brute_force(graph, deadzone: int) -> tuple[int, float, float] | None:
    """Every chain of nodes (in |displacement| order), checked edge by edge."""
    w = graph.weights(deadzone)
    best_w: dict[tuple[int, int], float] = {}
    for e in range(graph.src.size):
        key = (int(graph.src[e]), int(graph.dst[e]))
        best_w[key] = min(best_w.get(key, np.inf), float(w[e]))
    nodes = range(1, graph.size)
    best = None
    for k in range(0, graph.size):
        for subset in itertools.combinations(nodes, k):
            chain = (0, *subset, graph.sink)
            ws = [best_w.get((a, b), np.inf) for a, b in itertools.pairwise(chain)]
            if all(x < graph.alpha for x in ws):
                val = (k, max(ws), sum(ws))
                if best is None or val < best:
                    best = val
        if best is not None:
            return best
    return None


@pytest.mark.parametrize(
    "seed, alpha", [(0, 0.6), (1, 0.45), (2, 0.6), (3, 0.45), (4, 0.6), (5, 0.5)]
)
def test_dynamic_programme_equals_brute_force_and_flow_model(seed: int, alpha: float) -> None:
    model = ResponseModel(as_response(_random_response(seed)), statistics="raw")
    reach = min(model.reach.values())
    rng = int(min(reach, 40))
    for sign in (1, -1):
        g = build_graph(model, sign, alpha=alpha, range=rng)
        assert g.size <= 15
        for dz in (0, 2, 5):
            path = shortest_path(g, dz)
            brute = _brute_force(g, dz)
            if brute is None:
                assert path is None
                continue
            assert path is not None
            assert path.count == brute[0]
            assert path.bottleneck == pytest.approx(brute[1], abs=1e-12)
            assert path.total == pytest.approx(brute[2], abs=1e-9)
        dz = smallest_deadzone(g)
        if dz is None:
            continue
        assert shortest_path(g, dz) is not None
        assert dz == 0 or shortest_path(g, dz - 1) is None
        # the flow model (Clarabel LP, integral polytope): same count; with the bottleneck as
        # threshold, the same count + eps * sum; below it, no chain of that count
        path = shortest_path(g, dz)
        eps = 1.0 / (g.size + 2)
        lp = flow_path(g, dz)
        assert lp is not None and math.floor(lp[0] + 1e-6) == path.count
        at = flow_path(g, dz, threshold=path.bottleneck)
        assert at is not None
        assert at[0] == pytest.approx(path.count + eps * path.total, abs=1e-6)
        w = g.weights(dz)
        lower = w[w < path.bottleneck]
        if lower.size:
            below = flow_path(g, dz, threshold=float(lower.max()))
            assert below is None or math.floor(below[0] + 1e-6) > path.count


def _brute_force_by_count(graph, deadzone: int, max_count: int) -> list[float]:
    """Smallest bottleneck over chains of at most c nodes, every chain enumerated."""
    w = graph.weights(deadzone)
    best_w: dict[tuple[int, int], float] = {}
    for e in range(graph.src.size):
        if w[e] < graph.alpha:
            key = (int(graph.src[e]), int(graph.dst[e]))
            best_w[key] = min(best_w.get(key, np.inf), float(w[e]))
    out = [np.inf] * (max_count + 1)
    for k in range(max_count + 1):
        for subset in itertools.combinations(range(1, graph.size), k):
            chain = (0, *subset, graph.sink)
            ws = [best_w.get(p, np.inf) for p in itertools.pairwise(chain)]
            out[k] = min(out[k], max(ws))
    return list(np.minimum.accumulate(out))


@pytest.mark.parametrize("seed", [1, 3, 5])
def test_node_budget_programme_equals_brute_force(seed: int) -> None:
    model = ResponseModel(as_response(_random_response(seed)), statistics="raw")
    rng = int(min(min(model.reach.values()), 40))
    for sign in (1, -1):
        g = build_graph(model, sign, alpha=0.5, range=rng)
        for dz in (1, 4):
            got = bottleneck_by_count(g, dz, 5)
            want = _brute_force_by_count(g, dz, 5)
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
            path = shortest_path(g, dz)
            if path is not None:
                assert got[path.count] == pytest.approx(path.bottleneck)
                assert np.isinf(got[path.count - 1])


def test_design_with_a_node_budget(toy: pd.DataFrame) -> None:
    minimal = fewest(toy, alpha=0.5, range=128, deadzone=4)
    roomy = fewest(toy, alpha=0.5, range=128, deadzone=4, max_nodes=len(minimal.nodes) + 4)
    assert len(minimal.nodes) < len(roomy.nodes) <= len(minimal.nodes) + 4
    assert roomy.worst < minimal.worst
    same = fewest(toy, alpha=0.5, range=128, deadzone=4, max_nodes=len(minimal.nodes))
    assert same.worst == pytest.approx(minimal.worst) and len(same.nodes) == len(minimal.nodes)
    assert roomy.table.provenance["options"]["max_nodes"] == len(minimal.nodes) + 4
    with pytest.raises(InfeasibleDesign, match=f"the fewest is {len(minimal.nodes)}"):
        fewest(toy, alpha=0.5, range=128, deadzone=4, max_nodes=len(minimal.nodes) - 1)
    with pytest.raises(UsageError, match="max_nodes"):
        fewest(toy, alpha=0.5, range=128, max_nodes=2)
    # with deadzone auto: the smallest deadzone at which the budget suffices
    auto = fewest(toy, alpha=0.5, range=128)
    tight = fewest(toy, alpha=0.5, range=128, max_nodes=5)
    assert len(tight.nodes) <= 5 and tight.deadzone >= auto.deadzone
    if tight.deadzone > 0:
        with pytest.raises(InfeasibleDesign):
            fewest(toy, alpha=0.5, range=128, max_nodes=5, deadzone=tight.deadzone - 1)


def test_flow_model_as_milp_with_highs() -> None:
    model = ResponseModel(as_response(_random_response(7)), statistics="raw")
    g = build_graph(model, 1, alpha=0.6, range=int(min(min(model.reach.values()), 40)))
    dz = smallest_deadzone(g)
    assert dz is not None
    path = shortest_path(g, dz)
    at = flow_path(g, dz, solver="HIGHS", integer=True, threshold=path.bottleneck)
    assert at is not None
    assert at[0] == pytest.approx(path.count + path.total / (g.size + 2), abs=1e-7)
    assert set(np.flatnonzero(at[1] > 0.5)) == set(path.edges)


# ---------------------------------------------------------------------------------------------
# The realistic synthetic campaign
# ---------------------------------------------------------------------------------------------
def test_independent_recomputation_of_condition_10(toy: pd.DataFrame, tmp_path: Path) -> None:
    d = design(toy, alpha=0.5, range=128)
    path = tmp_path / "controller.json"
    d.write(path)
    doc = json.loads(path.read_text())
    nodes = [(n["displacement"], n["torque"]) for n in doc["nodes"]]
    dz, alpha = doc["deadzone"], doc["alpha"]
    lhs = doc["certificate"]["lhs"]
    checked = 0
    for i, e in enumerate(range(-doc["range"], doc["range"] + 1)):
        if abs(e) <= dz:
            assert lhs[i] is None
            continue
        lo, hi = bounds_from_table(toy, reference_pulse(nodes, dz, e), "lower", "upper")
        scatter, centre = (hi - lo) / 2, (hi + lo) / 2
        value = (scatter + abs(centre - e)) / abs(e)  # condition (10)
        assert value < alpha, e
        assert value == pytest.approx(lhs[i], rel=1e-9, abs=1e-12)
        checked += 1
    assert checked == 2 * (doc["range"] - dz)


def test_realistic_design_figures(toy: pd.DataFrame) -> None:
    # Speed is shown in benchmarks/bench_design.py, not here.
    d = design(toy, alpha=0.5, range=128)
    assert d.candidates >= 1000
    assert d.deadzone <= 4 and d.max_pulses <= 6 + 1 and len(d.nodes) <= 11
    assert d.max_pulses == corollary_2_1(0.5, d.deadzone, 128)
    assert d.statistics == "inflated"
    assert 0 in set(d.nodes["displacement"])
    text = d.table_text()
    assert text.splitlines()[0].startswith("Node") and "τ [ms]" in text
    for disp in d.nodes["displacement"]:
        assert str(int(disp)) in text.splitlines()[1]
    frame = d.to_frame()
    assert list(frame.columns) == ["node", "displacement", "amplitude", "duration"]


def test_deadzone_auto_is_the_smallest(toy: pd.DataFrame) -> None:
    d = fewest(toy, alpha=0.5, range=128, statistics="raw")
    assert d.deadzone >= 1
    with pytest.raises(InfeasibleDesign) as err:
        fewest(toy, alpha=0.5, range=128, statistics="raw", deadzone=d.deadzone - 1)
    assert err.value.exit_code == 1
    assert err.value.diagnosis.deadzone_min == d.deadzone
    fixed = fewest(toy, alpha=0.5, range=128, statistics="raw", deadzone=str(d.deadzone + 3))
    assert fixed.deadzone == d.deadzone + 3 and len(fixed.nodes) <= len(d.nodes)


def test_infeasible_design_is_diagnosed(toy: pd.DataFrame) -> None:
    with pytest.raises(InfeasibleDesign) as err:
        fewest(toy, alpha=0.1, range=128, deadzone=3)
    diag = err.value.diagnosis
    assert diag.gaps, "the displacement intervals no segment serves"
    for gap in diag.gaps:
        assert gap.first <= gap.last and 3 < min(abs(gap.first), abs(gap.last))
        assert gap.alpha_needed >= 0.1
    assert all(a > 0.1 for a in diag.alpha_min.values())
    text = str(err.value)
    assert "alpha" in text and "what would help" in text and "toolkit plan" in text
    # a design exists just above the smallest alpha reported
    a_min = max(diag.alpha_min.values())
    alpha = min(a_min * 1.001 + 1e-9, 0.99)
    near = fewest(toy, alpha=alpha, range=128, deadzone=3)
    worst = max(lhs_from_table(toy, near).values())
    assert near.deadzone == 3 and near.worst == pytest.approx(worst, rel=1e-9)
    # a_min is the smallest alpha with a design: this one's worst lies between the two
    assert a_min <= worst < alpha


def test_infeasible_with_inflated_bounds_suggests_more_repeats() -> None:
    # scatter small in raw terms but inflated hard: raw designs exist where inflated ones do not
    resp = synthetic_response(reps=10, seed=2, durations_ms=[1, 2, 3])
    resp["lower"] = resp["centre"] - 3.0 * (resp["centre"] - resp["min"]) - 2
    resp["upper"] = resp["centre"] + 3.0 * (resp["max"] - resp["centre"]) + 2
    raw = design(resp, alpha=0.5, range=60, statistics="raw")
    with pytest.raises(InfeasibleDesign) as err:
        design(resp, alpha=0.5, range=60, deadzone=raw.deadzone)
    assert any(h.startswith("more repeats") for h in err.value.diagnosis.hints)


def test_fitted_statistics_with_an_amplitude_step() -> None:
    resp = synthetic_response(amplitudes=np.arange(-20.0, 20.5, 1.0), seed=4)
    # monotone envelopes of the samples, as the ingest fits would be: displacement falls with
    # amplitude (positive torque, negative counts), so the tightest non-increasing envelopes are
    # running extremes from the left (lower) and from the right (upper)
    for _, group in resp.groupby("duration"):
        g = group.sort_values("amplitude")
        resp.loc[g.index, "fit_lower"] = np.minimum.accumulate(g["lower"].to_numpy())
        resp.loc[g.index, "fit_upper"] = np.maximum.accumulate(g["upper"].to_numpy()[::-1])[::-1]
    coarse = design(resp, alpha=0.5, range=128, statistics="fitted")
    fine = design(resp, alpha=0.5, range=128, statistics="fitted", amplitude_step=0.25)
    assert fine.candidates > 3 * coarse.candidates
    assert (fine.deadzone, len(fine.nodes)) <= (coarse.deadzone, len(coarse.nodes))
    assert fine.table.statistics == "fitted"
    with pytest.raises(UsageError, match="fitted"):
        design(resp, alpha=0.5, range=128, statistics="raw", amplitude_step=0.25)
    # a step too fine to search (0.01 N·m ran out of memory) is refused before anything is built,
    # naming the smallest step that fits (to three digits), and that step is accepted
    with pytest.raises(UsageError, match=r"than the 1000 a duration may have") as err:
        design(resp, alpha=0.5, range=128, statistics="fitted", amplitude_step=1e-9)
    hinted = float(re.search(r"at least ([0-9.e-]+) N·m fits every duration", str(err.value))[1])
    design(resp, alpha=0.5, range=128, statistics="fitted", amplitude_step=hinted)
    finer = float(f"{hinted * 0.99:.3g}")
    with pytest.raises(UsageError, match="than the 1000"):
        design(resp, alpha=0.5, range=128, statistics="fitted", amplitude_step=finer)


def test_durations_and_max_amplitude_restrict_the_nodes(toy: pd.DataFrame) -> None:
    d = design(toy, alpha=0.5, range=100, durations=[0.003, 0.005], max_amplitude=18)
    nz = d.nodes[d.nodes["displacement"] != 0]
    assert set(np.round(nz["duration"], 9)) <= {0.003, 0.005}
    assert (nz["amplitude"].abs() <= 18).all()
    with pytest.raises(UsageError, match="not a measured pulse duration"):
        design(toy, alpha=0.5, range=100, durations=[0.0115])


def cross_response() -> pd.DataFrame:
    """Exact displacements: 1-sample pulses A = 1, 2 move 2, 4; 2-sample pulses stick up to 1.5
    N·m and A = 3, 4 move 10, 20 (mirrored for negative torque). Same-duration chains need a
    deadzone of 6 (the 2-sample blend 0 -> 10 moves 4 for d = 7: 3/7)."""
    one = {1.0: (2, 2), 2.0: (4, 4)}
    two = {1.5: (0, 0), 3.0: (10, 10), 4.0: (20, 20)}
    mirror = lambda t: {**t, **{-a: (-hi, -lo) for a, (lo, hi) in t.items()}}  # noqa: E731
    return exact_response({1: mirror(one), 2: mirror(two)})


def test_cross_duration_blends_need_measured_evidence() -> None:
    resp = cross_response()
    base = design(resp, alpha=0.5, range=20, statistics="raw")
    assert base.deadzone == 6
    assert list(base.nodes["displacement"]) == [-20, -10, 0, 10, 20]
    # the blends the runtime emits between node 4 (A = 2, 1 ms) and node 10 (A = 3, 2 ms)
    nodes = [(-10, [-3.0, -3.0]), (-4, [-2.0]), (0, []), (4, [2.0]), (10, [3.0, 3.0])]
    pulses = {d: reference_pulse(nodes, 0, d) for d in [*range(-9, -4), *range(5, 10)]}
    assert all(len(set(p)) == 2 for p in pulses.values()), "two-level pulses"
    measured = pd.concat([resp, general_rows(pulses)], ignore_index=True)
    d = design(measured, alpha=0.5, range=20, statistics="raw")
    assert d.deadzone == 0
    assert {-10, -4, 4, 10} <= set(d.nodes["displacement"])
    cert = d.certificate.set_index("displacement")
    for e in [*range(-9, -4), *range(5, 10)]:
        assert cert.loc[e, "evidence"] == f"torque:d={e}"
        assert math.isnan(cert.loc[e, "amplitude"]) and cert.loc[e, "duration"] == 2 * PERIOD
        assert cert.loc[e, "lhs"] == pytest.approx(1 / abs(e))  # raw: min, max = d -+ 1
    # one blend missing: that segment is left out, and the deadzone is back to 6
    partial = pd.concat([resp, general_rows({k: v for k, v in pulses.items() if k != 7})])
    assert design(partial, alpha=0.5, range=20, statistics="raw").deadzone == 6
    # a measured pulse that differs from the emitted one by more than the tolerance is no evidence
    off = {k: [t + (2e-4 if k == 7 else 0.0) for t in v] for k, v in pulses.items()}
    shifted = pd.concat([resp, general_rows(off)], ignore_index=True)
    assert design(shifted, alpha=0.5, range=20, statistics="raw").deadzone == 6
    assert (
        design(shifted, alpha=0.5, range=20, statistics="raw", blend_tolerance=1e-3).deadzone == 0
    )


# ---------------------------------------------------------------------------------------------
# The artefact
# ---------------------------------------------------------------------------------------------
def test_controller_json_validates_and_is_deterministic(toy: pd.DataFrame, tmp_path: Path) -> None:
    a = design(toy, alpha=0.5, range=128)
    b = design(toy.copy(), alpha=0.5, range=128)
    pa_, pb_ = tmp_path / "a.json", tmp_path / "b.json"
    a.write(pa_)
    b.write(pb_)
    assert pa_.read_bytes() == pb_.read_bytes()
    assert a.to_json() == pa_.read_text()
    doc = json.loads(pa_.read_text())
    jsonschema.validate(doc, json.loads(SCHEMA_FILE.read_text()))
    assert "time" not in pa_.read_text().lower().replace("settling_time", "")
    assert doc["provenance"]["options"]["deadzone"] == "auto"
    assert len(doc["provenance"]["input_sha256"]) == 64
    assert doc["pulse_period"] == 0.08  # settling 0.04 + 4 x 10 ms, rounded up to 0.01 s
    assert doc["pulse_period_rule"]["source"] == "settling_time"
    table = load_controller(pa_)
    assert table.deadzone == a.deadzone and len(table.torques) == len(a.nodes)
    # floats round-trip: torque samples are float32 values
    for node in doc["nodes"]:
        assert all(float(np.float32(t)) == t for t in node["torque"])


def test_file_input_hash_and_metadata(toy: pd.DataFrame, tmp_path: Path) -> None:
    table = pa.Table.from_pandas(toy, preserve_index=False)
    meta = {"bounds": {"coverage": 0.9, "confidence": 0.9, "rule": "..."}, "warnings": ["w"]}
    table = table.replace_schema_metadata({"toolkit.response": json.dumps(meta)})
    path = tmp_path / "response.parquet"
    pq.write_table(table, path)
    d = design(path, alpha=0.5, range=128, pulse_period=0.1)
    prov = d.table.provenance
    from toolkit.io import content_sha256

    # the response's content: the same written in other row groups, and given in memory
    assert prov["input_sha256"] == content_sha256(table)
    other = tmp_path / "other.parquet"
    pq.write_table(table, other, row_group_size=3, compression="snappy")
    assert (
        design(other, alpha=0.5, range=128, pulse_period=0.1).table.provenance["input_sha256"]
        == prov["input_sha256"]
    )
    assert prov["input"] == "response.parquet"
    assert prov["response_metadata"] == {"bounds": {"coverage": 0.9, "confidence": 0.9}}
    assert d.table.pulse_period == 0.1


def test_plot_and_save_plot(toy, toy_design, tmp_path: Path) -> None:
    ax = toy_design.plot()
    assert ax.get_xlabel().startswith("desired displacement")
    # the margin curve shows (10) as recomputed from the response table, one line per side
    lhs = lhs_from_table(toy, toy_design)
    negative, positive = ax.lines[:2]
    for line, side in ((negative, range(-128, 0)), (positive, range(1, 129))):
        np.testing.assert_array_equal(line.get_xdata(), list(side))
        expected = [lhs.get(d, math.nan) for d in side]
        np.testing.assert_allclose(line.get_ydata(), expected, rtol=1e-9, equal_nan=True)
    at = max(lhs, key=lambda e: (lhs[e], e))  # the worst d (the larger d of a tie)
    (marker,) = [line for line in ax.lines if line.get_marker() == "x"]
    np.testing.assert_allclose(marker.get_xydata(), [[at, lhs[at]]], rtol=1e-9)
    assert lhs[at] < 0.5
    out = tmp_path / "margin.png"
    toy_design.save_plot(out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# ---------------------------------------------------------------------------------------------
# Bad input
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"alpha": 0.0}, "alpha"),
        ({"alpha": 1.0}, "alpha"),
        ({"alpha": float("nan")}, "alpha"),
        ({"alpha": "half"}, "alpha"),
        ({"range": -5}, "range"),
        ({"range": 12.5}, "range"),
        ({"deadzone": -1}, "deadzone"),
        ({"deadzone": 1.5}, "deadzone"),
        ({"deadzone": 128}, "deadzone"),
        ({"deadzone": "1.5"}, "deadzone"),
        ({"deadzone": "some"}, "deadzone"),
        ({"statistics": "median"}, "statistics"),
        ({"tie_break": "random"}, "tie_break"),
        ({"between": "spline"}, "between"),
        ({"max_amplitude": -1.0}, "max_amplitude"),
        ({"pulse_period": 0.0}, "pulse_period"),
    ],
)
def test_bad_options_are_usage_errors(toy: pd.DataFrame, kwargs: dict, match: str) -> None:
    args = {"alpha": 0.5, "range": 128} | kwargs
    with pytest.raises(UsageError, match=match) as err:
        design(toy, **args)
    assert err.value.exit_code == 2


def test_bad_response_tables_are_data_errors(toy: pd.DataFrame, tmp_path: Path) -> None:
    with pytest.raises(DataError, match="scatter"):
        design(toy.drop(columns=["scatter"]), alpha=0.5, range=128)
    bad = toy.copy()
    bad.loc[5, "lower"] = np.nan
    with pytest.raises(DataError) as err:
        design(bad, alpha=0.5, range=128)
    assert err.value.column == "lower" and err.value.row == 5
    empty = toy.copy()
    empty["lower"] = np.nan
    with pytest.raises(UsageError, match="statistics='raw'"):
        design(empty, alpha=0.5, range=128)
    frac = toy.copy()
    frac.loc[3, "duration"] = 0.0015
    with pytest.raises(DataError, match="multiple of the sample period"):
        design(frac, alpha=0.5, range=128)
    text = tmp_path / "response.parquet"
    text.write_text("not parquet")
    with pytest.raises(DataError, match="not a Parquet file"):
        design(text, alpha=0.5, range=128)
    no_settle = toy.copy()
    no_settle["settling_time"] = np.nan
    with pytest.raises(UsageError, match="pulse_period"):
        design(no_settle, alpha=0.5, range=128)
    assert {c.name for c in RESPONSE_COLUMNS} <= set(toy.columns)


def test_with_the_ingest_stage(tmp_path: Path) -> None:
    """The response table of the real ingest stage on a toy campaign designs cleanly."""
    from tests.conftest import synthetic_experiments
    from toolkit.ingest import ingest

    path = tmp_path / "experiments.parquet"
    pq.write_table(synthetic_experiments(), path)
    resp = tmp_path / "response.parquet"
    ingest(path).write(resp)
    frame = pd.read_parquet(resp)
    columns = {"inflated": ("lower", "upper"), "raw": ("min", "max")}
    columns["fitted"] = ("fit_lower", "fit_upper")
    for statistics, (lo, hi) in columns.items():
        d = design(
            resp,
            alpha=0.5,
            range=128,
            statistics=statistics,
            pulse_period=0.1,
            allow_few_repeats=True,  # the conftest campaign pools 12 to 15 experiments a shape
        )
        worst = max(lhs_from_table(frame, d, lo, hi).values())
        assert d.worst == pytest.approx(worst, rel=1e-9)
        assert worst < 0.5 and d.deadzone <= 4


# ---------------------------------------------------------------------------------------------
# The reserve objective (the default)
# ---------------------------------------------------------------------------------------------
def test_reserve_objective_keeps_its_reserve_and_its_deadzone_is_the_smallest(toy) -> None:
    d = design(toy, alpha=0.5, range=128)
    o = d.table.certificate["objective"]
    assert o == {
        "name": "reserve",
        "reserve": 0.1,
        "design_alpha": pytest.approx(0.45),
        "max_nodes": 32,
        "ends": o["ends"],
    }
    assert len(d.nodes) <= 32
    again = recheck(d.table, d.model)  # the emitted pulses, looked up afresh
    assert np.nanmax(again["lhs"]) < 0.45
    # one count less of deadzone has no design at 0.45 within 32 nodes
    with pytest.raises(InfeasibleDesign):
        design(toy, alpha=0.5, range=128, deadzone=d.deadzone - 1)
    # the reserve costs deadzone, never margin: against the fewest nodes at the same deadzone
    minimal = fewest(toy, alpha=0.5, range=128, deadzone=d.deadzone)
    assert d.worst <= minimal.worst
    assert "reserve objective: designed at alpha 0.45" in d.summary()


def test_reserve_objective_covers_the_range_ends_with_nodes(toy) -> None:
    d = design(toy, alpha=0.5, range=100)
    reach = d.model.cand_displacement
    assert reach.max() >= 100 and reach.min() <= -100  # the candidates reach both ends
    assert d.table.certificate["objective"]["ends"] == "nodes"
    disp = d.nodes["displacement"]
    assert disp.max() >= 100 and disp.min() <= -100
    minimal = fewest(toy, alpha=0.5, range=100)
    assert min(disp.max(), -disp.min()) >= min(
        minimal.nodes["displacement"].max(), -minimal.nodes["displacement"].min()
    )


def test_a_larger_reserve_gives_more_margin(toy) -> None:
    small = design(toy, alpha=0.5, range=128, reserve=0.0, deadzone=8)
    large = design(toy, alpha=0.5, range=128, reserve=0.3, deadzone=8)
    for d, design_alpha in ((small, 0.5), (large, 0.5 * (1 - 0.3))):
        worst = max(lhs_from_table(toy, d).values())
        assert d.worst == pytest.approx(worst, rel=1e-9)
        assert worst < design_alpha
    assert large.worst <= small.worst


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"objective": "fewest", "reserve": 0.1}, "reserve belongs"),
        ({"reserve": 1.0}, "reserve"),
        ({"reserve": -0.1}, "reserve"),
        ({"objective": "smallest"}, "objective"),
    ],
)
def test_bad_objective_options_are_usage_errors(toy, kwargs, match) -> None:
    with pytest.raises(UsageError, match=match):
        design(toy, alpha=0.5, range=128, **kwargs)


def test_a_range_beyond_the_rigs_reach_has_no_design(toy) -> None:
    """Not a usage error: the rig does not reach it (exit 1), and the message says what would."""
    with pytest.raises(InfeasibleDesign, match="beyond what any measured pulse reaches") as err:
        design(toy, alpha=0.5, range=400)
    assert err.value.exit_code == 1 and "a range of at most" in str(err.value)


def test_a_node_pulse_longer_than_the_pulse_period_is_refused(toy, toy_design) -> None:
    longest = float(toy_design.nodes["duration"].max())
    with pytest.raises(UsageError, match="does not fit in the pulse period"):
        design(toy, alpha=0.5, range=128, pulse_period=longest / 2)
    unsettled = toy.assign(settling_time=np.nan)  # no settling time to hold the period against
    assert design(unsettled, alpha=0.5, range=128, pulse_period=longest).table.pulse_period == (
        longest
    )


def test_a_pulse_period_shorter_than_the_settling_time_is_refused(toy, toy_design) -> None:
    """Issue 26: a pulse period given was never held against the settling times; shorter, the
    next pulse starts while the joint still moves, outside the model of (10)."""
    derived = toy_design.table.to_dict()["pulse_period_rule"]
    settle = derived["longest_settling_time"]
    assert derived["source"] == "settling_time" and toy_design.table.pulse_period >= settle
    with pytest.raises(UsageError) as err:
        design(toy, alpha=0.5, range=128, pulse_period=settle * 0.9)
    assert str(err.value) == (
        f"--pulse-period {settle * 0.9:g} s is shorter than the longest settling time of the "
        f"pulses the design emits, {settle:g} s: the next pulse would start before the joint is "
        "at rest, outside the model of condition (10) (every pulse from rest); give "
        f"--pulse-period {settle:g} or more, or leave it out ({toy_design.table.pulse_period:g} "
        "s: the longest settling time rounded up to 0.01 s)"
    )
    given = design(toy, alpha=0.5, range=128, pulse_period=settle)
    assert given.table.to_dict()["pulse_period_rule"] == {
        "source": "given",
        "longest_settling_time": settle,
        "step": None,
        "checked": True,
    }
    assert "warning" not in given.summary() and "warning" not in toy_design.summary()


def test_a_pulse_period_nothing_can_check_is_said_in_the_summary(toy) -> None:
    """Issue 26: --pulse-period 0.02 for a log without trajectories went without a word."""
    d = design(toy.assign(settling_time=np.nan), alpha=0.5, range=128, pulse_period=0.02)
    assert d.table.to_dict()["pulse_period_rule"] == {
        "source": "given",
        "longest_settling_time": None,
        "step": None,
        "checked": False,
    }
    assert d.summary().splitlines()[1:] == [
        "warning: pulse period 0.02 s given and not checked: the response table has no settling "
        "times (the log has no trajectories), so nothing shows the joint at rest before the next "
        "pulse; log the position records (trajectories) to check it"
    ]


def test_a_sample_period_that_makes_pulses_too_long_is_refused_before_any_search(toy) -> None:
    """Issue 26: ``--sample-period 1e-9`` made the 10 ms pulses 10**7 samples and the design
    ran past 120 s building them; refused now by the model, before the search."""
    with pytest.raises(UsageError) as err:
        ResponseModel(as_response(toy), sample_period=1e-9)
    assert str(err.value) == (
        "--sample-period 1e-09 s makes the 0.01 s pulses 1e+07 samples long, beyond the 10000 "
        "samples a pulse may last (MAX_PULSE_SAMPLES): give the control sample period in seconds "
        "(the paper's: 0.001)"
    )
    with pytest.raises(UsageError, match=r"MAX_PULSE_SAMPLES"):
        design(toy, alpha=0.5, range=128, sample_period=1e-9)
    # at the limit: 10 ms at 1 µs is 10000 samples
    assert ResponseModel(as_response(toy), sample_period=1e-6).allowed_samples[-1] == 10_000
    # a table whose own sample period is absurd names the row of the longest pulse
    edited = toy.assign(sample_period=1e-9)
    with pytest.raises(DataError) as err:
        design(edited, alpha=0.5, range=128)
    first_10ms = int(np.flatnonzero(toy["duration"].to_numpy() == 0.01)[0])
    assert (err.value.column, err.value.row) == ("duration", first_10ms)
    assert err.value.message == (
        "duration 0.01 s is 1e+07 sample periods of 1e-09 s, beyond the 10000 samples a pulse "
        "may last (MAX_PULSE_SAMPLES)"
    )


def test_a_settling_time_beyond_any_pulse_period_is_a_data_error() -> None:
    """Found by fuzzing (fuzz/corpus/response/regress-settling-time-beyond-any-period.parquet):
    ceil(1e307 s / 0.01 s) overflowed (an OverflowError traceback from ``toolkit design``)."""
    frame = synthetic_response().assign(settling_time=1e307)
    with pytest.raises(DataError) as err:
        design(frame, alpha=0.5, range=128, objective="fewest")
    assert err.value.column == "settling_time"
    assert "settling time 1e+307 s is beyond any pulse period (a joint at rest after a pulse " in (
        str(err.value)
    )
    with pytest.raises(DataError, match="beyond any pulse period"):  # no period is long enough
        design(frame, alpha=0.5, range=128, objective="fewest", pulse_period=0.1)


def test_an_amplitude_beyond_the_tables_torque_bound_is_refused_by_row() -> None:
    """Found by fuzzing (fuzz/corpus/response/regress-amplitude-beyond-float32.parquet): 1.5e308
    N·m overflowed float32. The bound is now the controller table's, 2**126 N·m: a float32 value
    above it (1e38) would make a table its own schema refuses."""
    frame = synthetic_response()
    frame["amplitude"] = frame["amplitude"].astype(float)
    row = int(frame.index[frame["amplitude"] != 0][0])
    frame.loc[row, "amplitude"] = 1e38
    with pytest.raises(DataError) as err:
        design(frame, alpha=0.5, range=128, objective="fewest")
    assert (err.value.column, err.value.row) == ("amplitude", row)
    assert "amplitude 1e+38 N·m is beyond what a controller table holds (at most 2**126" in str(
        err.value
    )


def test_a_duration_of_no_whole_sample_count_is_refused_without_warnings() -> None:
    """Found by fuzzing (fuzz/corpus/response/regress-duration-beyond-any-sample-count.parquet):
    1e308 s / 1 ms overflowed, numpy's RuntimeWarnings on stderr beside the error line."""
    frame = synthetic_response()
    frame.loc[0, "duration"] = 1e308
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(DataError, match=r"duration 1e\+308 s is inf sample periods") as err:
            design(frame, alpha=0.5, range=128, objective="fewest")
    assert (err.value.column, err.value.row) == ("duration", 0)


# ---------------------------------------------------------------------------------------------
# Memory bounded by design (toolkit/design/graph.py: MAX_CHUNK_ELEMENTS, MAX_KEPT_ENTRIES)
# ---------------------------------------------------------------------------------------------
def _measured_cross() -> pd.DataFrame:
    """cross_response with the measured blends of its cross-duration segment (BLEND edges)."""
    nodes = [(-10, [-3.0, -3.0]), (-4, [-2.0]), (0, []), (4, [2.0]), (10, [3.0, 3.0])]
    pulses = {d: reference_pulse(nodes, 0, d) for d in [*range(-9, -4), *range(5, 10)]}
    return pd.concat([cross_response(), general_rows(pulses)], ignore_index=True)


def _graphs_and_designs(data: pd.DataFrame, rng: int, statistics: str) -> tuple[dict, list, dict]:
    """Both graphs, their weights at every deadzone 0..range + 1, and the design's document."""
    model = ResponseModel(as_response(data), statistics=statistics)
    graphs = {s: build_graph(model, s, alpha=0.45, range=rng) for s in (1, -1)}
    weights = [graphs[s].weights(dz) for s in (1, -1) for dz in range(rng + 2)]
    return (
        graphs,
        weights,
        design(data, alpha=0.5, range=rng, statistics=statistics).table.to_dict(),
    )


@pytest.mark.parametrize(
    ("data", "rng", "statistics"),
    [
        (
            synthetic_response(np.arange(-20.0, 20.5, 2.0), durations_ms=[2, 9]),
            128,
            "inflated",
        ),
        (_measured_cross(), 20, "raw"),
    ],
    ids=["rectangular", "measured-blends"],
)
def test_a_graph_in_chunks_is_the_graph_in_one(
    monkeypatch: pytest.MonkeyPatch, data: pd.DataFrame, rng: int, statistics: str
) -> None:
    """The chunks set the memory, never the result: with 61 entries of (10) evaluated at a time
    and blocks of several entries kept (a weight inside a block evaluated again), every segment,
    its kept maxima, its weight at every deadzone and the design are those of one chunk, bit for
    bit; and each weight is the masked maximum of its segment's entries, straight from them."""
    one, w_one, doc_one = _graphs_and_designs(data, rng, statistics)
    monkeypatch.setattr(graph_module, "MAX_CHUNK_ELEMENTS", 61)
    monkeypatch.setattr(graph_module, "MAX_KEPT_ENTRIES", 50)
    many, w_many, doc_many = _graphs_and_designs(data, rng, statistics)
    assert all(many[s].pair_block.max() > 1 for s in (1, -1))  # blocks of several entries
    assert all(one[s].pair_block.max() == 1 for s in (1, -1))
    for s in (1, -1):
        for name in ("src", "dst", "kind", "pair_count", "pair_max", "pair_required"):
            a, b = getattr(one[s], name), getattr(many[s], name)
            assert a.dtype == b.dtype and np.array_equal(a, b), name
        assert np.array_equal(one[s].required_deadzone(), many[s].required_deadzone())
    assert all(np.array_equal(a, b) for a, b in zip(w_one, w_many, strict=True))
    assert doc_one == doc_many
    for g in (one[1], many[-1]):
        reach = np.abs(np.concatenate([g.displacement, [g.range + 1]]))
        node = np.concatenate([g.node_lhs, [0.0]])
        entries = [g.entries(e) for e in range(g.src.size)]
        for dz in (0, 1, 3, 7, rng // 2):
            expect = [
                max(
                    float(np.max(np.where(v > dz, lhs, 0.0), initial=0.0)),
                    float(node[t]) if dz < reach[t] <= g.range else 0.0,
                )
                for (v, lhs), t in zip(entries, g.dst, strict=True)
            ]
            assert g.weights(dz).tolist() == expect, dz


def test_a_graph_of_millions_of_entries_holds_megabytes() -> None:
    """The rough rig's campaign ran out of memory: the graph held (10) for every (segment, d)
    at once, 16 bytes an entry and the temporaries beside, O(segments x range). Here 664
    candidates of three durations on a fine encoder (displacements to 3,200 counts, a range of
    2,000) make 37,000 segments and 20 million entries: the graphs and the search took 1.6 GiB
    before (tracemalloc; 110 MiB now), bounded by the chunks (about 25 arrays of
    MAX_CHUNK_ELEMENTS 8-byte elements), what each graph keeps (at most MAX_KEPT_ENTRIES block
    maxima) and its segments (about 60 bytes each)."""
    import tracemalloc

    resp = synthetic_response(np.arange(-20.0, 20.001, 0.125), durations_ms=[2, 5, 9])
    for column in ("centre", "min", "max", "scatter", "lower", "upper"):
        resp[column] = resp[column] * 10
    model = ResponseModel(as_response(resp))
    tracemalloc.start()
    try:
        graphs = {s: build_graph(model, s, alpha=0.45, range=2000) for s in (1, -1)}
        dz = max(smallest_deadzone(g) for g in graphs.values())
        chains = [shortest_path(g, dz) for g in graphs.values()]
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    entries = sum(int(g.pair_count.sum()) for g in graphs.values())
    segments = sum(g.src.size for g in graphs.values())
    assert entries > 20_000_000 and all(c is not None for c in chains)
    bound = (
        2 * (25 * 8 * graph_module.MAX_CHUNK_ELEMENTS + 8 * graph_module.MAX_KEPT_ENTRIES)
        + 100 * segments
    )
    assert peak < bound < 200 * 2**20, (peak, bound)


def test_a_graph_beyond_its_segment_limit_is_refused_before_it_is_built(
    monkeypatch: pytest.MonkeyPatch, toy: pd.DataFrame
) -> None:
    """Segments are pairs of candidates: past MAX_SEGMENTS the design says which and what would
    shrink them (exit 2), rather than a MemoryError traceback."""
    monkeypatch.setattr(graph_module, "MAX_SEGMENTS", 5_000)
    with pytest.raises(UsageError) as err:
        design(toy, alpha=0.5, range=128)
    text = str(err.value)
    assert "would have more than" in text and "beyond the 5000 it may have (MAX_SEGMENTS" in text
    assert "fewer durations (--durations)" in text and "--amplitude-step" in text


def _mirrored(side: dict[float, tuple[float, float]]) -> dict[float, tuple[float, float]]:
    """A sweep and its mirror image in the other direction."""
    return {**side, **{-a: (-hi, -lo) for a, (lo, hi) in side.items()}}


def test_the_step_an_amplitude_step_refusal_names_fits_every_duration() -> None:
    # 1 ms measured on 1 N·m steps, 2 ms on 0.05 N·m steps: the 2 ms sweep needs the wider step
    one = {a: (2.0 * a, 2.0 * a + 1) for a in np.arange(1.0, 20.5, 1.0)}
    two = {round(a, 2): (4.0 * a, 4.0 * a + 1) for a in np.arange(1.0, 20.01, 0.05)}
    data = as_response(exact_response({1: _mirrored(one), 2: _mirrored(two)}))
    with pytest.raises(UsageError, match="than the 1000 a duration may have") as err:
        ResponseModel(data, statistics="fitted", amplitude_step=1e-9)
    hinted = float(re.search(r"at least ([0-9.e-]+) N·m fits every duration", str(err.value))[1])
    assert ResponseModel(data, statistics="fitted", amplitude_step=hinted).n_candidates > 0
    with pytest.raises(UsageError, match="than the 1000"):
        ResponseModel(data, statistics="fitted", amplitude_step=float(f"{hinted * 0.99:.3g}"))
