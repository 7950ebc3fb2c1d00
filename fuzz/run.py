"""``make fuzz``: each fuzz target for a time box, with its executions, coverage and findings.

Targets: the atheris harnesses ``experiments``, ``response``, ``plan`` and ``controller``
(``python -m fuzz.fuzz_<target>``) and the libFuzzer harness ``pulse`` (``fuzz/build/fuzz_pulse``,
built first by :mod:`fuzz.build_pulse`). Each runs for ``--seconds`` (``FUZZ_SECONDS``) over its
working corpus ``fuzz/work/<target>/`` (new inputs are kept there between runs; not committed)
and the committed ``fuzz/corpus/<target>/``. libFuzzer stops at a finding; the target is then
started again for the rest of its time box (at most :data:`RESTARTS` times). Findings are saved
as ``fuzz/findings/<target>/crash-*`` (``timeout-*``, ``oom-*``): the input that broke the
contract, to be replayed with ``python -m fuzz.fuzz_<target> FILE`` (or ``fuzz_pulse FILE``).

Printed per target: executions, the coverage (libFuzzer's last ``cov:`` figure: edges of the
instrumented code, the toolkit's Python for atheris, the runtime's C for ``pulse``), new corpus
inputs and the findings; then one JSON line with every figure. Exit status 1 when anything was
found, or when a harness stopped without a finding (its log is named).

Usage::

    python fuzz/run.py [--seconds 60] [--timeout 30] [TARGET ...]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

FUZZ = ROOT / "fuzz"
TARGETS = ("experiments", "response", "plan", "controller", "pulse")
RESTARTS = 20
#: Largest input each target's fuzzer makes [bytes]: room for the mutants of its largest seed
#: (a table written uncompressed, a JSON document indented).
MAX_LEN = {
    "experiments": 131072,
    "response": 262144,
    "plan": 65536,
    "controller": 262144,
    "pulse": 4096,
}

__all__ = ["TARGETS", "command", "main", "parse_log"]


def command(target: str, seconds: int, timeout: int, findings: Path) -> list[str]:
    """The libFuzzer command line of a target.

    Parameters
    ----------
    target : str
        One of :data:`TARGETS`.
    seconds : int
        The time box [s].
    timeout : int
        Longest run of one input before it counts as a finding (``timeout-*``) [s].
    findings : path
        Where findings are saved.

    Returns
    -------
    list of str
    """
    options = [
        f"-max_total_time={seconds}",
        f"-timeout={timeout}",
        f"-max_len={MAX_LEN[target]}",
        "-rss_limit_mb=3072",
        "-print_final_stats=1",
        f"-artifact_prefix={findings}/",
    ]
    corpora = [str(FUZZ / "work" / target), str(FUZZ / "corpus" / target)]
    if target == "pulse":
        return [str(FUZZ / "build" / "fuzz_pulse"), *options, *corpora]
    return [sys.executable, "-m", f"fuzz.fuzz_{target}", *options, *corpora]


_COV = re.compile(r"^#(\d+)\s+\S+\s+cov: (\d+) ft: (\d+) corp: (\d+)", re.MULTILINE)
_STAT = re.compile(r"^stat::(\w+):\s+(\d+)", re.MULTILINE)


def parse_log(text: str) -> dict[str, int]:
    """Executions, coverage, features and corpus size from a libFuzzer log.

    Parameters
    ----------
    text : str
        libFuzzer's stderr.

    Returns
    -------
    dict
        ``executions`` (``stat::number_of_executed_units``, else the last ``#N``), ``cov``,
        ``ft``, ``corpus`` (the last status line's), ``new_units``; 0 where absent.
    """
    out = {"executions": 0, "cov": 0, "ft": 0, "corpus": 0, "new_units": 0}
    lines = _COV.findall(text)
    if lines:
        last = lines[-1]
        out.update(executions=int(last[0]), cov=int(last[1]), ft=int(last[2]))
        out["corpus"] = int(last[3])
    stats = dict(_STAT.findall(text))
    if "number_of_executed_units" in stats:
        out["executions"] = int(stats["number_of_executed_units"])
    out["new_units"] = int(stats.get("new_units_added", 0))
    return out


def _first_line(path: Path, log: str) -> str:
    """What a finding is: the exception, the sanitizer's or libFuzzer's error line in the log."""
    if path.name.startswith("slow-unit-"):
        return "slow input: over 10 s for one run (libFuzzer's -report_slow_units)"
    marker = log.find("Uncaught Python exception")
    if marker >= 0:  # the exception's line follows atheris's marker
        lines = [x for x in log[marker:].splitlines()[1:] if x.strip()]
        if lines:
            return lines[0][:200]
    for pattern in (
        r"^fuzz_pulse: .*$",
        r"^.*runtime error: .*$",
        r"^==\d+==ERROR: \w+Sanitizer: .*$",
        r"^==\d+== ERROR: libFuzzer: .*$",
    ):
        match = re.search(pattern, log, re.M)
        if match:
            return match.group(0)[:200]
    return path.name


def run_target(target: str, seconds: int, timeout: int) -> dict[str, object]:
    """Fuzz one target for its time box; restart after each finding.

    Parameters
    ----------
    target : str
        One of :data:`TARGETS`.
    seconds : int
        The time box [s].
    timeout : int
        Per-input timeout [s].

    Returns
    -------
    dict
        The figures of :func:`parse_log` summed over the runs (coverage: the last run's), the
        seconds spent and the findings (file and first line).
    """
    findings = FUZZ / "findings" / target
    findings.mkdir(parents=True, exist_ok=True)
    (FUZZ / "work" / target).mkdir(parents=True, exist_ok=True)
    logs = FUZZ / "work" / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    total = {"executions": 0, "cov": 0, "ft": 0, "corpus": 0, "new_units": 0}
    found: list[dict[str, str]] = []
    failed: dict[str, str] = {}
    start = time.monotonic()
    env = {**os.environ, "PYTHONPATH": str(ROOT), "ASAN_OPTIONS": "detect_leaks=1"}
    for attempt in range(RESTARTS + 1):
        left = int(seconds - (time.monotonic() - start))
        if left < 5 and attempt > 0:
            break
        before = set(findings.iterdir())
        result = subprocess.run(
            command(target, max(left, 5), timeout, findings),
            cwd=ROOT,
            env=env,
            capture_output=True,
            text=True,
            check=False,
        )
        log = result.stdout + result.stderr
        (logs / f"{target}-{attempt}.log").write_text(log)
        figures = parse_log(log)
        for key in ("executions", "new_units"):
            total[key] += figures[key]
        for key in ("cov", "ft", "corpus"):
            total[key] = figures[key] or total[key]
        new = sorted(set(findings.iterdir()) - before)
        found += [{"file": str(p.relative_to(ROOT)), "what": _first_line(p, log)} for p in new]
        if result.returncode != 0 and not new:  # the harness itself failed: say so, stop
            failed["harness_failed"] = str((logs / f"{target}-{attempt}.log").relative_to(ROOT))
        if result.returncode == 0 or not new:
            break
    return {**total, "seconds": round(time.monotonic() - start), "findings": found, **failed}


def main(argv: list[str] | None = None) -> int:
    """Run the targets; print a line per target and a JSON line; exit 1 on any finding."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--seconds", type=int, default=60, help="time box per target [s]")
    parser.add_argument("--timeout", type=int, default=30, help="per-input timeout [s]")
    parser.add_argument("targets", nargs="*", help=f"some of {', '.join(TARGETS)} (default all)")
    args = parser.parse_args(argv)
    targets = args.targets or list(TARGETS)
    unknown = sorted(set(targets) - set(TARGETS))
    if unknown:
        parser.error(f"unknown targets {', '.join(unknown)} (known: {', '.join(TARGETS)})")
    if "pulse" in targets:
        from fuzz.build_pulse import build

        build(FUZZ / "build")
    report = {}
    for target in targets:
        r = run_target(target, args.seconds, args.timeout)
        report[target] = r
        print(
            f"{target:<12} {r['seconds']:>5} s  {r['executions']:>9} executions  "
            f"cov {r['cov']:>6}  ft {r['ft']:>6}  corpus {r['corpus']:>5} "
            f"(+{r['new_units']})  findings {len(r['findings'])}",
            flush=True,
        )
        for f in r["findings"]:  # type: ignore[union-attr]
            print(f"    {f['file']}: {f['what']}", flush=True)
        if "harness_failed" in r:
            print(f"    the harness stopped, no finding: see {r['harness_failed']}", flush=True)
    print(json.dumps(report, sort_keys=True))
    return 1 if any(r["findings"] or "harness_failed" in r for r in report.values()) else 0


if __name__ == "__main__":
    sys.exit(main())
