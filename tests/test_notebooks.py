"""The analysis notebooks run headless, draw their figures, and are committed without outputs.

Each notebook is executed with nbclient on the ``python3`` kernel (ipykernel, started with the
interpreter running the tests, so the toolkit of this tree); every cell tagged ``figure`` must
have produced a PNG image. The notebooks assert what they claim (a failing assert is an error of
the run), and a cell that demonstrates an error fails when the error does not happen. The
committed files must carry no outputs and no execution counts, and the README's figures are the
bytes ``docs/figures/make_figures.py`` renders.
"""

from __future__ import annotations

import ast
import copy
import runpy
import sys
import time
from pathlib import Path

import matplotlib
import matplotlib.ft2font
import nbclient
import nbformat
import pytest

pytestmark = pytest.mark.slow  # end-to-end runs: make test, not make test-fast

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS = ROOT / "notebooks"
FIGURES = ROOT / "docs" / "figures"
NAMES = ("analysis.ipynb", "own_rig.ipynb")
#: Cells that demonstrate an error by catching it, per notebook (own_rig: the unmapped log and two
#: infeasible designs).
DEMONSTRATED = {"analysis.ipynb": 0, "own_rig.ipynb": 3}
#: Wall-clock budget per notebook [s]: the notebooks promise to run in about a minute.
BUDGET = 120.0


def _read(name: str):
    return nbformat.read(NOTEBOOKS / name, as_version=4)


def _figure_cells(nb) -> list:
    return [c for c in nb.cells if "figure" in c.get("metadata", {}).get("tags", [])]


@pytest.mark.parametrize("name", NAMES)
def test_notebook_is_committed_without_outputs(name: str) -> None:
    nb = _read(name)
    nbformat.validate(nb)
    assert nb.metadata["kernelspec"]["name"] == "python3"
    for i, cell in enumerate(nb.cells):
        if cell.cell_type != "code":
            continue
        assert cell.outputs == [], f"{name} cell {i} has outputs: strip them before committing"
        assert cell.execution_count is None, f"{name} cell {i} has an execution count"
    assert _figure_cells(nb), f"{name} has no cell tagged 'figure'"


def _execute(name: str):
    nb = _read(name)
    client = nbclient.NotebookClient(
        copy.deepcopy(nb),
        kernel_name="python3",
        timeout=300,
        resources={"metadata": {"path": str(NOTEBOOKS)}},
    )
    start = time.perf_counter()
    executed = client.execute()
    return executed, time.perf_counter() - start


@pytest.fixture(scope="module", params=NAMES)
def executed(request: pytest.FixtureRequest):
    return request.param, *_execute(request.param)


def test_notebook_runs_and_draws_its_figures(executed) -> None:
    name, nb, seconds = executed
    errors = [
        (i, out.get("ename"), out.get("evalue"))
        for i, cell in enumerate(nb.cells)
        if cell.cell_type == "code"
        for out in cell.get("outputs", [])
        if out.get("output_type") == "error"
    ]
    assert not errors, f"{name}: {errors}"
    figures = _figure_cells(nb)
    for cell in figures:
        images = [
            out for out in cell.outputs if "image/png" in out.get("data", {})
        ]  # display_data or execute_result
        assert images, f"{name}: figure cell {cell.get('id')} produced no image:\n{cell.source}"
    assert seconds < BUDGET, f"{name} took {seconds:.0f} s (budget {BUDGET:.0f} s)"


def test_kernel_is_this_interpreter() -> None:
    """The ``python3`` kernel runs the interpreter of the tests (the venv with this toolkit)."""
    nb = nbformat.v4.new_notebook(
        cells=[
            nbformat.v4.new_code_cell(
                "import sys, toolkit\nprint(sys.executable)\nprint(toolkit.__file__)"
            )
        ]
    )
    client = nbclient.NotebookClient(nb, kernel_name="python3", timeout=60)
    out = client.execute().cells[0].outputs
    text = "".join(o.get("text", "") for o in out if o.get("output_type") == "stream").split()
    assert text[0] == sys.executable
    assert Path(text[1]).resolve().is_relative_to(ROOT / "toolkit")


@pytest.mark.parametrize("name", NAMES)
def test_cells_that_demonstrate_a_failure_assert_it(name: str) -> None:
    """A cell that shows an error by catching it fails when the error does not happen: its try
    block ends in ``raise AssertionError(...)`` (the caught error is never AssertionError)."""
    shown = 0
    for i, cell in enumerate(_read(name).cells):
        if cell.cell_type != "code":
            continue
        source = "\n".join(
            line for line in cell.source.splitlines() if not line.lstrip().startswith(("%", "!"))
        )
        for node in ast.walk(ast.parse(source)):
            if not isinstance(node, ast.Try):
                continue
            shown += 1
            caught = [ast.unparse(h.type) for h in node.handlers if h.type is not None]
            assert caught and "AssertionError" not in caught, f"{name} cell {i}: {caught}"
            last = node.body[-1]
            assert (
                isinstance(last, ast.Raise)
                and isinstance(last.exc, ast.Call)
                and ast.unparse(last.exc.func) == "AssertionError"
            ), f"{name} cell {i}: the try block does not fail when {caught} is not raised"
    assert shown == DEMONSTRATED[name]


def test_docs_figures_are_the_ones_the_script_renders(tmp_path: Path) -> None:
    """``docs/figures/make_figures.py`` still runs, and renders the committed PNGs byte for byte.

    Every figure it draws is deterministic (two renders are byte-identical: fixed seeds, no
    timestamps in the PNGs), so a change in what a README figure shows fails here until
    ``make figures`` is rerun and its files committed. The bytes also depend on the matplotlib
    (and its FreeType) that rendered them, printed with a difference.
    """
    script = runpy.run_path(str(FIGURES / "make_figures.py"), run_name="make_figures")
    written = script["render"](tmp_path)  # the script's own settings: the committed figures'
    assert sorted(p.name for p in written) == sorted(p.name for p in FIGURES.glob("*.png"))
    for path in written:
        assert path.read_bytes().startswith(b"\x89PNG\r\n\x1a\n"), path.name
    stale = [p.name for p in written if p.read_bytes() != (FIGURES / p.name).read_bytes()]
    assert not stale, (
        f"docs/figures/{', '.join(stale)} differ from what make_figures.py draws now: run "
        f"`make figures` and commit them (matplotlib {matplotlib.__version__}, FreeType "
        f"{matplotlib.ft2font.__freetype_version__})"
    )
