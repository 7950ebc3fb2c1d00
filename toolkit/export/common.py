"""What every export target shares: templates, provenance, names, exact number formats, the output,
and the base of the runtime loaders that run an export back.

Templates are real files under ``toolkit/export/templates/<target>/``, filled with the standard
library's :class:`string.Template` using the delimiter ``@@`` (``@@{name}``), which none of the
target languages (C, CMake, Make, Python, XML, YAML) uses for itself. Files without the ``.in``
suffix are copied verbatim. The provenance lines every export carries are written by
:meth:`Provenance.lines` and read back by :func:`read_provenance`, one format in one place.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import keyword
import math
import os
import re
import string
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from toolkit._version import __version__
from toolkit.controller import VERSION_PATTERN, ControllerTable, table_sha256
from toolkit.errors import DataError, UsageError
from toolkit.io import atomic_directory, check_output_folder

__all__ = [
    "C_KEYWORDS",
    "INPUT_SHA_LINE",
    "ROS_OPTIONS",
    "RUNTIME_SYMBOLS",
    "TABLE_SHA_LINE",
    "TEMPLATES",
    "Bundle",
    "Provenance",
    "RosOptions",
    "Runtime",
    "Template",
    "bits_hex",
    "c_float",
    "check_c_identifier",
    "check_output",
    "check_python_module_name",
    "check_ros_package_name",
    "f32_bits",
    "import_file",
    "markdown_text",
    "provenance",
    "py_float",
    "read_provenance",
    "render",
    "ros_options",
    "template_text",
    "wrap",
    "write_bundle",
    "xml_text",
    "yaml_float",
    "yaml_string",
]

TEMPLATES = Path(__file__).resolve().parent / "templates"


class Template(string.Template):
    """:class:`string.Template` with the delimiter ``@@``: placeholders are ``@@{name}``."""

    delimiter = "@@"


def template_text(relpath: str) -> str:
    """The text of a template or verbatim file under ``templates/``.

    Parameters
    ----------
    relpath : str
        Path of the file under ``templates/`` (POSIX), e.g. ``c/pulse_controller.h``.
    """
    return (TEMPLATES / relpath).read_text(encoding="utf-8")


def render(relpath: str, values: Mapping[str, Any]) -> str:
    """Fill a template file; every placeholder must have a value.

    Parameters
    ----------
    relpath : str
        Path of the template under ``templates/``.
    values : mapping
        Placeholder name -> value (converted with ``str``).
    """
    template = Template(template_text(relpath))
    if not template.is_valid():  # a stray @@ in the template file itself
        raise RuntimeError(f"template {relpath}: a malformed placeholder")
    # one pass: a value that contains "@@{name}" is text, never a placeholder
    return template.substitute({k: str(v) for k, v in values.items()})


# ---------------------------------------------------------------------------------------------
# Provenance
# ---------------------------------------------------------------------------------------------
TABLE_SHA_LINE = "Controller table sha256: "
"""The provenance line that names the table an export was made from (then 64 hex digits)."""
INPUT_SHA_LINE = "Designed from response data sha256: "
"""The provenance line that names the response data the table was designed from."""
_HEX64 = "([0-9a-f]{64})"


@dataclass(frozen=True)
class Provenance:
    """Where an exported table comes from; written into every export.

    Parameters
    ----------
    table_sha256 : str
        SHA-256 of the controller table (its canonical ``controller.json``).
    input_sha256 : str
        SHA-256 of the response data the table was designed from.
    designed_with : str
        Toolkit version that designed the table.
    exported_with : str
        Toolkit version that exported it.
    alpha : float
        Convergence rate of condition (10).
    range : int
        Θ*, the largest error the guarantee covers [counts].
    deadzone : int
        Δo [counts].
    max_pulses : int
        n_o of Corollary 2.1.
    statistics : str
        Displacement statistics of the design-time certificate.
    certified : bool
        True when the table carries an out-of-sample certificate (``toolkit certify``).
    nodes : int
        Number of interpolation nodes.
    """

    table_sha256: str
    input_sha256: str
    designed_with: str
    exported_with: str
    alpha: float
    range: int
    deadzone: int
    max_pulses: int
    statistics: str
    certified: bool
    nodes: int

    def __post_init__(self) -> None:
        for name in ("designed_with", "exported_with"):
            if not VERSION_PATTERN.fullmatch(getattr(self, name)):
                raise DataError(f"{getattr(self, name)!r} is not a PEP 440 version", column=name)
        for line in self.lines():
            if not _INERT_LINE.fullmatch(line) or "--" in line:
                raise DataError(f"provenance line {line!r} is not plain text for a comment")

    def lines(self) -> list[str]:
        """Plain ASCII lines for a header comment.

        Every line is made of letters, digits, spaces and ``.,;:()+_=/-`` alone (never ``--``):
        inert in a C, C++, Make, CMake, shell, YAML or Python comment, a Python docstring and an
        XML comment (checked when the provenance is made).
        """
        cert = (
            "out-of-sample certificate (toolkit certify)"
            if self.certified
            else "NOT CERTIFIED: design only, exported as uncertified on request"
        )
        return [
            f"{TABLE_SHA_LINE}{self.table_sha256}",
            f"{INPUT_SHA_LINE}{self.input_sha256}",
            f"pulse-toolkit: designed with {self.designed_with}, exported with "
            f"{self.exported_with}",
            f"{self.nodes} nodes; alpha {self.alpha!r}; range {self.range} counts; deadzone "
            f"{self.deadzone} counts; max_pulses {self.max_pulses} (Corollary 2.1)",
            f"Statistics {self.statistics}; {cert}",
        ]

    def comment(self, prefix: str) -> str:
        """The lines as a comment block, each line starting with ``prefix``.

        Parameters
        ----------
        prefix : str
            Written before every line (``"# "``, ``" * "``); trailing spaces are stripped.
        """
        return "\n".join((prefix + line).rstrip() for line in self.lines())

    def sentence(self) -> str:
        """One line, for a package description."""
        return (
            f"controller table sha256 {self.table_sha256}, designed with pulse-toolkit "
            f"{self.designed_with} from response data sha256 {self.input_sha256}, exported "
            f"with pulse-toolkit {self.exported_with}; alpha {self.alpha!r}, range "
            f"{self.range} counts, deadzone {self.deadzone} counts, max_pulses "
            f"{self.max_pulses}"
        )


_INERT_LINE = re.compile(r"[A-Za-z0-9 .,;:()+_=/-]*")
"""The characters of a provenance line (:meth:`Provenance.lines`)."""


def read_provenance(text: str) -> tuple[str | None, str | None]:
    """The table and input SHA-256 from an export's provenance lines (:meth:`Provenance.lines`).

    Parameters
    ----------
    text : str
        A file of the export (a header comment, a docstring, a parameter file).

    Returns
    -------
    table_sha256, input_sha256 : str or None
        The hashes, None where the text has no such line.
    """
    table = re.search(re.escape(TABLE_SHA_LINE) + _HEX64, text)
    data = re.search(re.escape(INPUT_SHA_LINE) + _HEX64, text)
    return (table.group(1) if table else None, data.group(1) if data else None)


def provenance(table: ControllerTable) -> Provenance:
    """The provenance of a table.

    Parameters
    ----------
    table : ControllerTable
        The controller table.

    Returns
    -------
    Provenance
    """
    prov = table.provenance
    return Provenance(
        table_sha256=table_sha256(table),
        input_sha256=str(prov.get("input_sha256", "")),
        designed_with=str(prov["toolkit_version"]),
        exported_with=__version__,
        alpha=table.alpha,
        range=table.range,
        deadzone=table.deadzone,
        max_pulses=table.max_pulses,
        statistics=table.statistics,
        certified=table.out_of_sample is not None,
        nodes=len(table.torques),
    )


# ---------------------------------------------------------------------------------------------
# Names
# ---------------------------------------------------------------------------------------------
C_KEYWORDS = frozenset(
    """auto break case char const continue default do double else enum extern float for goto if
    inline int long register restrict return short signed sizeof static struct switch typedef
    union unsigned void volatile while _Bool _Complex _Imaginary _Alignas _Alignof _Atomic
    _Generic _Noreturn _Static_assert _Thread_local bool true false asm""".split()
)
RUNTIME_SYMBOLS = frozenset(
    """pc_table pc_dac_table pc_pulse pc_sample_period pc_pulse_period pc_capacity pc_pulse_dac
    pc_dac_sample_period_ns pc_dac_pulse_period_ns pc_dac_capacity pc_bracket pc_select
    pc_div_round main""".split()
)
_C_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_ROS_PACKAGE = re.compile(r"[a-z][a-z0-9]*(?:_[a-z0-9]+)*")


def check_c_identifier(name: str, *, what: str = "name") -> str:
    """A C identifier usable as an external symbol, or UsageError.

    Refuses keywords, reserved identifiers (leading ``__`` or ``_`` and a capital), the
    runtime's own symbols and names longer than the 31 characters C99 keeps significant.

    Parameters
    ----------
    name : str
        The identifier to check.
    what : str
        What the name is, for the message (e.g. ``table symbol``).

    Returns
    -------
    str
        ``name``, unchanged.
    """
    if not isinstance(name, str) or not _C_IDENTIFIER.fullmatch(name):
        raise UsageError(f"{what} {name!r} is not a valid C identifier (letters, digits, _)")
    if name in C_KEYWORDS:
        raise UsageError(f"{what} {name!r} is a C keyword")
    if name.startswith("__") or re.match(r"_[A-Z]", name):
        raise UsageError(f"{what} {name!r} is reserved in C (leading __ or _ and a capital)")
    if name in RUNTIME_SYMBOLS or name.startswith("PC_ERR_") or name.upper() == "PC_NO_FLOAT":
        raise UsageError(f"{what} {name!r} clashes with a symbol of the C runtime")
    if len(name) > 31:
        raise UsageError(f"{what} {name!r} is longer than the 31 characters C99 guarantees")
    return name


def check_ros_package_name(name: str) -> str:
    """A ROS package name (REP 144), or UsageError: lowercase letters, digits and single
    underscores between them, starting with a letter, at least two characters.

    Parameters
    ----------
    name : str
        The package name to check.

    Returns
    -------
    str
        ``name``, unchanged.
    """
    if not isinstance(name, str) or len(name) < 2 or not _ROS_PACKAGE.fullmatch(name):
        raise UsageError(
            f"{name!r} is not a valid ROS package name (REP 144: lowercase letters, digits and "
            "single underscores, starting with a letter, at least 2 characters)"
        )
    return name


def check_python_module_name(name: str) -> str:
    """A Python module name (identifier, not a keyword, ASCII), or UsageError.

    Parameters
    ----------
    name : str
        The module name to check.

    Returns
    -------
    str
        ``name``, unchanged.
    """
    if (
        not isinstance(name, str)
        or not name.isidentifier()
        or not name.isascii()
        or keyword.iskeyword(name)
    ):
        raise UsageError(f"{name!r} is not a valid Python module name")
    return name


# ---------------------------------------------------------------------------------------------
# Numbers written exactly
# ---------------------------------------------------------------------------------------------
def f32_bits(value: float) -> int:
    """The IEEE-754 binary32 bit pattern of a float32 value.

    Parameters
    ----------
    value : float
        The value; rounded to the nearest float32 first.

    Returns
    -------
    int
        The bit pattern, 0 .. 2^32 − 1.
    """
    return int(np.array([value], dtype=np.float32).view(np.uint32)[0])


def c_float(value: float) -> str:
    """A C99 hexadecimal floating constant with suffix ``f``, exactly the float32 value.

    Parameters
    ----------
    value : float
        The value; rounded to the nearest float32 first. UsageError when it is not finite.
    """
    v = float(np.float32(value))
    if not math.isfinite(v):
        raise UsageError(f"cannot write the non-finite value {v} as a C constant")
    text = v.hex()  # e.g. '0x1.4000000000000p+4', '-0x0.0p+0'
    sign = "-" if text.startswith("-") else ""
    text = text.lstrip("-")
    mantissa, exponent = text[2:].split("p")
    if "." in mantissa:
        whole, frac = mantissa.split(".")
        frac = frac.rstrip("0")
        mantissa = f"{whole}.{frac}" if frac else whole
    return f"{sign}0x{mantissa}p{exponent}f"


def py_float(value: float) -> str:
    """Python's shortest repr of a float (round-trips to the same binary64 value).

    Parameters
    ----------
    value : float
        The value; UsageError when it is not finite.
    """
    v = float(value)
    if not math.isfinite(v):
        raise UsageError(f"cannot embed the non-finite value {v}")
    return repr(v)


def yaml_float(value: float) -> str:
    """A YAML float that YAML 1.1 parsers (PyYAML, rosparam) and ROS 2 read as the same double.

    PyYAML needs a dot in the mantissa (``1.0e-05``, not ``1e-05``, which it reads as a string).

    Parameters
    ----------
    value : float
        The value; UsageError when it is not finite.
    """
    text = py_float(value)
    if "e" in text:
        mantissa, exponent = text.split("e")
        if "." not in mantissa:
            mantissa += ".0"
        text = f"{mantissa}e{exponent}"
    elif "." not in text:
        text += ".0"
    return text


def wrap(items: Iterable[str], *, indent: str, width: int = 96, sep: str = ", ") -> str:
    """Items joined with ``sep`` into lines of at most ``width`` characters, each indented; every
    line but the last ends with the separator (stripped of its trailing space).

    Parameters
    ----------
    items : iterable of str
        The items, in order; an item is never split.
    indent : str
        Written before every line.
    width : int
        Longest line, indent and separator included [characters]; an item longer than that
        stays whole on its own line.
    sep : str
        Written between two items of a line.
    """
    lines: list[str] = []
    line = ""
    for item in items:
        candidate = f"{line}{sep}{item}" if line else item
        if line and len(indent) + len(candidate) + len(sep.rstrip()) > width:
            lines.append(indent + line + sep.rstrip())
            line = item
        else:
            line = candidate
    if line:
        lines.append(indent + line)
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------
# The output tree
# ---------------------------------------------------------------------------------------------
@dataclass
class Bundle:
    """The files of one export, before they are written.

    Attributes
    ----------
    files : dict
        Relative path (POSIX) -> (content, executable).
    summary : str
        What was exported, for the command's output.
    """

    files: dict[str, tuple[bytes, bool]] = field(default_factory=dict)
    summary: str = ""

    def add(self, relpath: str, content: str | bytes, *, executable: bool = False) -> None:
        """Add a file (text is written as UTF-8 with ``\\n`` line ends).

        Parameters
        ----------
        relpath : str
            Path of the file in the export (POSIX); RuntimeError when it was added before.
        content : str or bytes
            The file's content; a str is encoded as UTF-8 (its line ends are not converted).
        executable : bool
            Write the file with mode 0755 instead of 0644.
        """
        if relpath in self.files:
            raise RuntimeError(f"{relpath} added twice")
        data = content.encode("utf-8") if isinstance(content, str) else bytes(content)
        self.files[relpath] = (data, executable)


def check_output(out: Path, force: bool) -> None:
    """Refuse, before anything is generated, an output that may not be written.

    Parameters
    ----------
    out : Path
        The output folder.
    force : bool
        Accept a non-empty folder the toolkit wrote (it will be replaced).

    Raises
    ------
    UsageError
        ``out`` is a file, a non-empty folder without ``force``, or with ``force`` a folder
        holding files the toolkit did not write (:func:`toolkit.io.check_output_folder`).
    """
    try:
        check_output_folder(out, force=force)
    except FileExistsError as err:
        raise UsageError(str(err)) from None


def write_bundle(bundle: Bundle, out: str | os.PathLike[str], *, force: bool) -> list[Path]:
    """Write the files atomically as the directory ``out``; returns the paths written.

    Modes are set explicitly (0755 folders and executables, 0644 files) and the files are
    written in sorted order, so the tree does not depend on the umask.

    Parameters
    ----------
    bundle : Bundle
        The files to write.
    out : path-like
        The output folder; it must not exist or be empty, unless ``force``.
    force : bool
        Replace a non-empty output folder.

    Returns
    -------
    list of Path
        ``out / relpath`` of every file, in sorted order.

    Raises
    ------
    UsageError
        The output is a file, or a non-empty folder without ``force``.
    """
    out = Path(out)
    check_output(out, force)
    written: list[Path] = []
    try:
        with atomic_directory(out, force=force) as tmp:
            os.chmod(tmp, 0o755)
            for relpath in sorted(bundle.files):
                data, executable = bundle.files[relpath]
                target = tmp / relpath
                for parent in reversed(target.relative_to(tmp).parents):
                    folder = tmp / parent
                    if not folder.exists():
                        folder.mkdir()
                        os.chmod(folder, 0o755)
                target.write_bytes(data)
                os.chmod(target, 0o755 if executable else 0o644)
                written.append(out / relpath)
    except FileExistsError as err:
        raise UsageError(str(err)) from None
    return written


def bits_hex(value: float) -> str:
    """The binary32 bit pattern as 8 hexadecimal digits.

    Parameters
    ----------
    value : float
        The value; rounded to the nearest float32 first (see :func:`f32_bits`).
    """
    return f"{f32_bits(value):08x}"


# ---------------------------------------------------------------------------------------------
# ROS packages (ROS 1 and ROS 2)
# ---------------------------------------------------------------------------------------------
ROS_OPTIONS: dict[str, str] = {
    "counts_per_rev": "encoder counts per revolution of the joint, JointState rad -> counts "
    "(required unless the table carries it) [counts/rev]",
    "joint_name": "joint to control in sensor_msgs/JointState (default: the first joint)",
    "maintainer": "package.xml maintainer name",
    "maintainer_email": "package.xml maintainer e-mail",
    "license": "package.xml license (default BSD-3-Clause)",
}
"""Options of the ROS targets: option name -> description."""

_EMAIL = re.compile(r"[^@\s<>\"']+@[^@\s<>\"']+\.[^@\s<>\"']+")


@dataclass(frozen=True)
class RosOptions:
    """The checked options of a ROS export.

    Parameters
    ----------
    package : str
        Package name (REP 144).
    counts_per_rev : int
        Encoder counts per revolution [counts/rev].
    joint_name : str
        Joint to control; empty for the first joint of each message.
    maintainer, maintainer_email, license : str
        package.xml fields.
    version : str
        package.xml version (the toolkit's, when it is X.Y.Z).
    """

    package: str
    counts_per_rev: int
    joint_name: str
    maintainer: str
    maintainer_email: str
    license: str
    version: str


def ros_options(
    table: ControllerTable,
    *,
    name: str | None,
    default_name: str,
    counts_per_rev: int | None = None,
    joint_name: str | None = None,
    maintainer: str | None = None,
    maintainer_email: str | None = None,
    license: str | None = None,
) -> RosOptions:
    """Check the options of a ROS export; UsageError with a clear message otherwise.

    Parameters
    ----------
    table : ControllerTable
        The controller table; its provenance may carry ``counts_per_rev``.
    name : str or None
        Package name (REP 144); None for ``default_name``.
    default_name : str
        The target's default package name.
    counts_per_rev : int, optional
        Encoder counts per revolution of the joint, JointState [rad] -> counts [counts/rev];
        a positive integer. Default: the value the table's provenance options carry, if any.
    joint_name : str, optional
        Joint to control in sensor_msgs/JointState, printable, without outer spaces. Default:
        empty, the first joint of each message.
    maintainer : str, optional
        package.xml maintainer name (default ``Pulse controller maintainer``).
    maintainer_email : str, optional
        package.xml maintainer e-mail (default ``maintainer@example.com``).
    license : str, optional
        package.xml license (default ``BSD-3-Clause``).

    Returns
    -------
    RosOptions
        The checked options; the version is the toolkit's when it is X.Y.Z, else ``0.0.0``.
    """
    package = check_ros_package_name(default_name if name is None else name)
    if counts_per_rev is None:
        counts_per_rev = table.provenance.get("options", {}).get("counts_per_rev")
    if counts_per_rev is None:
        raise UsageError(
            "the ROS targets need counts_per_rev (--counts-per-rev), the encoder counts per "
            "revolution that convert JointState positions [rad] to counts"
        )
    if (
        isinstance(counts_per_rev, bool)
        or not isinstance(counts_per_rev, int | np.integer)
        or not 0 < int(counts_per_rev) < 2**63
    ):
        raise UsageError(f"counts_per_rev must be a positive integer, got {counts_per_rev!r}")
    joint = "" if joint_name is None else str(joint_name)
    if not joint.isprintable() or joint != joint.strip():
        raise UsageError(f"joint_name {joint_name!r} must be printable, without outer spaces")
    who = "Pulse controller maintainer" if maintainer is None else str(maintainer)
    if not who.strip() or not who.isprintable():
        raise UsageError(f"maintainer {maintainer!r} must be a printable, non-empty name")
    email = "maintainer@example.com" if maintainer_email is None else str(maintainer_email)
    if not _EMAIL.fullmatch(email):
        raise UsageError(f"maintainer_email {maintainer_email!r} is not an e-mail address")
    lic = "BSD-3-Clause" if license is None else str(license)
    if not lic.strip() or not lic.isprintable():
        raise UsageError(f"license {license!r} must be a printable, non-empty name")
    version = __version__
    if not re.fullmatch(r"\d+\.\d+\.\d+", version):
        version = "0.0.0"
    return RosOptions(package, int(counts_per_rev), joint, who, email, lic, version)


def xml_text(text: str) -> str:
    """Text escaped for XML character data and attribute values.

    Parameters
    ----------
    text : str
        The text; ``&``, ``<``, ``>`` and ``"`` are escaped.
    """
    return (
        text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;").replace('"', "&quot;")
    )


def markdown_text(text: str) -> str:
    """Text for a README's Markdown (a table cell): every ASCII punctuation mark backslash-escaped.

    Parameters
    ----------
    text : str
        The text (printable); CommonMark reads each escaped mark as itself, so the text can open
        no code span, link, HTML tag or emphasis, nor split the table's row.
    """
    return re.sub(r"([!-/:-@\[-`{-~])", r"\\\1", text)


def yaml_string(text: str) -> str:
    """A YAML double-quoted scalar (a JSON string is one).

    Parameters
    ----------
    text : str
        The text; non-ASCII characters are written as ``\\u`` escapes.
    """
    return json.dumps(text, ensure_ascii=True)


# ---------------------------------------------------------------------------------------------
# Running an export back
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
        """The pulse the runtime emits for an error.

        Parameters
        ----------
        error_counts : int
            Desired minus measured position [counts]; the runtimes saturate it to int32.

        Returns
        -------
        ndarray
            Torque samples [N·m], one per sample period (float64 images of the runtime's
            values); empty inside the deadzone.
        """
        raise NotImplementedError

    def __call__(self, errors: np.ndarray) -> list[np.ndarray]:
        """The closed-loop controller callback: one pulse per error [counts]."""
        return [self.pulse(int(e)) for e in errors]

    def close(self) -> None:
        """Release what the runtime holds (a loaded library, a module)."""


def import_file(path: Path, label: str) -> ModuleType:
    """Import a Python file as a fresh module (not through ``sys.path``, not the toolkit).

    Parameters
    ----------
    path : Path
        The Python file.
    label : str
        Part of the module's name (``_toolkit_verify_LABEL_...``, with a hash of the path).

    Returns
    -------
    module
        The module, not entered in ``sys.modules``.

    Raises
    ------
    DataError
        The file cannot be imported, or running it raises.
    """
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
