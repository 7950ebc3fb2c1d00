"""The layout rules of docs/architecture.md ("The layers"), checked from the imports (ast).

1. No import cycle at run time; the only imports that run upwards (to a higher layer) are the
   lazy presentation hooks listed in HOOKS, each inside its function.
2. No ``_private`` name is imported across packages: a helper two packages need moves down.
3. ``toolkit/sim/`` imports only the foundation: the rig knows nothing of design.

And the layout (docs/architecture.md, "a module per concept"): a package's ``__init__.py`` only
gathers its public names, in at most ``INIT_MAX_LINES`` lines, and no module is longer than
``MODULE_MAX_LINES`` lines.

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
    ("toolkit.io", "toolkit._checks", "toolkit.schemas", "toolkit.artefacts", "toolkit._process"),
    ("toolkit.condition", "toolkit.plans", "toolkit.manifest"),
    ("toolkit.controller", "toolkit.sim"),
    ("toolkit.evidence", "toolkit.brackets"),
    ("toolkit.response",),
    ("toolkit.ingest", "toolkit.design", "toolkit.identification"),
    ("toolkit.certify", "toolkit.export", "toolkit.runners"),
    ("toolkit.validation",),
    ("toolkit.verify", "toolkit.campaign"),
    ("toolkit.plots",),
    ("toolkit.report",),
    ("toolkit.cli", "toolkit.__main__", "toolkit"),
)
"""Modules and packages from the lowest layer up; a module is in the layer of its package."""

HOOKS: frozenset[tuple[str, str, str]] = frozenset(
    {
        ("toolkit.response.artefact", "Response.plot", "toolkit.plots"),
        ("toolkit.design.document", "MarginPlot.plot", "toolkit.plots"),
        ("toolkit.design.document", "MarginPlot.save_plot", "toolkit.plots"),
        ("toolkit.export.folder", "ExportResult.plot", "toolkit.plots"),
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

INIT_MAX_LINES = 150
"""Most lines of a package's ``__init__.py``: its docstring, imports and ``__all__``."""

MODULE_MAX_LINES = 950
"""Most lines of any module of the tree."""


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


def _gathers(node: ast.stmt, first: bool) -> bool:
    """A statement that only gathers names: the docstring, an import (``from __future__`` too),
    ``__all__``, imports under ``if TYPE_CHECKING:``, the call that makes a stage module callable
    (``callable_as(__name__, stage)``, :mod:`toolkit._stage`), or a lazy loader (PEP 562
    ``__getattr__`` and ``__dir__``, and the private constants they read)."""
    if isinstance(node, ast.Import | ast.ImportFrom):
        return True
    if isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant):
        return first and isinstance(node.value.value, str)
    if isinstance(node, ast.Assign | ast.AnnAssign | ast.AugAssign):
        targets = node.targets if isinstance(node, ast.Assign) else [node.target]
        names = [t.id for t in targets if isinstance(t, ast.Name)]
        if len(names) != len(targets) or node.value is None:
            return False
        if names == ["__all__"]:
            return True
        private = all(n.startswith("_") and not n.startswith("__") for n in names)
        try:
            ast.literal_eval(node.value)
        except ValueError:
            return False
        return private and not isinstance(node, ast.AugAssign)
    if isinstance(node, ast.If) and _is_type_checking(node.test):
        imports = all(isinstance(n, ast.Import | ast.ImportFrom) for n in node.body)
        return imports and not node.orelse
    if isinstance(node, ast.Expr) and isinstance(node.value, ast.Call):
        call = node.value
        return (
            isinstance(call.func, ast.Name)
            and call.func.id == "callable_as"
            and not call.keywords
            and len(call.args) == 2
            and isinstance(call.args[0], ast.Name)
            and call.args[0].id == "__name__"
            and isinstance(call.args[1], ast.Name)
        )
    return isinstance(node, ast.FunctionDef) and node.name in ("__getattr__", "__dir__")


def _statement(node: ast.stmt) -> str:
    """A statement named for a failure message: ``def f``, ``class C``, ``x = ...``."""
    if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
        return f"{'class' if isinstance(node, ast.ClassDef) else 'def'} {node.name}"
    if isinstance(node, ast.Assign | ast.AnnAssign | ast.AugAssign):
        targets = node.targets if isinstance(node, ast.Assign) else [node.target]
        return f"{', '.join(ast.unparse(t) for t in targets)} = ..."
    return type(node).__name__.lower()


def package_inits_beyond_gathering(root: Path, max_lines: int = INIT_MAX_LINES) -> list[str]:
    """Each package ``__init__.py`` longer than ``max_lines`` or holding more than its docstring,
    imports and ``__all__`` (see :func:`_gathers`): one line per file, at its first statement
    that does more, with how many do."""
    found = []
    for path in sorted(root.rglob("__init__.py")):
        if "templates" in path.parts:
            continue
        text = path.read_text(encoding="utf-8")
        shown = str(path.relative_to(root.parent))
        lines = len(text.splitlines())
        if lines > max_lines:
            found.append(f"{shown}: {lines} lines, more than {max_lines}")
        body = ast.parse(text, filename=str(path)).body
        more = [node for i, node in enumerate(body) if not _gathers(node, i == 0)]
        if more:
            also = f" (and {len(more) - 1} more statements)" if len(more) > 1 else ""
            found.append(
                f"{shown}:{more[0].lineno}: {_statement(more[0])}{also}; a package's __init__ "
                "only gathers its public names (docstring, imports, __all__)"
            )
    return found


def long_modules(root: Path, max_lines: int = MODULE_MAX_LINES) -> list[str]:
    """Each module of the tree (templates excluded) longer than ``max_lines`` lines."""
    found = []
    for path in sorted(root.rglob("*.py")):
        if "templates" in path.parts:
            continue
        lines = len(path.read_text(encoding="utf-8").splitlines())
        if lines > max_lines:
            found.append(f"{path.relative_to(root.parent)}: {lines} lines, more than {max_lines}")
    return found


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


def test_package_inits_only_gather_their_public_names() -> None:
    found = package_inits_beyond_gathering(ROOT)
    assert not found, "\n".join(found)


def test_no_module_is_longer_than_the_limit() -> None:
    found = long_modules(ROOT)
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


def test_the_layout_checks_find_an_init_that_does_more_and_a_long_module(tmp_path: Path) -> None:
    root = _tree(
        tmp_path,
        {
            "__init__.py": (
                '"""The root."""\n\nfrom __future__ import annotations\n\nimport importlib\n\n'
                '_STAGES = ("design",)\n__all__ = ["design"]\n\n\n'
                "def __getattr__(name):\n    return importlib.import_module(name)\n"
            ),
            "design/__init__.py": (
                '"""A stage."""\n\nfrom typing import TYPE_CHECKING\n\n'
                "from toolkit._stage import callable_as\nfrom toolkit.design.stage import design\n"
                "\nif TYPE_CHECKING:\n    from toolkit.response import Response\n\n"
                '__all__ = ["design"]\n\ncallable_as(__name__, design)\n'
            ),
            "response/__init__.py": (
                '"""Too much."""\n\nimport math\n\n__all__ = ["Response"]\n'
                'LIMIT = 3\n"""A documented constant."""\n\n\nclass Response:\n    pass\n'
            ),
            "export/__init__.py": "".join(f"from toolkit.x import n{i}\n" for i in range(151)),
            "verify.py": "x = 1\n" * 951,
            "export/templates/ros2/__init__.py": "print('a template')\n" * 951,
        },
    )
    assert package_inits_beyond_gathering(root) == [
        "toolkit/export/__init__.py: 151 lines, more than 150",
        "toolkit/response/__init__.py:6: LIMIT = ... (and 2 more statements); a package's "
        "__init__ only gathers its public names (docstring, imports, __all__)",
    ]
    assert long_modules(root) == ["toolkit/verify.py: 951 lines, more than 950"]
