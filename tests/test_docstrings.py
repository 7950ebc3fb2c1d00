"""The public API documents itself: ``__all__`` in every module, numpydoc parameters with units.

Like python-control's docstring test: for every module of the package, ``__all__`` names what is
public; every public function, and every public method and constructor of a public class,
documents each of its parameters in a numpydoc ``Parameters`` section (a class's constructor may
list them under ``Attributes``); and every parameter that is a physical quantity (by name, see
``PHYSICAL``) carries its unit in brackets, ``[counts]``, ``[N·m]``, ``[s]`` or ``[-]``.
"""

from __future__ import annotations

import ast
import importlib
import inspect
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent / "toolkit"

MODULES = sorted(
    ".".join(p.relative_to(ROOT.parent).with_suffix("").parts).removesuffix(".__init__")
    for p in ROOT.rglob("*.py")
    if "templates" not in p.parts and p.name != "__main__.py"
)

PHYSICAL = frozenset(
    """amplitude duration torque displacement deadzone range period position start starts target
    targets goals error errors tolerance window band scale centre scatter lower upper desired time
    seconds inertia counts width height dpi margin span""".split()
)
"""Words that make a parameter name a physical quantity (``sample_period``, ``error_counts``):
its description names a unit in brackets, unless its type is a text, a flag or a choice."""

UNIT = re.compile(r"\[[^\]]+\]")


def _sections(doc: str) -> dict[str, list[str]]:
    """The numpydoc sections of a docstring: title -> its lines."""
    lines = inspect.cleandoc(doc).splitlines()
    out: dict[str, list[str]] = {}
    current = None
    i = 0
    while i < len(lines):
        line = lines[i]
        underline = lines[i + 1].strip() if i + 1 < len(lines) else ""
        if line.strip() and len(underline) >= 3 and set(underline) == {"-"}:
            current = line.strip()
            out[current] = []
            i += 2
            continue
        if current is not None:
            out[current].append(line)
        i += 1
    return out


def documented(doc: str, section: str) -> dict[str, str]:
    """Parameter name -> its type line and description, from one numpydoc section."""
    entries: dict[str, str] = {}
    names: list[str] = []
    for line in _sections(doc).get(section, []):
        if line and not line[0].isspace():
            head = line.split(" : ", 1)
            names = [n.strip().lstrip("*") for n in head[0].split(",") if n.strip()]
            for n in names:
                entries[n] = line
        elif names:
            for n in names:
                entries[n] += "\n" + line
    return entries


def _parameters(function) -> list[str]:
    try:
        signature = inspect.signature(function)
    except (TypeError, ValueError):
        return []
    return [
        p.name
        for p in signature.parameters.values()
        if p.name not in ("self", "cls") and not p.name.startswith("_")
    ]


def _problems(label: str, function, doc: str | None, sections: tuple[str, ...]) -> list[str]:
    params = _parameters(function)
    if not params:
        return []
    if not doc:
        return [f"{label}: no docstring"]
    entries: dict[str, str] = {}
    for section in sections:
        entries |= documented(doc, section)
    found = []
    for name in params:
        if name not in entries:
            found.append(f"{label}: parameter {name!r} is not documented")
        elif is_physical(name, entries[name]) and not UNIT.search(entries[name]):
            found.append(f"{label}: parameter {name!r} has no unit in brackets")
    return found


def is_physical(name: str, entry: str = "") -> bool:
    """A parameter that is a physical quantity: a word of its name is in ``PHYSICAL`` and its
    documented type (``entry``, the numpydoc head line first) is not a text, a flag or a choice."""
    kind = entry.split("\n", 1)[0].partition(" : ")[2].strip()
    if kind.startswith(("{", "str", "bool")):
        return False
    return any(word in PHYSICAL for word in name.split("_"))


def public_objects(module):
    """(label, object) of every public function and class of a module, from its ``__all__``."""
    for name in module.__all__:
        obj = getattr(module, name)
        if getattr(obj, "__module__", None) != module.__name__:
            continue  # documented where it is defined
        if inspect.isfunction(obj) or inspect.isclass(obj):
            yield f"{module.__name__}.{name}", obj


def problems_of(module) -> list[str]:
    """What the module's public API leaves undocumented."""
    found: list[str] = []
    for label, obj in public_objects(module):
        if inspect.isfunction(obj):
            found += _problems(label, obj, obj.__doc__, ("Parameters",))
            continue
        if "__init__" in vars(obj) and not getattr(obj, "_is_protocol", False):
            # its own constructor (a dataclass's too; a Protocol has none to call)
            found += _problems(label, obj, obj.__doc__, ("Parameters", "Attributes"))
        for name, member in vars(obj).items():
            if name.startswith("_") or not inspect.isfunction(member):
                continue
            found += _problems(f"{label}.{name}", member, member.__doc__, ("Parameters",))
    return found


@pytest.mark.parametrize("name", MODULES)
def test_every_module_declares_all(name: str) -> None:
    path = ROOT.parent / Path(*name.split("."))
    path = path / "__init__.py" if path.is_dir() else path.with_suffix(".py")
    tree = ast.parse(path.read_text(encoding="utf-8"))
    assigned = {
        t.id
        for node in tree.body
        if isinstance(node, ast.Assign | ast.AnnAssign)
        for t in (node.targets if isinstance(node, ast.Assign) else [node.target])
        if isinstance(t, ast.Name)
    }
    assert "__all__" in assigned, f"{path}: no __all__"
    module = importlib.import_module(name)
    missing = [n for n in module.__all__ if not hasattr(module, n)]
    assert not missing, f"{name}.__all__ names what it does not define: {missing}"


@pytest.mark.parametrize("name", MODULES)
def test_public_functions_document_their_parameters_with_units(name: str) -> None:
    found = problems_of(importlib.import_module(name))
    assert not found, "\n".join(found)


def test_the_check_finds_an_undocumented_parameter_and_a_missing_unit() -> None:
    def good(amplitude: float, seed: int) -> None:
        """A function.

        Parameters
        ----------
        amplitude : float
            Pulse amplitude [N·m].
        seed : int
            Seed of the draw.
        """

    def bad(amplitude: float, duration: float, seed: int) -> None:
        """A function.

        Parameters
        ----------
        amplitude, duration : float
            Of the pulse.
        """

    assert _problems("good", good, good.__doc__, ("Parameters",)) == []
    assert _problems("bad", bad, bad.__doc__, ("Parameters",)) == [
        "bad: parameter 'amplitude' has no unit in brackets",
        "bad: parameter 'duration' has no unit in brackets",
        "bad: parameter 'seed' is not documented",
    ]
