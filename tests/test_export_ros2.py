"""Tests of toolkit.export.ros2: the ament_python package, checked statically (no ROS 2 runtime
runs here): package.xml validates with catkin_pkg, params.yaml has the ROS 2 structure and the
right flat shapes, the Python compiles, and the node's loop runs against the reference."""

from __future__ import annotations

import ast
import configparser
import importlib.util
import itertools
import math
import py_compile
from pathlib import Path
from types import ModuleType

import pytest
import yaml

from tests.test_export_c import awkward_table, toy_table
from tests.toy import sealed
from toolkit.controller import ControllerTable, pulse
from toolkit.errors import UsageError
from toolkit.export import export

_counter = itertools.count()


def load_package_module(path: Path) -> ModuleType:
    """Import one file of an exported package by path (a fresh module each time)."""
    spec = importlib.util.spec_from_file_location(f"exported_{next(_counter)}_{path.stem}", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def validate_package_xml(path: Path):
    """Parse and validate a package.xml with catkin_pkg; returns the package."""
    from catkin_pkg.package import parse_package

    warnings: list[str] = []
    package = parse_package(str(path), warnings=warnings)
    package.validate(warnings=warnings)
    assert not warnings, warnings
    return package


@pytest.fixture(scope="module")
def package(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("ros2") / "pulse_controller"
    export(
        toy_table(),
        target="ros2",
        uncertified=True,
        out=out,
        counts_per_rev=1024000,
        joint_name="joint1",
    )
    return out


def test_package_layout_and_manifest(package: Path) -> None:
    files = sorted(p.relative_to(package).as_posix() for p in package.rglob("*") if p.is_file())
    assert files == [
        ".toolkit-manifest.json",
        "README.md",
        "config/params.yaml",
        "launch/pulse_controller.launch.py",
        "package.xml",
        "pulse_controller/__init__.py",
        "pulse_controller/node.py",
        "pulse_controller/pulse_controller.py",
        "pulse_controller/pulse_loop.py",
        "resource/pulse_controller",
        "setup.cfg",
        "setup.py",
    ]
    pkg = validate_package_xml(package / "package.xml")
    assert pkg.name == "pulse_controller" and pkg.package_format == 3
    assert pkg.get_build_type() == "ament_python"
    assert {"rclpy", "std_msgs", "sensor_msgs", "launch_ros"} <= {d.name for d in pkg.exec_depends}
    sha = load_package_module(package / "pulse_controller/pulse_controller.py").TABLE_SHA256
    assert sha in pkg.description
    assert "No ROS 2 runtime runs in the toolkit's CI" in (package / "README.md").read_text()
    assert (package / "resource/pulse_controller").read_bytes() == b""
    cfg = configparser.ConfigParser()
    cfg.read(package / "setup.cfg")
    assert cfg["install"]["install_scripts"] == "$base/lib/pulse_controller"
    setup = ast.parse((package / "setup.py").read_text())
    call = next(
        n
        for n in ast.walk(setup)
        if isinstance(n, ast.Call) and getattr(n.func, "id", "") == "setup"
    )
    keywords = {k.arg: ast.literal_eval(k.value) for k in call.keywords if k.arg == "entry_points"}
    assert keywords["entry_points"] == {
        "console_scripts": ["pulse_controller_node = pulse_controller.node:main"]
    }


def compile_python(path: Path, scratch: Path) -> None:
    """Byte-compile a file (raises on a syntax error); the .pyc goes to ``scratch``."""
    py_compile.compile(str(path), cfile=str(scratch / "compiled.pyc"), doraise=True)


def test_python_compiles_and_the_runtime_uses_only_the_standard_library(
    package: Path, tmp_path: Path
) -> None:
    for f in package.rglob("*.py"):
        compile_python(f, tmp_path)
    allowed = {"__future__", "bisect", "math", "operator", "struct", "collections", "typing", "os"}
    ros = {"rclpy", "rcl_interfaces", "sensor_msgs", "std_msgs", "launch", "launch_ros"}
    ros |= {"ament_index_python", "setuptools"}
    for f in package.rglob("*.py"):
        tree = ast.parse(f.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                roots = {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                roots = {(node.module or "").split(".")[0]}
            else:
                continue
            assert roots <= allowed | ros, (f, roots)
            if f.name in ("pulse_controller.py", "pulse_loop.py"):
                assert roots <= allowed, (f, roots)


def test_params_yaml_has_the_ros2_structure_and_flat_shapes(package: Path) -> None:
    table = toy_table()
    doc = yaml.safe_load((package / "config/params.yaml").read_text())
    assert list(doc) == ["pulse_controller"]
    assert list(doc["pulse_controller"]) == ["ros__parameters"]
    p = doc["pulse_controller"]["ros__parameters"]
    # Every value is a scalar or a flat array of one type (ROS 2 cannot nest arrays).
    for key, value in p.items():
        if isinstance(value, list):
            assert value and len({type(v) for v in value}) == 1, key
            assert not isinstance(value[0], list | dict), key
        else:
            assert isinstance(value, int | float | str), key
    n = p["n_nodes"]
    assert n == len(table.torques) == len(p["displacements"]) == len(p["torque_lengths"])
    assert sum(p["torque_lengths"]) == len(p["torques"])
    assert all(isinstance(v, float) for v in p["torques"])
    assert all(isinstance(v, int) for v in p["displacements"] + p["torque_lengths"])
    assert isinstance(p["sample_period"], float) and isinstance(p["pulse_period"], float)
    assert isinstance(p["deadzone"], int) and isinstance(p["counts_per_rev"], int)
    # The flat arrays with their shape give back the table exactly.
    out, start = [], 0
    for length in p["torque_lengths"]:
        out.append(p["torques"][start : start + length])
        start += length
    assert out == [[float(v) for v in q] for q in table.torques]
    assert p["displacements"] == [int(d) for d in table.displacements]
    assert p["joint_name"] == "joint1" and p["counts_per_rev"] == 1024000


def test_node_core_from_the_parameters_matches_the_reference(package: Path) -> None:
    """What the rclpy node does with its parameters, without rclpy: unflatten, build the
    controller, run the loop."""
    table = toy_table()
    p = yaml.safe_load((package / "config/params.yaml").read_text())["pulse_controller"][
        "ros__parameters"
    ]
    node_source = (package / "pulse_controller/node.py").read_text()
    tree = ast.parse(node_source)
    (unflatten_def,) = [
        n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == "unflatten"
    ]
    namespace: dict = {}
    exec(compile(ast.Module([unflatten_def], []), "node.py", "exec"), namespace)
    torques = namespace["unflatten"](p["torques"], p["torque_lengths"])
    with pytest.raises(ValueError, match="sum to"):
        namespace["unflatten"](p["torques"][:-1], p["torque_lengths"])
    runtime = load_package_module(package / "pulse_controller/pulse_controller.py")
    loop_mod = load_package_module(package / "pulse_controller/pulse_loop.py")
    controller = runtime.PulseController(
        p["displacements"], torques, p["deadzone"], p["sample_period"], p["pulse_period"]
    )
    loop = loop_mod.PulseLoop(controller, p["counts_per_rev"], p["joint_name"])
    cpr = p["counts_per_rev"]
    t = 0.0
    for position, target in [(0, 100), (-40, 60), (5, 5), (1000, -200), (7, 9)]:
        loop.on_target(target)
        t += 1.0
        loop.on_joint_state(["joint1"], [position * 2 * math.pi / cpr], t)
        samples = loop.on_pulse_period(t + 0.5)
        assert samples == [float(v) for v in pulse(table, target - position)]
        emitted = []
        while (s := loop.next_sample(t + 0.6)) is not None:
            emitted.append(s)
        assert emitted == ([*samples, 0.0] if samples else [])
    # The node's declared parameter defaults are the embedded table.
    assert runtime.DISPLACEMENTS == tuple(p["displacements"])
    assert 'declare("torque_lengths"' in node_source and "read_only=True" in node_source


def test_launch_file_names_the_node_as_the_parameters_do(package: Path) -> None:
    text = (package / "launch/pulse_controller.launch.py").read_text()
    tree = ast.parse(text)
    node_calls = [
        n for n in ast.walk(tree) if isinstance(n, ast.Call) and getattr(n.func, "id", "") == "Node"
    ]
    (call,) = node_calls
    kw = {k.arg: k.value for k in call.keywords}
    assert ast.literal_eval(kw["name"]) == "pulse_controller"
    assert ast.literal_eval(kw["executable"]) == "pulse_controller_node"
    assert "generate_launch_description" in text


def test_options_names_and_determinism(tmp_path: Path) -> None:
    out = tmp_path / "never"
    with pytest.raises(UsageError, match="counts_per_rev"):
        export(toy_table(), target="ros2", uncertified=True, out=out)
    with pytest.raises(UsageError, match="ROS package name"):
        export(toy_table(), target="ros2", uncertified=True, out=out, name="Arm", counts_per_rev=10)
    doc = toy_table().to_dict()
    doc["nodes"] = [
        {"displacement": -3, "torque": [], "amplitude": None, "duration": None},
        {"displacement": 4, "torque": [], "amplitude": None, "duration": None},
    ]
    with pytest.raises(UsageError, match="no torque samples"):
        export(
            ControllerTable(sealed(doc)),
            target="ros2",
            uncertified=True,
            out=out,
            counts_per_rev=10,
        )
    assert not out.exists()
    trees = []
    for name in ("a", "b"):
        root = tmp_path / name
        export(
            awkward_table(4),
            target="ros2",
            uncertified=True,
            out=root,
            name="wrist",
            counts_per_rev=4096,
        )
        trees.append({q.relative_to(root): q.read_bytes() for q in root.rglob("*") if q.is_file()})
    assert trees[0] == trees[1]
    assert Path("wrist/node.py") in trees[0] and Path("launch/wrist.launch.py") in trees[0]
    p = yaml.safe_load(trees[0][Path("config/params.yaml")])["wrist"]["ros__parameters"]
    table = awkward_table(4)
    assert sum(p["torque_lengths"]) == len(p["torques"]) == sum(len(q) for q in table.torques)
