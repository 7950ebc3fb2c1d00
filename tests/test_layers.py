"""The layout rules of docs/architecture.md ("The layers"), checked from the imports (ast).

1. No import cycle at run time; the only imports that run upwards (to a higher layer) are the
   lazy presentation hooks listed in HOOKS, each inside its function.
2. No ``_private`` name is imported across packages: a helper two packages need moves down.
3. ``toolkit/sim/`` imports only the foundation: the rig knows nothing of design.

Imports under ``if TYPE_CHECKING:`` do not run and are not counted. Each failure names the
importing file and line.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent / "toolkit"

LAYERS: tuple[tuple[str, ...], ...] = (
    ("toolkit._version", "toolkit.errors", "toolkit._stage", "toolkit.keys", "toolkit.background"),
    ("toolkit.io", "toolkit._checks", "toolkit.schemas", "toolkit.artefacts"),
    ("toolkit.condition", "toolkit.plans"),
    ("toolkit.controller", "toolkit.sim"),
    ("toolkit.response",),
    ("toolkit.ingest", "toolkit.design"),
    ("toolkit.certify", "toolkit.export"),
    ("toolkit.verify", "toolkit.campaign"),
    ("toolkit.plots",),
    ("toolkit.report",),
    ("toolkit.cli", "toolkit.__main__", "toolkit"),
)
"""Modules and packages from the lowest layer up; a module is in the layer of its package."""

HOOKS: frozenset[tuple[str, str, str]] = frozenset(
    {
        ("toolkit.response", "Response.plot", "toolkit.plots"),
        ("toolkit.design.document", "MarginPlot.plot", "toolkit.plots"),
        ("toolkit.design.document", "MarginPlot.save_plot", "toolkit.plots"),
        ("toolkit.export", "ExportResult.plot", "toolkit.plots"),
        ("toolkit.verify.verification", "Verification.plot", "toolkit.report"),
        ("toolkit.verify.verification", "Verification.write_report", "toolkit.report"),
    }
)
"""The lazy presentation hooks: (importing module, function, imported module)."""

FOUNDATION = frozenset(
    {
        "toolkit._checks",
        "toolkit._version",
        "toolkit.errors",
        "toolkit.io",
        "toolkit.plans",
        "toolkit.schemas",
    }
)
"""What ``toolkit/sim/`` may import besides itself."""


@dataclass(frozen=True)
class Import:
    """One import statement that runs: who imports what, where."""

    source: str  # importing module
    target: str  # imported module
    names: tuple[str, ...]  # names taken from it (empty for ``import x``)
    file: str
    line: int
    function: str | None  # qualified name of the enclosing function, None at module level

    def where(self) -> str:
        return f"{self.file}:{self.line}"


def module_name(path: Path, root: Path) -> str:
    """``toolkit/design/graph.py`` -> ``toolkit.design.graph``; a package is its ``__init__``."""
    parts = list(path.relative_to(root.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def package_of(module: str, is_package: bool) -> str:
    """The package a module belongs to (a package's ``__init__`` belongs to the package)."""
    return module if is_package else module.rpartition(".")[0]


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def imports_of(path: Path, root: Path, modules: set[str]) -> list[Import]:
    """The run-time imports of a file that name a module of the tree, with their function."""
    source = module_name(path, root)
    is_package = path.name == "__init__.py"
    relative_base = package_of(source, is_package)
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found: list[Import] = []
    shown = str(path.relative_to(root.parent))

    def resolve(node: ast.ImportFrom) -> str:
        if node.level == 0:
            return node.module or ""
        base = relative_base.split(".")
        base = base[: len(base) - (node.level - 1)]
        return ".".join(base + ([node.module] if node.module else []))

    def visit(node: ast.AST, function: str | None, scope: list[str]) -> None:
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            for child in node.orelse:
                visit(child, function, scope)
            return
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name in modules:
                    found.append(Import(source, alias.name, (), shown, node.lineno, function))
            return
        if isinstance(node, ast.ImportFrom):
            base = resolve(node)
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                if sub in modules:  # ``from toolkit import plots`` imports a module
                    found.append(Import(source, sub, (), shown, node.lineno, function))
                elif base in modules:
                    found.append(Import(source, base, (alias.name,), shown, node.lineno, function))
            return
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            inner = [*scope, node.name]
            for child in node.body:
                visit(child, ".".join(inner), inner)
            return
        if isinstance(node, ast.ClassDef):
            inner = [*scope, node.name]
            for child in node.body:
                visit(child, function, inner)
            return
        for child in ast.iter_child_nodes(node):
            visit(child, function, scope)

    visit(tree, None, [])
    return found


def collect(root: Path) -> tuple[list[Import], dict[str, bool]]:
    """Every run-time import between modules of the tree under ``root`` (templates excluded)."""
    files = [p for p in sorted(root.rglob("*.py")) if "templates" not in p.parts]
    packages = {module_name(p, root): p.name == "__init__.py" for p in files}
    modules = set(packages)
    found = [imp for p in files for imp in imports_of(p, root, modules)]
    return found, packages


def layer_of(module: str, layers: tuple[tuple[str, ...], ...]) -> int:
    """The layer of ``module``: of its own name, or of the longest listed package it is in (the
    root package matches only itself)."""
    best, rank = -1, -1
    for i, layer in enumerate(layers):
        for name in layer:
            inside = "." in name and module.startswith(name + ".")
            if (module == name or inside) and len(name) > best:
                best, rank = len(name), i
    if rank < 0:
        raise AssertionError(f"module {module} is in no layer: add it to LAYERS")
    return rank


def is_hook(imp: Import, hooks: frozenset[tuple[str, str, str]]) -> bool:
    """A listed lazy presentation hook: inside its function, importing its module."""
    return imp.function is not None and (imp.source, imp.function, imp.target) in hooks


def upward(imports: list[Import], layers, hooks) -> list[str]:
    """Imports of a higher layer that are not listed hooks."""
    return [
        f"{imp.where()}: {imp.source} imports {imp.target}, a higher layer"
        for imp in imports
        if layer_of(imp.target, layers) > layer_of(imp.source, layers) and not is_hook(imp, hooks)
    ]


def cycles(imports: list[Import], hooks) -> list[str]:
    """Import cycles among run-time imports, the listed hooks left out: one line per back edge
    of a depth-first search, each import of the cycle with its file and line."""
    edges: dict[str, list[Import]] = {}
    for imp in imports:
        if not is_hook(imp, hooks) and imp.source != imp.target:
            edges.setdefault(imp.source, []).append(imp)
    found: list[str] = []
    done: set[str] = set()
    path: list[Import] = []  # the imports from the search's root to the current module
    on_path: dict[str, int] = {}  # module -> index in ``path`` of the import leaving it

    def walk(module: str) -> None:
        on_path[module] = len(path)
        for imp in edges.get(module, []):
            if imp.target in on_path:
                loop = [*path[on_path[imp.target] :], imp]
                found.append(" -> ".join(f"{e.source} ({e.where()})" for e in loop))
            elif imp.target not in done:
                path.append(imp)
                walk(imp.target)
                path.pop()
        del on_path[module]
        done.add(module)

    for module in sorted(edges):
        if module not in done:
            walk(module)
    return found


def private_across_packages(imports: list[Import], packages: dict[str, bool]) -> list[str]:
    """``from X import _name`` where X is in another package than the importer."""
    bad = []
    for imp in imports:
        private = [n for n in imp.names if n.startswith("_") and not n.startswith("__")]
        if not private:
            continue
        mine = package_of(imp.source, packages[imp.source])
        theirs = package_of(imp.target, packages[imp.target])
        if mine != theirs:
            bad.append(
                f"{imp.where()}: {imp.source} imports {', '.join(private)} from {imp.target}, "
                f"another package's private name"
            )
    return bad


def sim_beyond_foundation(imports: list[Import], foundation: frozenset[str]) -> list[str]:
    """Imports of ``toolkit.sim`` modules that reach beyond the rig and the foundation."""
    return [
        f"{imp.where()}: {imp.source} imports {imp.target}; the rig imports only the foundation"
        for imp in imports
        if imp.source.startswith("toolkit.sim")
        and not imp.target.startswith("toolkit.sim")
        and imp.target not in foundation
    ]


# ---------------------------------------------------------------------------------------------
# The toolkit
# ---------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def toolkit_imports() -> tuple[list[Import], dict[str, bool]]:
    return collect(ROOT)


def test_every_module_has_a_layer(toolkit_imports) -> None:
    _, packages = toolkit_imports
    for module in packages:
        layer_of(module, LAYERS)


def test_no_import_cycle_at_run_time(toolkit_imports) -> None:
    imports, _ = toolkit_imports
    found = cycles(imports, HOOKS)
    assert not found, "import cycles:\n" + "\n".join(found)


def test_upward_imports_are_only_the_listed_hooks(toolkit_imports) -> None:
    imports, _ = toolkit_imports
    found = upward(imports, LAYERS, HOOKS)
    assert not found, "\n".join(found)
    used = {(i.source, i.function, i.target) for i in imports if i.function}
    assert HOOKS <= used, f"hooks listed but not in the code: {sorted(HOOKS - used)}"


def test_no_private_name_crosses_a_package(toolkit_imports) -> None:
    imports, packages = toolkit_imports
    found = private_across_packages(imports, packages)
    assert not found, "\n".join(found)


def test_the_rig_imports_only_the_foundation(toolkit_imports) -> None:
    imports, _ = toolkit_imports
    assert any(i.source.startswith("toolkit.sim") for i in imports)
    found = sim_beyond_foundation(imports, FOUNDATION)
    assert not found, "\n".join(found)


# ---------------------------------------------------------------------------------------------
# The checks themselves find what they look for
# ---------------------------------------------------------------------------------------------
def _tree(root: Path, files: dict[str, str]) -> Path:
    for name, text in files.items():
        path = root / "toolkit" / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
    return root / "toolkit"


def test_the_checks_report_each_broken_rule_with_file_and_line(tmp_path: Path) -> None:
    root = _tree(
        tmp_path,
        {
            "__init__.py": "",
            "errors.py": "",
            "condition.py": "from toolkit.design.graph import _interior\n",
            "plots.py": "from toolkit.response import Response\n",
            "design/__init__.py": "",
            "design/graph.py": "import toolkit.condition\n\ndef _interior():\n    pass\n",
            "response/__init__.py": (
                "from typing import TYPE_CHECKING\n"
                "if TYPE_CHECKING:\n    from toolkit.verify import Verification\n"
                "class Response:\n    def plot(self):\n        from toolkit.plots import x\n"
                "    def other(self):\n        from toolkit import plots\n"
            ),
            "verify.py": "",
            "sim/__init__.py": "from toolkit.condition import margin\n",
        },
    )
    imports, packages = collect(root)
    layers = (
        ("toolkit.errors",),
        ("toolkit.condition", "toolkit.sim"),
        ("toolkit.response",),
        ("toolkit.design", "toolkit.verify"),
        ("toolkit.plots",),
        ("toolkit",),
    )
    hooks = frozenset({("toolkit.response", "Response.plot", "toolkit.plots")})
    assert cycles(imports, hooks) == [
        "toolkit.condition (toolkit/condition.py:1) -> "
        "toolkit.design.graph (toolkit/design/graph.py:1)",
        "toolkit.plots (toolkit/plots.py:1) -> toolkit.response (toolkit/response/__init__.py:8)",
    ]
    assert upward(imports, layers, hooks) == [
        "toolkit/condition.py:1: toolkit.condition imports toolkit.design.graph, a higher layer",
        "toolkit/response/__init__.py:8: toolkit.response imports toolkit.plots, a higher layer",
    ]
    assert private_across_packages(imports, packages) == [
        "toolkit/condition.py:1: toolkit.condition imports _interior from toolkit.design.graph, "
        "another package's private name"
    ]
    assert sim_beyond_foundation(imports, frozenset({"toolkit.errors"})) == [
        "toolkit/sim/__init__.py:1: toolkit.sim imports toolkit.condition; the rig imports "
        "only the foundation"
    ]
    # the TYPE_CHECKING import of toolkit.verify runs never and is not an edge
    assert not any(i.target == "toolkit.verify" for i in imports)
