"""Mutation testing of the modules that carry the guarantee (mutmut 3), time-boxed per module.

``make mutate`` runs this script. Each module is mutated in a folder of its own,
``mutants/by-module/<name>/``, and its mutants are run against its own test files only (the table
``MODULES`` below), so that a mutant counts as killed only when the tests written for that module
catch it. A module split into several files (``PARTS``: the experiments reader) is mutated whole,
every file of it in the one folder. The settings shared by all modules come from ``[tool.mutmut]``
in ``pyproject.toml``; this script replaces its ``only_mutate`` and its test selection per module.

The time box: each module's ``mutmut run`` (mutant generation, the stats run, the clean run and
the mutants) gets ``--seconds`` (``MUTATE_SECONDS``, default 180 s: the seven modules take at most
about 21 minutes, plus about half a second of reporting per survivor). When the box ends, mutmut
is interrupted (30 s to stop, then killed) and the mutants it had not run are reported as ``not
checked``; a module whose clean test run fails is reported as failed (exit status 1).

Printed per module: each surviving mutant with the lines it changes, marked where docs/mutants.md
does not name it (a survivor to look at: a missing test, or an equivalent mutant to list there with
its reason), and one summary line (mutants, killed, survived, timeout, no tests, not checked).
Then one summary line over all modules and, last, one JSON line with every figure.

Usage::

    python tools/mutate.py [--seconds S] [--jobs N] [--resume] [MODULE ...]

``MODULE`` is a name of ``MODULES`` (``condition``, ``controller``, ...); all seven by default.
Inside a module's folder the usual mutmut commands work: ``cd mutants/by-module/condition && mutmut
show NAME``. ``--resume`` keeps the folders of the last run: the mutants it did not reach, its
survivors and its mutants without tests are run (new tests may kill them: the map of which tests
reach which code is collected again), killed and timed-out mutants keep their verdict; without it
each run starts afresh. A time box too short for a large module leaves mutants ``not checked``:
resume, or give that module more seconds.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
WORK = ROOT / "mutants" / "by-module"
MUTMUT = Path(sys.executable).with_name("mutmut")

MODULES: dict[str, tuple[str, tuple[str, ...]]] = {
    "condition": ("toolkit/condition.py", ("tests/test_condition.py",)),
    "controller": ("toolkit/controller.py", ("tests/test_controller.py",)),
    "statistics": (
        "toolkit/response/statistics.py",
        ("tests/test_response.py", "tests/test_mutants.py"),
    ),
    "experiments": (
        "toolkit/ingest/experiments.py",
        ("tests/test_ingest.py", "tests/test_ingest_usability.py", "tests/test_mutants.py"),
    ),
    "certify": ("toolkit/certify.py", ("tests/test_certify.py", "tests/test_mutants.py")),
    "episodes": ("toolkit/verify/episodes.py", ("tests/test_verify.py", "tests/test_mutants.py")),
    "bags": ("toolkit/ingest/bags.py", ("tests/test_bags.py",)),
}
"""Module name -> (the file mutated, its own test files)."""

PARTS: dict[str, tuple[str, ...]] = {
    "experiments": (
        "toolkit/ingest/experiments.py",
        "toolkit/ingest/log.py",
        "toolkit/ingest/columns.py",
        "toolkit/ingest/formats.py",
        "toolkit/ingest/rules.py",
        "toolkit/ingest/duplicates.py",
        "toolkit/ingest/steady.py",
    ),
}
"""Module name -> every file it is split into, the one ``MODULES`` names first: mutated together,
against the module's test files. Its section in docs/mutants.md is the first file's, and lists
the survivors of every file by function (``x__steady_state__mutmut_19``): a function that moves
between the files keeps its name and its mutants' numbers."""


def files_of(name: str) -> tuple[str, ...]:
    """The files mutated for a module name of ``MODULES``."""
    return PARTS.get(name, (MODULES[name][0],))


STATUSES = ("killed", "survived", "timeout", "no tests", "not checked")
"""The statuses counted on their own; any other mutmut status (suspicious, segfault, skipped,
interrupted) is counted as ``other``."""

_RESULT_LINE = re.compile(r"^\s+(\S+): (.+)$")


def _toml_value(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float | str):
        return json.dumps(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"no TOML for {value!r}")


def _without_table(text: str, table: str) -> str:
    """The TOML text without one top-level table (header up to the next header)."""
    out, skipping = [], False
    for line in text.splitlines(keepends=True):
        if line.startswith("["):
            skipping = line.strip() == f"[{table}]"
        if not skipping:
            out.append(line)
    return "".join(out)


def _config(modules: list[str], tests: list[str]) -> dict[str, object]:
    base = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    config = dict(base.get("tool", {}).get("mutmut", {}))
    config["only_mutate"] = modules
    config["pytest_add_cli_args_test_selection"] = tests
    return config


def prepare(name: str, *, resume: bool) -> Path:
    """The folder in which mutmut runs one module: links to the sources and a pyproject.toml whose
    ``[tool.mutmut]`` mutates that module against its tests."""
    _, tests = MODULES[name]
    tests = [t for t in tests if (ROOT / t).is_file()]
    work = WORK / name
    if work.exists() and not resume:
        shutil.rmtree(work)
    work.mkdir(parents=True, exist_ok=True)
    config = _config(list(files_of(name)), tests)
    links = {str(p).split("/")[0] for p in config.get("source_paths", ["toolkit"])}
    links |= {"tests", *(str(p).split("/")[0] for p in config.get("also_copy", []))}
    for link in sorted(links):
        target = work / link
        if not target.is_symlink():
            target.symlink_to(ROOT / link)
    text = _without_table((ROOT / "pyproject.toml").read_text(encoding="utf-8"), "tool.mutmut")
    table = "\n".join(f"{key} = {_toml_value(value)}" for key, value in config.items())
    (work / "pyproject.toml").write_text(f"{text.rstrip()}\n\n[tool.mutmut]\n{table}\n", "utf-8")
    if resume:
        for module in files_of(name):
            _reset_unkilled(work / "mutants" / (module + ".meta"))
        # mutmut runs a mutant only against the tests its stats run saw reach the mutated code;
        # tests written since are in no such list, so the stats are collected again
        (work / "mutants" / "mutmut-stats.json").unlink(missing_ok=True)
    return work


_RETEST = (0, 5, 33)
"""mutmut's exit codes of a survivor (0) and of a mutant without tests (5, 33)."""


def _reset_unkilled(meta: Path) -> None:
    """Forget the survivors and the mutants without tests in a module's mutmut record, so that a
    resumed run tests them again (mutmut keeps a verdict until the mutated function changes, and
    new tests may kill them); killed and timed-out mutants keep their verdict."""
    if not meta.is_file():
        return
    data = json.loads(meta.read_text(encoding="utf-8"))
    codes = data.get("exit_code_by_key", {})
    for key, code in codes.items():
        if code in _RETEST:
            codes[key] = None
    meta.write_text(json.dumps(data), encoding="utf-8")


def run_box(work: Path, seconds: float, jobs: int) -> tuple[float, bool, int | None]:
    """``mutmut run`` in a folder for at most ``seconds``; (elapsed, interrupted, exit code)."""
    start = time.monotonic()
    with (work / "mutmut.log").open("wb") as log:
        proc = subprocess.Popen(
            [str(MUTMUT), "run", "--max-children", str(jobs)],
            cwd=work,
            stdin=subprocess.DEVNULL,
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        interrupted = False
        try:
            proc.wait(timeout=seconds)
        except subprocess.TimeoutExpired:
            interrupted = True
            proc.send_signal(signal.SIGINT)  # mutmut stops its workers and keeps the verdicts
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        try:  # workers of mutmut that outlived it: same session, started by this script
            os.killpg(proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
    return time.monotonic() - start, interrupted, proc.returncode


def results(work: Path, module: str | tuple[str, ...]) -> dict[str, str]:
    """Mutant name -> status, from ``mutmut results --all true``, of a module's file(s); empty
    before generation."""
    modules = (module,) if isinstance(module, str) else module
    if not any((work / "mutants" / (m + ".meta")).is_file() for m in modules):
        return {}
    out = subprocess.run(
        [str(MUTMUT), "results", "--all", "true"],
        cwd=work,
        capture_output=True,
        text=True,
        check=False,
    ).stdout
    found = {}
    for line in out.splitlines():
        m = _RESULT_LINE.match(line)
        if m:
            found[m.group(1)] = m.group(2).strip()
    return found


def show(work: Path, name: str) -> list[str]:
    """The changed lines of a mutant (``mutmut show``), without the diff's file headers."""
    out = subprocess.run(
        [str(MUTMUT), "show", name], cwd=work, capture_output=True, text=True, check=False
    ).stdout
    return [
        line
        for line in out.splitlines()
        if line[:1] in "+-" and not line.startswith(("+++", "---"))
    ]


DOC = ROOT / "docs" / "mutants.md"
_DOC_TOKEN = re.compile(r"`(x\w+?)__mutmut_(\d+)`|`_(\d+)`|(?<=`)(\s\.\.\s)(?=`)")


def listed(module: str, text: str | None = None) -> set[str]:
    """The mutant names docs/mutants.md gives in the section of ``module`` (its file path).

    Names are written in full (`x__f__mutmut_12`, a method's `xǁClassǁmethod__mutmut_3`), then as
    `_13`, and as ranges `_14` .. `_16`; each short number belongs to the full name before it.
    """
    text = DOC.read_text(encoding="utf-8") if text is None else text
    head = f"## {module}\n"
    if head not in text:
        return set()
    section = text.split(head, 1)[1].split("\n## ", 1)[0]
    prefix = _prefix(module)
    found: set[str] = set()
    base, last, span = None, None, False
    for full, number, short, dots in _DOC_TOKEN.findall(section):
        if dots:
            span = last is not None
            continue
        if full:
            base, span = full, False
        n = int(number or short)
        if base is None:
            continue
        first = last + 1 if span and last is not None and n > last else n
        found.update(f"{prefix}{base}__mutmut_{k}" for k in range(first, n + 1))
        last, span = n, False
    return found


def _prefix(module: str) -> str:
    """``toolkit/ingest/steady.py`` -> ``toolkit.ingest.steady.``: how its mutants' names begin."""
    return module.removesuffix(".py").replace("/", ".") + "."


def documented(name: str, text: str | None = None) -> set[str]:
    """The mutant names docs/mutants.md gives for a module name of ``MODULES``.

    Those of the section of each of its files (:func:`listed`); for a module split into several
    files (``PARTS``), every name of the first file's section stands for the mutant of that
    function in whichever file of the module holds it.
    """
    text = DOC.read_text(encoding="utf-8") if text is None else text
    files = files_of(name)
    first = listed(files[0], text)
    found: set[str] = set()
    for module in files:
        found |= listed(module, text)
        found |= {_prefix(module) + n.removeprefix(_prefix(files[0])) for n in first}
    return found


def counts(statuses: dict[str, str]) -> dict[str, int]:
    """Mutants per status: mutants, killed, survived, timeout, no_tests, not_checked, other."""
    out = {"mutants": len(statuses)}
    for s in STATUSES:
        out[s.replace(" ", "_")] = sum(v == s for v in statuses.values())
    out["other"] = out["mutants"] - sum(out[s.replace(" ", "_")] for s in STATUSES)
    return out


def _summary(label: str, c: dict[str, int]) -> str:
    return (
        f"{label}: {c['mutants']} mutants, {c['killed']} killed, {c['survived']} survived, "
        f"{c['timeout']} timeout, {c['no_tests']} no tests, {c['not_checked']} not checked"
        + (f", {c['other']} other" if c["other"] else "")
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("modules", nargs="*", metavar="MODULE", help=", ".join(MODULES))
    parser.add_argument(
        "--seconds",
        type=float,
        default=float(os.environ.get("MUTATE_SECONDS", 180)),
        help="time box of each module's mutmut run [s] (MUTATE_SECONDS, default 180)",
    )
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="mutmut workers")
    parser.add_argument("--resume", action="store_true", help="keep the last run, retest the rest")
    args = parser.parse_args(argv)
    unknown = [m for m in args.modules if m not in MODULES]
    if unknown:
        parser.error(f"unknown module {', '.join(unknown)} (one of {', '.join(MODULES)})")
    if not MUTMUT.exists():
        print(f"{MUTMUT} is missing: pip install -e '.[mutate]'", file=sys.stderr)
        return 2
    names = args.modules or list(MODULES)
    print(f"mutation testing {', '.join(names)}: {args.seconds:g} s per module, {args.jobs} jobs")
    report: dict[str, dict[str, object]] = {}
    failed = []
    for name in names:
        module, _ = MODULES[name]
        files = files_of(name)
        work = prepare(name, resume=args.resume)
        elapsed, interrupted, code = run_box(work, args.seconds, args.jobs)
        statuses = results(work, files)
        c = counts(statuses)
        survivors = sorted(k for k, v in statuses.items() if v == "survived")
        boxed = " (time box)" if interrupted else ""
        print(f"\n== {name} ({', '.join(files)}) in {elapsed:.0f} s{boxed}")
        if not interrupted and code != 0:
            failed.append(name)
            log = (work / "mutmut.log").read_text(encoding="utf-8", errors="replace")
            tail = log.replace("\r", "\n").splitlines()[-15:]
            print(f"mutmut run failed (exit {code}); {work / 'mutmut.log'} ends:")
            print("\n".join("    " + line for line in tail))
        known = documented(name)
        unlisted = [s for s in survivors if s not in known]
        for survivor in survivors:
            mark = "" if survivor in known else "   <- not in docs/mutants.md"
            print(f"  survived {survivor}{mark}")
            for line in show(work, survivor):
                print(f"      {line.strip()}")
        print(_summary(name, c) + f"; {len(unlisted)} survivors not in docs/mutants.md")
        report[name] = {
            "module": module,
            "files": list(files),
            **c,
            "seconds": round(elapsed, 1),
            "time_box_hit": interrupted,
            "survivors": survivors,
            "unlisted": unlisted,
        }
    total = {k: sum(int(r[k]) for r in report.values()) for k in counts({})}
    print()
    print(_summary("all modules", total) + f" (time box {args.seconds:g} s per module)")
    final = {"time_box_seconds": args.seconds, "total": total, "modules": report}
    print(json.dumps(final, sort_keys=True))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
