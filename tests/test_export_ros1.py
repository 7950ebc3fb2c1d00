"""Tests of toolkit.export.ros1: the catkin package, its loop against the reference, a catkin
build, and the node end to end under ROS 1 (roscore, rosparam, the exported rospy node and a node
wrapping the bundled simulated rig).

The ROS processes run under Debian's /usr/bin/python3 (rospy lives in its dist-packages); the rig
node runs under the toolkit's interpreter with that folder appended to sys.path
(toolkit.export.ros1_rig). Every process is started in its own session and stopped by its process
group, even when a test fails. Without ROS 1 the end-to-end tests skip, except under CI=true.
"""

from __future__ import annotations

import ast
import contextlib
import functools
import json
import math
import os
import re
import signal
import socket
import stat
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
import xmlrpc.client
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml

from tests.test_export_c import toy_table
from tests.test_export_ros2 import compile_python, load_package_module, validate_package_xml
from toolkit.controller import ControllerTable, pulse
from toolkit.design import design
from toolkit.errors import UsageError
from toolkit.export import export, ros1
from toolkit.export.common import template_text
from toolkit.ingest import ingest
from toolkit.sim import grid_shapes, load_rig, simulate_campaign
from toolkit.sim.ros1_rig import RigBridge

SYSTEM_PYTHON = "/usr/bin/python3"
SYSTEM_PATH = "/usr/bin:/bin:/usr/sbin:/sbin"
IN_CI = os.environ.get("CI", "").lower() == "true"


def _ros1_missing() -> str | None:
    """Why ROS 1 cannot run here, or None."""
    if not Path(SYSTEM_PYTHON).exists():
        return f"{SYSTEM_PYTHON} is not installed"
    for tool in ("roscore", "rosparam", "rostopic"):
        if not Path("/usr/bin", tool).exists():
            return f"{tool} is not installed (Debian: apt-get install ros-core)"
    probe = subprocess.run(
        [SYSTEM_PYTHON, "-c", "import rospy, std_msgs.msg, sensor_msgs.msg"],
        capture_output=True,
        check=False,
    )
    if probe.returncode != 0:
        return "rospy, std_msgs or sensor_msgs missing for /usr/bin/python3"
    return None


def require(reason: str | None) -> None:
    """Skip for a missing tool, or fail under CI=true where it must run."""
    if reason is None:
        return
    if IN_CI:
        pytest.fail(f"CI=true but ROS 1 is unavailable: {reason}")
    pytest.skip(reason)


# ---------------------------------------------------------------------------------------------
# A controller designed on the bundled paper rig (so that it positions the simulated joint)
# ---------------------------------------------------------------------------------------------
@functools.cache
def _paper_document(folder: str) -> dict:
    rig = load_rig("paper")
    shapes = grid_shapes("fine", durations=[0.001, 0.003, 0.005, 0.009], amplitude_step=0.5)
    experiments = Path(folder) / "experiments.parquet"
    pq.write_table(simulate_campaign(rig, shapes, reps=10, seed=1), experiments)
    response = Path(folder) / "response.parquet"
    ingest(experiments, fit=False).write(response)
    table = design(
        response, alpha=0.5, range=128, sample_period=rig.sample_period, pulse_period=0.1
    ).table
    return table.to_dict()


@pytest.fixture(scope="module")
def paper_table(tmp_path_factory: pytest.TempPathFactory) -> ControllerTable:
    return ControllerTable(_paper_document(str(tmp_path_factory.mktemp("paper"))))


@pytest.fixture(scope="module")
def toy_package(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("ros1") / "pulse_controller"
    export(
        toy_table(),
        target="ros1",
        uncertified=True,
        out=out,
        counts_per_rev=1024000,
        joint_name="joint1",
    )
    return out


# ---------------------------------------------------------------------------------------------
# The package's files
# ---------------------------------------------------------------------------------------------
def test_package_layout_manifest_and_provenance(toy_package: Path, tmp_path: Path) -> None:
    files = sorted(p.relative_to(toy_package).as_posix() for p in toy_package.rglob("*"))
    files = [f for f in files if (toy_package / f).is_file()]
    assert files == [
        ".toolkit-manifest.json",
        "CMakeLists.txt",
        "README.md",
        "config/pulse_controller.yaml",
        "launch/pulse_controller.launch",
        "launch/pulse_controller_runner.launch",
        "package.xml",
        "scripts/pulse_controller_node",
        "scripts/pulse_controller_runner",
        "setup.py",
        "src/c/pulse_controller.c",
        "src/c/pulse_controller.h",
        "src/c/pulse_table.c",
        "src/c/pulse_table.h",
        "src/c/test_vectors/pulse.txt",
        "src/c/tests/test_pulse_controller.c",
        "src/pulse_controller/__init__.py",
        "src/pulse_controller/pulse_controller.py",
        "src/pulse_controller/pulse_loop.py",
        "src/pulse_controller_node.cpp",
    ]
    # the C runtime is the C export's, byte for byte
    export(toy_table(), target="c", uncertified=True, out=tmp_path / "c")
    for f in ros1.C_RUNTIME_FILES:
        assert (toy_package / "src/c" / f).read_bytes() == (tmp_path / "c" / f).read_bytes(), f
    pkg = validate_package_xml(toy_package / "package.xml")
    assert pkg.name == "pulse_controller" and pkg.package_format == 3
    assert {d.name for d in pkg.exec_depends} == {"roscpp", "rospy", "std_msgs", "sensor_msgs"}
    assert {d.name for d in pkg.build_depends} == {"roscpp", "std_msgs", "sensor_msgs"}
    assert {d.name for d in pkg.buildtool_depends} >= {"catkin"}
    assert pkg.get_build_type() == "catkin"
    sha = load_package_module(toy_package / "src/pulse_controller/pulse_controller.py").TABLE_SHA256
    assert sha in pkg.description
    for f in ("package.xml", "CMakeLists.txt", "config/pulse_controller.yaml", "README.md"):
        assert sha in (toy_package / f).read_text(), f
    config = (toy_package / "config/pulse_controller.yaml").read_text()
    assert f"Designed from response data sha256: {toy_table().provenance['input_sha256']}" in config
    node = toy_package / "scripts/pulse_controller_node"
    assert stat.S_IMODE(node.stat().st_mode) == 0o755
    assert node.read_text().startswith("#!/usr/bin/env python3\n")
    for f in [node, *toy_package.rglob("*.py")]:
        compile_python(f, tmp_path)
    imported = set()
    for f in [node, *(toy_package / "src").rglob("*.py")]:
        for n in ast.walk(ast.parse(f.read_text())):
            if isinstance(n, ast.Import):
                imported |= {a.name.split(".")[0] for a in n.names}
            elif isinstance(n, ast.ImportFrom) and n.level == 0:
                imported.add((n.module or "").split(".")[0])
    stdlib = {"__future__", "bisect", "collections", "math", "operator", "os", "struct", "sys"}
    stdlib.add("threading")
    assert imported == stdlib | {"typing", "rospy", "sensor_msgs", "std_msgs", "pulse_controller"}
    launch = ET.parse(toy_package / "launch/pulse_controller.launch").getroot()
    assert launch.tag == "launch"
    (node_el,) = launch.findall("node")
    # the type is picked by impl:=py|cpp (roslaunch resolves it: test_catkin_make_builds_...)
    assert "'py': 'pulse_controller_node', 'cpp': 'pulse_controller_cpp_node'" in node_el.get(
        "type"
    )
    assert node_el.find("rosparam").get("command") == "load"
    cmake = (toy_package / "CMakeLists.txt").read_text()
    assert "catkin_install_python(PROGRAMS scripts/pulse_controller_node" in cmake
    assert "add_executable(pulse_controller_cpp_node src/pulse_controller_node.cpp)" in cmake


def test_rosparam_yaml_holds_the_table_exactly(toy_package: Path) -> None:
    table = toy_table()
    params = yaml.safe_load((toy_package / "config/pulse_controller.yaml").read_text())
    assert params["displacements"] == [int(d) for d in table.displacements]
    assert params["torques"] == [[float(v) for v in q] for q in table.torques]
    assert all(isinstance(v, float) for q in params["torques"] for v in q)
    assert params["deadzone"] == table.deadzone and isinstance(params["deadzone"], int)
    assert params["sample_period"] == table.sample_period
    assert params["pulse_period"] == table.pulse_period
    assert params["counts_per_rev"] == 1024000 and params["joint_name"] == "joint1"
    assert params["range"] == table.range and params["max_pulses"] == table.max_pulses


@pytest.mark.ros
def test_launch_file_loads_the_parameters_with_roslaunch(toy_package: Path) -> None:
    if not Path("/usr/bin/roslaunch").exists():
        require("roslaunch is not installed (Debian: apt-get install ros-core)")
    env = {
        "PATH": SYSTEM_PATH,
        "HOME": str(toy_package.parent),
        "ROS_HOME": str(toy_package.parent / "ros_home"),
        "ROS_PACKAGE_PATH": str(toy_package.parent),
    }
    out = subprocess.run(
        ["roslaunch", "--dump-params", "pulse_controller", "pulse_controller.launch"],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    dumped = yaml.safe_load(out.stdout)
    params = yaml.safe_load((toy_package / "config/pulse_controller.yaml").read_text())
    assert {k: dumped[f"/pulse_controller/{k}"] for k in params} == params


def test_names_and_options_are_checked(tmp_path: Path) -> None:
    out = tmp_path / "never"
    for name in ("Pulse", "pulse-controller", "1pulse", "p", "pulse__ctl", "pulse_", "_p"):
        with pytest.raises(UsageError, match="ROS package name"):
            export(
                toy_table(),
                target="ros1",
                uncertified=True,
                out=out,
                name=name,
                counts_per_rev=4096,
            )
    with pytest.raises(UsageError, match="counts_per_rev"):
        export(toy_table(), target="ros1", uncertified=True, out=out)
    for bad in (0, -5, 4096.0, True, "4096"):
        with pytest.raises(UsageError, match="counts_per_rev"):
            export(toy_table(), target="ros1", uncertified=True, out=out, counts_per_rev=bad)
    with pytest.raises(UsageError, match="e-mail"):
        export(
            toy_table(),
            target="ros1",
            uncertified=True,
            out=out,
            counts_per_rev=4096,
            maintainer_email="x",
        )
    with pytest.raises(UsageError, match="unknown option"):
        export(
            toy_table(), target="ros1", uncertified=True, out=out, counts_per_rev=4096, dac_bits=12
        )
    assert not out.exists()
    ok = tmp_path / "arm_joint2"
    export(
        toy_table(),
        target="ros1",
        uncertified=True,
        out=ok,
        name="arm_joint2",
        counts_per_rev=4096,
        maintainer="A & B <lab>",
        maintainer_email="lab@example.org",
    )
    pkg = validate_package_xml(ok / "package.xml")
    assert pkg.name == "arm_joint2" and pkg.maintainers[0].name == "A & B <lab>"
    assert (ok / "scripts/arm_joint2_node").exists() and (ok / "launch/arm_joint2.launch").exists()


def test_reexport_is_byte_identical(tmp_path: Path) -> None:
    trees = []
    for name in ("a", "b"):
        export(
            toy_table(), target="ros1", uncertified=True, out=tmp_path / name, counts_per_rev=2000
        )
        root = tmp_path / name
        trees.append({p.relative_to(root): p.read_bytes() for p in root.rglob("*") if p.is_file()})
    assert trees[0] == trees[1]


# ---------------------------------------------------------------------------------------------
# The loop of the node, without ROS
# ---------------------------------------------------------------------------------------------
def _loop_modules(package: Path):
    runtime = load_package_module(package / "src/pulse_controller/pulse_controller.py")
    loop = load_package_module(package / "src/pulse_controller/pulse_loop.py")
    return runtime, loop


def test_loop_emits_the_reference_pulse_then_zero_and_waits_for_fresh_states(
    toy_package: Path,
) -> None:
    table = toy_table()
    runtime, loop_mod = _loop_modules(toy_package)
    params = yaml.safe_load((toy_package / "config/pulse_controller.yaml").read_text())
    controller = runtime.PulseController(
        params["displacements"],
        params["torques"],
        params["deadzone"],
        params["sample_period"],
        params["pulse_period"],
    )
    loop = loop_mod.PulseLoop(controller, params["counts_per_rev"], params["joint_name"])
    cpr = params["counts_per_rev"]

    def rad(counts: int) -> float:
        return counts * 2 * math.pi / cpr

    assert loop.on_pulse_period(0.0) is None  # no target, no state
    loop.on_target(1000)
    assert loop.on_pulse_period(0.1) is None  # no state yet
    assert not loop.on_joint_state(["other"], [rad(5)], 0.15)
    assert loop.on_joint_state(["other", "joint1"], [rad(5), rad(930)], 0.15)
    samples = loop.on_pulse_period(0.2)
    assert samples == [float(v) for v in pulse(table, 70)]
    assert loop.last_error == 70 and loop.emitting and loop.pulses == 1
    assert loop.on_pulse_period(0.2005) is None  # one pulse at a time
    emitted = []
    t = 0.2
    while (s := loop.next_sample(t)) is not None:
        emitted.append(s)
        t += table.sample_period
    assert emitted == [*samples, 0.0]
    assert not loop.emitting and loop.pulse_end == pytest.approx(t - table.sample_period)
    # A state measured before the pulse ended is stale: no decision.
    loop.on_joint_state(["joint1"], [rad(990)], 0.205)
    assert loop.on_pulse_period(0.3) is None
    loop.on_joint_state(["joint1"], [rad(999)], 0.25)
    assert loop.on_pulse_period(0.4) == []  # error 1: inside the deadzone
    assert loop.settled() and loop.next_sample(0.4) is None
    # The conversion is exact far from zero, in both directions.
    for counts in (-(10**9), -1, 0, 1, 123456789, 10**9):
        assert loop.counts(rad(counts)) == counts
    with pytest.raises(ValueError):
        loop_mod.PulseLoop(controller, 0)


def test_loop_never_emits_a_sample_beyond_the_table_torque(toy_package: Path) -> None:
    """A pulse with a sample beyond the largest node torque (or not finite) is cut: only its
    closing zero goes out, and the loop records what it cut."""
    _, loop_mod = _loop_modules(toy_package)

    class Controller:  # a runtime gone wrong: its pulse leaves the table's torques
        deadzone = 2
        torques = ((3.0, -5.0), (4.5,))

        def __init__(self, pulse: list[float]) -> None:
            self._pulse = pulse

        def pulse(self, error: int) -> list[float]:
            return self._pulse

    for bad, first in (
        ([1.0, -5.0000005], -5.0000005),
        ([math.nan, 1.0], math.nan),
        ([2.0, math.inf], math.inf),
    ):
        loop = loop_mod.PulseLoop(Controller(bad), 4096)
        assert loop.torque_limit == 5.0
        loop.on_target(100)
        loop.on_joint_state(["j"], [0.0], 1.0)
        assert loop.on_pulse_period(2.0) is None
        ((error, sample),) = loop.cut
        assert error == 100 and (sample == first or (math.isnan(sample) and math.isnan(first)))
        assert loop.emitting and loop.pulses == 0 and loop.last_error == 100
        assert loop.next_sample(2.001) == 0.0 and loop.next_sample(2.002) is None
        assert not loop.emitting and loop.pulse_end == 2.001
    # at the limit exactly, and of either sign, the pulse goes out
    loop = loop_mod.PulseLoop(Controller([-5.0, 5.0]), 4096)
    loop.on_target(100)
    loop.on_joint_state(["j"], [0.0], 1.0)
    assert loop.on_pulse_period(2.0) == [-5.0, 5.0] and not loop.cut


def test_timing_verdict_by_hand(toy_package: Path) -> None:
    """Refused when the median lateness exceeds half a sample period; a warning when the p99
    does; quantiles by the lower nearest rank (sorted[floor(q (n - 1))])."""
    _, loop_mod = _loop_modules(toy_package)
    period = 0.001
    assert loop_mod.quantile([3.0, 1.0, 2.0], 0.5) == 2.0
    assert loop_mod.quantile([4.0, 1.0, 3.0, 2.0], 0.5) == 2.0  # floor(1.5) = 1
    assert loop_mod.quantile(list(range(200)), 0.99) == 197
    assert loop_mod.timing_verdict([1e-4] * 200, period) == (
        "info",
        "sample period 0.001 s: lateness over 200 deadlines p50 0.0001 s, p99 0.0001 s, "
        "max 0.0001 s",
    )
    # 2 late of 200 stay above the p99 rank (197): no warning; 3 late reach it
    level, says = loop_mod.timing_verdict([1e-4] * 198 + [6e-4] * 2, period)
    assert level == "info" and says.endswith("p99 0.0001 s, max 0.0006 s")
    level, says = loop_mod.timing_verdict([1e-4] * 197 + [6e-4] * 3, period)
    assert level == "warning"
    assert says.endswith(
        "p99 0.0006 s, max 0.0006 s (1 % of the samples more than half a period late)"
    )
    # exactly half a period is held; just above it, from the median on, is refused
    assert loop_mod.timing_verdict([5e-4] * 200, period)[0] == "info"
    level, says = loop_mod.timing_verdict([1e-4] * 99 + [5.01e-4] * 101, period)
    assert level == "fatal"
    assert says.startswith("this machine cannot hold the sample period 0.001 s: lateness")
    assert says.endswith(
        "(the median exceeds half a sample period: every pulse would be stretched)"
    )
    assert loop_mod.timing_verdict([1e-4] * 101 + [5.01e-4] * 99, period)[0] == "warning"


def test_loop_and_rig_bridge_close_the_loop_without_ros(
    paper_table: ControllerTable, tmp_path: Path
) -> None:
    """The node's loop driving the simulated rig through the same calls as the two ROS nodes:
    the joint reaches each target within the deadzone, every pulse the reference pulse."""
    from toolkit.export.python import module_source

    namespace: dict = {}
    exec(compile(module_source(paper_table), "pulse_controller.py", "exec"), namespace)
    copy = tmp_path / "pulse_loop.py"  # the shipped file, loaded outside the source tree
    copy.write_text(template_text("common/pulse_loop.py"))
    loop_mod = load_package_module(copy)
    controller = namespace["PulseController"](
        [int(d) for d in paper_table.displacements],
        [[float(v) for v in q] for q in paper_table.torques],
        paper_table.deadzone,
        paper_table.sample_period,
        paper_table.pulse_period,
    )
    rig = load_rig("paper")
    bridge = RigBridge(rig, start=250_000, seed=2)
    loop = loop_mod.PulseLoop(controller, rig.counts_per_rev, "")
    t = 0.0
    for target in (250_100, 250_020, 249_930):
        loop.on_target(target)
        for _ in range(12):
            t += paper_table.pulse_period  # the rig at rest half a period after each pulse
            loop.on_joint_state(["j"], [bridge.position], t - paper_table.pulse_period / 2)
            samples = loop.on_pulse_period(t)
            if samples == []:
                break
            assert samples == [float(v) for v in pulse(paper_table, target - bridge.reading)]
            k = 0
            while (s := loop.next_sample(t + k * paper_table.sample_period)) is not None:
                record = bridge.effort(s)
                k += 1
            assert record is not None and list(record.samples) == samples
            assert not bridge.busy
        assert abs(target - bridge.reading) <= paper_table.deadzone, (target, bridge.reading)


def test_rig_bridge_applies_a_pulse_when_the_command_returns_to_zero() -> None:
    rig = load_rig("paper")
    bridge = RigBridge(rig, start=1000, seed=0)
    fresh = RigBridge(rig, start=1000, seed=0)
    assert bridge.effort(0.0) is None and not bridge.busy  # zero at rest: nothing happens
    for _ in range(5):
        assert bridge.effort(-20.0) is None
        assert bridge.busy
    record = bridge.effort(0.0)
    assert record is not None and not bridge.busy
    assert record.samples == (-20.0,) * 5 and record.reading_before == 1000
    assert record.reading_after == bridge.reading != 1000
    assert bridge.position == bridge.reading * 2 * math.pi / rig.counts_per_rev
    # The same physics as a campaign: Plant.run_pulses from the same state.
    run = fresh.plant.run_pulses(
        fresh.state, np.full((1, 5), -20.0), np.array([5]), horizon=10 * rig.record_length
    )
    assert int(run.reading[0]) == record.reading_after
    assert json.loads(record.to_json())["samples"] == [-20.0] * 5


# ---------------------------------------------------------------------------------------------
# A catkin build of the package
# ---------------------------------------------------------------------------------------------
@pytest.mark.ros
def test_catkin_make_builds_and_installs_the_package(toy_package: Path, tmp_path: Path) -> None:
    if not Path("/usr/bin/catkin_make").exists():
        require("catkin_make is not installed (Debian: apt-get install catkin)")
    ws = tmp_path / "ws"
    (ws / "src").mkdir(parents=True)
    subprocess.run(["cp", "-r", str(toy_package), str(ws / "src" / "pulse_controller")], check=True)
    env = {"PATH": SYSTEM_PATH, "HOME": str(tmp_path), "ROS_HOME": str(tmp_path / "ros")}
    for args in (["catkin_make"], ["catkin_make", "install"]):
        result = subprocess.run(
            args, cwd=ws, env=env, capture_output=True, text=True, timeout=300, check=False
        )
        assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    install = ws / "install"
    node = install / "lib/pulse_controller/pulse_controller_node"
    assert node.exists() and os.access(node, os.X_OK)
    installed = install / "lib/python3/dist-packages/pulse_controller/pulse_controller.py"
    assert (
        installed.read_bytes()
        == (toy_package / "src/pulse_controller/pulse_controller.py").read_bytes()
    )
    assert (install / "share/pulse_controller/config/pulse_controller.yaml").exists()
    assert (install / "share/pulse_controller/launch/pulse_controller.launch").exists()
    cpp_node = install / "lib/pulse_controller/pulse_controller_cpp_node"
    assert cpp_node.exists() and os.access(cpp_node, os.X_OK)
    # the C runtime as built into the package against its shipped test vectors
    vectors = subprocess.run(
        [
            str(ws / "devel/lib/pulse_controller/pulse_controller_vectors"),
            str(toy_package / "src/c/test_vectors"),
        ],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert vectors.returncode == 0, vectors.stdout + vectors.stderr
    assert " 0 failures" in vectors.stdout and "errors checked" in vectors.stdout
    # roslaunch picks the node by impl:=py|cpp, and refuses anything else by name
    launch_env = {
        **env,
        "CMAKE_PREFIX_PATH": str(ws / "devel"),
        "ROS_PACKAGE_PATH": str(ws / "src"),
    }
    for impl, executable in (
        ("py", "pulse_controller_node"),
        ("cpp", "pulse_controller_cpp_node"),
    ):
        args = subprocess.run(
            [
                "roslaunch",
                "--args",
                "/pulse_controller",
                "pulse_controller",
                "pulse_controller.launch",
                f"impl:={impl}",
            ],
            env=launch_env,
            capture_output=True,
            text=True,
            timeout=60,
            check=False,
        )
        assert args.returncode == 0, args.stderr
        command = [w for w in args.stdout.split() if "=" not in w]  # no environment, remaps
        assert command == [str(ws / "devel/lib/pulse_controller" / executable)], args.stdout
    bogus = subprocess.run(
        [
            "roslaunch",
            "--args",
            "/pulse_controller",
            "pulse_controller",
            "pulse_controller.launch",
            "impl:=java",
        ],
        env=launch_env,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert bogus.returncode != 0
    assert "impl_must_be_py_or_cpp" in bogus.stdout + bogus.stderr


# ---------------------------------------------------------------------------------------------
# End to end under ROS 1
# ---------------------------------------------------------------------------------------------
def _free_port(default: bool = True) -> int:
    """11311 when it is free and ``default``, else a free ephemeral port."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        if default and s.connect_ex(("127.0.0.1", 11311)) != 0:
            try:
                s2 = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                s2.bind(("127.0.0.1", 11311))
                s2.close()
                return 11311
            except OSError:
                pass
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _descends_from(pid: int, ancestor: int) -> bool:
    """Whether process ``pid`` is ``ancestor`` or one of its descendants (by /proc ppid)."""
    while pid > 1:
        if pid == ancestor:
            return True
        try:
            stat = Path(f"/proc/{pid}/stat").read_text()
        except OSError:
            return False
        pid = int(stat.rsplit(")", 1)[1].split()[1])  # the field after the state: ppid
    return False


class Ros:
    """roscore on loopback and the processes of a test, each in its own process group."""

    def __init__(self, home: Path) -> None:
        self.home = home
        self.env = {
            "PATH": SYSTEM_PATH,
            "HOME": str(home),
            "ROS_HOME": str(home / "ros"),
            "ROS_LOG_DIR": str(home / "ros" / "log"),
            "ROS_IP": "127.0.0.1",
            "PYTHONUNBUFFERED": "1",
        }
        self._use_port(_free_port())
        self.processes: list[tuple[str, subprocess.Popen]] = []

    def _use_port(self, port: int) -> None:
        self.port = port
        self.uri = f"http://127.0.0.1:{port}"
        self.env["ROS_MASTER_URI"] = self.uri

    def spawn(
        self, name: str, cmd: list[str], env: dict[str, str] | None = None
    ) -> subprocess.Popen:
        log = open(self.home / f"{name}.log", "wb")
        proc = subprocess.Popen(
            cmd,
            env=env or self.env,
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        log.close()
        self.processes.append((name, proc))
        return proc

    def spawn_rig(
        self, start: int, seed: int, log: Path, *options: str, joint: str = "j1"
    ) -> subprocess.Popen:
        """The bundled paper rig as a ROS node (``toolkit.export.ros1_rig``) at ``start`` [counts],
        logging every pulse it takes to ``log``; ``options`` are more of its arguments."""
        cmd = [sys.executable, "-m", "toolkit.export.ros1_rig", "--rig", "paper"]
        cmd += ["--start", str(start), "--seed", str(seed), "--joint", joint, "--log", str(log)]
        # the venv's python for the rig, the system's for ROS tools it may start
        env = {**self.env, "PATH": f"{Path(sys.executable).parent}:{SYSTEM_PATH}"}
        return self.spawn("rig", [*cmd, *options], env=env)

    def run(self, cmd: list[str]) -> str:
        out = subprocess.run(
            cmd, env=self.env, capture_output=True, text=True, timeout=60, check=False
        )
        assert out.returncode == 0, f"{cmd}: {out.stdout}\n{out.stderr}"
        return out.stdout

    def start_master(self) -> None:
        """Start roscore and wait for its master, checking that the master answering is this
        roscore's (a child of it: roslaunch starts it in a session of its own, so not by process
        group; roslaunch stops it when roscore is stopped): two test sessions on one machine
        may pick the same free port, and nodes of one must never join the other's graph. On a
        port taken meanwhile, another ephemeral port (three tries)."""
        for _ in range(3):
            roscore = self.spawn("roscore", ["roscore", "-p", str(self.port)])
            master = xmlrpc.client.ServerProxy(self.uri)
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline and roscore.poll() is None:
                try:
                    code, _, _ = master.getSystemState("/test")
                    if code == 1:
                        _, _, pid = master.getPid("/test")
                        if _descends_from(int(pid), roscore.pid):
                            return
                        break  # another session's master on this port
                except OSError:
                    pass
                time.sleep(0.2)
            else:
                if roscore.poll() is None:
                    raise AssertionError(f"roscore did not start: {self.log('roscore')}")
            self.stop(roscore)
            self._use_port(_free_port(default=False))
        raise AssertionError(f"roscore did not start on a port of its own: {self.log('roscore')}")

    def _node(self, name: str) -> xmlrpc.client.ServerProxy:
        """The XML-RPC API of a node of this session's graph, by its name (``/rig``)."""
        code, message, uri = xmlrpc.client.ServerProxy(self.uri).lookupNode("/test", name)
        if code != 1:
            raise LookupError(f"node {name}: {message}")
        return xmlrpc.client.ServerProxy(uri)

    def sent(self, publisher: str, topic: str, subscriber: str) -> int | None:
        """Messages node ``publisher`` has sent on ``topic`` to the nodes whose names begin with
        ``subscriber`` (``/record`` for ``rosbag record``), by the publisher's own bus
        statistics; None while no such subscriber is connected (or the node is not up yet)."""
        try:
            node = self._node(publisher)
            _, _, info = node.getBusInfo("/test")
            _, _, (published, _, _) = node.getBusStats("/test")
        except (LookupError, OSError):
            return None
        ids = {c[0] for c in info if c[4] == topic and str(c[1]).startswith(subscriber)}
        if not ids:
            return None
        counts = [n for t, _, conns in published if t == topic for i, _, n, _ in conns if i in ids]
        return sum(counts) if counts else None

    def wait_sent(
        self, publisher: str, topic: str, subscriber: str, more: int = 0, timeout: float = 60
    ) -> None:
        """Wait until ``subscriber`` is connected to ``publisher`` on ``topic`` and, with
        ``more``, has been sent that many more messages from now: the event a recorder's log
        waits for (it holds what it was sent), not a sleep."""
        deadline = time.monotonic() + timeout
        start = None
        while time.monotonic() < deadline:
            now = self.sent(publisher, topic, subscriber)
            if now is not None:
                start = now if start is None else start
                if now - start >= more:
                    return
            time.sleep(0.02)
        raise AssertionError(
            f"{subscriber} was sent {None if start is None else now - start} of {more} more "
            f"messages on {topic} from {publisher} within {timeout} s"
        )

    def log(self, name: str) -> str:
        path = self.home / f"{name}.log"
        return path.read_text(errors="replace")[-4000:] if path.exists() else ""

    def stop(self, proc: subprocess.Popen) -> None:
        """SIGINT to the process group, then SIGTERM, then SIGKILL."""
        for sig, wait in ((signal.SIGINT, 10), (signal.SIGTERM, 5), (signal.SIGKILL, 5)):
            if proc.poll() is not None:
                break
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, sig)
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(timeout=wait)
        # Children left in the group (roscore's rosmaster and rosout) go too.
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)

    def stop_all(self) -> None:
        for _, proc in reversed(self.processes):
            self.stop(proc)


@contextlib.contextmanager
def ros_session(home: Path) -> Iterator[Ros]:
    ros = Ros(home)
    try:
        ros.start_master()
        yield ros
    finally:
        ros.stop_all()


def _records(path: Path) -> list[dict]:
    if not path.exists():
        return []
    lines = path.read_text().splitlines()
    return [json.loads(line) for line in lines if line.strip() and '"pulse"' in line]


def _catkin_missing() -> str | None:
    """Why the roscpp node cannot be built here, or None."""
    if not Path("/usr/bin/catkin_make").exists():
        return "catkin_make is not installed (Debian: apt-get install catkin)"
    for header, package in (
        ("/usr/include/ros/ros.h", "libroscpp-dev"),
        ("/usr/include/std_msgs/Float64.h", "libstd-msgs-dev"),
        ("/usr/include/sensor_msgs/JointState.h", "libsensor-msgs-dev"),
    ):
        if not Path(header).exists():
            return f"{header} is missing (Debian: apt-get install {package})"
    return None


def node_commands(package: Path, devel: Path) -> dict[str, list[str]]:
    """The command line of each node of an exported package: ``py`` (the rospy script, run
    from the package folder) and ``cpp`` (the roscpp executable of its catkin build)."""
    return {
        "py": [SYSTEM_PYTHON, str(package / "scripts/pulse_controller_node")],
        "cpp": [str(devel / "pulse_controller_cpp_node")],
    }


def catkin_build(package: Path, ws: Path) -> Path:
    """Copy an exported package into a fresh workspace ``ws`` and ``catkin_make`` it; the
    workspace's devel/lib folder of the package."""
    (ws / "src").mkdir(parents=True)
    subprocess.run(["cp", "-r", str(package), str(ws / "src" / package.name)], check=True)
    env = {"PATH": SYSTEM_PATH, "HOME": str(ws), "ROS_HOME": str(ws / "ros")}
    result = subprocess.run(
        ["catkin_make"], cwd=ws, env=env, capture_output=True, text=True, timeout=600, check=False
    )
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return ws / "devel" / "lib" / package.name


@pytest.fixture(scope="module")
def paper_build(
    paper_table: ControllerTable, tmp_path_factory: pytest.TempPathFactory
) -> tuple[Path, Path]:
    """The paper table's package (joint j1) and the devel/lib folder of its catkin build."""
    require(_catkin_missing())
    root = tmp_path_factory.mktemp("paper_ws")
    package = root / "pulse_controller"
    rig = load_rig("paper")
    export(
        paper_table,
        target="ros1",
        uncertified=True,
        out=package,
        counts_per_rev=rig.counts_per_rev,
        joint_name="j1",
    )
    return package, catkin_build(package, root / "ws")


def _position_targets(
    table: ControllerTable, package: Path, node_cmd: list[str], home: Path
) -> tuple[list[dict], str]:
    """The node of ``node_cmd`` positions the simulated joint (seed 4, start 400000) to five
    targets under a real roscore; the rig's pulse records and the node's log. Every pulse is
    checked against the reference pulse for its error, bit for bit."""
    start = 400_000
    targets = [start + d for d in (100, 30, 75, -45, 80)]  # moves +100, -70, +45, -120, +125
    rig_log = home / "rig.jsonl"
    home.mkdir()
    period = table.pulse_period
    with ros_session(home) as ros:
        ros.run(
            ["rosparam", "load", str(package / "config/pulse_controller.yaml"), "/pulse_controller"]
        )
        assert ros.run(["rosparam", "get", "/pulse_controller/deadzone"]).strip() == str(
            table.deadzone
        )
        rig_proc = ros.spawn_rig(start, 4, rig_log)
        node = ros.spawn("node", node_cmd)
        done = 0  # records of earlier targets
        for target in targets:
            pub = ros.spawn(
                "target", ["rostopic", "pub", "-l", "/target", "std_msgs/Int64", f"data: {target}"]
            )
            deadline = time.monotonic() + 90
            settled_since = None
            while time.monotonic() < deadline:
                assert node.poll() is None, ros.log("node")
                assert rig_proc.poll() is None, ros.log("rig")
                records = _records(rig_log)
                at = records[-1]["reading_after"] if records else start
                if len(records) > done and abs(target - at) <= table.deadzone:
                    settled_since = settled_since or (time.monotonic(), len(records))
                    if time.monotonic() - settled_since[0] > 6 * period:
                        break
                time.sleep(0.05)
            else:
                raise AssertionError(
                    f"target {target} not reached: {_records(rig_log)}\n{ros.log('node')}"
                )
            records = _records(rig_log)
            assert len(records) == settled_since[1], "a pulse after the joint settled"
            mine = records[done:]
            previous = records[done - 1]["reading_after"] if done else start
            for rec in mine:
                assert rec["reading_before"] == previous
                want = [float(v) for v in pulse(table, target - rec["reading_before"])]
                assert rec["samples"] == want, rec
                previous = rec["reading_after"]
            assert abs(target - previous) <= table.deadzone
            assert 1 <= len(mine) <= 3 * table.max_pulses
            done = len(records)
            ros.stop(pub)
            assert pub.poll() is not None
        error = ros.run(["rostopic", "echo", "-n", "1", "/pulse_controller/error"])
        assert abs(int(yaml.safe_load(error.split("---")[0])["data"])) <= table.deadzone
    for name, proc in ros.processes:
        assert proc.poll() is not None, f"{name} still running"
    return _records(rig_log), ros.log("node")


@pytest.mark.ros
def test_both_nodes_position_the_simulated_joint_end_to_end(
    paper_table: ControllerTable, paper_build: tuple[Path, Path], tmp_path: Path
) -> None:
    """The rospy node and the roscpp node, each with a real roscore against the simulated joint
    on the same seeds: every pulse the reference pulse bit for bit (float32 values through
    std_msgs/Float64), every target reached, and the same pulse sequence from both."""
    require(_ros1_missing())
    package, devel = paper_build
    runs = {
        impl: _position_targets(paper_table, package, cmd, tmp_path / impl)
        for impl, cmd in node_commands(package, devel).items()
    }
    for impl, (_, log) in runs.items():
        assert "within the deadzone" in log, (impl, log)
        assert "sample period 0.001 s: lateness over 200 deadlines" in log, (impl, log)
    assert "C runtime, table sha256" in runs["cpp"][1]
    assert runs["py"][0] == runs["cpp"][0]


def _refused(ros: Ros, name: str, cmd: list[str]) -> str:
    """Run a node that must refuse to start: its exit status 1 and its log."""
    proc = ros.spawn(name, cmd)
    try:
        proc.wait(timeout=60)
    except subprocess.TimeoutExpired:
        raise AssertionError(f"{name} did not refuse to start: {ros.log(name)}") from None
    assert proc.returncode == 1, (proc.returncode, ros.log(name))
    return ros.log(name)


@pytest.mark.ros
def test_cpp_node_refuses_parameters_of_another_table(
    paper_build: tuple[Path, Path], toy_package: Path, tmp_path: Path
) -> None:
    require(_ros1_missing())
    _, devel = paper_build
    node = [str(devel / "pulse_controller_cpp_node")]
    with ros_session(tmp_path) as ros:
        log = _refused(ros, "bare", node)
        assert "parameter ~counts_per_rev missing" in log
        ros.run(
            [
                "rosparam",
                "load",
                str(toy_package / "config/pulse_controller.yaml"),
                "/pulse_controller",
            ]
        )
        log = _refused(ros, "toy", node)
        assert "the parameters describe another table than the one compiled into this node" in log
        assert "re-export, then rebuild" in log


@pytest.mark.ros
def test_both_nodes_refuse_a_sample_period_this_machine_cannot_hold(
    tmp_path: Path,
) -> None:
    """A table of 1 µs samples: no sleep on a general-purpose kernel wakes within half a
    microsecond of its deadline, so both nodes measure, refuse and say what they measured."""
    require(_ros1_missing())
    require(_catkin_missing())
    doc = toy_table().to_dict()
    doc["sample_period"] = 1e-6
    for node in doc["nodes"]:  # the same samples, each a microsecond long
        node["duration"] = len(node["torque"]) * 1e-6
    package = tmp_path / "pulse_controller"
    export(ControllerTable(doc), target="ros1", uncertified=True, out=package, counts_per_rev=4096)
    devel = catkin_build(package, tmp_path / "ws")
    home = tmp_path / "home"
    home.mkdir()
    with ros_session(home) as ros:
        ros.run(
            ["rosparam", "load", str(package / "config/pulse_controller.yaml"), "/pulse_controller"]
        )
        for name, cmd in node_commands(package, devel).items():
            log = _refused(ros, name, cmd)
            assert "this machine cannot hold the sample period 1e-06 s" in log, (name, log)
            assert "lateness over 200 deadlines p50" in log, (name, log)


# ---------------------------------------------------------------------------------------------
# Faults: the rules of PulseLoop (rospy and rclpy) and of the roscpp node
# ---------------------------------------------------------------------------------------------
INT64_MIN = -(2**63)
INT64_MAX = 2**63 - 1


def _toy_loop(package: Path, **options):
    """A PulseLoop of the toy package (joint1, 1,024,000 counts/rev) and its counts -> rad."""
    runtime, loop_mod = _loop_modules(package)
    params = yaml.safe_load((package / "config/pulse_controller.yaml").read_text())
    controller = runtime.PulseController(
        params["displacements"],
        params["torques"],
        params["deadzone"],
        params["sample_period"],
        params["pulse_period"],
    )
    loop = loop_mod.PulseLoop(controller, params["counts_per_rev"], "joint1", **options)
    cpr = params["counts_per_rev"]
    return loop, lambda counts: counts * 2 * math.pi / cpr


def _finish(loop, t: float) -> list[float]:
    """Emit the rest of the pulse from time t [s], one sample per millisecond."""
    out = []
    while (s := loop.next_sample(t)) is not None:
        out.append(s)
        t += 0.001
    return out


def _said(loop) -> list[str]:
    return [f"{level}: {text}" for level, text in loop.take_events()]


def test_loop_stale_joint_states_block_pulses_and_are_said_once(toy_package: Path) -> None:
    """stale(now, limit) is pure; with a target set and the latest state older than
    stale_after, no pulse starts (even on a state measured after the last pulse) and one warning
    says so for the whole episode; one info line when a state makes the position current."""
    table = toy_table()
    loop, rad = _toy_loop(toy_package)
    assert loop.stale_after == 1.0
    assert loop.stale(0.0, 1.0) and loop.stale(1e9, 1e9)  # no state yet
    loop.on_joint_state(["joint1"], [rad(930)], 1.0)
    assert not loop.stale(1.5, 1.0) and not loop.stale(2.0, 1.0) and loop.stale(2.0001, 1.0)
    assert loop.stale(1.5, 0.4) and not loop.stale(1.5, 0.6)
    assert loop.events == [] and loop.target is None  # asking changes nothing
    # no target: old states are no fault
    assert loop.on_pulse_period(5.0) is None and _said(loop) == []
    loop.on_target(1000)
    assert loop.on_pulse_period(5.0) is None  # fresh (no pulse yet) but 4 s old: not acted on
    assert _said(loop) == ["warning: no joint state for 4.0 s (stale_after 1 s): not pulsing"]
    loop.on_joint_state(["joint1"], [rad(930)], 5.0)
    samples = loop.on_pulse_period(5.1)
    assert samples == [float(v) for v in pulse(table, 70)] and loop.pulses == 1
    assert _said(loop) == ["info: joint states back after 4.0 s without one"]
    assert _finish(loop, 5.1) == [*samples, 0.0]
    # the joint states stop: one warning for the whole silence, however many periods
    said = []
    t = 5.1
    for _ in range(30):
        t += 0.1
        assert loop.on_pulse_period(t) is None
        said += _said(loop)
    assert said == ["warning: no joint state for 1.1 s (stale_after 1 s): not pulsing"]
    loop.on_joint_state(["joint1"], [rad(990)], 8.0)
    assert loop.on_pulse_period(8.1) == [float(v) for v in pulse(table, 10)]
    assert _said(loop) == ["info: joint states back after 3.0 s without one"]
    _finish(loop, 8.1)
    # the rig's silence while it integrates a pulse (0.1-0.3 s) is no episode
    for k in range(1, 4):
        assert loop.on_pulse_period(8.1 + 0.1 * k) is None
    loop.on_joint_state(["joint1"], [rad(1000)], 8.45)
    assert loop.on_pulse_period(8.5) == [] and _said(loop) == []
    # no state at all, a target set
    fresh, _ = _toy_loop(toy_package, stale_after=0.25)
    fresh.on_target(5)
    assert fresh.on_pulse_period(0.0) is None
    assert _said(fresh) == ["warning: no joint state yet (stale_after 0.25 s): not pulsing"]
    fresh.on_joint_state(["joint1"], [rad(0)], 0.3)
    assert fresh.on_pulse_period(0.4) == [float(v) for v in pulse(table, 5)]
    assert _said(fresh) == ["info: joint states back: the first one arrived"]
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="stale_after"):
            _toy_loop(toy_package, stale_after=bad)


def test_loop_ignores_states_out_of_order_not_finite_or_beyond_int64(toy_package: Path) -> None:
    """Such states are ignored, counted and warned about once per kind and 10 s (with the
    count); a jump is a measurement like any other: the error is recomputed from it."""
    table = toy_table()
    loop, rad = _toy_loop(toy_package)
    loop.on_target(1000)
    assert loop.on_joint_state(["joint1"], [rad(930)], 1.0)
    assert not loop.on_joint_state(["joint1"], [rad(500)], 0.999)  # stamped before: ignored
    assert loop.on_joint_state(["joint1"], [rad(930)], 1.0)  # the same stamp is no fault
    for bad in (math.nan, math.inf, -math.inf):
        assert not loop.on_joint_state(["joint1"], [bad], 1.01)
    huge = 2.0**63 * 2 * math.pi / 1024000  # 2**63 counts: one beyond int64
    for bad in (huge, -2 * huge, 1e308):  # 1e308 rad overflows to inf counts
        assert not loop.on_joint_state(["joint1"], [bad], 1.01)
    assert loop.ignored == {"out_of_order": 1, "not_finite": 3, "beyond_int64": 3}
    assert loop.position == 930 and loop.position_stamp == 1.0
    assert loop.on_pulse_period(1.05) == [float(v) for v in pulse(table, 70)]
    assert _said(loop) == [
        "warning: joint state stamped before the latest accepted one: ignored (1 so far)",
        "warning: joint state with a position not finite: ignored (3 so far)",
        "warning: joint state with a position beyond int64 counts: ignored (3 so far)",
    ]
    _finish(loop, 1.05)
    # more of them: silent for 10 s, then one warning per kind with the count so far
    said = []
    t = 1.05
    for k in range(1, 111):
        t = 1.05 + 0.1 * k
        loop.on_joint_state(["joint1"], [rad(1000)], t - 0.05)
        loop.on_joint_state(["joint1"], [math.nan], t - 0.04)
        loop.on_joint_state(["joint1"], [rad(-7)], t - 0.06)  # out of order
        loop.on_pulse_period(t)
        said += [(k, line) for line in _said(loop)]
    k = 101 if 1.05 + 0.1 * 100 - 1.05 < 10.0 else 100  # the first period 10 s after 1.05 s
    order = "joint state stamped before the latest accepted one"
    assert said == [
        (k, f"warning: {order}: ignored ({1 + k} so far)"),
        (k, f"warning: joint state with a position not finite: ignored ({3 + k} so far)"),
    ]
    assert loop.settled() and loop.position == 1000
    # a jump, no pulse in between: the next error comes from it, whatever the last position
    assert loop.on_joint_state(["joint1"], [rad(-50_000)], t + 0.01)
    assert loop.on_joint_state(["joint1"], [rad(999)], t + 0.02)
    assert loop.on_pulse_period(t + 0.05) == [] and loop.last_error == 1
    assert loop.on_joint_state(["joint1"], [rad(-50_000)], t + 0.06)
    assert loop.on_pulse_period(t + 0.1) == [float(v) for v in pulse(table, 51_000)]
    assert loop.last_error == 51_000
    # the largest positions that fit int64 are readings
    assert loop.on_joint_state(["joint1"], [2.0**62 * 2 * math.pi / 1024000], t + 1.0)
    assert loop.position == 2**62


def test_loop_far_targets_saturate_and_warn_once_per_target(toy_package: Path) -> None:
    """target - position never overflows: it saturates to int64 (what ~error carries) and the
    runtime to int32 (the end node's pulse); beyond the range, one warning per target."""
    table = toy_table()
    loop, rad = _toy_loop(toy_package, range_counts=table.range)
    assert loop.range_counts == 128
    t = 0.0
    said = []

    def period(target: int, position: int) -> list[float] | None:
        nonlocal t
        t += 0.1
        loop.on_target(target)
        loop.on_joint_state(["joint1"], [rad(position)], t - 0.05)
        samples = loop.on_pulse_period(t)
        _finish(loop, t)
        said.extend(_said(loop))
        return samples

    end = [float(v) for v in pulse(table, INT64_MAX)]
    assert (
        end == [float(v) for v in pulse(table, 2**31 - 1)] == [float(v) for v in table.torques[-1]]
    )
    for position in (-1000, 0, 1000):
        assert period(INT64_MAX, position) == end
    assert loop.last_error == INT64_MAX - 1000
    assert period(INT64_MAX, -1000) == end and loop.last_error == INT64_MAX  # saturated
    assert period(INT64_MIN, 1000) == [float(v) for v in table.torques[0]]
    assert loop.last_error == INT64_MIN
    assert period(INT64_MIN, -5) == [float(v) for v in table.torques[0]]
    assert loop.last_error == INT64_MIN + 5
    assert period(129, 0) == [float(v) for v in pulse(table, 129)]  # just beyond the range
    assert period(128, 0) == [float(v) for v in pulse(table, 128)]  # within: no warning
    assert period(INT64_MAX, 0) == end  # the same far target again, after another one
    guarantee = "the convergence guarantee covers errors up to 128 counts only"
    assert said == [
        f"warning: error {INT64_MAX} counts beyond the table's range 128 counts: {guarantee} "
        "(the pulse is still applied)",
        f"warning: error {INT64_MIN} counts beyond the table's range 128 counts: {guarantee} "
        "(the pulse is still applied)",
        f"warning: error 129 counts beyond the table's range 128 counts: {guarantee} "
        "(the pulse is still applied)",
        f"warning: error {INT64_MAX} counts beyond the table's range 128 counts: {guarantee} "
        "(the pulse is still applied)",
    ]
    # without a range (the API's default), no warning
    quiet, _ = _toy_loop(toy_package)
    quiet.on_target(INT64_MAX)
    quiet.on_joint_state(["joint1"], [rad(-1000)], 0.0)
    assert quiet.on_pulse_period(0.05) == end and quiet.last_error == INT64_MAX
    assert _said(quiet) == []


FAULT_SCENARIO = r'''
"""The fault scenario of test_both_nodes_ride_out_faults_under_ros1 (rospy, /usr/bin/python3):
plays the joint (joint states of positions it chooses) and the target, records every effort
sample with the phase it arrived in, writes them as JSON to argv[1]."""
import json, math, sys, threading, time

import rospy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Int64

out, joint, cpr, target = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
INT64_MAX, INT64_MIN = 2**63 - 1, -(2**63)
rospy.init_node("fault_scenario", disable_signals=True)
lock = threading.Lock()
log = {"samples": [], "phases": []}
count = {"started": 0, "closed": 0}
phase = ["connect"]
last = [0.0]


def on_effort(msg):
    with lock:
        log["samples"].append([phase[0], msg.data])
        if msg.data != 0.0 and last[0] == 0.0:
            count["started"] += 1
        if msg.data == 0.0 and last[0] != 0.0:
            count["closed"] += 1
        last[0] = msg.data


effort = rospy.Subscriber("/effort_command", Float64, on_effort, queue_size=10000)
states = rospy.Publisher("/joint_states", JointState, queue_size=100)
targets = rospy.Publisher("/target", Int64, queue_size=10, latch=True)


def rad(counts):
    return counts * 2 * math.pi / cpr


def state(position, stamp=None):
    msg = JointState()
    msg.header.stamp = stamp if stamp is not None else rospy.Time.now()
    msg.name = [joint]
    msg.position = [position]
    states.publish(msg)
    return msg.header.stamp


def begin(name):
    with lock:
        phase[0] = name
    log["phases"].append([name, time.time()])


def wait(condition, timeout=20.0):
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise SystemExit("timed out in phase %s: %s" % (phase[0], count))
        time.sleep(0.005)


def feed(position, seconds):
    """Joint states stamped now at 50 Hz for a while."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        state(position)
        time.sleep(0.02)


def pulses(n, position):
    """Joint states of one position until n pulses have started, then until they closed. All
    carry one stamp, renewed after each pulse closed: exactly one pulse per stamp."""
    with lock:
        started, closed = count["started"], count["closed"]
    stamp = rospy.Time.now()
    seen = closed
    while True:
        with lock:
            if count["started"] - started >= n:
                break
            if count["closed"] > seen:
                seen = count["closed"]
                stamp = rospy.Time.now()
        state(position, stamp)
        time.sleep(0.02)
    wait(lambda: count["closed"] - closed >= n)


wait(
    lambda: states.get_num_connections() > 0
    and targets.get_num_connections() > 0
    and effort.get_num_connections() > 0,
    60.0,
)
time.sleep(0.5)
begin("fresh")  # a fresh state, 100 counts short of the target: one pulse
feed(rad(target - 100), 0.2)
targets.publish(Int64(target))
pulses(1, rad(target - 100))
begin("out_of_order")  # at the target, then older-stamped states 100 counts short: ignored
time.sleep(0.3)
feed(rad(target), 0.2)
latest = state(rad(target))
for _ in range(6):
    state(rad(target - 100), latest - rospy.Duration(0.05))
    time.sleep(0.05)
time.sleep(0.2)
begin("not_finite")  # positions NaN, inf, beyond int64 counts: ignored
for bad in (float("nan"), float("inf"), 1e300, float("nan")):
    state(rad(target))
    state(bad)
    time.sleep(0.05)
feed(rad(target), 0.2)
begin("stopped")  # no joint state for 2.5 s; a new target 100 counts away meanwhile
time.sleep(1.5)
targets.publish(Int64(target + 100))
time.sleep(1.0)
begin("resumed")  # states back: one pulse
pulses(1, rad(target))
begin("far_max")  # INT64_MAX: the end node's pulse (twice), one warning
targets.publish(Int64(INT64_MAX))
pulses(2, rad(target))
begin("far_min")  # INT64_MIN: the other end node's pulse
targets.publish(Int64(INT64_MIN))
pulses(1, rad(target))
begin("end")
time.sleep(0.3)
with lock:
    with open(out, "w") as f:
        json.dump(log, f)
'''


def _ride_out_faults(
    table: ControllerTable, package: Path, node_cmd: list[str], home: Path
) -> tuple[dict, str]:
    """Run FAULT_SCENARIO against the node of ``node_cmd`` under a real roscore: the recorded
    samples with their phases and the node's log up to the scenario's end."""
    home.mkdir()
    script = home / "scenario.py"
    script.write_text(FAULT_SCENARIO)
    out = home / "scenario.json"
    rig = load_rig("paper")
    with ros_session(home) as ros:
        ros.run(
            ["rosparam", "load", str(package / "config/pulse_controller.yaml"), "/pulse_controller"]
        )
        node = ros.spawn("node", node_cmd)
        scenario = ros.spawn(
            "scenario",
            [SYSTEM_PYTHON, str(script), str(out), "j1", str(rig.counts_per_rev), "5000"],
        )
        deadline = time.monotonic() + 120
        while scenario.poll() is None and time.monotonic() < deadline:
            assert node.poll() is None, ros.log("node")
            time.sleep(0.05)
        assert scenario.poll() == 0, ros.log("scenario")
        assert node.poll() is None, ros.log("node")  # no crash
    # all of it, once the node stopped: roscpp's stdout (ROS_INFO) is flushed at exit
    return json.loads(out.read_text()), (home / "node.log").read_text(errors="replace")


def _log_lines(log: str, until: float) -> list[tuple[float, str]]:
    """(wall time [s], line) of the log lines of rospy and roscpp stamped before ``until``,
    in time order (roscpp writes ROS_INFO to stdout and ROS_WARN to stderr: not in order)."""
    lines = []
    for line in log.splitlines():
        m = re.search(r"\[\s*(?:DEBUG|INFO|WARN|ERROR|FATAL)\]\s*\[(\d+\.\d+)\]", line)
        if m and float(m.group(1)) < until:
            lines.append((float(m.group(1)), line))
    return sorted(lines)


@pytest.mark.ros
def test_both_nodes_ride_out_faults_under_ros1(
    paper_table: ControllerTable, paper_build: tuple[Path, Path], tmp_path: Path
) -> None:
    """Both nodes under a real roscore against a scripted joint: a fresh state gives a pulse;
    an older-stamped state is ignored; NaN, inf and positions beyond int64 are ignored; joint
    states that stop stop the pulses (one warning), their return resumes them (one info line);
    targets at INT64_MAX and INT64_MIN give the end nodes' pulses, one range warning each, no
    crash. Every sample is the reference pulse's, the same sequence from both nodes."""
    require(_ros1_missing())
    package, devel = paper_build
    runs = {
        impl: _ride_out_faults(paper_table, package, cmd, tmp_path / impl)
        for impl, cmd in node_commands(package, devel).items()
    }

    def pulses(*errors: int) -> list[float]:
        return [v for e in errors for v in [*(float(s) for s in pulse(paper_table, e)), 0.0]]

    expect = {
        "connect": [],
        "fresh": pulses(100),
        "out_of_order": [],  # an older-stamped state 100 counts short: no pulse for it
        "not_finite": [],
        "stopped": [],  # the new target is 100 counts away, the only state 1.5 s old
        "resumed": pulses(100),
        "far_max": pulses(INT64_MAX - 5000, INT64_MAX - 5000),
        "far_min": pulses(INT64_MIN),
        "end": [],
    }
    assert pulses(INT64_MAX) == pulses(2**31 - 1) != pulses(INT64_MIN)
    guarantee = "the convergence guarantee covers errors up to 128 counts only"
    for impl, (record, log) in runs.items():
        got = {name: [v for p, v in record["samples"] if p == name] for name in expect}
        assert got == expect, (impl, got, log)
        assert len(record["samples"]) == sum(len(v) for v in expect.values()), impl
        assert "Traceback" not in log and "ERROR]" not in log, (impl, log)
        # each fault said once per episode (the scenario lasts less than 10 s), up to its end
        end = dict(record["phases"])["end"]
        lines = _log_lines(log, end)
        text = "\n".join(line for _, line in lines)
        for line in (
            "joint state stamped before the latest accepted one: ignored (",
            "joint state with a position not finite: ignored (",
            "joint state with a position beyond int64 counts: ignored (1 so far)",
            f"error {INT64_MAX - 5000} counts beyond the table's range 128 counts: "
            f"{guarantee} (the pulse is still applied)",
            # INT64_MIN - 5000 saturates
            f"error {INT64_MIN} counts beyond the table's range 128 counts: {guarantee} "
            "(the pulse is still applied)",
            "(stale_after 1 s): not pulsing",
            "joint states back after ",
        ):
            assert text.count(line) == 1, (impl, line, text)
        (stale,) = [(t, line) for t, line in lines if "not pulsing" in line]
        (back,) = [(t, line) for t, line in lines if "joint states back" in line]
        phases = dict(record["phases"])
        assert phases["stopped"] < stale[0] < back[0] < phases["far_max"], (impl, text)
        assert re.search(r"no joint state for 1\.\d s \(stale_after 1 s\)", stale[1]), impl
        assert re.search(r"joint states back after 2\.\d s without one", back[1]), impl
    assert runs["py"][0]["samples"] == runs["cpp"][0]["samples"]


# ---------------------------------------------------------------------------------------------
# Soak: many targets in a row on the simulated joint (also benchmarks/bench_ros_soak.py)
# ---------------------------------------------------------------------------------------------
SOAK_DRIVER = r'''
"""The soak driver (rospy, /usr/bin/python3): targets drawn with a fixed seed within +-span
counts of the current reading, one after the other; per target, the pulses until the node says
the error is within the deadzone (its ~error), or the per-target bound; the node's VmRSS every
rss_every targets. JSON lines to argv[1]."""
import json, math, os, random, sys, threading, time

import rospy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Int64

(out, pid, n, seed, span, deadzone, cpr, joint, per_target, time_limit, every) = sys.argv[1:12]
pid, n, seed, span, deadzone, cpr = (int(v) for v in (pid, n, seed, span, deadzone, cpr))
per_target, time_limit, every = float(per_target), float(time_limit), int(every)
rospy.init_node("soak_driver", disable_signals=True)
cond = threading.Condition()
live = {"reading": None, "closed": 0, "errors": [], "last": 0.0}


def on_state(msg):
    if joint in msg.name:
        counts = round(msg.position[msg.name.index(joint)] * cpr / (2.0 * math.pi))
        with cond:
            live["reading"] = counts
            cond.notify_all()


def on_effort(msg):
    with cond:
        if msg.data == 0.0 and live["last"] != 0.0:
            live["closed"] += 1
        live["last"] = msg.data


def on_error(msg):
    with cond:
        live["errors"].append(msg.data)
        cond.notify_all()


subs = [
    rospy.Subscriber("/joint_states", JointState, on_state, queue_size=100),
    rospy.Subscriber("/effort_command", Float64, on_effort, queue_size=10000),
    rospy.Subscriber("/pulse_controller/error", Int64, on_error, queue_size=100),
]
targets = rospy.Publisher("/target", Int64, queue_size=10, latch=True)


def rss_kb():
    with open("/proc/%d/status" % pid) as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])


def write(f, **record):
    f.write(json.dumps(record) + "\n")
    f.flush()


rng = random.Random(seed)
t_start = time.monotonic()
with open(out, "w") as f:
    deadline = time.monotonic() + 60
    while not (
        targets.get_num_connections() > 0
        and all(s.get_num_connections() > 0 for s in subs[:2])
        and live["reading"] is not None
    ):
        if time.monotonic() > deadline:
            write(f, failed="no connection to the node and the rig")
            sys.exit(1)
        time.sleep(0.05)
    write(f, rss_kb=rss_kb(), targets=0)
    sampled = 0
    for i in range(n):
        if time.monotonic() - t_start > time_limit:
            write(f, stopped="time limit", targets=i)
            break
        with cond:
            start = live["reading"]
            closed = live["closed"]
            seen = len(live["errors"])
        target = start + rng.randint(-span, span)
        targets.publish(Int64(target))
        t0 = time.monotonic()
        reached = False
        with cond:
            while time.monotonic() - t0 < per_target:
                if any(
                    abs(e) <= deadzone and e == target - live["reading"]
                    for e in live["errors"][seen:]
                ):
                    reached = True
                    break
                seen = max(seen, len(live["errors"]) - 1)
                cond.wait(0.05)
            reading = live["reading"]
            pulses = live["closed"] - closed
        alive = os.path.exists("/proc/%d" % pid)
        write(
            f,
            i=i,
            target=target,
            start=start,
            reading=reading,
            error=target - reading,
            pulses=pulses,
            reached=reached,
            seconds=time.monotonic() - t0,
        )
        if not alive:
            write(f, crashed=True, targets=i + 1)
            break
        if (i + 1) % every == 0:
            write(f, rss_kb=rss_kb(), targets=i + 1)
            sampled = i + 1
    else:
        i = n
    if os.path.exists("/proc/%d" % pid) and sampled < i:  # stopped early: the last VmRSS too
        write(f, rss_kb=rss_kb(), targets=i)
    write(f, done=True, elapsed=time.monotonic() - t_start)
'''


RIG_LATENCY = 0.05
"""The soak's rig stamps its joint states this long ago [s] (toolkit.sim.ros1_rig --latency): a
state published while a pulse's first sample is still on its way to the rig never passes for a
state measured after that pulse."""


def soak(
    table: ControllerTable,
    package: Path,
    node_cmd: list[str],
    home: Path,
    *,
    targets: int,
    rss_every: int,
    seed: int = 7,
    span: int = 100,
    per_target: float = 15.0,
    time_limit: float = 1500.0,
) -> dict:
    """The node of ``node_cmd`` drives the simulated joint (seed 4, start 400000, states stamped
    :data:`RIG_LATENCY` ago) through ``targets`` targets drawn with ``seed`` within ±``span``
    counts of the current reading, under a real roscore.

    Each target is given at most ``per_target`` seconds [s] (then it is recorded as not reached,
    with its error), the whole run at most ``time_limit`` seconds [s] (then it stops early and
    says so). The node's VmRSS is read every ``rss_every`` targets.

    Returns
    -------
    dict
        ``targets`` (done), ``stopped`` (why it stopped early, or None), ``crashed`` (the node
        or the rig exited), ``reached`` (within max_pulses), ``reached_late`` and
        ``not_reached`` (lists of {target, error, pulses}), ``pulses_mean``, ``pulses_max``,
        ``rss_kb`` ([targets, kB] samples), ``rss_growth_kb`` (from the first sample after
        target ``rss_every`` to the last), ``seconds``, ``records`` (the rig's pulse records)
        and the node's ``log``.
    """
    home.mkdir()
    script = home / "soak.py"
    script.write_text(SOAK_DRIVER)
    out = home / "soak.jsonl"
    rig_log = home / "rig.jsonl"
    rig = load_rig("paper")
    with ros_session(home) as ros:
        ros.run(
            ["rosparam", "load", str(package / "config/pulse_controller.yaml"), "/pulse_controller"]
        )
        rig_proc = ros.spawn_rig(400000, 4, rig_log, "--latency", str(RIG_LATENCY))
        node = ros.spawn("node", node_cmd)
        driver = ros.spawn(
            "driver",
            [
                SYSTEM_PYTHON,
                str(script),
                str(out),
                str(node.pid),
                str(targets),
                str(seed),
                str(span),
                str(table.deadzone),
                str(rig.counts_per_rev),
                "j1",
                str(per_target),
                str(time_limit),
                str(rss_every),
            ],
        )
        started = time.monotonic()
        crashed = False
        while driver.poll() is None:
            if node.poll() is not None or rig_proc.poll() is not None:
                crashed = True
                break
            if time.monotonic() - started > time_limit + per_target + 120:
                break  # the driver itself hung: stopped below, reported as not done
            time.sleep(0.5)
        crashed = crashed or node.poll() is not None or rig_proc.poll() is not None
    rows = [json.loads(line) for line in out.read_text().splitlines()] if out.exists() else []
    done = [r for r in rows if "i" in r]
    rss = [[r["targets"], r["rss_kb"]] for r in rows if "rss_kb" in r]
    after = [kb for k, kb in rss if k >= rss_every]
    pulses = [r["pulses"] for r in done]

    def brief(r: dict) -> dict:
        return {"target": r["target"], "error": r["error"], "pulses": r["pulses"]}

    return {
        "targets": len(done),
        "stopped": next((r["stopped"] for r in rows if "stopped" in r), None),
        "crashed": crashed or any(r.get("crashed") for r in rows),
        "reached": sum(r["reached"] and r["pulses"] <= table.max_pulses for r in done),
        "reached_late": [brief(r) for r in done if r["reached"] and r["pulses"] > table.max_pulses],
        "not_reached": [brief(r) for r in done if not r["reached"]],
        "pulses_mean": float(np.mean(pulses)) if pulses else math.nan,
        "pulses_max": max(pulses, default=0),
        "rss_kb": rss,
        "rss_growth_kb": after[-1] - after[0] if after else None,
        "seconds": next((r["elapsed"] for r in rows if "elapsed" in r), None),
        "records": _records(rig_log),
        "log": (home / "node.log").read_text(errors="replace"),
    }


SOAK_RSS_BOUND_KB = 2048
"""Largest growth of the node's VmRSS allowed from the first sample to the last [kB]."""


@pytest.mark.ros
def test_both_nodes_soak_through_many_targets(
    paper_table: ControllerTable, paper_build: tuple[Path, Path], tmp_path: Path
) -> None:
    """A short soak (benchmarks/bench_ros_soak.py runs 2,000 targets): each node drives the
    simulated joint through 30 targets within ±100 counts, at most 15 s each and 150 s in all:
    no crash, every target reached within max_pulses or listed, VmRSS growth under 2 MB from
    target 10 to 30, and the same pulses from both nodes."""
    require(_ros1_missing())
    package, devel = paper_build
    runs = {}
    for impl, cmd in node_commands(package, devel).items():
        runs[impl] = run = soak(
            paper_table, package, cmd, tmp_path / impl, targets=30, rss_every=10, time_limit=150
        )
        assert not run["crashed"], (impl, run["log"][-3000:])
        assert run["stopped"] is None and run["targets"] == 30, (impl, run)
        listed = len(run["reached_late"]) + len(run["not_reached"])
        assert run["reached"] + listed == 30
        # the table's guarantee on the simulated joint: every target within max_pulses
        assert run["reached_late"] == [] and run["not_reached"] == [], (impl, run)
        assert 0 <= run["pulses_mean"] <= run["pulses_max"] <= paper_table.max_pulses
        assert [k for k, _ in run["rss_kb"]] == [0, 10, 20, 30], impl
        assert run["rss_growth_kb"] < SOAK_RSS_BOUND_KB, (impl, run["rss_kb"])
        assert "Traceback" not in run["log"] and "ERROR]" not in run["log"], impl
        for rec in run["records"]:
            assert rec["samples"] and all(s != 0.0 for s in rec["samples"])
    assert runs["py"]["records"] == runs["cpp"]["records"]
