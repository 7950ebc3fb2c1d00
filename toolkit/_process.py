"""A command line run in a process group of its own: bounded in time, ended with its caller.

What :class:`toolkit.runners.CommandRunner` needs of a rig's command, and what a bare
``subprocess.run`` does not give: the command's shell is a session leader (its process group is
the command and everything it starts), and that group is ended, SIGTERM first and SIGKILL after
a grace period, whenever the call returns: at the time limit, when the shell exits (anything it
left running goes with it), or on an exception in the caller (Ctrl-C included; SIGTERM raises
:class:`toolkit.errors.Interrupted` while the command runs, when no handler of the caller's is in
place). A watchdog (``/bin/sh``, in a session of its own, reading a pipe only the caller holds)
ends the group when the caller dies without doing so itself, SIGKILL included; the shell itself is
also sent SIGKILL when its parent thread dies (Linux ``PR_SET_PDEATHSIG``), which covers the
instant before the watchdog is up. Processes that leave the group (``setsid``, a daemon that
detaches) are beyond reach. The command's stdin is ``/dev/null``; of its stdout and stderr, read
as they come by a thread each, only the last :data:`TAIL_BYTES` are kept.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import IO

from toolkit.errors import Interrupted

__all__ = ["GRACE", "TAIL_BYTES", "Finished", "last_line", "run_command"]

GRACE = 5.0
"""Time between SIGTERM and SIGKILL when a command's process group is ended [s]: long enough for
a runner that finishes the experiment under way on SIGTERM (the ROS 1 export's runner never cuts
a pulse), short enough that Ctrl-C is not a wait."""

TAIL_BYTES = 64 * 1024
"""Bytes kept of each of a command's stdout and stderr: the last ones [bytes]."""

LINE_CHARS = 300
"""Characters kept of the end of a line quoted from a command's output [-]."""

_CHUNK = 64 * 1024
_POLL = 0.02  # interval of the checks whether a group is gone [s]
_PR_SET_PDEATHSIG = 1

#: The watchdog: a line on stdin (the caller ended the group itself) lets it go; end of file
#: (the caller is gone, however it died) ends the group "$1", SIGTERM then SIGKILL after "$2"
#: tenths of a second.
_WATCHDOG = """read done && exit 0
kill -s TERM -- -"$1" 2>/dev/null || exit 0
i=0
while [ "$i" -lt "$2" ] && kill -s 0 -- -"$1" 2>/dev/null; do sleep 0.1; i=$((i + 1)); done
kill -s KILL -- -"$1" 2>/dev/null
exit 0
"""


@dataclass(frozen=True)
class Finished:
    """How a command ended, and the last of what it printed.

    Attributes
    ----------
    returncode : int
        The shell's exit status; negative: the signal that ended it (as ``subprocess``).
    timed_out : bool
        The command ran past its time limit and its group was ended.
    stdout, stderr : str
        The last :data:`TAIL_BYTES` of each (UTF-8, undecodable bytes replaced).
    """

    returncode: int
    timed_out: bool
    stdout: str
    stderr: str

    def last_line(self) -> str | None:
        """The last non-empty line of stderr, else of stdout; None when it printed nothing."""
        return last_line(self.stderr) or last_line(self.stdout)


def last_line(text: str) -> str | None:
    """The last non-empty line of ``text``, stripped, its last :data:`LINE_CHARS` characters.

    Parameters
    ----------
    text : str
        A command's output.

    Returns
    -------
    str or None
        The line (``…`` in front where it was cut); None when there is none.
    """
    for line in reversed(text.splitlines()):
        line = line.strip()
        if line:
            return line if len(line) <= LINE_CHARS else "…" + line[-LINE_CHARS:]
    return None


def run_command(line: str, timeout: float, *, grace: float = GRACE) -> Finished:
    """Run ``line`` in ``/bin/sh`` in a session of its own; end its process group on return.

    Parameters
    ----------
    line : str
        The command line (shell syntax).
    timeout : float
        The time limit [s]: past it the group is ended and ``timed_out`` set.
    grace : float
        Time between SIGTERM and SIGKILL when the group is ended [s].

    Returns
    -------
    Finished
        The exit status and the tails of the output.

    Raises
    ------
    KeyboardInterrupt
        Ctrl-C, or :class:`toolkit.errors.Interrupted` for SIGTERM, while the command ran: its
        group was ended first.
    """
    proc = subprocess.Popen(
        line,
        shell=True,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
        preexec_fn=_dies_with(os.getpid()),
    )
    group = proc.pid  # a session leader's process group is its pid
    watchdog: _Watchdog | None = None
    try:
        watchdog = _Watchdog(group, grace)
        out, err = _Tail(proc.stdout), _Tail(proc.stderr)
        timed_out = False
        with _sigterm_raises():
            try:
                proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                timed_out = True
    except BaseException:
        _end_group(group, proc, grace)
        if watchdog is not None:
            watchdog.release()
        raise
    _end_group(group, proc, grace)  # what the command left running, or all of it at the limit
    watchdog.release()
    code = proc.wait()
    return Finished(code, timed_out, out.text(grace), err.text(grace))


def _dies_with(parent: int) -> Callable[[], None] | None:
    """The shell's preexec function on Linux: SIGKILL when its parent thread dies, and at once
    if the parent died already (between fork and prctl); None elsewhere."""
    if not sys.platform.startswith("linux"):
        return None
    libc = ctypes.CDLL(None, use_errno=True)
    prctl = libc.prctl

    def preexec() -> None:
        prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        if os.getppid() != parent:
            os._exit(137)

    return preexec


class _Watchdog:
    """``/bin/sh`` in a session of its own that ends process group ``group`` when the pipe to it
    closes without a word: when the caller dies (the kernel closes the pipe), however it died."""

    def __init__(self, group: int, grace: float) -> None:
        read, write = os.pipe()  # both ends close-on-exec: no other child inherits them
        try:
            ticks = str(max(1, round(grace * 10)))
            self._proc = subprocess.Popen(
                ["/bin/sh", "-c", _WATCHDOG, "toolkit-watchdog", str(group), ticks],
                stdin=read,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                start_new_session=True,  # terminal signals to the caller do not reach it
            )
        except BaseException:
            os.close(write)
            raise
        finally:
            os.close(read)
        self._pipe = open(write, "wb", buffering=0)  # closed on release, or when collected

    def release(self) -> None:
        """The group is ended: let the watchdog go and reap it."""
        with contextlib.suppress(OSError):
            self._pipe.write(b"done\n")
        self._pipe.close()
        try:
            self._proc.wait(timeout=10)
        except subprocess.TimeoutExpired:  # pragma: no cover - a shell that does not read
            self._proc.kill()
            self._proc.wait()


class _Tail:
    """The last :data:`TAIL_BYTES` of a pipe, read as they come by a thread of its own."""

    def __init__(self, pipe: IO[bytes] | None) -> None:
        self._kept = bytearray()
        self._thread = threading.Thread(
            target=self._read, args=(pipe,), name="toolkit-command-output", daemon=True
        )
        self._thread.start()

    def _read(self, pipe: IO[bytes] | None) -> None:
        if pipe is None:
            return
        with pipe, contextlib.suppress(OSError, ValueError):
            while chunk := pipe.read1(_CHUNK):  # type: ignore[attr-defined]
                self._kept += chunk
                if len(self._kept) > TAIL_BYTES:
                    del self._kept[: len(self._kept) - TAIL_BYTES]

    def text(self, wait: float) -> str:
        """What was kept, once the pipe is at its end or after ``wait`` [s] (a process that
        left the group may hold it open)."""
        self._thread.join(wait)
        return bytes(self._kept).decode("utf-8", errors="replace")


@contextlib.contextmanager
def _sigterm_raises() -> Iterator[None]:
    """SIGTERM raises :class:`Interrupted` within the block, so that the command's group is
    ended before the process exits; only in the main thread, and only where SIGTERM has its
    default action (a handler of the caller's stays in place)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    if signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL:
        yield
        return

    def stop(signum: int, _frame: object) -> None:
        raise Interrupted(signum)

    signal.signal(signal.SIGTERM, stop)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _end_group(group: int, proc: subprocess.Popen, grace: float) -> None:
    """SIGTERM to the group, SIGKILL to what is left of it after ``grace`` [s]; returns once
    none of it runs (zombies do not count)."""
    try:
        os.killpg(group, signal.SIGTERM)
    except (ProcessLookupError, PermissionError):
        return
    deadline = time.monotonic() + grace
    while _group_runs(group, proc):
        if time.monotonic() >= deadline:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(group, signal.SIGKILL)
            deadline = time.monotonic() + grace  # SIGKILL is not ignored: it ends in moments
            while _group_runs(group, proc) and time.monotonic() < deadline:
                time.sleep(_POLL)
            return
        time.sleep(_POLL)


def _group_runs(group: int, proc: subprocess.Popen) -> bool:
    """Whether a process of the group runs (is not a zombie): the shell reaped, then on Linux
    the group's processes found in /proc, elsewhere ``killpg(group, 0)``."""
    proc.poll()
    try:
        os.killpg(group, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        names = os.listdir("/proc")
    except OSError:
        return True
    for name in names:
        if not name.isdigit():
            continue
        try:
            with open(f"/proc/{name}/stat", "rb") as f:
                stat = f.read()
        except OSError:
            continue
        fields = stat[stat.rindex(b")") + 2 :].split()
        if int(fields[2]) == group and fields[0] not in (b"Z", b"X"):
            return True
    return False
