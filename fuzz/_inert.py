"""What an export does, apart from its comments and its data: to show that text is inert in it.

:func:`code_view` reduces each generated file to what its language executes or declares:

* C and C++ (``.c``, ``.h``, ``.cpp``): the source with its comments removed by the
  preprocessor itself (``gcc -fpreprocessed -dD -E -P``: directives kept, nothing included);
* Python (``.py``, ``setup.py``, scripts with a Python shebang): the syntax tree without its
  docstrings (``ast.dump``), so a file that does not parse fails here;
* YAML: the data ``yaml.safe_load`` reads;
* XML (``.xml``, ``.launch``): the canonical form without comments (a file that is not well
  formed fails here);
* Make and CMake: the lines that are not comments, after refusing a comment line that ends in a
  backslash (Make continues a comment there);
* README files: left out (documentation, read by people);
* anything else (test vectors): the text as it is.

Two exports of tables that differ only in free text have the same code view when that text is
inert: it sits in comments or is never written. Where a value is data by design (a ROS option:
the maintainer, the joint name), :func:`code_view` takes it out of the view (``data``), replaced
by ``MARKER`` wherever a string equals it or contains it, in the parsed string values only.
"""

from __future__ import annotations

import ast
import shutil
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

__all__ = ["HOSTILE", "MARKER", "check_inert", "code_view", "differences"]

MARKER = "MARKER"
"""What a data value is replaced by in a view."""

HOSTILE = (
    "0.1.0\nX := $(shell touch PWNED)\n#",
    "$(shell touch PWNED)",
    "*/ int PWNED(void) { return 1; } /*",
    '*/\n#include "/etc/passwd"\n/* PWNED',
    '"""\nimport os; os.system("touch PWNED")\n"""',
    "'''; PWNED = 1; '''",
    "\\\nPWNED = 1",
    "PWNED: {evil: 1}\nnew_key: PWNED",
    "#PWNED",
    '</description><PWNED/><description>"',
    "-->PWNED<!--",
    "@@{package}PWNED",
    "'; touch PWNED; '",
    "PWNED\u2028import os",
    "PWNED\u202e/* */",
    "PWNED\x00",
    "PWNED\ud800",
    "  PWNED  ",
    "PWNED" * 400,
    "a@PWNED.org$(PWNED)&lt;`PWNED`",
)
"""Strings that would be code if written verbatim into C, Make, CMake, YAML, XML, Python or a
shell, each carrying the marker PWNED."""


_C = {".c": "c", ".h": "c", ".cpp": "c++", ".hpp": "c++"}


def _c_code(path: Path, language: str) -> str:
    gcc = shutil.which("gcc")
    if gcc is None:
        raise RuntimeError("gcc is needed to strip C comments")
    done = subprocess.run(
        [gcc, "-fpreprocessed", "-dD", "-E", "-P", "-x", language, str(path)],
        capture_output=True,
        text=True,
        check=False,
    )
    if done.returncode != 0:
        raise AssertionError(f"{path.name}: the preprocessor refused it: {done.stderr.strip()}")
    return done.stdout


def _unmark(value: str, data: list[str]) -> str:
    for d in data:
        if d:
            value = value.replace(d, MARKER)
    return value


class _Strings(ast.NodeTransformer):
    """Drop docstrings, take data values out of string constants."""

    def __init__(self, data: list[str]) -> None:
        self.data = data

    def _body(self, node: Any) -> Any:
        body = node.body
        if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
            if isinstance(body[0].value.value, str):
                node.body = body[1:] or [ast.Pass()]
        return self.generic_visit(node)

    visit_Module = visit_FunctionDef = visit_AsyncFunctionDef = visit_ClassDef = _body

    def visit_Constant(self, node: ast.Constant) -> ast.Constant:
        if isinstance(node.value, str):
            return ast.Constant(_unmark(node.value, self.data))
        return node


def _python_code(text: str, name: str, data: list[str]) -> str:
    try:
        tree = ast.parse(text, filename=name)
    except SyntaxError as err:
        raise AssertionError(f"{name}: not Python any more ({err})") from None
    return ast.dump(_Strings(data).visit(tree))


def _yaml_data(value: Any, data: list[str]) -> Any:
    if isinstance(value, dict):
        return {_yaml_data(k, data): _yaml_data(v, data) for k, v in value.items()}
    if isinstance(value, list):
        return [_yaml_data(v, data) for v in value]
    return _unmark(value, data) if isinstance(value, str) else value


def _xml_code(text: str, name: str, data: list[str]) -> str:
    try:
        root = ET.fromstring(text.encode("utf-8"))
    except ET.ParseError as err:
        raise AssertionError(f"{name}: not well-formed XML any more ({err})") from None
    for element in root.iter():
        if element.text:
            element.text = _unmark(element.text, data)
        if element.tail:
            element.tail = _unmark(element.tail, data)
        for key, value in list(element.attrib.items()):
            element.attrib[key] = _unmark(value, data)
    return ET.canonicalize(ET.tostring(root, encoding="unicode"), with_comments=False)


def _make_code(text: str, name: str) -> str:
    kept = []
    for number, line in enumerate(text.splitlines(), 1):
        if line.lstrip().startswith("#"):
            if line.endswith("\\"):
                raise AssertionError(f"{name}:{number}: a comment continued onto the next line")
            continue
        kept.append(line)
    return "\n".join(kept)


def code_view(folder: Path, *, data: list[str] | None = None) -> dict[str, Any]:
    """Each file of an export folder reduced to its code (see the module docstring).

    Parameters
    ----------
    folder : Path
        The export folder.
    data : list of str, optional
        Values that are data by design, taken out of parsed string values.

    Returns
    -------
    dict
        Relative path -> the file's code view.

    Raises
    ------
    AssertionError
        A file no longer parses in its language, or a Make comment continues onto code.
    """
    import yaml

    values = list(data or [])
    view: dict[str, Any] = {}
    for path in sorted(p for p in folder.rglob("*") if p.is_file()):
        rel = path.relative_to(folder).as_posix()
        if rel.startswith(".toolkit"):
            continue
        raw = path.read_bytes()
        text = raw.decode("utf-8")
        if path.suffix in _C:
            view[rel] = _c_code(path, _C[path.suffix])
        elif path.suffix == ".py" or text.startswith("#!/usr/bin/env python"):
            view[rel] = _python_code(text, rel, values)
        elif path.suffix == ".yaml":
            view[rel] = _yaml_data(yaml.safe_load(text), values)
        elif path.suffix in (".xml", ".launch"):
            view[rel] = _xml_code(text, rel, values)
        elif path.name in ("Makefile", "CMakeLists.txt"):
            view[rel] = _make_code(text, rel)
        elif path.suffix == ".md":
            continue  # documentation, read by people: neither code nor data
        else:
            view[rel] = _unmark(text, values)
    return view


def differences(a: dict[str, Any], b: dict[str, Any]) -> list[str]:
    """The files whose code views differ, or that only one export has.

    Parameters
    ----------
    a, b : dict
        Two code views (:func:`code_view`).

    Returns
    -------
    list of str
        The relative paths, sorted.
    """
    return sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))


def check_inert(folder: Path) -> None:
    """An export holds no hostile text and every generated file still parses in its language.

    Parameters
    ----------
    folder : Path
        An export folder made from a table that may hold strings of :data:`HOSTILE`.

    Raises
    ------
    AssertionError
        A file holds the marker ``PWNED`` (hostile text written verbatim, in a comment or not),
        or no longer parses (:func:`code_view`).
    """
    for path in folder.rglob("*"):
        if path.is_file() and b"PWNED" in path.read_bytes():
            raise AssertionError(f"{path.relative_to(folder)}: holds hostile text from the input")
    code_view(folder)
