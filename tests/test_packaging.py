"""The wheel carries everything the toolkit reads at run time, and works outside the source tree."""

from __future__ import annotations

import importlib.util
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "toolkit"

needs_wheel = pytest.mark.skipif(
    importlib.util.find_spec("wheel") is None,
    reason="building a wheel needs the 'wheel' package (pip install -e '.[test]')",
)


def _data_files() -> set[str]:
    """Every non-Python file under toolkit/ that the toolkit reads: schemas, rigs, templates."""
    return {
        p.relative_to(ROOT).as_posix()
        for p in PACKAGE.rglob("*")
        if p.is_file() and p.suffix not in (".py", ".pyc") and "__pycache__" not in p.parts
    }


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """A wheel built from a copy of the sources (the build writes into its source tree)."""
    src = tmp_path_factory.mktemp("src")
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    shutil.copytree(PACKAGE, src / "toolkit", ignore=shutil.ignore_patterns("__pycache__"))
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", str(src), "--no-deps", "--no-build-isolation",
         "--no-index", "-q", "-w", str(out)],
        check=True,
        capture_output=True,
    )  # fmt: skip
    (built,) = out.glob("*.whl")
    return built


@needs_wheel
def test_wheel_ships_the_schemas_rigs_and_templates(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    data = _data_files()
    assert {"toolkit/schema_files/experiments.schema.json", "toolkit/sim/rigs/paper.toml"} <= data
    assert any(n.startswith("toolkit/export/templates/c/") for n in data)
    assert data - names == set()


@needs_wheel
def test_installed_wheel_reads_its_own_schemas_and_rigs(wheel, tmp_path):
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    probe = (
        "import toolkit, toolkit.schemas as s, toolkit.controller as c, toolkit.sim.rig as r\n"
        "print(toolkit.__file__)\n"
        "assert s.load_schema_file('experiments')['name'] == 'experiments'\n"
        "assert c._schema()['title']\n"
        "assert r.load_rig('paper').name == 'paper'\n"
    )
    env = {**os.environ, "PYTHONPATH": str(site)}
    result = subprocess.run(
        [sys.executable, "-c", probe], cwd=tmp_path, env=env, capture_output=True, text=True
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip().startswith(str(site))
