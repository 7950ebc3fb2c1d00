"""Tests of toolkit.report and toolkit.plots: the HTML page, its PNG figures, the JSON summary."""

from __future__ import annotations

import copy
import json
import re
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import pytest

from tests.test_verify import certified_table, paper_verification
from toolkit import plots, report
from toolkit.errors import UsageError
from toolkit.report import FIGURES, html_page, write_report
from toolkit.verify import verify

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_report_folder(tmp_path: Path) -> None:
    v = paper_verification()
    index = v.write_report(tmp_path / "report")
    assert index == tmp_path / "report" / "index.html"
    files = _files(tmp_path / "report")
    assert set(files) == {"index.html", "summary.json", *(name for name, _ in FIGURES)}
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
    v.write_report(out, force=True)
    assert not (out / "keep.txt").exists() and (out / "index.html").is_file()


def test_perturbed_report_lists_the_rigs() -> None:
    v = verify(certified_table(), runtimes="reference", episodes=20, perturb=0.1, rigs=2, pid=False)
    page = html_page(v)
    assert "Rig uncertainty" in page
    assert page.count("paper~0.1#") == 2


def test_plots_by_name() -> None:
    v = paper_verification()
    for kind in report.KINDS:
        out = v.plot(kind)
        fig = out if kind == "episodes" else out.figure
        assert fig.axes
    fig = report.episodes_figure(v)
    assert len(fig.axes) == 2 * len(v.traces) == 4
    ax = plots.new_figure().add_subplot(1, 1, 1)
    assert v.plot("final_error", ax=ax) is ax
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any("PID" in s for s in labels) and any("pulse" in s for s in labels)
    ax = plots.margin_curve(certified_table())
    assert len(ax.get_lines()) >= 5  # design and out-of-sample, both sides, alpha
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
    assert rules["td"]["overflow-wrap"] == "anywhere"  # a sha256 wraps instead of widening
    assert rules["code"]["overflow-wrap"] == "anywhere"
    assert page.tables and all(t["in_scroll"] for t in page.tables)
    assert {i["src"] for i in page.images} == {name for name, _ in FIGURES}
