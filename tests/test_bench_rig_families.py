"""The rig families of the robustness benchmark (``benchmarks/rig_families.py``): seeded,
valid presets, ``around`` identical to bench_robust's draw, every rig movable by the paper
grid's largest pulse."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import pytest

from toolkit.errors import UsageError
from toolkit.sim import Rig, load_rig
from toolkit.sim.rig import _SPECS

BENCHMARKS = Path(__file__).resolve().parent.parent / "benchmarks"


def _module(name: str) -> ModuleType:
    """A benchmark module by its file (``benchmarks`` is not a package)."""
    key = f"_benchmarks_{name}"
    if key not in sys.modules:
        spec = importlib.util.spec_from_file_location(key, BENCHMARKS / f"{name}.py")
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        sys.modules[key] = module
        spec.loader.exec_module(module)
    return sys.modules[key]


families = _module("rig_families")


def _as_preset(rig: Rig, path: Path) -> Path:
    """Write ``rig`` as a preset TOML file, every parameter with its unit (the reader's specs)."""
    tables: dict[str, list[str]] = {}
    for spec in _SPECS:
        section, _, key = spec.key.rpartition(".")
        value = getattr(rig, spec.field)
        if spec.kind == "choice":
            line = f'{key} = "{value}"'
        else:
            line = f'{key} = {{ value = {value!r}, unit = "{spec.unit}" }}'
        tables.setdefault(section, []).append(line)
    lines = [f'name = "{rig.name}"', f'description = "{rig.description}"']
    for section, entries in tables.items():
        lines += [f"[{section}]", *entries]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def test_around_is_bench_robusts_draw() -> None:
    robust = _module("bench_robust")
    for index in range(20):
        assert families.draw("around", index) == robust.draw_rig(index), index


def test_draws_are_seeded_by_family_and_index() -> None:
    assert families.draw("dahl", 3) == families.draw("dahl", 3)
    assert families.draw("dahl", 3) != families.draw("dahl", 4)
    a, b = families.draw("drift", 0), families.draw("rough", 0)
    assert a.surface_seed != b.surface_seed != load_rig("paper").surface_seed
    with pytest.raises(UsageError, match=r"unknown rig family 'smooth'.*dahl"):
        families.draw("smooth", 0)
    assert set(families.KEY_PARAMETERS) == set(families.FAMILIES)


@pytest.mark.parametrize("family", list(families.FAMILIES))
def test_three_rigs_of_each_family_load_and_move_thirty_counts_both_ways(
    family: str, tmp_path: Path
) -> None:
    paper = load_rig("paper")
    for index in range(3):
        rig = families.draw(family, index)
        # A valid preset: every parameter in its domain, consistent, read back the same.
        assert load_rig(_as_preset(rig, tmp_path / f"{rig.name}.toml")) == rig
        assert rig.friction_law == ("dahl" if family == "dahl" else "elastoplastic")
        if family not in ("around", "encoder"):
            assert rig.counts_per_rev == paper.counts_per_rev
        plus, minus = families.reach(rig, reps=4)
        assert plus.min() >= 30 and minus.min() >= 30, (rig.name, plus, minus)


def test_bench_robust_job_records_a_rig_beyond_reach_without_a_table() -> None:
    # drawn00 moves 108 counts at most in the positive direction: no table for a range of 128.
    robust = _module("bench_robust")
    row = robust.job("around", 0, 0.5)
    for p in ("", "baseline_"):
        assert row[p + "certified"] is None and row[p + "exit"] == "InfeasibleDesign", row
        assert row[p + "exit_code"] == 1 and not row[p + "table_written"]
        assert "beyond what any measured pulse reaches" in row[p + "diagnosis"]
    got = robust.figures([row], (0.5,))
    assert got["campaigns"] == 1 and got["certified"] == got["baseline_certified"] == 0
    assert got["no_table_without_certificate"] and got["errors"] == 0
    assert got["median_experiments"] is None and got["speedup_experiments"] is None
