"""The wheel carries everything the toolkit reads at run time, and works outside the source tree."""

from __future__ import annotations

import importlib.util
import os
import re
import shutil
import subprocess
import sys
import tomllib
import zipfile
from dataclasses import dataclass
from importlib.metadata import version
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

from tests.conftest import IN_CI

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "toolkit"

#: Building the wheel needs the test extras; outside CI the tests skip without them, under CI=true
#: (which installs them) they run, and fail if the build cannot.
needs_wheel = pytest.mark.skipif(
    importlib.util.find_spec("wheel") is None and not IN_CI,
    reason="building a wheel needs the 'wheel' package (pip install -e '.[test]')",
)


def _data_files() -> set[str]:
    """Every non-Python file under toolkit/ that the toolkit reads: schemas, rigs, templates."""
    return {
        p.relative_to(ROOT).as_posix()
        for p in PACKAGE.rglob("*")
        if p.is_file() and p.suffix not in (".py", ".pyc") and "__pycache__" not in p.parts
    }


@dataclass(frozen=True)
class Build:
    """A wheel and everything its build printed."""

    wheel: Path
    log: str


@pytest.fixture(scope="module")
def build(tmp_path_factory) -> Build:
    """A wheel built from a copy of the sources (the build writes into its source tree), with the
    build backend's output (``pip -v``: its warnings included)."""
    src = tmp_path_factory.mktemp("src")
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy(ROOT / name, src / name)
    shutil.copytree(PACKAGE, src / "toolkit", ignore=shutil.ignore_patterns("__pycache__"))
    out = tmp_path_factory.mktemp("wheel")
    result = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", str(src), "--no-deps", "--no-build-isolation",
         "--no-index", "-v", "-w", str(out)],
        capture_output=True,
        text=True,
        check=False,
    )  # fmt: skip
    log = result.stdout + result.stderr
    assert result.returncode == 0, f"the wheel did not build (setuptools>=77 installed?)\n{log}"
    (built,) = out.glob("*.whl")
    return Build(built, log)


@pytest.fixture(scope="module")
def wheel(build) -> Path:
    """The built wheel."""
    return build.wheel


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


def _warnings(log: str, context: int = 12) -> list[str]:
    """Each warning of a build log with the lines after it (setuptools warns over many lines)."""
    lines = [line for line in log.splitlines() if not line.lstrip().startswith("adding '")]
    return [  # the files the wheel adds (its LICENSE among them) are no part of any warning
        "\n".join(lines[i : i + context])
        for i, line in enumerate(lines)
        if re.search(r"warn", line, re.IGNORECASE)
    ]


@needs_wheel
def test_wheel_has_an_spdx_license_and_its_build_no_license_warning(build):
    warned = [w for w in _warnings(build.log) if re.search(r"licen[cs]e", w, re.IGNORECASE)]
    assert not warned, "\n\n".join(warned)
    assert _warnings("x\nSetuptoolsDeprecationWarning: License classifiers are deprecated.\ny")
    with zipfile.ZipFile(build.wheel) as whl:
        (metadata,) = [n for n in whl.namelist() if n.endswith(".dist-info/METADATA")]
        headers = whl.read(metadata).decode().split("\n\n", 1)[0].splitlines()
    assert "License-Expression: BSD-3-Clause" in headers
    assert not [h for h in headers if h.startswith("License:")]  # the old field is gone


def test_the_venv_setuptools_meets_the_build_requirement():
    """The wheel tests build without isolation: with the environment's setuptools, which must be
    one the build requires (PEP 639 license expressions need setuptools>=77)."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    assert project["project"]["license"] == "BSD-3-Clause"
    (pin,) = [r for r in project["build-system"]["requires"] if r.startswith("setuptools")]
    minimum = int(re.fullmatch(r"setuptools>=(\d+)(\.\d+)*", pin).group(1))
    assert minimum >= 77
    assert int(version("setuptools").split(".")[0]) >= minimum, version("setuptools")


def test_the_wheel_ships_the_license_text(build) -> None:
    import zipfile

    with zipfile.ZipFile(build.wheel) as wheel:
        names = [n for n in wheel.namelist() if n.endswith("LICENSE")]
        assert names, wheel.namelist()
        assert "BSD 3-Clause License" in wheel.read(names[0]).decode()


def _lock() -> dict[str, str]:
    """constraints.txt: normalised name -> pinned version."""
    pins = {}
    for line in (ROOT / "constraints.txt").read_text(encoding="utf-8").splitlines():
        if line.strip() and not line.startswith("#"):
            name, sep, pinned = line.partition("==")
            assert sep and pinned.strip(), f"constraints.txt: {line!r} is not NAME==VERSION"
            pins[canonicalize_name(name)] = pinned.strip()
    return pins


def test_the_lock_pins_every_dependency_within_its_range() -> None:
    """Every requirement of pyproject.toml (the build's and every extra's) is pinned in the lock
    to a version its range allows: a fresh clone installs the lock, and the ranges stay true."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    required = [*project["build-system"]["requires"], *project["project"]["dependencies"]]
    for extra in project["project"]["optional-dependencies"].values():
        required += extra
    pins = _lock()
    for text in required:
        req = Requirement(text)
        name = canonicalize_name(req.name)
        assert name in pins, f"{req.name} ({text}) is not in constraints.txt: run make lock"
        assert req.specifier.contains(pins[name], prereleases=True), (
            f"constraints.txt pins {req.name}=={pins[name]}, outside pyproject.toml's {text!r}"
        )
    assert {"pip", "setuptools", "wheel"} <= pins.keys()  # the venv's own tools are locked too


def test_make_installs_from_the_lock() -> None:
    """Every install of the Makefile's venv goes through the lock (``-c $(LOCK)``): the venv's
    pip installs uv, and uv (``$(UV)``, which ``$(INSTALL)`` is) everything else."""
    makefile = (ROOT / "Makefile").read_text(encoding="utf-8")
    lines = makefile.splitlines()
    installs = [line for line in lines if "$(BIN)/python -m pip install" in line]
    installs += [line for line in lines if re.match(r"UV\s*=", line)]
    assert len(installs) >= 2
    for line in installs:
        assert "-c $(LOCK)" in line, line
    assert re.search(r"^INSTALL\s*=\s*\$\(UV\)", makefile, re.M)
    assert re.search(r"^LOCK\s*:=\s*constraints\.txt$", makefile, re.M)
    assert "$(INSTALL) -e '.[test]'" in makefile


def test_the_venv_holds_the_locks_versions() -> None:
    """What the tests run on is the lock: every installed distribution the lock names has the
    lock's version (the extras not installed are simply absent)."""
    from importlib import metadata

    lock = {}
    for line in (ROOT / "constraints.txt").read_text(encoding="utf-8").splitlines():
        if line and not line.startswith("#"):
            name, version = line.split("==")
            lock[re.sub(r"[-_.]+", "-", name).lower()] = version
    installed = {
        re.sub(r"[-_.]+", "-", d.metadata["Name"]).lower(): d.version
        for d in metadata.distributions()
    }
    if Path(sys.prefix).resolve() != (ROOT / ".venv").resolve():
        pytest.skip(f"{sys.prefix} is not the venv make installs from the lock (.venv)")
    off = {n: (v, lock[n]) for n, v in installed.items() if n in lock and v != lock[n]}
    assert not off, f"installed (version, lock's version): {off}"
