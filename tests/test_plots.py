"""The paper's Fig. 1 and Fig. 7a drawn from response tables and designs (toolkit.plots)."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from matplotlib.collections import QuadMesh

from tests.toy import synthetic_response
from toolkit import plots
from toolkit.design import design
from toolkit.errors import UsageError


def _rect(duration: float, amplitudes: list[float], centre_of) -> list[dict]:
    return [
        {
            "shape_id": f"rect:A={a:g}:tau={duration:g}",
            "kind": "rectangular",
            "amplitude": a,
            "duration": duration,
            "centre": centre_of(a, duration),
            "min": int(np.floor(centre_of(a, duration))) - 1,
            "max": int(np.ceil(centre_of(a, duration))) + 1,
        }
        for a in amplitudes
    ]


def _table() -> pd.DataFrame:
    """Two durations, one on a coarse amplitude grid, one on a finer, narrower one, and a general
    pulse that the map must leave out."""

    def centre(a: float, tau: float) -> float:
        return -a * tau * 1e3

    rows = _rect(0.001, [-2.0, -1.0, 0.0, 1.0, 2.0], centre)
    rows += _rect(0.002, [-2.0, -1.5, -1.0, 0.0, 1.0], centre)
    rows.append(
        {
            "shape_id": "torque:x",
            "kind": "general",
            "amplitude": np.nan,
            "duration": 0.002,
            "centre": 99.0,
            "min": 98,
            "max": 100,
        }
    )
    return pd.DataFrame(rows)


def test_centre_map_draws_every_rectangular_shape_once_with_its_centre() -> None:
    table = _table()
    ax = plots.centre_map(table, scale="linear")
    meshes = [c for c in ax.collections if isinstance(c, QuadMesh)]
    assert len(meshes) == 2  # one row of cells per duration
    drawn = np.concatenate([np.asarray(m.get_array()).ravel() for m in meshes])
    rect = table[table["kind"] == "rectangular"].sort_values(["duration", "amplitude"])
    np.testing.assert_array_equal(drawn, rect["centre"].to_numpy())
    assert 99.0 not in drawn
    # Each cell is centred on its amplitude; rows reaching the extreme amplitude share its edge.
    first, second = (m.get_coordinates()[0, :, 0] for m in meshes)
    np.testing.assert_allclose(first, [-2.5, -1.5, -0.5, 0.5, 1.5, 2.5])
    np.testing.assert_allclose(second, [-2.5, -1.75, -1.25, -0.5, 0.5, 1.5])
    assert ax.get_ylim() == pytest.approx((0.5, 2.5))  # durations in ms, cells a step tall
    assert len(ax.figure.axes) == 2  # the colour bar


def test_centre_map_symlog_scale_is_symmetric_about_zero() -> None:
    ax = plots.centre_map(_table())
    norm = next(c for c in ax.collections if isinstance(c, QuadMesh)).norm
    assert norm.vmin == -norm.vmax == -4.0
    assert norm(0.0) == pytest.approx(0.5)


@pytest.mark.parametrize(
    ("argument", "options", "message"),
    [
        ("general-only", {}, "no rectangular"),
        ("table", {"scale": "log"}, "scale must be"),
        ("nothing", {}, "expected a Response"),
        ("no-centre", {}, "no column centre"),
    ],
)
def test_centre_map_refuses_what_it_cannot_draw(argument: str, options: dict, message: str) -> None:
    table = _table()
    given = {
        "general-only": table[table["kind"] == "general"],
        "table": table,
        "nothing": 42,
        "no-centre": table.drop(columns="centre"),
    }[argument]
    with pytest.raises(UsageError, match=message):
        plots.centre_map(given, **options)


NODES = pd.DataFrame(
    {
        "node": [1, 2, 3, 4, 5, 6],
        "displacement": [-19, -2, 0, 4, 23, 75],
        "amplitude": [20.0, 8.5, 0.0, -10.0, -20.0, -20.0],
        "duration": [0.001, 0.001, 0.0, 0.002, 0.002, 0.005],
    }
)


def _dashed(ax) -> list[tuple[tuple[float, ...], tuple[float, ...]]]:
    return [
        (tuple(line.get_xdata()), tuple(line.get_ydata()))
        for line in ax.get_lines()
        if line.get_linestyle() == "--"
    ]


def _response_for(durations: list[float]) -> pd.DataFrame:
    rows = []
    for tau in durations:
        rows += _rect(tau, list(np.arange(-20.0, 20.5, 0.5)), lambda a, t: -a * t * 1e3)
    return pd.DataFrame(rows)


def test_node_curve_joins_only_neighbouring_nodes_of_its_own_duration() -> None:
    response = _response_for([0.001, 0.002, 0.005])
    one = plots.node_curve(response, NODES, 0.001)
    assert _dashed(one) == [((20.0, 8.5), (-19.0, -2.0)), ((8.5, 0.0), (-2.0, 0.0))]
    two = plots.node_curve(response, NODES, 0.002)
    assert _dashed(two) == [((0.0, -10.0), (0.0, 4.0)), ((-10.0, -20.0), (4.0, 23.0))]
    # The 5 ms node's neighbour is a 2 ms node: the blend between them is a two-level pulse.
    five = plots.node_curve(response, NODES, 0.005)
    assert _dashed(five) == []
    circles = [line for line in five.get_lines() if line.get_marker() == "o"]
    assert [tuple(c.get_xdata()) for c in circles] == [(0.0, -20.0)]  # zero pulse and node 6
    labels = sorted(t.get_text() for t in five.texts)
    assert labels == ["3", "6"]


def test_node_curve_names_the_durations_it_has() -> None:
    with pytest.raises(UsageError, match=r"no rectangular pulses of duration 3 ms.*1, 2, 5 ms"):
        plots.node_curve(_response_for([0.001, 0.002, 0.005]), NODES, 0.003)


def test_node_curve_of_a_real_design_puts_every_node_on_a_curve() -> None:
    response = synthetic_response(
        amplitudes=np.arange(-20.0, 20.5, 1.0), durations_ms=[1, 2, 3], seed=4
    )
    result = design(response, alpha=0.5, range=60, deadzone="auto", durations=[0.001, 0.003])
    used = plots.node_durations(result)
    assert used and set(used) <= {0.001, 0.003}
    drawn = 0
    for tau in used:
        ax = plots.node_curve(response, result, tau)
        circles = next(line for line in ax.get_lines() if line.get_marker() == "o")
        drawn += len(circles.get_xdata()) - 1  # the zero pulse is on every curve
    assert drawn == len(result.nodes) - 1
    # The same nodes through the controller table.
    table_nodes = plots.nodes_frame(result.table)
    pd.testing.assert_frame_equal(
        table_nodes[["displacement", "amplitude", "duration"]],
        plots.nodes_frame(result)[["displacement", "amplitude", "duration"]],
        check_dtype=False,
    )


def test_nodes_frame_sorts_and_rejects_what_holds_no_nodes() -> None:
    shuffled = NODES.sample(frac=1.0, random_state=1)
    assert plots.nodes_frame(shuffled)["displacement"].tolist() == [-19, -2, 0, 4, 23, 75]
    assert plots.node_durations(NODES) == [0.001, 0.002, 0.005]
    with pytest.raises(UsageError, match="expected a design"):
        plots.nodes_frame(object())
    with pytest.raises(UsageError, match="no column duration"):
        plots.nodes_frame(NODES.drop(columns="duration"))


def test_save_png_is_byte_reproducible_and_carries_no_software_stamp(tmp_path: Path) -> None:
    paths = []
    for name in ("a.png", "b.png"):
        ax = plots.centre_map(_table())
        plots.save_png(ax, tmp_path / name)
        paths.append(tmp_path / name)
    data = [p.read_bytes() for p in paths]
    assert data[0] == data[1]
    assert data[0].startswith(b"\x89PNG") and b"Software" not in data[0]
    plots.save_png(plots.centre_map(_table()).figure, tmp_path / "c.png")  # or a Figure
    assert (tmp_path / "c.png").read_bytes() == data[0]
    buffer = io.BytesIO()
    plots.centre_map(_table()).figure.savefig(buffer, format="png", dpi=110)
    assert b"Software" in buffer.getvalue()  # what save_png leaves out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.png", "b.png", "c.png"]


# --------------------------------------------------------------------------------------------
# The margin curve (Fig. 7b) writes its verdict on the figure
# --------------------------------------------------------------------------------------------


def _failing(table):
    """The table with its out-of-sample curve pushed above alpha at d = -7."""
    from toolkit.controller import ControllerTable

    data = table.to_dict()
    oos = data["out_of_sample"]
    oos["lhs"][oos["displacement"].index(-7)] = 0.52
    oos["worst"], oos["worst_displacement"] = 0.52, -7
    return ControllerTable(data)


def test_margin_curve_says_pass_with_the_worst_d_in_plain_words() -> None:
    from tests.test_verify import certified_table

    table = certified_table()
    ax = plots.margin_curve(table)
    assert "(10)" in ax.get_title()
    assert "contraction per pulse" in ax.get_ylabel()
    assert not ax.get_ylabel().startswith("left-hand side")
    texts = {t.get_text(): t.get_color() for t in ax.texts}
    cert, oos = table.certificate, table.out_of_sample
    design = next(t for t in texts if t.startswith("design: "))
    fresh = next(t for t in texts if t.startswith("out of sample (certify): "))
    for line, c in ((design, cert), (fresh, oos)):
        at = f"{c['worst_displacement']:d}".replace("-", "\N{MINUS SIGN}")
        assert f"worst {c['worst']:.3f} < α 0.5 at d = {at} counts" in line
        assert "fails" not in line and texts[line] != "C3"
    # The design's worst lies inside the widened deadzone of the certified table: it says whose.
    assert f"outside its deadzone ±{cert['deadzone']}" in design
    # The worst points are marked.
    marks = [ln for ln in ax.get_lines() if ln.get_marker() == "x"]
    assert sorted((float(m.get_xdata()[0]), float(m.get_ydata()[0])) for m in marks) == sorted(
        [
            (float(cert["worst_displacement"]), cert["worst"]),
            (float(oos["worst_displacement"]), oos["worst"]),
        ]
    )


def test_margin_curve_writes_a_failure_in_red() -> None:
    from tests.test_verify import certified_table

    ax = plots.margin_curve(_failing(certified_table()))
    texts = {t.get_text(): t.get_color() for t in ax.texts}
    line = next(t for t in texts if t.startswith("out of sample (certify): "))
    assert line.endswith("worst 0.520 ≥ α 0.5 at d = \N{MINUS SIGN}7 counts: fails")
    assert texts[line] == "C3"
    design = next(t for t in texts if t.startswith("design: "))
    assert "fails" not in design and texts[design] != "C3"


def test_worst_text_tells_close_values_apart_and_finds_an_unstated_worst() -> None:
    cert = {
        "displacement": [-3, -2, -1, 0, 1, 2, 3],
        "lhs": [0.2, None, 0.9, None, 0.9, 0.4, 0.4996],
        "worst": None,
        "worst_displacement": None,
    }
    text, passed = plots.worst_text(cert, 0.5, 1)  # inside ±1 does not count
    assert passed is True and text == "worst 0.4996 < α 0.5 at d = 3 counts"
    text, passed = plots.worst_text({**cert, "deadzone": 2}, 0.5, 1)  # the certificate's own
    assert text == "worst 0.4996 < α 0.5 at d = 3 counts (outside its deadzone ±2)"
    assert plots.worst_text(cert, 0.5, 3) == (
        "no left-hand side measured outside the deadzone",
        None,
    )
    assert plots.worst_text({**cert, "worst": 0.5, "worst_displacement": -4}, 0.5, 1) == (
        "worst 0.500 ≥ α 0.5 at d = \N{MINUS SIGN}4 counts: fails",
        False,
    )


def test_margin_png_is_byte_reproducible(tmp_path: Path) -> None:
    from tests.test_verify import certified_table

    for name in ("a.png", "b.png"):
        plots.save_png(plots.margin_curve(_failing(certified_table())), tmp_path / name)
    assert (tmp_path / "a.png").read_bytes() == (tmp_path / "b.png").read_bytes()
    assert b"Software" not in (tmp_path / "a.png").read_bytes()


# --------------------------------------------------------------------------------------------
# The xi warning of a response (toolkit.response) says what it means for the design
# --------------------------------------------------------------------------------------------


def test_xi_warning_explains_itself_on_one_line() -> None:
    from toolkit.response import build_response

    shapes = pd.DataFrame(
        {
            "shape_id": ["rect:A=+8:tau=0.004", "rect:A=+12:tau=0.004"],
            "kind": ["rectangular"] * 2,
            "amplitude": [8.0, 12.0],
            "duration": [0.004] * 2,
            "sample_period": [np.nan] * 2,
            "torque": [None] * 2,
            "direction": np.array([1, 1], dtype=np.int8),
        }
    )
    # At breakaway: sticks in half the repeats, slides 20 counts in the others.
    stick_slide = [0] * 5 + [20] * 5
    samples = pd.DataFrame(
        {
            "shape": [0] * 10 + [1] * 10,
            "displacement": [*stick_slide, 40, 41, 42, 40, 41, 42, 40, 41, 42, 41],
            "initial_position": np.arange(20) * 1000,
        }
    )
    r = build_response(shapes, samples, fit=False, bounds=False)
    assert r.xi == pytest.approx(1.0)
    (line,) = [w for w in r.warnings if w.startswith("xi = ")]
    assert line.startswith("xi = 1.000 >= 1 (at rect:A=+8:tau=0.004)")
    assert "\n" not in line
    for words in (
        "random scatter is at least as large as its centre displacement",
        "sticks in some repeats and slides in others",
        "information, not a failure",
        "the design does not use xi",
        "condition (10) takes the measured bounds of each emitted pulse",
        "cannot be a node for small d",
    ):
        assert words in line


def test_margin_curve_hatches_the_d_without_a_measured_bound() -> None:
    """A given table's pulses that no experiment measured have no left-hand side (None): the
    figure hatches those d, one band per run, outside the deadzone only."""
    from tests.test_verify import certified_table
    from toolkit.controller import ControllerTable

    data = certified_table().to_dict()
    cert = data["certificate"]
    d = cert["displacement"]
    for gap in (-9, -8, -7, 5, 9, 10):
        cert["lhs"][d.index(gap)] = None
    ax = plots.margin_curve(ControllerTable(data))
    bands = [p for p in ax.patches if p.get_hatch() == "///"]
    edges = sorted(round(p.get_x() + 0.5) for p in bands)
    dz = data["deadzone"]
    want = [(-9, -7), (9, 10)] + ([(5, 5)] if 5 > dz else [])
    assert edges == sorted(lo for lo, _ in want)
    labels = [p.get_label() for p in bands]
    assert labels.count("not measured: no bound") == 1
    untouched = plots.margin_curve(certified_table())
    assert not [p for p in untouched.patches if p.get_hatch() == "///"]
