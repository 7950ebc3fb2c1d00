"""Data never becomes code: hostile strings in every free-text field, through every target.

Each string of :data:`HOSTILE` goes into every string field of a certified table (and as a key of
its free-form objects), one field at a time: either loading refuses it (a DataError naming the
field), or the four exports of the table holding it in every field that accepts it have the same
code as the exports of the clean table (``fuzz._inert.code_view``: C without comments, Python
without docstrings, YAML data, XML without comments, Make and CMake without comments) and no file
holds the marker ``PWNED``. The ROS options (maintainer, e-mail, licence, joint) are data by
design: each is refused or parses back as exactly the text given, in its place only.
"""

from __future__ import annotations

import copy
import functools
import json
import subprocess
from pathlib import Path
from typing import Any

import pytest

from fuzz._inert import HOSTILE, MARKER, code_view, differences
from tests.conftest import needs_gcc
from tests.test_verify import certified_table
from toolkit.controller import ControllerTable, table_sha256
from toolkit.errors import DataError, ToolkitError, UsageError
from toolkit.export import export

TARGETS = {
    "c": {},
    "python": {},
    "ros1": {"counts_per_rev": 4096},
    "ros2": {"counts_per_rev": 4096},
}


@functools.cache
def _clean_doc() -> dict[str, Any]:
    doc = certified_table().to_dict()
    doc["provenance"]["input"] = "response.parquet"
    return doc


def _text_fields(doc: dict[str, Any]) -> list[tuple[Any, ...]]:
    """The paths of the document's string values: one per list of strings, one per node."""
    paths: list[tuple[Any, ...]] = []

    def walk(value: Any, path: tuple[Any, ...]) -> None:
        if isinstance(value, dict):
            for k, v in value.items():
                walk(v, (*path, k))
        elif isinstance(value, list):
            first = next((i for i, v in enumerate(value) if isinstance(v, str)), None)
            if first is not None:
                paths.append((*path, first))
            for i, v in enumerate(value[:1] if path == ("nodes",) else value):
                if isinstance(v, dict | list):
                    walk(v, (*path, i))
        elif isinstance(value, str):
            paths.append(path)

    walk(doc, ())
    return paths


def _placed(doc: dict[str, Any], path: tuple[Any, ...], text: str) -> dict[str, Any]:
    out = copy.deepcopy(doc)
    *head, last = path
    where = out
    for key in head:
        where = where[key]
    where[last] = text
    return out


def _keyed(doc: dict[str, Any], where: str, text: str) -> dict[str, Any]:
    out = copy.deepcopy(doc)
    out["provenance"][where][text] = text
    return out


def _accepted(doc: dict[str, Any]) -> ControllerTable | None:
    try:
        table = ControllerTable(doc)
    except DataError as err:
        assert err.column, err  # the refusal names the field
        return None
    return table


def _exports(table: ControllerTable, root: Path) -> dict[str, dict[str, Any]]:
    """The code views of the table's four exports; no file may hold the marker."""
    views = {}
    for target, options in TARGETS.items():
        out = root / target
        export(table, target=target, out=out, **options)
        for path in out.rglob("*"):
            if path.is_file():
                assert "PWNED" not in path.read_text(encoding="utf-8"), path
        views[target] = code_view(out, data=[table_sha256(table)])
    return views


@pytest.fixture(scope="module")
def clean_views(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, Any]]:
    """The code views of the four exports of the clean table."""
    return _exports(ControllerTable(_clean_doc()), tmp_path_factory.mktemp("clean"))


@needs_gcc
@pytest.mark.parametrize("text", HOSTILE, ids=range(len(HOSTILE)))
def test_hostile_text_in_any_field_is_refused_or_inert(
    text: str, clean_views: dict[str, dict[str, Any]], tmp_path_factory: pytest.TempPathFactory
) -> None:
    doc = _clean_doc()
    accepted = []
    for path in _text_fields(doc):
        if _accepted(_placed(doc, path, text)) is not None:
            accepted.append(path)
    for where in ("options", "response_metadata"):
        if _accepted(_keyed(doc, where, text)) is not None:
            accepted.append(("key", where))
    # the fields that reach generated files refuse every hostile string
    for refused in (("provenance", "toolkit_version"), ("provenance", "input_sha256")):
        assert refused not in accepted
    hostile = copy.deepcopy(doc)
    for path in accepted:
        hostile = (
            _keyed(hostile, path[1], text) if path[0] == "key" else _placed(hostile, path, text)
        )
    table = _accepted(hostile)
    if table is None:  # each field alone is fine, all together not: nothing to export
        assert not accepted
        return
    root = tmp_path_factory.mktemp("hostile")
    try:
        views = _exports(table, root)
    except ToolkitError as err:  # refused at export (the evidence no longer matches): fine
        assert str(err).count("\n") == 0
        return
    for target in TARGETS:
        assert differences(clean_views[target], views[target]) == [], (target, accepted)


ROS_OPTIONS = ("maintainer", "maintainer_email", "license", "joint_name")


@needs_gcc
@pytest.mark.parametrize("option", ROS_OPTIONS)
def test_hostile_ros_options_are_refused_or_only_data(
    option: str, tmp_path_factory: pytest.TempPathFactory
) -> None:
    table = ControllerTable(_clean_doc())
    base = {"maintainer_email": "a@b.org"} if option != "maintainer_email" else {}
    marker = "m@b.org" if option == "maintainer_email" else MARKER
    ros = {"ros1": {}, "ros2": {}}
    clean_root = tmp_path_factory.mktemp("clean")
    for target in ros:
        out = clean_root / target
        export(table, target=target, out=out, counts_per_rev=4096, **base, **{option: marker})
        ros[target] = code_view(out, data=[marker])
    tried = refused = 0
    for text in HOSTILE:
        for target in ros:
            tried += 1
            out = tmp_path_factory.mktemp("hostile") / target
            try:
                export(table, target=target, out=out, counts_per_rev=4096, **base, **{option: text})
            except UsageError as err:
                refused += 1
                assert option in str(err) and not out.exists()
                continue
            view = code_view(out, data=[text])
            assert differences(ros[target], view) == [], (option, text, target)
    assert 0 < refused < tried  # some refused, some exported as data


@needs_gcc
def test_the_makefile_runs_no_shell_from_the_table(tmp_path: Path) -> None:
    """The tester's case: ``make -n test`` in the exported C package ran ``touch PWNED`` from
    ``provenance.toolkit_version``; now the version is refused, and a table that does reach the
    export (hostile text in every field that takes it) leaves make nothing to run but its own."""
    doc = _clean_doc()
    bad = _placed(doc, ("provenance", "toolkit_version"), HOSTILE[0])
    with pytest.raises(DataError, match="toolkit_version"):
        ControllerTable(bad)
    hostile = doc
    for path in _text_fields(doc):
        candidate = _placed(hostile, path, HOSTILE[1])
        if _accepted(candidate) is not None:
            hostile = candidate
    out = tmp_path / "c"
    export(ControllerTable(hostile), target="c", out=out)
    done = subprocess.run(
        ["make", "-n", "test"], cwd=out, capture_output=True, text=True, check=False
    )
    assert done.returncode == 0, done.stderr
    assert "PWNED" not in done.stdout + done.stderr
    assert not (out / "PWNED").exists() and not Path("PWNED").exists()
    assert json.dumps(hostile).count("PWNED") > 0  # the table did carry the text
