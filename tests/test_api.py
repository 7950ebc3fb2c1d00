"""The library API mirrors the commands: ``toolkit.ingest(...)``, ``toolkit.design(...)``, ..."""

from __future__ import annotations

import inspect
import re
import subprocess
import sys

import pandas as pd
import pytest

import toolkit

STAGES = ("ingest", "design", "certify", "export", "verify")


def test_import_toolkit_loads_no_stage_and_no_solver():
    probe = "import sys, toolkit; print(sorted(m for m in sys.modules if m.startswith(('toolkit.', 'cvxpy'))))"  # noqa: E501
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


@pytest.mark.parametrize("name", STAGES)
def test_each_stage_module_is_callable_as_its_function(name):
    module = getattr(toolkit, name)
    function = getattr(module, name)
    assert callable(module) and module._stage is function
    assert inspect.signature(module) == inspect.signature(function)
    assert name in toolkit.__all__ and name in dir(toolkit)


def test_ingest_and_design_through_the_package(experiments_file):
    response = toolkit.ingest(experiments_file, fit=False)
    again = toolkit.ingest.ingest(experiments_file, fit=False)
    pd.testing.assert_frame_equal(response.to_frame(), again.to_frame())
    design = toolkit.design(response.to_frame(), alpha=0.5, range=60, pulse_period=0.05)
    direct = toolkit.design.design(response.to_frame(), alpha=0.5, range=60, pulse_period=0.05)
    pd.testing.assert_frame_equal(design.to_frame(), direct.to_frame())


def test_simulate_takes_the_commands_names_and_unknown_names_fail(tmp_path):
    from toolkit.errors import MissingFileError, UsageError
    from toolkit.sim import grid_shapes, load_rig, simulate_campaign

    table = toolkit.simulate("paper", "fine", durations=[0.002], reps=2, seed=3)
    shapes = grid_shapes("fine", durations=[0.002])
    assert table.equals(simulate_campaign(load_rig("paper"), shapes, reps=2, seed=3))
    with pytest.raises(MissingFileError, match=r"paper: no such file"):
        toolkit.simulate("paper", tmp_path / "paper")  # a Path named like a grid is a plan
    with pytest.raises(UsageError, match="not from a plan"):
        toolkit.simulate("paper", tmp_path / "plan.parquet", durations=[0.001])
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        _ = toolkit.nope


@pytest.mark.parametrize("name", STAGES)
def test_help_of_a_stage_starts_with_its_function(name):
    import pydoc
    import textwrap

    from tests.test_docstrings import documented

    module = getattr(toolkit, name)
    function = getattr(module, name)
    summary = inspect.getdoc(function).partition("\n")[0]
    assert summary in pydoc.render_doc(module)  # help()'s own rendering
    text = pydoc.render_doc(module, renderer=pydoc.plaintext)  # the same, without bold
    # The synopsis is the function's summary; the description opens with the call ...
    assert f"toolkit.{name} - {summary}\n" in text
    section = text.split("\nDESCRIPTION\n", 1)[1]
    description = textwrap.dedent(re.split(r"\n(?=[A-Z][A-Z ]+\n)", section, maxsplit=1)[0])
    assert description.startswith(f"toolkit.{name}("), description[:200]
    call = description.split("\n\n", 1)[0]
    parameters = inspect.signature(function).parameters
    assert all(re.search(rf"\b{p}\b", call) for p in parameters), call
    # ... then the function's parameters, each documented, then the module's own text.
    function_part, own = description.split(f"\nModule toolkit.{name}\n", 1)
    assert set(parameters) <= set(documented(function_part, "Parameters")), function_part
    assert inspect.getdoc(function).splitlines()[-1].strip() in function_part
    assert pydoc.synopsis(module.__file__) in own  # the module's own docstring, from its source
    assert inspect.signature(module) == inspect.signature(function)
