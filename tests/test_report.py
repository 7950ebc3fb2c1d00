"""Tests of toolkit.report and toolkit.plots: the HTML page, its PNG figures, the JSON summary."""

from __future__ import annotations

import copy
import hashlib
import json
import math
import re
from collections import Counter
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from matplotlib.patches import Polygon
from matplotlib.path import Path as MplPath

from tests.conftest import corollary_2_1
from tests.test_verify import certified_table, paper_verification
from toolkit import plots
from toolkit.errors import UsageError
from toolkit.io import MANIFEST
from toolkit.report import FIGURES, KINDS, html_page, write_report
from toolkit.verify import verify

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


@pytest.mark.slow
def test_report_folder(tmp_path: Path) -> None:
    v = paper_verification()
    index = v.write_report(tmp_path / "report")
    assert index == tmp_path / "report" / "index.html"
    files = _files(tmp_path / "report")
    assert set(files) == {
        "index.html",
        "summary.json",
        MANIFEST,
        *(name for name, _ in FIGURES),
    }
    listed = json.loads(files[MANIFEST])["files"]
    assert listed == {n: hashlib.sha256(d).hexdigest() for n, d in files.items() if n != MANIFEST}
    assert json.loads(files["summary.json"]) == json.loads(v.to_json())
    page = files["index.html"].decode("utf-8")
    assert "PASSED" in page and "agree" in page
    for name, _ in FIGURES:
        assert f'src="{name}"' in page
        data = files[name]
        assert data.startswith(PNG_MAGIC)
        assert b"Software" not in data and b"tIME" not in data
    for runtime in ("reference", "python", "c", "ros1"):
        assert f"<td>{runtime}</td>" in page
    assert "Conventional baseline: PID" in page
    assert certified_table().provenance["input_sha256"] in page
    # the same verification written again: byte-identical files
    v.write_report(tmp_path / "again")
    assert _files(tmp_path / "again") == files


@pytest.mark.slow
def test_same_seed_gives_a_byte_identical_report(tmp_path: Path) -> None:
    args = {"runtimes": "reference,python", "episodes": 30, "seed": 2, "pid": False}
    write_report(verify(certified_table(), **args), tmp_path / "a")
    write_report(verify(certified_table(), **args), tmp_path / "b")
    a, b = _files(tmp_path / "a"), _files(tmp_path / "b")
    assert a == b
    assert "Conventional baseline" not in a["index.html"].decode("utf-8")
    other = verify(certified_table(), **{**args, "seed": 3})
    write_report(other, tmp_path / "c")
    assert _files(tmp_path / "c")["summary.json"] != a["summary.json"]


def test_refuses_a_folder_that_is_not_empty(tmp_path: Path) -> None:
    v = verify(certified_table(), runtimes="reference", episodes=10, pid=False)
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    with pytest.raises(FileExistsError, match="not empty"):
        v.write_report(out)
    assert (out / "keep.txt").read_text() == "mine"
    with pytest.raises(FileExistsError, match="not a folder the toolkit wrote"):
        v.write_report(out, force=True)
    assert (out / "keep.txt").read_text() == "mine" and not (out / "index.html").exists()
    (out / "keep.txt").unlink()
    v.write_report(out)
    v.write_report(out, force=True)  # its own report: replaced
    assert (out / "index.html").is_file()


def test_perturbed_report_lists_the_rigs() -> None:
    v = verify(certified_table(), runtimes="reference", episodes=20, perturb=0.1, rigs=2, pid=False)
    page = html_page(v)
    assert "Rig uncertainty" in page
    assert page.count("paper~0.1#") == 2


def _lines(ax) -> dict[str, Any]:
    """The labelled lines of an axes, by label."""
    return {line.get_label(): line for line in ax.get_lines() if line.get_label()[0] != "_"}


def _held(line, values, ts: float) -> None:
    """A zero-order-hold staircase of ``values`` at ``ts``: the samples it shows, then the last one
    held to the end."""
    x, y = line.get_xdata(), line.get_ydata()
    shown = len(y) - 1
    assert 1 <= shown <= len(values) and y[-1] == y[-2]
    np.testing.assert_array_equal(y[:-1], np.asarray(values, dtype=np.float64)[:shown])
    np.testing.assert_allclose(x[:-1], np.arange(shown) * ts)


def _bounds_lhs(cert: dict[str, Any]) -> dict[int, float]:
    """(10) recomputed from a certificate's bounds, max(upper − d, d − lower) / |d|, wherever it
    lists them (outside the design's deadzone), NaN elsewhere."""
    measured_from = cert.get("design_deadzone", cert["deadzone"])
    out = {}
    for d, lo, hi in zip(cert["displacement"], cert["lower"], cert["upper"], strict=True):
        assert (lo is not None) == (hi is not None) == (abs(d) > measured_from), d
        out[d] = math.nan if lo is None else max(hi - d, d - lo) / abs(d)
    return out


@pytest.mark.slow
def test_plots_by_name() -> None:
    """Each figure shows the data it names, recomputed here from the verification."""
    assert KINDS == ("episodes", "pulses", "final_error", "contraction", "margin")  # all below
    v = paper_verification()
    run, table = v.runs[v.primary], v.table
    dz, alpha = table.deadzone, table.alpha
    n_o = corollary_2_1(alpha, dz, table.range)
    assert table.max_pulses == n_o

    # episodes: per traced episode, torque above and displacement from the start below, the pulse
    # controller and the PID on the same start and target
    fig = v.plot("episodes")
    cols = len(v.traces)
    assert cols == 2 and len(fig.axes) == 2 * cols
    for c, tr in enumerate(v.traces):
        top, bottom = _lines(fig.axes[c]), _lines(fig.axes[cols + c])
        d = tr.target - tr.start
        ts = tr.sample_period
        _held(top["pulses"], tr.pulse_torque, ts)
        _held(bottom["pulses"], tr.pulse_position - tr.start, ts)
        assert len(bottom["pulses"].get_ydata()) == tr.pulse_position.size + 1  # all of it
        _held(top["PID"], tr.pid_torque, ts)
        _held(bottom["PID"], tr.pid_position - tr.start, ts)
        assert list(bottom[f"target {d:+d}"].get_ydata()) == [d, d]
        # the traced episode is the run's: it ends d − final error from its start
        assert tr.pulse_position[-1] - tr.start == d - run.final_errors[tr.episode]
        (band,) = fig.axes[cols + c].patches
        assert band.get_y() == pytest.approx(d - dz - 0.5) and band.get_height() == 2 * dz + 1

    # pulses: episodes per number of pulses to reach the deadzone, and n_o of Corollary 2.1
    ax = v.plot("pulses")
    reach = Counter(
        next(i for i, e in enumerate(seq) if abs(e) <= dz) for seq in run.errors
    )  # every episode of this run reaches the deadzone
    (bars,) = ax.containers
    heights = [int(b.get_height()) for b in bars]
    assert len(heights) > max(max(reach), n_o)
    assert heights == [reach.get(i, 0) for i in range(len(heights))]
    assert sum(heights) == len(run.errors) == 200
    (limit,) = [line for line in ax.get_lines() if "Corollary 2.1" in line.get_label()]
    assert list(limit.get_xdata()) == [n_o + 0.5] * 2

    # final errors: one bar per count, for the pulse controller and for the PID
    ax = v.plot("final_error")
    shapes = {p.get_label(): p for p in ax.patches if isinstance(p, Polygon)}
    assert set(shapes) == {f"pulse controller ({run.name})", "PID baseline"}
    for label, finals in (
        (f"pulse controller ({run.name})", run.final_errors),
        ("PID baseline", v.pid.final_errors),
    ):
        outline = MplPath(shapes[label].get_xy())
        counts = Counter(int(e) for e in finals)
        assert sum(counts.values()) == 200
        for k in range(min(counts) - 1, max(counts) + 2):
            h = counts.get(k, 0)
            assert outline.contains_point((k, h + 0.25)) is False, (label, k, h)
            if h:
                assert outline.contains_point((k, h - 0.25)), (label, k, h)
    assert max(abs(e) for e in run.final_errors) <= dz

    # contraction: |e(n+1)| against |e(n)| for every pulse, split at α|e(n)|
    ax = v.plot("contraction")
    pairs = [
        (abs(seq[i]), abs(seq[i + 1]))
        for seq, p in zip(run.errors, run.pulses, strict=True)
        for i in range(int(p))
    ]
    lines = _lines(ax)
    for label, keep in (("contracting", True), ("not contracting", False)):
        shown = sorted(zip(lines[label].get_xdata(), lines[label].get_ydata(), strict=True))
        assert shown == sorted((x, y) for x, y in pairs if (y < alpha * x) is keep)
    assert len(pairs) > 150
    (rate,) = [line for name, line in lines.items() if name.startswith("α|e(n)|")]
    np.testing.assert_allclose(rate.get_ydata(), alpha * np.asarray(rate.get_xdata()))

    # margin: (10) against d, both sides, for the design and for the fresh data, as recomputed
    # from the bounds each certificate lists
    doc = table.to_dict()
    ax = v.plot("margin")
    sides = [line for line in ax.get_lines() if len(line.get_xdata()) == table.range]
    assert len(sides) == 4
    for cert, (negative, positive) in zip(
        (doc["certificate"], doc["out_of_sample"]), (sides[:2], sides[2:]), strict=True
    ):
        lhs = _bounds_lhs(cert)
        for line, ds in ((negative, range(-table.range, 0)), (positive, range(1, table.range + 1))):
            np.testing.assert_array_equal(line.get_xdata(), list(ds))
            expected = [lhs[d] for d in ds]
            np.testing.assert_allclose(line.get_ydata(), expected, rtol=1e-12, equal_nan=True)
        assert max(value for d, value in lhs.items() if abs(d) > dz) < alpha  # (10) holds
    (level,) = [line for line in ax.get_lines() if line.get_label() == f"α = {alpha:g}"]
    assert list(level.get_ydata()) == [alpha, alpha]

    ax = plots.new_figure().add_subplot(1, 1, 1)
    assert v.plot("final_error", ax=ax) is ax
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any("PID" in s for s in labels) and any("pulse" in s for s in labels)
    with pytest.raises(UsageError, match="unknown figure"):
        v.plot("bode")
    with pytest.raises(UsageError, match="without ax"):
        v.plot("episodes", ax=ax)


# --------------------------------------------------------------------------------------------
# The page read as HTML: the result beside its threshold, the node table, a layout that fits
# --------------------------------------------------------------------------------------------


class Page(HTMLParser):
    """The parts of ``index.html`` the tests read: the style sheet, the verdict paragraph, the
    result items, and every table with its rows of cell texts and whether a scrolling box holds
    it."""

    def __init__(self, text: str) -> None:
        super().__init__()
        self.style = ""
        self.verdict = ""
        self.results: list[str] = []
        self.tables: list[dict[str, Any]] = []
        self.images: list[dict[str, str | None]] = []
        self._open: list[tuple[str, dict[str, str | None]]] = []
        self._text: list[str] | None = None
        self._cell: list[str] | None = None
        self.feed(text)
        self.close()

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        if tag == "img":
            self.images.append(a)
            return
        if tag == "meta":
            return
        self._open.append((tag, a))
        classes = (a.get("class") or "").split()
        if tag == "table":
            boxes = [c for t, c in self._open[:-1] if t == "div"]
            held = any("scroll" in (c.get("class") or "").split() for c in boxes)
            self.tables.append({"class": a.get("class"), "rows": [], "in_scroll": held})
        elif tag == "tr":
            self.tables[-1]["rows"].append([])
        elif tag in ("td", "th"):
            self._cell = []
        elif (tag == "li" and self._inside("ul", "results")) or (
            tag == "p" and "verdict" in classes
        ):
            self._text = []

    def _inside(self, tag: str, cls: str) -> bool:
        return any(t == tag and cls in (c.get("class") or "").split() for t, c in self._open)

    def handle_endtag(self, tag: str) -> None:
        while self._open:
            t, _ = self._open.pop()
            if t == tag:
                break
        if tag in ("td", "th") and self._cell is not None:
            self.tables[-1]["rows"][-1].append("".join(self._cell).strip())
            self._cell = None
        elif tag == "li" and self._text is not None:
            self.results.append("".join(self._text).strip())
            self._text = None
        elif tag == "p" and self._text is not None:
            self.verdict = "".join(self._text).strip()
            self._text = None

    def handle_data(self, data: str) -> None:
        if self._open and self._open[-1][0] == "style":
            self.style += data
        if self._cell is not None:
            self._cell.append(data)
        if self._text is not None:
            self._text.append(data)


def _rules(css: str) -> dict[str, dict[str, str]]:
    """Selector -> declarations of a flat style sheet."""
    out: dict[str, dict[str, str]] = {}
    for selectors, body in re.findall(r"([^{}]+)\{([^{}]*)\}", css):
        decls = dict(
            (k.strip(), v.strip()) for k, v in (d.split(":", 1) for d in body.split(";") if d)
        )
        for sel in selectors.split(","):
            out.setdefault(sel.strip(), {}).update(decls)
    return out


def _small() -> Any:
    return verify(certified_table(), runtimes="reference,python", episodes=30, seed=2, pid=False)


def test_page_shows_each_runtime_result_beside_the_threshold(tmp_path: Path) -> None:
    v = _small()
    page = Page(write_report(v, tmp_path / "r").read_text(encoding="utf-8"))
    rates = {name: r.success_rate for name, r in v.runs.items()}
    assert rates == {"reference": 1.0, "python": 1.0}
    assert page.results[:2] == [
        "reference: success 100.0 % (threshold 99.0 %): PASSED",
        "python: success 100.0 % (threshold 99.0 %): PASSED",
    ]
    assert page.results[2] == "agreement: every runtime emits the reference's pulses: PASSED"
    assert page.verdict.startswith("PASSED: every runtime reached the deadzone within max_pulses")
    assert "in at least 99.0 % of its episodes" in page.verdict
    assert "minimum success" not in page.verdict


class _Lower:
    """A verification whose python runtime reached the deadzone in a share ``rate`` of its
    episodes, against the threshold 99 %."""

    def __init__(self, v: Any, rate: float) -> None:
        self._v, self._rate = v, rate

    def __getattr__(self, name: str) -> Any:
        return getattr(self._v, name)

    passed = False

    def to_dict(self) -> dict[str, Any]:
        data = copy.deepcopy(self._v.to_dict())
        data["settings"]["min_success"] = 0.99
        data["runtimes"]["python"]["success_rate"] = self._rate
        return data


def test_page_writes_a_failed_runtime_with_digits_that_tell_it_from_the_threshold() -> None:
    page = Page(html_page(_Lower(_small(), 0.9896)))
    assert page.results[0] == "reference: success 100.0 % (threshold 99.0 %): PASSED"
    assert page.results[1] == "python: success 98.96 % (threshold 99.00 %): FAILED"
    assert page.verdict == "FAILED: success below the threshold for python."
    strong = re.findall(r'<strong class="(\w+)">(\w+)</strong>', html_page(_Lower(_small(), 0.5)))
    assert ("failed", "FAILED") in strong and ("passed", "PASSED") in strong


def test_controller_section_lists_the_nodes_like_table_2() -> None:
    v = _small()
    page = Page(html_page(v))
    (nodes,) = [t for t in page.tables if t["class"] == "nodes"]
    header, *rows = nodes["rows"]
    assert header == ["node", "Δθ [counts]", "A [N·m]", "τ [ms]"]
    frame = v.table.nodes_frame()
    assert len(rows) == len(frame) == len(v.table.displacements)
    for row, rec in zip(rows, frame.itertuples(index=False), strict=True):
        assert int(row[0]) == rec.node
        assert int(row[1]) == rec.displacement
        assert float(row[2]) == pytest.approx(rec.amplitude, rel=1e-4)
        assert float(row[3]) == pytest.approx(rec.duration * 1e3, rel=1e-6)
    assert [int(r[1]) for r in rows] == v.table.displacements.tolist()
    # The provenance is a two-column table of names and values, the hashes in full.
    (fields,) = [t for t in page.tables if t["class"] == "fields"]
    named = dict(fields["rows"])
    assert named["sha256"] == v.to_dict()["table"]["sha256"]
    assert named["designed from (sha256)"] == certified_table().provenance["input_sha256"]
    assert named["deadzone [counts]"] == str(v.table.deadzone)


def test_layout_fits_a_1280_px_window() -> None:
    page = Page(html_page(_small()))
    rules = _rules(page.style)
    body = rules["body"]
    width = re.fullmatch(r"(\d+(?:\.\d+)?)em", body["max-width"])
    assert width and float(width.group(1)) * 16 <= 1280 - 2 * 16  # at the default 16 px font
    assert body["margin"].endswith("auto")
    assert rules["*"]["box-sizing"] == "border-box"  # padding inside the widths
    scroll = rules[".scroll"]
    assert scroll["overflow-x"] == "auto" and scroll["max-width"] == "100%"
    assert rules["img"]["max-width"] == "100%" and rules["img"]["height"] == "auto"
    # Cells wrap between words only (a wide table scrolls in its box, tests/test_report_browser.py
    # checks it in Chromium); a sha256 or a path, in <code>, wraps instead of widening its table.
    assert rules["td"]["overflow-wrap"] == rules["th"]["overflow-wrap"] == "normal"
    assert rules["code"]["overflow-wrap"] == "anywhere"
    assert page.tables and all(t["in_scroll"] for t in page.tables)
    assert {i["src"] for i in page.images} == {name for name, _ in FIGURES}
