"""A campaign's runners cannot hang it: time limit, signals, SIGKILL, output tail, the files named.

Real processes throughout: the runners are Python scripts run by ``/bin/sh``, each writing its
own pid and its child's to a file, and ``toolkit campaign`` is a real subprocess that the tests
signal. Whether a process still runs is read from ``/proc`` (a zombie does not run: where no init
reaps orphans, the runner's ended children stay zombies), polled up to a generous deadline.
"""

from __future__ import annotations

import json
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from toolkit.campaign import MANIFEST
from toolkit.errors import RunnerError, UsageError
from toolkit.plans import Plan, plan_frame
from toolkit.runners import CommandRunner, runner_timeout

pytestmark = pytest.mark.skipif(
    not Path("/proc/self/stat").exists(), reason="reads process states from /proc (Linux)"
)

TOOLKIT = [sys.executable, "-m", "toolkit"]
PYTHON = shlex.quote(sys.executable)
DEADLINE = 60.0  # [s]: far beyond what ending a process group takes on any machine

#: A rig that hangs: it starts a child, writes "PID CHILD_PID" to argv[1], and sleeps.
HANGS = """
import os, subprocess, sys, time
child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)"])
with open(sys.argv[1] + ".tmp", "w") as f:
    f.write(f"{os.getpid()} {child.pid}\\n")
os.replace(sys.argv[1] + ".tmp", sys.argv[1])
time.sleep(600)
"""

#: A rig that fails after 200 MB on stderr [bytes], its reason on the last line.
LOUD = """
import sys
block = (b"x" * 1023 + b"\\n") * 1024
for _ in range(200):
    sys.stderr.buffer.write(block)
sys.stderr.buffer.write(b"drive fault F7: encoder lost\\n\\n")
sys.exit(1)
"""

#: A rig that hangs, in sh (it starts in moments): a child, "PID CHILD_PID" to $1, a sleep.
HANGS_SH = 'sleep 600 & echo $$ $! > "$1.tmp" && mv "$1.tmp" "$1"; sleep 600'


def _running(pid: int) -> bool:
    """Whether process ``pid`` exists and is not a zombie."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return False
    return stat.rsplit(")", 1)[1].split()[0] not in ("Z", "X")


def _gone(pids: list[int]) -> list[int]:
    """Polls until none of ``pids`` runs (up to DEADLINE); the ones still running."""
    end = time.monotonic() + DEADLINE
    while any(_running(p) for p in pids) and time.monotonic() < end:
        time.sleep(0.05)
    return [p for p in pids if _running(p)]


def _pids(path: Path) -> list[int]:
    """The pids a runner wrote, once it has (up to DEADLINE)."""
    end = time.monotonic() + DEADLINE
    while not path.exists():
        assert time.monotonic() < end, f"the runner wrote no {path}"
        time.sleep(0.05)
    return [int(p) for p in path.read_text().split()]


def _plan(tmp_path: Path) -> Path:
    """A plan of two pulses, two repeats each (4 experiments)."""
    path = tmp_path / "plan.parquet"
    Plan(plan_frame([[9.0, 9.0], [-12.0] * 3], 0.001, 2), {"kind": "test"}).write(path)
    return path


def _script(tmp_path: Path, name: str, text: str) -> str:
    (tmp_path / name).write_text(text)
    return f"{PYTHON} {shlex.quote(str(tmp_path / name))}"


# ---------------------------------------------------------------------------------------------
# The library's CommandRunner
# ---------------------------------------------------------------------------------------------
def test_a_runner_past_its_time_limit_is_stopped_with_its_child(tmp_path) -> None:
    pids = tmp_path / "pids"
    (tmp_path / "rig.sh").write_text(HANGS_SH)
    runner = CommandRunner(f"sh {tmp_path / 'rig.sh'} {pids} {{plan}} {{out}}", timeout=1)
    with pytest.raises(RunnerError) as err:
        runner(_plan(tmp_path), tmp_path / "log.parquet", 4)
    message = str(err.value)
    assert message.startswith(f"{runner.name}, round 4: ran past its time limit of 1 s")
    assert "--runner-timeout SECONDS (more than 1)" in message
    if pids.exists():  # it had started (on a machine slow beyond 1 s it has not: nothing ran)
        assert _gone(_pids(pids)) == []
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # as it was before the call


def test_what_a_runner_leaves_running_ends_with_its_round(tmp_path) -> None:
    """A runner that exits 0 and leaves a process behind, holding its stdout: the call returns
    (the pipe does not keep it waiting) and the process is ended."""
    left = tmp_path / "left"
    line = f"sleep 600 & echo $! > {left}; {PYTHON} -c pass {{plan}} {{out}}"
    CommandRunner(line)(_plan(tmp_path), tmp_path / "log.parquet", 0)
    assert _gone(_pids(left)) == []


def test_a_runner_ended_by_a_signal_is_said_so(tmp_path) -> None:
    runner = CommandRunner("echo the drive tripped >&2; kill -s KILL $$ # {plan} {out}")
    with pytest.raises(RunnerError, match=r"round 2: ended by SIGKILL .*\(the drive tripped\)"):
        runner(_plan(tmp_path), tmp_path / "log.parquet", 2)


def test_the_default_time_limit_grows_with_the_plan_and_the_pulse_period() -> None:
    assert runner_timeout(4510) == 300 + 4510 * 2  # the paper's grid: 2.6 h
    assert runner_timeout(1000, pulse_period=0.1) == 300 + 1000 * 2
    assert runner_timeout(1000, pulse_period=0.5) == 300 + 1000 * 10
    assert CommandRunner("rig {plan} {out}").timeout is None
    assert CommandRunner("rig {plan} {out}", timeout=5).timeout == 5.0
    for bad in (0, -1, float("inf"), "soon"):
        with pytest.raises(UsageError, match="--runner-timeout must be a positive number"):
            CommandRunner("rig {plan} {out}", timeout=bad)


def test_a_csv_runner_is_named_by_the_csv_it_was_told_to_write(tmp_path) -> None:
    silent = CommandRunner(f"{PYTHON} -c pass {{plan_json}} {{out_csv}}")
    out = tmp_path / "round00_blends_runner.parquet"
    assert silent.wrote(out) == tmp_path / "round00_blends_runner.csv"
    with pytest.raises(RunnerError, match=r"round 0: it wrote no .*round00_blends_runner\.csv$"):
        silent(_plan(tmp_path), out, 0)


# ---------------------------------------------------------------------------------------------
# toolkit campaign, a real process: signals, SIGKILL, a loud runner
# ---------------------------------------------------------------------------------------------
def _campaign(tmp_path: Path, runner: str, *more: str) -> subprocess.Popen:
    """``toolkit campaign`` without logs (round 0 measures the paper grid at once) through
    ``runner``, SIGINT at its default (a background job of a shell starts with it ignored)."""
    cmd = [*TOOLKIT, "campaign", "--out", str(tmp_path / "c"), "--runner", runner, *more]
    return subprocess.Popen(
        cmd,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )


def _errors(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if line.startswith("error: ")]


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signalled_campaign_ends_its_runner_first(tmp_path, signum) -> None:
    pids = tmp_path / "pids"
    line = f"{_script(tmp_path, 'rig.py', HANGS)} {pids} {{plan}} {{out}}"
    campaign = _campaign(tmp_path, line)
    running = _pids(pids)
    assert all(_running(p) for p in running)
    campaign.send_signal(signum)
    _, stderr = campaign.communicate(timeout=DEADLINE)
    assert campaign.returncode == 128 + signum, stderr
    assert _gone(running) == []
    errors = _errors(stderr)
    assert len(errors) == 1 and "Traceback" not in stderr, stderr
    assert f"round 0: stopped by {signal.Signals(signum).name} while it measured" in errors[0]
    assert errors[0].endswith("run the same command again to resume at round 0")
    # the folder is the campaign's from its first round on, with its settings
    manifest = json.loads((tmp_path / "c" / MANIFEST).read_text())
    assert manifest["rounds"] == [] and manifest["settings"]["runner"] == f"runner {line!r}"


@pytest.mark.slow  # two campaigns started: about 8 s
def test_the_same_command_resumes_a_campaign_interrupted_in_round_0(tmp_path) -> None:
    pids = tmp_path / "pids"
    line = f"{_script(tmp_path, 'rig.py', HANGS)} {pids} {{plan}} {{out}}"
    campaign = _campaign(tmp_path, line)
    _pids(pids)
    campaign.send_signal(signal.SIGINT)
    campaign.communicate(timeout=DEADLINE)
    assert campaign.returncode == 130
    (tmp_path / "rig.py").write_text("import sys; sys.exit('motor fault')")
    again = _campaign(tmp_path, line)  # round 0 again, not "holds no campaign"
    _, stderr = again.communicate(timeout=DEADLINE)
    assert again.returncode == 2
    assert _errors(stderr) == [
        f"error: runner {line!r}, round 0: exit code 1 measuring "
        f"{tmp_path / 'c' / 'round00_identify_plan.parquet'} (motor fault)"
    ]


def test_a_campaign_killed_by_sigkill_takes_its_runner_and_its_child_along(tmp_path) -> None:
    """SIGKILL cannot be caught: the runner's watchdog ends its group once the campaign is gone."""
    pids = tmp_path / "pids"
    campaign = _campaign(tmp_path, f"{_script(tmp_path, 'rig.py', HANGS)} {pids} {{plan}} {{out}}")
    running = _pids(pids)
    assert all(_running(p) for p in running)
    campaign.kill()
    campaign.communicate(timeout=DEADLINE)
    assert campaign.returncode == -signal.SIGKILL
    assert _gone(running) == []


def test_a_timed_out_campaign_names_the_limit_and_how_to_raise_it(tmp_path) -> None:
    line = "sleep 600 # {plan} {out}"
    campaign = _campaign(tmp_path, line, "--runner-timeout", "0.5")
    _, stderr = campaign.communicate(timeout=DEADLINE)
    assert campaign.returncode == 2, stderr
    assert _errors(stderr) == [
        f"error: runner {line!r}, round 0: ran past its time limit of 0.5 s measuring "
        f"{tmp_path / 'c' / 'round00_identify_plan.parquet'} and was stopped; if the rig needs "
        "longer, give --runner-timeout SECONDS (more than 0.5) and run again"
    ]


#: Runs a command and prints its exit code, its stderr and the peak resident set of its process
#: tree [KiB], as JSON. A child's peak includes its parent's resident set when it was forked
#: (Linux keeps the high-water mark across exec): measured from this small process, not pytest's.
PEAK = """
import json, resource, subprocess, sys
done = subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
print(json.dumps({"returncode": done.returncode, "stderr": done.stderr, "peak": peak}))
"""


def test_a_runner_printing_200_mb_leaves_the_campaign_small(tmp_path) -> None:
    """Only the tail of the runner's output is kept: the campaign's peak resident set stays near
    its own (about 220 MiB with numpy, pyarrow and cvxpy loaded), not 200 MB more."""
    runner = f"{_script(tmp_path, 'rig.py', LOUD)} {{plan}} {{out}}"
    cmd = [*TOOLKIT, "campaign", "--out", str(tmp_path / "c"), "--runner", runner]
    done = subprocess.run(
        [sys.executable, "-c", PEAK, *cmd], capture_output=True, text=True, timeout=DEADLINE
    )
    assert done.returncode == 0, done.stderr
    got = json.loads(done.stdout)
    peak = got["peak"] / 1024  # [MiB]: ru_maxrss is in KiB on Linux
    assert got["returncode"] == 2, got["stderr"]
    assert _errors(got["stderr"])[0].endswith("(drive fault F7: encoder lost)")
    assert peak < 300, f"peak resident set {peak:.0f} MiB"


def test_the_cli_refuses_a_runner_timeout_without_a_runner(tmp_path) -> None:
    from typer.testing import CliRunner

    from toolkit.cli import app

    out = tmp_path / "c"
    got = CliRunner().invoke(app, ["campaign", "--out", str(out), "--runner-timeout", "60"])
    assert (got.exit_code, got.stderr) == (2, "error: --runner-timeout goes with --runner\n")
    assert not out.exists()


def test_a_short_csv_is_named_as_the_runner_wrote_it_and_kept(tmp_path) -> None:
    """The campaign checks the CSV it read: its message names the CSV (no internal name), which
    stays for a runner that resumes its file."""
    from toolkit.campaign import campaign

    script = "import sys; open(sys.argv[2], 'w').write('{}\\n{}\\n')".format(
        "experiment_id,amplitude,duration,initial_position,final_position", "r0-1,4.0,0.003,0,7"
    )
    runner = CommandRunner(f"{PYTHON} -c {shlex.quote(script)} {{plan}} {{out_csv}}")
    out = tmp_path / "c"
    with pytest.raises(RunnerError) as err:
        campaign([], alpha=0.5, range=128, out=out, runner=runner)
    csv = out / "round00_identify_runner.csv"
    assert str(err.value) == (
        f"{runner.name}, round 0: {csv} has 0 of the 3 experiments the plan asks for of "
        "amplitude -20 N·m for 1 ms (120 shapes short)"
    )
    assert ".part" not in str(err.value) and csv.exists()
