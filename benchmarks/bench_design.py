"""Benchmark: the design over more than 1,000 candidate nodes against the same node selection as a
mixed-integer programme in cvxpy with HiGHS.

Ours: ``toolkit.design.design(..., objective="fewest")`` (the objective the MILP below states; the
default ``reserve`` objective is a budgeted bottleneck search of the same graph) end to end
(response table in memory -> candidates, (10) for every segment and integer d, smallest deadzone,
the exact dynamic programme, the certificate and its re-check through the reference runtime).
Baseline: what a user would write with a MILP solver: the same segment table (our vectorised graph,
timed here too), then one MILP per design with a binary per valid segment, flow conservation from
the zero node to the range in each direction and a bottleneck variable, minimising node count + 0.5
x the largest left-hand side of (10) (lexicographic, as the node count is an integer and the
bottleneck below 1). Same optimum asserted: node count and bottleneck. The response is the toy rig
of the tests (durations 1..10 ms, amplitudes −20..20 N·m in 0.25 steps, displacement ~ (|A| −
breakaway)^1.5 τ, scatter 12 % + 0.8).

Run: ``.venv/bin/python benchmarks/bench_design.py``. The last line is JSON.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from tests.toy import synthetic_response
from toolkit.design import design
from toolkit.design.graph import build_graph
from toolkit.design.model import ResponseModel
from toolkit.response import as_response

ALPHA, RANGE = 0.5, 128


def milp_selection(graphs: dict, deadzone: int) -> tuple[int, float, float]:
    """Both directions in one MILP (HiGHS): returns (node count, bottleneck, solve seconds)."""
    blocks = []
    for g in graphs.values():
        w = g.weights(deadzone)
        ids = np.flatnonzero(w < ALPHA)
        blocks.append((g, ids, w[ids]))
    n_edges = sum(ids.size for _, ids, _ in blocks)
    x = cp.Variable(n_edges, boolean=True)
    t = cp.Variable(nonneg=True)
    cons = []
    count = []
    weights = []
    offset = 0
    for g, ids, w in blocks:
        n_total = g.size + 1
        cols = np.arange(ids.size) + offset
        rows = np.concatenate([g.src[ids], g.dst[ids]])
        vals = np.concatenate([np.ones(ids.size), -np.ones(ids.size)])
        inc = sp.csr_matrix(
            (vals, (rows, np.concatenate([cols, cols]) - offset)), shape=(n_total, ids.size)
        )
        b = np.zeros(n_total)
        b[0], b[g.sink] = 1.0, -1.0
        cons.append(inc @ x[offset : offset + ids.size] == b)
        count.append((g.dst[ids] != g.sink).astype(float))
        weights.append(w)
        offset += ids.size
    cvec = np.concatenate(count)
    wvec = np.concatenate(weights)
    cons.append(t >= cp.multiply(wvec, x))
    prob = cp.Problem(cp.Minimize(cvec @ x + 0.5 * t), cons)
    start = time.perf_counter()
    # an exact optimum: HiGHS stops at a relative gap of 1e-4 by default
    prob.solve(solver="HIGHS", highs_options={"mip_rel_gap": 0.0, "mip_abs_gap": 0.0})
    solve = time.perf_counter() - start
    assert prob.status == "optimal", prob.status
    xv = np.asarray(x.value) > 0.5
    return round(float(cvec @ xv)), float(np.max(wvec[xv])), solve


def main() -> None:
    resp = synthetic_response()
    design(resp, alpha=ALPHA, range=RANGE, objective="fewest")  # warm-up (imports, caches)
    runs = []
    for _ in range(3):
        start = time.perf_counter()
        d = design(resp, alpha=ALPHA, range=RANGE, objective="fewest")
        runs.append(time.perf_counter() - start)
    seconds = min(runs)
    ours_count = sum(p.count for p in d.paths.values())
    ours_bottleneck = max(p.bottleneck for p in d.paths.values())

    start = time.perf_counter()
    model = ResponseModel(as_response(resp), statistics="inflated")
    graphs = {s: build_graph(model, s, alpha=ALPHA, range=RANGE) for s in (1, -1)}
    graph_seconds = time.perf_counter() - start
    start = time.perf_counter()
    count, bottleneck, solve = milp_selection(graphs, d.deadzone)
    milp_seconds = time.perf_counter() - start
    baseline = graph_seconds + milp_seconds
    assert count == ours_count, (count, ours_count)
    assert abs(bottleneck - ours_bottleneck) <= 1e-6, (bottleneck, ours_bottleneck)

    speedup = baseline / seconds
    print(d.table_text())
    print(d.summary())
    print(
        f"design: {seconds:.3f} s over {d.candidates} candidates and {d.segments} segments "
        f"(best of {len(runs)}); MILP baseline: {baseline:.3f} s (segment table "
        f"{graph_seconds:.3f} s + cvxpy/HiGHS {milp_seconds:.3f} s, of which solve {solve:.3f} s); "
        f"same optimum ({count} nodes besides the zero pulse, bottleneck {bottleneck:.6f}); "
        f"speedup {speedup:.1f}x"
    )
    print(
        json.dumps(
            {
                "benchmark": "design",
                "candidates": d.candidates,
                "segments": d.segments,
                "seconds": round(seconds, 4),
                "baseline_seconds": round(baseline, 4),
                "milp_seconds": round(milp_seconds, 4),
                "speedup": round(speedup, 2),
                "nodes": len(d.nodes),
                "deadzone": d.deadzone,
                "max_pulses": d.max_pulses,
            }
        )
    )


if __name__ == "__main__":
    main()
