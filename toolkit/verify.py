"""``toolkit verify``: closed-loop Monte Carlo of every runtime of a controller on the bundled rig.

The paper's evidence is Fig. 8, Fig. 9 and "generally needs no more than six pulses" (section
4.4); ours is thousands of simulated episodes through the exact code that will run on the robot,
held against the guarantee the design printed (Theorem 2.1, Corollary 2.1). Each episode: a
random start, a target within ±``targets`` counts, then one pulse per pulse period computed by
the runtime under test, applied to the rig (``toolkit.sim.run_episodes``, the loop of eq. (6));
it ends inside the deadzone or after ``MAX_EPISODE_PULSES`` pulses.

The runtimes under test are adapters with one interface (:class:`Runtime`): ``pulse(error)``
returns the torque samples [N·m] of one pulse.

- ``reference``: :func:`toolkit.controller.pulse`.
- ``python``: the standalone module of ``toolkit export --target python``, imported from its
  file (not from the toolkit).
- ``c``: the C export compiled by ``gcc`` into a shared library and called through ``ctypes``
  (``pc_pulse`` on the generated table).
- ``ros1``: the table parsed from the package's ``config/NAME.yaml`` and run by the package's
  own node core without rospy: ``PulseController`` and ``PulseLoop`` from ``src/NAME/``, fed a
  joint state in radians and a target in counts, as the node's callbacks feed them.

Every runtime sees the same starts, targets and sub-count positions (the same seeds), so equal
pulses give equal episodes; the pulse sequences of every episode are compared between runtimes,
and every runtime is also compared with the reference on every integer error around the range.
The conventional baseline (``toolkit.pid``) runs on the same rig, starts and targets.
"""

from __future__ import annotations

import contextlib
import ctypes
import hashlib
import importlib.util
import math
import os
import re
import shutil
import subprocess
import tempfile
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from toolkit._stage import callable_as
from toolkit.controller import INT32_MAX, INT32_MIN, ControllerTable, as_controller, pulse
from toolkit.design import max_pulses as corollary_pulses
from toolkit.errors import DataError, UsageError
from toolkit.sim import ClosedLoopResult, Rig, load_rig, run_episodes
from toolkit.sim.rig import PERTURBED

RUNTIMES = ("reference", "python", "c", "ros1")
"""The runtimes ``verify`` can run, by name."""

EXPORT_TARGETS = {"python": "python", "c": "c", "ros1": "ros1"}
"""Runtime -> the ``toolkit export`` target it runs."""

MAX_EPISODE_PULSES = 20
"""An episode stops after this many pulses even outside the deadzone [-]."""

FIGURE_DISPLACEMENTS = (8, -30)
"""Desired displacements of the paper's Fig. 8 and Fig. 9 [counts]: the traced episodes are the
ones whose initial error is closest to these."""

STATIC_MARGIN = 50
"""The static agreement check covers every error within the range (or the outermost node) plus
this many counts, and the int32 extremes [counts]."""

PERTURBED_RIGS = 4
"""Rigs drawn for ``perturb > 0``; the episodes are shared out among them [-]."""

PID_DURATION = 0.3
"""Length of a PID baseline episode [s]."""

COMPILER = "gcc"
CFLAGS = ("-std=c99", "-O2", "-fPIC", "-shared", "-Wall", "-Wextra", "-pedantic")
"""How the C export is compiled (``-std=c99`` also turns floating-point contraction off)."""

Progress = Callable[[int, int], None]


# ---------------------------------------------------------------------------------------------
# Runtimes under test
# ---------------------------------------------------------------------------------------------
class Runtime:
    """A runtime under test: the pulse for an error, from the code that will run on the robot.

    Attributes
    ----------
    name : str
        ``reference``, ``python``, ``c`` or ``ros1``.
    folder : Path or None
        The export folder it runs from (None for the reference).
    temporary : bool
        True when ``verify`` exported the folder itself (a scratch folder, not reported).
    table_sha256 : str or None
        SHA-256 of the controller table the export says it was made from.
    input_sha256 : str or None
        SHA-256 of the response data that table was designed from, as the export records it.
    """

    name = "runtime"

    def __init__(self) -> None:
        self.folder: Path | None = None
        self.temporary = False
        self.table_sha256: str | None = None
        self.input_sha256: str | None = None
        self.description = self.name

    def pulse(self, error_counts: int) -> np.ndarray:
        """Torque samples of the pulse for an error, one per sample period [N·m] (float64
        images of the runtime's values); empty inside the deadzone."""
        raise NotImplementedError

    def __call__(self, errors: np.ndarray) -> list[np.ndarray]:
        """The closed-loop controller callback: one pulse per error [counts]."""
        return [self.pulse(int(e)) for e in errors]

    def close(self) -> None:
        """Release what the runtime holds (a loaded library, a module)."""


class ReferenceRuntime(Runtime):
    """The toolkit's reference, :func:`toolkit.controller.pulse`.

    Parameters
    ----------
    table : ControllerTable
        The controller table.
    """

    name = "reference"

    def __init__(self, table: ControllerTable) -> None:
        super().__init__()
        self.table = table
        self.description = "toolkit.controller.pulse"

    def pulse(self, error_counts: int) -> np.ndarray:
        return pulse(self.table, error_counts).astype(np.float64)


def _import_file(path: Path, label: str) -> ModuleType:
    """Import a Python file as a fresh module (not through ``sys.path``, not the toolkit)."""
    digest = hashlib.sha256(str(path.resolve()).encode("utf-8")).hexdigest()[:12]
    spec = importlib.util.spec_from_file_location(f"_toolkit_verify_{label}_{digest}", path)
    if spec is None or spec.loader is None:
        raise DataError("cannot be imported as a Python module", file=str(path))
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
    except Exception as err:  # the export's own code failed: report it as bad data
        raise DataError(
            f"importing it failed: {type(err).__name__}: {err}", file=str(path)
        ) from None
    return module


_SHA_LINE = re.compile(r"Controller table sha256: ([0-9a-f]{64})")
_INPUT_LINE = re.compile(r"Designed from response data sha256: ([0-9a-f]{64})")


def _provenance_lines(text: str) -> tuple[str | None, str | None]:
    """Table and input SHA-256 from an export's provenance comment."""
    table = _SHA_LINE.search(text)
    data = _INPUT_LINE.search(text)
    return (table.group(1) if table else None, data.group(1) if data else None)


def _python_module_file(folder: Path) -> Path:
    """The runtime module of a Python export: ``pulse_controller.py``, or the one module there
    that defines ``TABLE_SHA256``."""
    default = folder / "pulse_controller.py"
    if default.is_file():
        return default
    found = sorted(
        p for p in folder.glob("*.py") if "TABLE_SHA256 =" in p.read_text(encoding="utf-8")
    )
    if len(found) != 1:
        raise DataError(
            f"expected one runtime module (pulse_controller.py) in the Python export, found "
            f"{len(found)}",
            file=str(folder),
        )
    return found[0]


class PythonRuntime(Runtime):
    """The standalone module of ``toolkit export --target python``, imported from its file.

    Parameters
    ----------
    folder : path
        The export folder.
    """

    name = "python"

    def __init__(self, folder: str | os.PathLike[str]) -> None:
        super().__init__()
        self.folder = Path(folder)
        self.file = _python_module_file(self.folder)
        self.module = _import_file(self.file, "python")
        for constant in ("SAMPLE_PERIOD", "PULSE_PERIOD", "DEADZONE", "pulse"):
            if not hasattr(self.module, constant):
                raise DataError(f"the runtime module defines no {constant}", file=str(self.file))
        sha = getattr(self.module, "TABLE_SHA256", None)
        self.table_sha256 = str(sha) if sha else None
        self.input_sha256 = _provenance_lines(self.module.__doc__ or "")[1]
        self.description = f"{self.file.name} (imported from its file)"
        self._pulse = self.module.pulse

    def constants(self) -> dict[str, float]:
        """The module's sample period, pulse period [s] and deadzone [counts]."""
        return {
            "sample_period": float(self.module.SAMPLE_PERIOD),
            "pulse_period": float(self.module.PULSE_PERIOD),
            "deadzone": int(self.module.DEADZONE),
        }

    def pulse(self, error_counts: int) -> np.ndarray:
        return np.asarray(self._pulse(error_counts), dtype=np.float64)


def find_compiler() -> str:
    """The path of ``gcc``, or UsageError saying how to install it."""
    path = shutil.which(COMPILER)
    if path is None:
        raise UsageError(
            f"the c runtime is compiled with {COMPILER}, which is not installed: install it with "
            f"`apt-get install {COMPILER}` (or leave c out of --runtime)"
        )
    return path


_TABLE_SYMBOL = re.compile(r"^const\s+pc_table\s+([A-Za-z_][A-Za-z0-9_]*)\s*=", re.MULTILINE)


class CRuntime(Runtime):
    """The C export, compiled into a shared library and called through ``ctypes``.

    Parameters
    ----------
    folder : path
        The export folder (``pulse_controller.h``, ``pulse_controller.c``, ``pulse_table.c``).
    workdir : path
        Where the shared library is built.
    """

    name = "c"

    def __init__(self, folder: str | os.PathLike[str], workdir: str | os.PathLike[str]) -> None:
        super().__init__()
        self.folder = Path(folder)
        sources = [self.folder / "pulse_controller.c", self.folder / "pulse_table.c"]
        for src in [self.folder / "pulse_controller.h", *sources]:
            if not src.is_file():
                raise DataError(f"the C export lacks {src.name}", file=str(self.folder))
        table_text = sources[1].read_text(encoding="utf-8")
        symbols = _TABLE_SYMBOL.findall(table_text)
        if len(symbols) != 1:
            raise DataError(
                f"expected one `const pc_table NAME = ...` definition, found {len(symbols)}",
                file=str(sources[1]),
            )
        self.symbol = symbols[0]
        self.table_sha256, self.input_sha256 = _provenance_lines(table_text)
        compiler = find_compiler()
        build = Path(tempfile.mkdtemp(prefix="c-runtime-", dir=workdir))
        library = build / "libpulse_controller.so"
        command = [compiler, *CFLAGS, "-I", str(self.folder), "-o", str(library)]
        command += [str(s) for s in sources]
        done = subprocess.run(command, capture_output=True, text=True, check=False)
        if done.returncode != 0:
            first = "; ".join(done.stderr.strip().splitlines()[:3])
            raise DataError(
                f"{COMPILER} could not compile the C export: {first}", file=str(self.folder)
            )
        self._lib = ctypes.CDLL(str(library))
        self._lib.pc_pulse.argtypes = [
            ctypes.c_void_p,
            ctypes.c_int32,
            ctypes.POINTER(ctypes.c_float),
            ctypes.c_int32,
        ]
        self._lib.pc_pulse.restype = ctypes.c_int32
        for fn in ("pc_sample_period", "pc_pulse_period"):
            getattr(self._lib, fn).argtypes = [ctypes.c_void_p]
            getattr(self._lib, fn).restype = ctypes.c_float
        self._lib.pc_capacity.argtypes = [ctypes.c_void_p]
        self._lib.pc_capacity.restype = ctypes.c_int32
        self._table = ctypes.c_void_p(
            ctypes.addressof(ctypes.c_char.in_dll(self._lib, self.symbol))
        )
        self.capacity = int(self._lib.pc_capacity(self._table))
        if self.capacity < 0:
            raise DataError(f"pc_capacity returned {self.capacity}", file=str(sources[1]))
        self._buffer = (ctypes.c_float * max(self.capacity, 1))()
        self._view = np.frombuffer(self._buffer, dtype=np.float32)
        self.description = f"{sources[0].name} + {sources[1].name} ({self.symbol}), {COMPILER} -O2"

    def constants(self) -> dict[str, float]:
        """The table's sample period and pulse period as the library reports them [s]."""
        return {
            "sample_period": float(self._lib.pc_sample_period(self._table)),
            "pulse_period": float(self._lib.pc_pulse_period(self._table)),
        }

    def pulse(self, error_counts: int) -> np.ndarray:
        e = min(max(int(error_counts), INT32_MIN), INT32_MAX)
        n = self._lib.pc_pulse(self._table, e, self._buffer, self.capacity)
        if n < 0:
            raise DataError(
                f"pc_pulse returned the error code {n} for error {e}", file=str(self.folder)
            )
        return self._view[:n].astype(np.float64)


class Ros1Runtime(Runtime):
    """The ROS 1 package: its parameter file run by its own node core, without rospy.

    The table comes from ``config/NAME.yaml`` (parsed as rosparam would), the controller and the
    loop from the package's ``src/NAME/pulse_controller.py`` and ``src/NAME/pulse_loop.py``.
    Each pulse is decided as the node decides it: a joint state [rad] and a target [counts] go
    into ``PulseLoop``, which starts the pulse at the pulse period and emits its samples and a
    closing zero (the zero is the command the rig holds after every pulse anyway).

    Parameters
    ----------
    folder : path
        The package folder.
    rig : Rig
        The rig the package will drive; its encoder must match ``counts_per_rev``.
    """

    name = "ros1"

    def __init__(self, folder: str | os.PathLike[str], rig: Rig) -> None:
        super().__init__()
        self.folder = Path(folder)
        configs = sorted((self.folder / "config").glob("*.yaml"))
        if len(configs) != 1:
            raise DataError(
                f"expected one parameter file config/NAME.yaml, found {len(configs)}",
                file=str(self.folder),
            )
        self.config = configs[0]
        params = self._read_yaml(self.config)
        package = self.config.stem
        src = self.folder / "src" / package
        for name in ("pulse_controller.py", "pulse_loop.py"):
            if not (src / name).is_file():
                raise DataError(
                    f"the ROS 1 package lacks src/{package}/{name}", file=str(self.folder)
                )
        runtime = _import_file(src / "pulse_controller.py", "ros1_controller")
        loop = _import_file(src / "pulse_loop.py", "ros1_loop")
        for key in (
            "displacements",
            "torques",
            "deadzone",
            "sample_period",
            "pulse_period",
            "counts_per_rev",
        ):
            if key not in params:
                raise DataError("parameter missing", file=str(self.config), column=key)
        cpr = params["counts_per_rev"]
        if cpr != rig.counts_per_rev:
            raise DataError(
                f"counts_per_rev {cpr} differs from the {rig.counts_per_rev} counts/rev of rig "
                f"{rig.name}: the node would misread the joint states",
                file=str(self.config),
                column="counts_per_rev",
            )
        try:
            self.controller = runtime.PulseController(
                params["displacements"],
                params["torques"],
                params["deadzone"],
                params["sample_period"],
                params["pulse_period"],
            )
        except (TypeError, ValueError) as err:
            raise DataError(f"the node rejects the table: {err}", file=str(self.config)) from None
        self._loop = loop.PulseLoop
        self.counts_per_rev = int(cpr)
        self.joint_name = str(params.get("joint_name") or "")
        self._rad = 2.0 * math.pi / rig.counts_per_rev
        self.params = params
        sha = params.get("table_sha256")
        self.table_sha256 = str(sha) if sha else None
        self.input_sha256 = _provenance_lines(self.config.read_text(encoding="utf-8"))[1]
        self.description = f"config/{self.config.name} run by src/{package}/pulse_loop.py"

    @staticmethod
    def _read_yaml(path: Path) -> dict[str, Any]:
        try:
            import yaml
        except ImportError:
            raise UsageError(
                "the ros1 runtime reads its YAML parameters with PyYAML: pip install PyYAML"
            ) from None
        try:
            data = yaml.safe_load(path.read_text(encoding="utf-8"))
        except yaml.YAMLError as err:
            raise DataError(f"not valid YAML: {err}", file=str(path)) from None
        if not isinstance(data, dict):
            raise DataError("not a rosparam mapping", file=str(path))
        return data

    def constants(self) -> dict[str, float]:
        """Sample period, pulse period [s] and deadzone [counts] of the parameter file."""
        return {
            "sample_period": float(self.params["sample_period"]),
            "pulse_period": float(self.params["pulse_period"]),
            "deadzone": int(self.params["deadzone"]),
        }

    def pulse(self, error_counts: int) -> np.ndarray:
        loop = self._loop(self.controller, self.counts_per_rev, self.joint_name)
        # The joint state a driver publishes for the reading -error, the target 0: the node's
        # error target - position is then the episode's error.
        loop.on_target(0)
        loop.on_joint_state([self.joint_name or "joint"], [-int(error_counts) * self._rad], 0.0)
        started = loop.on_pulse_period(0.0)
        if started is None:
            raise DataError(
                "the node's loop decided no pulse on a fresh joint state", file=str(self.folder)
            )
        emitted = []
        t = 0.0
        while (sample := loop.next_sample(t)) is not None:
            emitted.append(sample)
            t += self.controller.sample_period
        expect = [*started, 0.0] if started else []
        if emitted != expect:
            raise DataError(
                f"the node's loop emitted {len(emitted)} samples for a pulse of {len(started)} "
                "(expected the pulse and one closing zero)",
                file=str(self.folder),
            )
        return np.asarray(started, dtype=np.float64)


def export_kind(folder: str | os.PathLike[str]) -> str:
    """Which runtime an export folder holds: ``c``, ``python`` or ``ros1``.

    Raises
    ------
    UsageError
        The folder does not exist or is no export ``verify`` can run.
    """
    path = Path(folder)
    if not path.is_dir():
        raise UsageError(f"{path}: no such export folder")
    if (path / "pulse_controller.h").is_file() and (path / "pulse_table.c").is_file():
        return "c"
    manifest = path / "package.xml"
    if manifest.is_file():
        text = manifest.read_text(encoding="utf-8")
        if "catkin" in text:
            return "ros1"
        raise UsageError(f"{path}: a ROS 2 package; verify runs the c, python and ros1 exports")
    if any("TABLE_SHA256 =" in p.read_text(encoding="utf-8") for p in path.glob("*.py")):
        return "python"
    raise UsageError(f"{path}: not an export of toolkit export (c, python or ros1)")


def parse_runtimes(runtimes: str | Sequence[str]) -> tuple[str, ...]:
    """Runtime names from ``"python,c"`` or a sequence, in order, without repeats.

    Raises
    ------
    UsageError
        An unknown or empty list of runtimes.
    """
    items = runtimes.split(",") if isinstance(runtimes, str) else list(runtimes)
    names: list[str] = []
    for item in items:
        name = str(item).strip().lower()
        if not name:
            continue
        if name not in RUNTIMES:
            raise UsageError(f"unknown runtime {item!r} (known runtimes: {', '.join(RUNTIMES)})")
        if name not in names:
            names.append(name)
    if not names:
        raise UsageError(f"no runtime given (known runtimes: {', '.join(RUNTIMES)})")
    return tuple(names)


def _assign_exports(
    exports: Sequence[str | os.PathLike[str]] | Mapping[str, str | os.PathLike[str]] | None,
    runtimes: tuple[str, ...],
) -> dict[str, Path]:
    """Export folder per runtime, from a list of folders (kinds detected) or a mapping."""
    if exports is None:
        return {}
    if isinstance(exports, str | os.PathLike):
        exports = [exports]
    pairs: list[tuple[str, Path]] = []
    if isinstance(exports, Mapping):
        for name, folder in exports.items():
            kind = export_kind(folder)
            if kind != name:
                raise UsageError(f"{folder}: a {kind} export, given for runtime {name}")
            pairs.append((kind, Path(folder)))
    else:
        pairs = [(export_kind(folder), Path(folder)) for folder in exports]
    out: dict[str, Path] = {}
    for kind, folder in pairs:
        if kind in out:
            raise UsageError(f"two {kind} exports given: {out[kind]} and {folder}")
        if kind not in runtimes:
            raise UsageError(
                f"{folder} is a {kind} export but runtime {kind} is not requested "
                f"(--runtime {','.join(runtimes)})"
            )
        out[kind] = folder
    return out


def open_runtime(
    name: str,
    table: ControllerTable,
    *,
    rig: Rig,
    workdir: str | os.PathLike[str],
    folder: str | os.PathLike[str] | None = None,
) -> Runtime:
    """The runtime ``name`` of a table, from its export folder or a fresh export in ``workdir``.

    Parameters
    ----------
    name : str
        One of :data:`RUNTIMES`.
    table : ControllerTable
        The controller table under test.
    rig : Rig
        The rig (its encoder resolution configures a fresh ROS 1 export).
    workdir : path
        A scratch folder for fresh exports and the compiled C library.
    folder : path, optional
        An existing export of the table.

    Raises
    ------
    UsageError
        An unknown runtime, or no C compiler.
    DataError
        The export's provenance differs from the table, or its periods or deadzone do.
    """
    if name not in RUNTIMES:
        raise UsageError(f"unknown runtime {name!r} (known runtimes: {', '.join(RUNTIMES)})")
    if name == "reference":
        return ReferenceRuntime(table)
    if name == "c":
        find_compiler()  # before exporting anything
    fresh = folder is None
    if fresh:
        from toolkit.export import export

        options: dict[str, Any] = {}
        if name == "ros1":
            options["counts_per_rev"] = rig.counts_per_rev
        folder = Path(workdir) / f"export-{name}"
        export(table, target=EXPORT_TARGETS[name], out=folder, **options)
    assert folder is not None
    runtime: Runtime
    if name == "python":
        runtime = PythonRuntime(folder)
    elif name == "c":
        runtime = CRuntime(folder, workdir)
    else:
        runtime = Ros1Runtime(folder, rig)
    runtime.temporary = fresh
    check_provenance(runtime, table)
    return runtime


def check_provenance(runtime: Runtime, table: ControllerTable) -> None:
    """The export must come from this very table, with its periods and deadzone.

    Raises
    ------
    DataError
        Naming the export and what differs.
    """
    from toolkit.export.common import table_sha256

    want = table_sha256(table)
    where = str(runtime.folder)
    if runtime.table_sha256 is None:
        raise DataError("the export records no controller table sha256 (provenance)", file=where)
    if runtime.table_sha256 != want:
        data = table.provenance.get("input_sha256")
        if runtime.input_sha256 and data and runtime.input_sha256 != data:
            why = "designed from other response data"
        else:
            why = "another table from the same response data (a design and its certified table?)"
        raise DataError(
            f"the {runtime.name} export was made from controller table sha256 "
            f"{runtime.table_sha256}, not from this table ({want}): {why}; re-export it",
            file=where,
        )
    constants = getattr(runtime, "constants", None)
    if constants is None:
        return
    have = constants()
    want_values = {
        "sample_period": table.sample_period,
        "pulse_period": table.pulse_period,
        "deadzone": table.deadzone,
    }
    for key, value in have.items():
        expect = want_values[key]
        same = (
            float(np.float32(value)) == float(np.float32(expect))
            if isinstance(value, float)
            else value == expect
        )
        if not same:
            raise DataError(
                f"the {runtime.name} export has {key} {value}, the table {expect}",
                file=where,
                column=key,
            )


# ---------------------------------------------------------------------------------------------
# Episodes and figures
# ---------------------------------------------------------------------------------------------
def draw_episodes(
    rig: Rig, episodes: int, targets: int, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """Random starts over one revolution and targets within ±``targets`` counts of them.

    Parameters
    ----------
    rig : Rig
        The rig (its encoder resolution).
    episodes : int
        Number of episodes.
    targets : int
        Largest |target − start| [counts].
    seed : int
        Seed of the draw.

    Returns
    -------
    starts, targets : ndarray of int64
        Encoder readings [counts].
    """
    rng = np.random.default_rng([int(seed), 0x7E51])
    starts = rng.integers(0, rig.counts_per_rev, size=episodes, dtype=np.int64)
    offsets = rng.integers(-targets, targets + 1, size=episodes, dtype=np.int64)
    return starts, starts + offsets


def _percentile(values: np.ndarray, q: float) -> float | None:
    """The q-th percentile as an observed value (inverted CDF), None for no values."""
    if values.size == 0:
        return None
    return float(np.percentile(values, q, method="inverted_cdf"))


def _stats(values: np.ndarray) -> dict[str, float | None]:
    """Mean, 95th percentile and maximum (None when empty)."""
    if values.size == 0:
        return {"mean": None, "p95": None, "max": None}
    return {
        "mean": float(np.mean(values)),
        "p95": _percentile(values, 95),
        "max": float(np.max(values)),
    }


def histogram(values: np.ndarray) -> dict[str, int]:
    """Counts per integer value, keys sorted numerically (JSON-friendly)."""
    keys, counts = np.unique(np.asarray(values, dtype=np.int64), return_counts=True)
    return {str(int(k)): int(c) for k, c in zip(keys, counts, strict=True)}


def episode_figures(
    errors: Sequence[Sequence[int]], table: ControllerTable, pulse_period: float
) -> dict[str, Any]:
    """The figures of a set of episodes, computed from their error sequences alone.

    Parameters
    ----------
    errors : sequence of sequences of int
        Per episode, the error before the first pulse and after every pulse [counts].
    table : ControllerTable
        Its deadzone, alpha, range and ``max_pulses`` are the guarantee held against.
    pulse_period : float
        Time between pulses [s].

    Returns
    -------
    dict
        ``episodes``; ``success`` and ``success_rate``: episodes inside the deadzone within
        ``max_pulses`` pulses (Corollary 2.1); ``reached_rate``: inside the deadzone within the
        episode's pulse cap; ``pulses``: mean, p95, max of the pulses to reach the deadzone
        (episodes that reached it); ``over_max_pulses``; ``corollary_exceeded``: episodes with
        |e1| within the range needing more pulses than Corollary 2.1 gives for their own
        initial error; ``contraction``: of the cycles from outside the deadzone and within the
        range, the fraction with |e(n+1)| < alpha |e(n)| (Theorem 2.1, eq. 8);
        ``time_to_position`` [s]: pulses × pulse period; ``final_error`` [counts]: mean, p95,
        max of |e| and the histogram; ``initial_inside``: episodes that started in the deadzone.
    """
    dz, alpha, rng, n_o = table.deadzone, table.alpha, table.range, table.max_pulses
    n = len(errors)
    reach = np.full(n, -1, dtype=np.int64)
    final = np.zeros(n, dtype=np.int64)
    exceeded = 0
    cycles = contracting = 0
    for i, seq in enumerate(errors):
        a = np.abs(np.asarray(seq, dtype=np.int64))
        final[i] = seq[-1]
        inside = np.flatnonzero(a <= dz)
        if inside.size:
            reach[i] = int(inside[0])
        before, after = a[:-1], a[1:]
        counted = (before > dz) & (before <= rng)
        cycles += int(counted.sum())
        contracting += int((after[counted] < alpha * before[counted]).sum())
        if dz < a[0] <= rng:
            bound = corollary_pulses(alpha, dz, int(a[0]))
            if reach[i] < 0 or reach[i] > bound:
                exceeded += 1
    reached = reach >= 0
    success = reached & (reach <= n_o)
    pulses = reach[reached].astype(np.float64)
    abs_final = np.abs(final).astype(np.float64)
    return {
        "episodes": n,
        "initial_inside": int(sum(1 for s in errors if abs(s[0]) <= dz)),
        "success": int(success.sum()),
        "success_rate": float(success.mean()) if n else None,
        "reached_rate": float(reached.mean()) if n else None,
        "max_pulses": n_o,
        "pulses": _stats(pulses),
        "over_max_pulses": int((reached & (reach > n_o)).sum() + (~reached).sum()),
        "corollary_exceeded": exceeded,
        "contraction": {
            "cycles": cycles,
            "contracting": contracting,
            "fraction": contracting / cycles if cycles else None,
            "alpha": alpha,
        },
        "time_to_position": _stats(pulses * pulse_period),
        "final_error": {
            **_stats(abs_final),
            "within_deadzone": float((abs_final <= dz).mean()) if n else None,
            "histogram": histogram(final),
        },
    }


def _digest(pulses: Sequence[bytes]) -> bytes:
    """A digest of a pulse sequence (each pulse's float64 bytes, with its length)."""
    h = hashlib.blake2b(digest_size=16)
    for p in pulses:
        h.update(len(p).to_bytes(4, "little"))
        h.update(p)
    return h.digest()


class _Recorder:
    """Wraps a runtime as the closed-loop callback: records each error's pulse, checks that the
    runtime is a function of the error, and reports progress."""

    def __init__(self, runtime: Runtime, tick: Callable[[int], None]) -> None:
        self.runtime = runtime
        self.seen: dict[int, bytes] = {}
        self.inconsistent: set[int] = set()
        self.calls = 0
        self._tick = tick
        self._active: int | None = None

    def start(self, n: int) -> None:
        self._active = n

    def __call__(self, errors: np.ndarray) -> list[np.ndarray]:
        if self._active is not None and errors.size < self._active:
            self._tick(self._active - errors.size)
        self._active = errors.size
        out = []
        for e in errors:
            key = int(e)
            p = self.runtime.pulse(key)
            raw = p.tobytes()
            old = self.seen.setdefault(key, raw)
            if old != raw:
                self.inconsistent.add(key)
            out.append(p)
        self.calls += 1
        return out

    def finish(self) -> None:
        if self._active:
            self._tick(self._active)
        self._active = None

    def sequence(self, errors: Sequence[int], pulses: int) -> bytes:
        """Digest of the pulses applied in an episode: those for its first ``pulses`` errors."""
        return _digest([self.seen[int(e)] for e in errors[:pulses]])


@dataclass
class RuntimeRun:
    """The episodes of one runtime and their figures.

    Attributes
    ----------
    name : str
        The runtime.
    description : str
        What ran (file, symbol, compiler).
    folder : str or None
        The export folder given; None for the reference or a temporary export.
    figures : dict
        :func:`episode_figures` of every episode.
    errors : list of tuple of int
        Per episode, the errors before and after every pulse [counts].
    pulses : ndarray of int64
        Pulses applied per episode [-].
    final_errors : ndarray of int64
        Error at the end of each episode [counts].
    digests : list of bytes
        Per episode, a digest of its pulse sequence.
    static_checked : int
        Errors on which the runtime was compared with the reference, outside the episodes.
    static_mismatches : list of int
        Those errors where it differed (the first 20).
    static_mismatch_count : int
        How many errors differed.
    inconsistent : int
        Errors for which the runtime returned different pulses at different calls.
    calls : int
        Controller calls (pulse periods in lockstep).
    seconds : float
        Wall time of the episodes [s] (not in the JSON summary: not reproducible).
    """

    name: str
    description: str
    folder: str | None
    figures: dict[str, Any]
    errors: list[tuple[int, ...]]
    pulses: np.ndarray
    final_errors: np.ndarray
    digests: list[bytes]
    static_checked: int
    static_mismatches: list[int]
    static_mismatch_count: int
    inconsistent: int
    calls: int
    seconds: float
    differing_episodes: int = 0

    @property
    def success_rate(self) -> float:
        """Fraction of episodes inside the deadzone within ``max_pulses`` pulses."""
        return float(self.figures["success_rate"] or 0.0)


def static_errors(table: ControllerTable) -> list[int]:
    """Errors of the static agreement check: every integer within the range or the outermost
    node plus :data:`STATIC_MARGIN`, and the int32 extremes [counts]."""
    span = max(table.range, int(np.max(np.abs(table.displacements)))) + STATIC_MARGIN
    return [*range(-span, span + 1), INT32_MIN, INT32_MAX]


def static_check(runtime: Runtime, table: ControllerTable) -> tuple[int, list[int]]:
    """Compare a runtime with the reference on :func:`static_errors`: (errors checked, errors
    where the pulses differ)."""
    errors = static_errors(table)
    bad = []
    for e in errors:
        want = pulse(table, e).astype(np.float64).tobytes()
        if runtime.pulse(e).tobytes() != want:
            bad.append(e)
    return len(errors), bad


@dataclass
class Trace:
    """Control action and displacement against time of one episode (like Fig. 8 and 9).

    Attributes
    ----------
    episode : int
        Index of the episode.
    start, target : int
        Start reading and desired position [counts].
    sample_period : float
        Time between samples [s].
    pulse_torque, pulse_position : ndarray
        Pulse controller: torque [N·m] per sample, reading [counts] per sample (element 0 at
        the start).
    pid_torque, pid_position : ndarray or None
        The PID baseline on the same episode.
    pid_rest_time : float or None
        When the PID's joint stalled for good; NaN if it still moved at the end [s].
    """

    episode: int
    start: int
    target: int
    sample_period: float
    pulse_torque: np.ndarray
    pulse_position: np.ndarray
    pid_torque: np.ndarray | None = None
    pid_position: np.ndarray | None = None
    pid_rest_time: float | None = None


@dataclass
class PidRun:
    """The PID baseline over every episode (all rigs)."""

    final_errors: np.ndarray
    rest_time: np.ndarray
    duration: float
    gains: dict[str, Any]
    stall_band: float
    figures: dict[str, Any]


@dataclass
class RigGroup:
    """One rig of the run and the episodes on it."""

    rig: Rig
    episodes: np.ndarray
    seed: int
    factors: dict[str, float] = field(default_factory=dict)


# ---------------------------------------------------------------------------------------------
# The verification
# ---------------------------------------------------------------------------------------------
class Verification:
    """The result of :func:`verify`: per-runtime figures, agreement, the PID baseline.

    Attributes
    ----------
    table : ControllerTable
        The controller under test.
    rig : Rig
        The nominal rig.
    groups : list of RigGroup
        The rigs the episodes ran on (one, or the perturbed rigs).
    runs : dict of str to RuntimeRun
        Per runtime, in the order requested.
    pid : PidRun or None
        The conventional baseline.
    traces : list of Trace
        Episodes for the Fig. 8/9-like figure.
    starts, targets : ndarray of int64
        The episodes [counts].
    """

    def __init__(
        self,
        *,
        table: ControllerTable,
        rig: Rig,
        groups: list[RigGroup],
        runs: dict[str, RuntimeRun],
        pid: PidRun | None,
        traces: list[Trace],
        starts: np.ndarray,
        targets: np.ndarray,
        settings: dict[str, Any],
    ) -> None:
        self.table = table
        self.rig = rig
        self.groups = groups
        self.runs = runs
        self.pid = pid
        self.traces = traces
        self.starts = starts
        self.targets = targets
        self.settings = settings

    min_success = property(lambda self: float(self.settings["min_success"]))
    primary = property(lambda self: next(iter(self.runs)), doc="The first runtime requested.")

    @property
    def agreed(self) -> bool:
        """True when every runtime gave the same pulse sequence in every episode and matched
        the reference on every error of the static check."""
        return all(
            r.differing_episodes == 0 and r.static_mismatch_count == 0 and r.inconsistent == 0
            for r in self.runs.values()
        )

    @property
    def passed(self) -> bool:
        """Every runtime reaches the deadzone within ``max_pulses`` in at least ``min_success``
        of the episodes, and the runtimes agree (:attr:`agreed`)."""
        return self.agreed and all(r.success_rate >= self.min_success for r in self.runs.values())

    @property
    def pid_ratio(self) -> dict[str, float | None]:
        """PID final |error| over the pulse controller's (first runtime): mean and p95, each
        denominator at least one count (the encoder's resolution)."""
        if self.pid is None:
            return {"mean": None, "p95": None}
        mine = self.runs[self.primary].figures["final_error"]
        theirs = self.pid.figures["final_error"]
        return {
            k: (
                theirs[k] / max(mine[k], 1.0)
                if theirs[k] is not None and mine[k] is not None
                else None
            )
            for k in ("mean", "p95")
        }

    def to_frame(self):  # -> pandas.DataFrame
        """Per-runtime figures, one row each, and a ``pid`` row with the baseline's final error.

        Columns: runtime, episodes, success_rate, reached_rate, max_pulses, pulses_mean,
        pulses_p95, pulses_max, contraction, time_mean, time_p95, time_max [s], final_mean,
        final_p95, final_max [counts, |e|], within_deadzone, differing_episodes,
        static_mismatches.
        """
        import pandas as pd

        rows = []
        for r in self.runs.values():
            f = r.figures
            rows.append(
                {
                    "runtime": r.name,
                    "episodes": f["episodes"],
                    "success_rate": f["success_rate"],
                    "reached_rate": f["reached_rate"],
                    "max_pulses": f["max_pulses"],
                    "pulses_mean": f["pulses"]["mean"],
                    "pulses_p95": f["pulses"]["p95"],
                    "pulses_max": f["pulses"]["max"],
                    "contraction": f["contraction"]["fraction"],
                    "time_mean": f["time_to_position"]["mean"],
                    "time_p95": f["time_to_position"]["p95"],
                    "time_max": f["time_to_position"]["max"],
                    "final_mean": f["final_error"]["mean"],
                    "final_p95": f["final_error"]["p95"],
                    "final_max": f["final_error"]["max"],
                    "within_deadzone": f["final_error"]["within_deadzone"],
                    "differing_episodes": r.differing_episodes,
                    "static_mismatches": r.static_mismatch_count,
                }
            )
        if self.pid is not None:
            fe = self.pid.figures["final_error"]
            rows.append(
                {
                    "runtime": "pid",
                    "episodes": self.pid.figures["episodes"],
                    "final_mean": fe["mean"],
                    "final_p95": fe["p95"],
                    "final_max": fe["max"],
                    "within_deadzone": fe["within_deadzone"],
                }
            )
        return pd.DataFrame(rows)

    def summary(self) -> str:
        """The figures as text for the terminal."""
        t = self.table
        lines = [
            f"verify on rig {self.rig.name}"
            + (
                f" perturbed ±{self.settings['perturb']:g} ({len(self.groups)} rigs)"
                if self.settings["perturb"]
                else ""
            )
            + f": {self.settings['episodes']} episodes, targets within ±{self.settings['targets']}"
            f" counts, seed {self.settings['seed']}; deadzone {t.deadzone} counts, alpha "
            f"{t.alpha:g}, max_pulses {t.max_pulses}, pulse period {t.pulse_period:g} s",
        ]
        for r in self.runs.values():
            f = r.figures
            p, tt, fe, c = f["pulses"], f["time_to_position"], f["final_error"], f["contraction"]
            lines.append(
                f"  {r.name:<9} success {f['success_rate']:.2%} within {f['max_pulses']} pulses "
                f"(reached {f['reached_rate']:.2%} within {self.settings['max_episode_pulses']}); "
                f"pulses mean {_fmt(p['mean'])} p95 {_fmt(p['p95'])} max {_fmt(p['max'])}; "
                f"time p95 {_fmt(tt['p95'], 's')}; contraction "
                f"{_fmt(c['fraction'], '%')} of {c['cycles']} cycles; final |e| mean "
                f"{_fmt(fe['mean'])} p95 {_fmt(fe['p95'])} max {_fmt(fe['max'])} counts"
            )
        first = self.primary
        for r in self.runs.values():
            lines.append(
                f"  agreement {r.name:<9} {r.differing_episodes} of {len(r.digests)} episodes "
                f"differ from {first}; {r.static_mismatch_count} of {r.static_checked} errors "
                "differ from the reference"
                + (f"; {r.inconsistent} errors gave varying pulses" if r.inconsistent else "")
            )
        if self.pid is not None:
            fe = self.pid.figures["final_error"]
            ratio = self.pid_ratio
            lines.append(
                f"  pid       final |e| mean {_fmt(fe['mean'])} p95 {_fmt(fe['p95'])} max "
                f"{_fmt(fe['max'])} counts (stall band {self.pid.stall_band:.1f} counts): "
                f"{_fmt(ratio['mean'])}x the pulse controller's mean, {_fmt(ratio['p95'])}x its p95"
            )
        verdict = "PASSED" if self.passed else "FAILED"
        why = []
        low = [r.name for r in self.runs.values() if r.success_rate < self.min_success]
        if low:
            why.append(f"success below {self.min_success:.2%} for {', '.join(low)}")
        if not self.agreed:
            why.append("runtimes disagree")
        lines.append(
            f"{verdict}"
            + (f": {'; '.join(why)}" if why else f" (min success {self.min_success:.2%})")
        )
        return "\n".join(lines)

    def to_dict(self) -> dict[str, Any]:
        """The JSON summary: every figure, no timestamps, no temporary paths."""
        from toolkit.export.common import table_sha256

        t = self.table
        runtimes = {}
        for r in self.runs.values():
            runtimes[r.name] = {
                "description": r.description,
                "export": r.folder,
                **r.figures,
                "agreement": {
                    "compared_with": self.primary,
                    "differing_episodes": r.differing_episodes,
                    "static_checked": r.static_checked,
                    "static_mismatches": r.static_mismatch_count,
                    "static_mismatch_errors": r.static_mismatches,
                    "inconsistent_errors": r.inconsistent,
                },
            }
        out: dict[str, Any] = {
            "schema_version": 1,
            "passed": self.passed,
            "agreed": self.agreed,
            "settings": dict(self.settings),
            "table": {
                "sha256": table_sha256(t),
                "input_sha256": t.provenance.get("input_sha256"),
                "alpha": t.alpha,
                "range": t.range,
                "deadzone": t.deadzone,
                "max_pulses": t.max_pulses,
                "sample_period": t.sample_period,
                "pulse_period": t.pulse_period,
                "nodes": len(t.torques),
                "certified": t.out_of_sample is not None,
            },
            "rig": {
                "name": self.rig.name,
                "rigs": [
                    {
                        "name": g.rig.name,
                        "episodes": int(g.episodes.size),
                        "factors": g.factors,
                        "success_rate": {r.name: _group_rate(r, g, t) for r in self.runs.values()},
                    }
                    for g in self.groups
                ],
            },
            "runtimes": runtimes,
            "pid": None,
        }
        if self.pid is not None:
            out["pid"] = {
                "gains": self.pid.gains,
                "stall_band": self.pid.stall_band,
                "duration": self.pid.duration,
                "stalled": int(np.isfinite(self.pid.rest_time).sum()),
                **self.pid.figures,
                "ratio_to_pulse": self.pid_ratio,
            }
        return out

    def to_json(self) -> str:
        """:meth:`to_dict` as text (sorted keys, two-space indents)."""
        from toolkit.io import json_text

        return json_text(_jsonable(self.to_dict()))

    def plot(self, kind: str = "episodes", ax: Any = None) -> Any:
        """One of the report's figures (see :mod:`toolkit.plots`).

        Parameters
        ----------
        kind : {"episodes", "pulses", "final_error", "contraction", "margin"}
            The figure.
        ax : matplotlib Axes, optional
            Where to draw (not for ``episodes``, which draws a whole figure).

        Returns
        -------
        matplotlib Figure or Axes
        """
        from toolkit import plots

        return plots.plot(self, kind, ax=ax)

    def write_report(self, out: str | os.PathLike[str], *, force: bool = False) -> Path:
        """Write the HTML report, its PNG figures and ``summary.json`` into the folder ``out``
        (atomically); returns the path of ``index.html``."""
        from toolkit.report import write_report

        return write_report(self, out, force=force)

    def __repr__(self) -> str:
        rates = ", ".join(f"{r.name} {r.success_rate:.2%}" for r in self.runs.values())
        return f"Verification({rates}; passed={self.passed})"


def _group_rate(run: RuntimeRun, group: RigGroup, table: ControllerTable) -> float | None:
    """Success rate of a runtime on one rig's episodes."""
    if group.episodes.size == 0:
        return None
    ok = 0
    for i in group.episodes:
        a = np.abs(np.asarray(run.errors[int(i)]))
        inside = np.flatnonzero(a <= table.deadzone)
        ok += bool(inside.size and inside[0] <= table.max_pulses)
    return ok / group.episodes.size


def _fmt(value: float | None, unit: str = "") -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    if unit == "%":
        return f"{value:.2%}"
    if unit == "s":
        return f"{value:.3g} s"
    return f"{value:.3g}"


def _jsonable(value: Any) -> Any:
    """Plain JSON types: numpy scalars to Python, NaN and infinities to None."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def _check_int(value: Any, name: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise UsageError(f"{name} must be an integer of at least {minimum}, got {value!r}")
    return int(value)


def _check_fraction(value: Any, name: str, *, closed: bool) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise UsageError(f"{name} must be a number, got {value!r}") from None
    ok = 0.0 <= v <= 1.0 if closed else 0.0 <= v < 1.0
    if not ok:
        interval = "[0, 1]" if closed else "[0, 1)"
        raise UsageError(f"{name} must lie in {interval}, got {value!r}")
    return v


def _rig_groups(rig: Rig, episodes: int, perturb: float, rigs: int, seed: int) -> list[RigGroup]:
    """The rigs of the run: the nominal rig, or ``rigs`` perturbed draws sharing the episodes."""
    if perturb == 0.0:
        return [RigGroup(rig=rig, episodes=np.arange(episodes), seed=int(seed))]
    groups = []
    names = PERTURBED
    for k, part in enumerate(np.array_split(np.arange(episodes), min(rigs, episodes))):
        draw = int(np.random.default_rng([int(seed), 0x9E7, k]).integers(0, 2**31 - 1))
        other = rig.with_perturbation(perturb, draw)
        factors = {n: getattr(other, n) / getattr(rig, n) for n in names}
        groups.append(RigGroup(rig=other, episodes=part, seed=draw, factors=factors))
    return groups


def _check_rig(table: ControllerTable, rig: Rig) -> None:
    if abs(table.sample_period - rig.sample_period) > 1e-9 * rig.sample_period:
        raise UsageError(
            f"the table's pulses are sampled every {table.sample_period:g} s, rig {rig.name} "
            f"every {rig.sample_period:g} s: verify on the rig the table was designed for"
        )
    longest = table.capacity * table.sample_period
    if longest > table.pulse_period * (1 + 1e-9):
        raise UsageError(
            f"pulses of {longest:g} s do not fit the table's pulse period {table.pulse_period:g} s"
        )


@contextlib.contextmanager
def _workdir() -> Iterator[Path]:
    with tempfile.TemporaryDirectory(prefix="toolkit-verify-") as tmp:
        yield Path(tmp)


def verify(
    controller: ControllerTable | Mapping[str, Any] | str | os.PathLike[str],
    *,
    rig: str | os.PathLike[str] | Rig = "paper",
    runtimes: str | Sequence[str] = ("python",),
    episodes: int = 1000,
    seed: int = 1,
    targets: int = 100,
    min_success: float = 0.99,
    perturb: float = 0.0,
    exports: Sequence[str | os.PathLike[str]] | Mapping[str, str | os.PathLike[str]] | None = None,
    progress: Progress | None = None,
    pid: bool = True,
    rigs: int = PERTURBED_RIGS,
    pid_duration: float = PID_DURATION,
    max_episode_pulses: int = MAX_EPISODE_PULSES,
) -> Verification:
    """Closed-loop Monte Carlo of a controller's runtimes on the bundled rig.

    Parameters
    ----------
    controller : ControllerTable, mapping or path
        The table (``controller.json`` or ``certified.json``), validated against its schema.
    rig : str, path or Rig
        A bundled preset (``paper``, ``benchtop``), a preset file, or a rig.
    runtimes : str or sequence of str
        Among ``reference``, ``python``, ``c``, ``ros1`` (``"python,c"`` is accepted).
    episodes : int
        Episodes per runtime [-].
    seed : int
        Seed of the starts, targets, sub-count positions, drifts and perturbed rigs.
    targets : int
        Largest |target − start| [counts].
    min_success : float
        Success rate (deadzone within ``max_pulses``) every runtime must reach to pass [-].
    perturb : float
        With ``perturb > 0`` the episodes run on ``rigs`` rigs whose inertia and friction levels
        are each drawn within ±perturb of the preset's (``Rig.with_perturbation``) [-].
    exports : sequence of paths or mapping, optional
        Export folders to run (kinds detected); runtimes without one are exported to a temporary
        folder from the table.
    progress : callable(done, total), optional
        Called as episodes finish (every runtime and the PID baseline).
    pid : bool
        Run the PID baseline on the same rigs, starts and targets.
    rigs : int
        Number of perturbed rigs [-].
    pid_duration : float
        Length of a PID episode [s].
    max_episode_pulses : int
        Pulses after which an episode stops [-].

    Returns
    -------
    Verification

    Raises
    ------
    UsageError
        An unknown runtime, a bad option, a missing C compiler, an export folder that is not
        an export or not requested.
    DataError
        A table that fails its schema, an export whose provenance differs from the table.
    """
    table = as_controller(controller)
    the_rig = rig if isinstance(rig, Rig) else load_rig(rig)
    names = parse_runtimes(runtimes)
    n = _check_int(episodes, "episodes", 1)
    span = _check_int(targets, "targets", 1)
    seed_i = _check_int(seed, "seed", 0)
    cap = _check_int(max_episode_pulses, "max_episode_pulses", 1)
    n_rigs = _check_int(rigs, "rigs", 1)
    need = _check_fraction(min_success, "min_success", closed=True)
    perturbation = _check_fraction(perturb, "perturb", closed=False)
    if pid and not (
        isinstance(pid_duration, int | float)
        and math.isfinite(pid_duration)
        and pid_duration >= the_rig.sample_period
    ):
        raise UsageError(
            f"pid_duration must be at least the sample period {the_rig.sample_period:g} s, got "
            f"{pid_duration!r}"
        )
    _check_rig(table, the_rig)
    folders = _assign_exports(exports, names)
    if "c" in names:
        find_compiler()

    starts, goals = draw_episodes(the_rig, n, span, seed_i)
    groups = _rig_groups(the_rig, n, perturbation, n_rigs, seed_i)
    total = n * (len(names) + (1 if pid else 0))
    done = [0]

    def tick(k: int) -> None:
        done[0] += k
        if progress is not None:
            progress(min(done[0], total), total)

    period = table.pulse_period
    runs: dict[str, RuntimeRun] = {}
    traces: list[Trace] = []
    trace_index = _trace_episodes(starts, goals)
    with _workdir() as work:
        opened = [
            open_runtime(name, table, rig=the_rig, workdir=work, folder=folders.get(name))
            for name in names
        ]
        try:
            for k, runtime in enumerate(opened):
                recorder = _Recorder(runtime, tick)
                errors: list[tuple[int, ...]] = [()] * n
                pulses = np.zeros(n, dtype=np.int64)
                t0 = time.perf_counter()
                for g in groups:
                    recorder.start(int(g.episodes.size))
                    result = run_episodes(
                        g.rig,
                        starts[g.episodes],
                        goals[g.episodes],
                        recorder,
                        max_pulses=cap,
                        pulse_period=period,
                        seed=g.seed,
                        traces=k == 0,
                    )
                    recorder.finish()
                    for local, ep in zip(g.episodes, result.episodes, strict=True):
                        errors[int(local)] = ep.errors
                        pulses[int(local)] = ep.pulses
                    if k == 0:
                        traces += _pulse_traces(result, g, trace_index, the_rig.sample_period)
                seconds = time.perf_counter() - t0
                checked, bad = static_check(runtime, table)
                runs[runtime.name] = RuntimeRun(
                    name=runtime.name,
                    description=runtime.description,
                    folder=None
                    if runtime.temporary or runtime.folder is None
                    else str(runtime.folder),
                    figures=episode_figures(errors, table, period),
                    errors=errors,
                    pulses=pulses,
                    final_errors=np.array([e[-1] for e in errors], dtype=np.int64),
                    digests=[
                        recorder.sequence(e, int(p)) for e, p in zip(errors, pulses, strict=True)
                    ],
                    static_checked=checked,
                    static_mismatches=bad[:20],
                    static_mismatch_count=len(bad),
                    inconsistent=len(recorder.inconsistent),
                    calls=recorder.calls,
                    seconds=seconds,
                )
        finally:
            for runtime in opened:
                runtime.close()
    first = next(iter(runs.values()))
    for r in runs.values():
        r.differing_episodes = sum(a != b for a, b in zip(first.digests, r.digests, strict=True))

    pid_run = None
    if pid:
        pid_run = _run_pid(
            the_rig, groups, starts, goals, trace_index, traces, pid_duration, tick, table
        )
    settings = {
        "episodes": n,
        "seed": seed_i,
        "targets": span,
        "min_success": need,
        "perturb": perturbation,
        "rigs": len(groups),
        "runtimes": list(names),
        "max_episode_pulses": cap,
        "pid": bool(pid),
        "pid_duration": pid_duration if pid else None,
    }
    return Verification(
        table=table,
        rig=the_rig,
        groups=groups,
        runs=runs,
        pid=pid_run,
        traces=traces,
        starts=starts,
        targets=goals,
        settings=settings,
    )


def _trace_episodes(starts: np.ndarray, goals: np.ndarray) -> list[int]:
    """The episodes whose initial error is closest to the displacements of Fig. 8 and 9."""
    offsets = goals - starts
    picked: list[int] = []
    for d in FIGURE_DISPLACEMENTS:
        order = np.argsort(np.abs(offsets - d), kind="stable")
        for i in order:
            if int(i) not in picked:
                picked.append(int(i))
                break
    return picked


def _pulse_traces(
    result: ClosedLoopResult, group: RigGroup, wanted: list[int], sample_period: float
) -> list[Trace]:
    out = []
    for local, episode in enumerate(group.episodes):
        if int(episode) in wanted:
            ep = result.episodes[local]
            assert ep.torque is not None and ep.position is not None
            out.append(
                Trace(
                    episode=int(episode),
                    start=ep.start,
                    target=ep.target,
                    sample_period=sample_period,
                    pulse_torque=ep.torque,
                    pulse_position=ep.position,
                )
            )
    out.sort(key=lambda t: wanted.index(t.episode))
    return out


def _run_pid(
    rig: Rig,
    groups: list[RigGroup],
    starts: np.ndarray,
    goals: np.ndarray,
    trace_index: list[int],
    traces: list[Trace],
    duration: float,
    tick: Callable[[int], None],
    table: ControllerTable,
) -> PidRun:
    """The PID baseline, tuned on the nominal rig, run on every rig of the run."""
    from toolkit.pid import run_pid, tune

    gains = tune(rig)
    n = starts.size
    final = np.zeros(n, dtype=np.int64)
    rest = np.full(n, np.nan)
    by_episode = {t.episode: t for t in traces}
    length = duration
    for g in groups:
        local_trace = [k for k, e in enumerate(g.episodes) if int(e) in trace_index]
        reported = [0]

        def on_progress(d: int, total: int, reported: list[int] = reported) -> None:
            tick(d - reported[0])
            reported[0] = d

        res = run_pid(
            g.rig,
            starts[g.episodes],
            goals[g.episodes],
            gains,
            duration=duration,
            seed=g.seed,
            trace=local_trace,
            progress=on_progress,
        )
        length = res.duration
        final[g.episodes] = res.final_errors
        rest[g.episodes] = res.rest_time
        for k in local_trace:
            t = by_episode.get(int(g.episodes[k]))
            if t is not None:
                t.pid_torque = res.torque[k]
                t.pid_position = res.position[k]
                t.pid_rest_time = float(res.rest_time[k])
    abs_final = np.abs(final).astype(np.float64)
    figures = {
        "episodes": n,
        "final_error": {
            **_stats(abs_final),
            "within_deadzone": float((abs_final <= table.deadzone).mean()),
            "histogram": histogram(final),
        },
    }
    return PidRun(
        final_errors=final,
        rest_time=rest,
        duration=length,
        gains=gains.to_dict(),
        stall_band=gains.stall_band(rig),
        figures=figures,
    )


callable_as(__name__, verify)  # toolkit.verify(...) is toolkit.verify.verify(...)
