"""Tests of toolkit.report and toolkit.plots: the HTML page, its PNG figures, the JSON summary."""

from __future__ import annotations

import json
from pathlib import Path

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
