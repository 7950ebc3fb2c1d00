"""The verification report in a real browser: headless Chromium lays ``index.html`` out in a
1,280 px desktop window and on a 390 px phone, and no word of it breaks across lines.

Chromium runs with ``--remote-debugging-pipe``: the DevTools protocol over two pipes, spoken
here in a few lines of JSON, since a headless window is never narrower than 500 px and only
device emulation (``Emulation.setDeviceMetricsOverride``, as a phone: ``mobile``, which honours
the page's ``<meta name="viewport">``) gives a 390 px viewport.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import re
import select
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from tests.conftest import IN_CI
from tests.test_verify import certified_table
from toolkit.report import FIGURES, PEERS_FIGURE, write_report
from toolkit.verify import verify

CHROMIUM = shutil.which("chromium")
#: Skip without Chromium, except under CI=true, where .ci/run installs it.
needs_chromium = pytest.mark.skipif(
    CHROMIUM is None and not IN_CI,
    reason="chromium is not installed (apt-get install chromium)",
)

TIMEOUT = 60.0
"""Seconds Chromium has to start, lay the page out and answer [s]."""

#: Runs in the page once it has loaded: measures the layout and returns it as one object.
#: A word is a run of non-whitespace in the text of the nearest th, td, h1-h3, p, li, caption
#: or figcaption around it (across inline elements such as <sub>); it is broken when the rects
#: of its Range lie on more than one line (rects on one line overlap vertically, by more than
#: 1 px). Broken words inside a <code> element are listed apart, as ``wrapped``, with their
#: width on one line and the room they have (the width of the table's scrolling box, or of
#: their text box outside tables): the page lets a digest or a path wrap there, and only there.
MEASURE = r"""
(async () => {
  if (document.readyState !== "complete") {
    await new Promise((done) => window.addEventListener("load", done));
  }
  await document.fonts.ready;
  const root = document.documentElement;
  const TEXT = "th,td,h1,h2,h3,p,li,caption,figcaption";
  const lines = (rects) => {
    const first = [];
    for (const r of rects) {
      if (r.width === 0 || r.height === 0) continue;
      if (!first.some((t) => r.top < t.bottom - 1 && t.top < r.bottom - 1)) first.push(r);
    }
    return first.length;
  };
  const broken = [], wrapped = [];
  let words = 0;
  for (const box of document.querySelectorAll(TEXT)) {
    const walker = document.createTreeWalker(box, NodeFilter.SHOW_TEXT);
    const nodes = [];
    let text = "";
    for (let n = walker.nextNode(); n; n = walker.nextNode()) {
      if (n.parentElement.closest(TEXT) !== box) continue;
      nodes.push([text.length, n]);
      text += n.data;
    }
    const at = (i) => {
      let k = nodes.length - 1;
      while (nodes[k][0] > i) k--;
      return [nodes[k][1], i - nodes[k][0]];
    };
    for (const m of text.matchAll(/\S+/g)) {
      words++;
      const range = document.createRange();
      range.setStart(...at(m.index));
      const [end, offset] = at(m.index + m[0].length - 1);
      range.setEnd(end, offset + 1);
      const rects = range.getClientRects();
      if (lines(rects) <= 1) continue;
      const word = {word: m[0], in: box.tagName.toLowerCase()};
      const code = range.startContainer.parentElement.closest("code");
      if (code === null || code !== end.parentElement.closest("code")) {
        broken.push(word);
        continue;
      }
      // its width on one line, and the widest its text box could be: the scrolling box
      word.width = [...rects].reduce((sum, r) => sum + r.width, 0);
      word.room = (box.closest(".scroll") || box).clientWidth;
      wrapped.push(word);
    }
  }
  const wide = [];
  for (const el of document.body.querySelectorAll("*")) {
    if (el.closest(".scroll")) continue;
    const r = el.getBoundingClientRect();
    if (r.right > root.clientWidth + 0.5) wide.push(`${el.tagName.toLowerCase()} ${r.right}`);
  }
  const images = [...document.images].map((img) => ({
    src: img.getAttribute("src"), natural: img.naturalWidth,
    left: img.getBoundingClientRect().left, right: img.getBoundingClientRect().right,
  }));
  const tables = [...document.querySelectorAll("table")].map((table) => {
    const box = table.parentElement;
    return {
      in_scroll: box.classList.contains("scroll"), table: table.getBoundingClientRect().width,
      client: box.clientWidth, scroll: box.scrollWidth, overflow: getComputedStyle(box).overflowX,
      right: box.getBoundingClientRect().right,
    };
  });
  return {
    innerWidth: window.innerWidth, clientWidth: root.clientWidth, scrollWidth: root.scrollWidth,
    words, broken, wrapped, wide, images, tables,
  };
})()
"""


class _DevTools:
    """The DevTools protocol over Chromium's pipes: NUL-terminated JSON messages, the commands
    on ``send``, the answers and events from ``receive``, within ``deadline`` (monotonic) [s]."""

    def __init__(self, send: int, receive: int, deadline: float) -> None:
        self.send, self.receive, self.deadline = send, receive, deadline
        self.buffer = b""
        self.events: list[dict[str, Any]] = []
        self.last = 0

    def _message(self) -> dict[str, Any]:
        while b"\0" not in self.buffer:
            left = self.deadline - time.monotonic()
            if left <= 0 or not select.select([self.receive], [], [], left)[0]:
                raise TimeoutError(f"chromium did not answer within {TIMEOUT:g} s")
            chunk = os.read(self.receive, 1 << 16)
            if not chunk:
                raise RuntimeError("chromium closed its DevTools pipe")
            self.buffer += chunk
        message, self.buffer = self.buffer.split(b"\0", 1)
        return json.loads(message)

    def call(self, method: str, session: str | None = None, **params: Any) -> dict[str, Any]:
        """Send the command ``method`` (to the page of ``session``) and return its result."""
        self.last += 1
        command: dict[str, Any] = {"id": self.last, "method": method, "params": params}
        if session is not None:
            command["sessionId"] = session
        os.write(self.send, json.dumps(command).encode() + b"\0")
        while True:
            message = self._message()
            if message.get("id") == self.last:
                if "error" in message:
                    raise RuntimeError(f"{method}: {message['error']}")
                return message["result"]
            self.events.append(message)

    def wait(self, method: str) -> dict[str, Any]:
        """The first event ``method``, received or to come."""
        while True:
            for event in self.events:
                if event.get("method") == method:
                    return event
            self.events.append(self._message())


_ON_FD_3_AND_4 = (
    "import os, sys; r, w = map(int, sys.argv[1:3]); os.dup2(r, 3); os.dup2(w, 4); "
    "os.close(r); os.close(w); os.execvp(sys.argv[3], sys.argv[3:])"
)
"""Run ``argv[3:]`` with the pipe ends ``argv[1]`` and ``argv[2]`` on fd 3 and 4, where
``--remote-debugging-pipe`` reads and writes."""


def _leftovers(pgid: int, home: Path) -> list[int]:
    """The live (not zombie) processes of the process group ``pgid`` and those started with a
    path in ``home`` (Chromium's crash handlers, which start sessions of their own)."""
    live = []
    for folder in Path("/proc").iterdir():
        if not folder.name.isdigit() or int(folder.name) == os.getpid():
            continue
        try:
            state, _, group = (folder / "stat").read_text().rsplit(")", 1)[1].split()[:3]
            cmdline = (folder / "cmdline").read_bytes()
        except OSError:
            continue
        if state != "Z" and (int(group) == pgid or os.fsencode(home) in cmdline):
            live.append(int(folder.name))
    return live


def _layout(page: Path, width: int, height: int, phone: bool, home: Path) -> dict[str, Any]:
    """Lay ``page`` out in headless Chromium at ``width`` x ``height`` CSS px (as a phone, which
    honours ``<meta name="viewport">``, when ``phone``) and return what :data:`MEASURE` found.

    Chromium's profile, crash reports and cache go to ``home``; it runs in a process group of
    its own, which is killed on the way out, and none of its processes is left running.
    """
    profile = home / "profile"
    profile.mkdir(parents=True)
    env = {**os.environ, "HOME": str(home), "XDG_CONFIG_HOME": str(home / "config")}
    env["XDG_CACHE_HOME"] = str(home / "cache")
    chromium_in, commands = os.pipe()  # we write commands, Chromium reads them on fd 3
    answers, chromium_out = os.pipe()  # Chromium answers on fd 4
    # above fd 4, so that moving them onto fd 3 and 4 in the child clobbers neither
    ends = [fcntl.fcntl(fd, fcntl.F_DUPFD_CLOEXEC, 5) for fd in (chromium_in, chromium_out)]
    for fd in (chromium_in, chromium_out):
        os.close(fd)
    chromium_in, chromium_out = ends
    args = [
        CHROMIUM or "chromium",
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        f"--user-data-dir={profile}",
        f"--window-size={width},{height}",
        "--remote-debugging-pipe",
        "about:blank",
    ]
    with open(home / "chromium.log", "wb") as log:
        proc = subprocess.Popen(
            [sys.executable, "-c", _ON_FD_3_AND_4, str(chromium_in), str(chromium_out), *args],
            pass_fds=(chromium_in, chromium_out),
            stdin=subprocess.DEVNULL,
            stdout=log,
            stderr=log,
            env=env,
            start_new_session=True,
        )
    os.close(chromium_in)
    os.close(chromium_out)
    try:
        tools = _DevTools(commands, answers, time.monotonic() + TIMEOUT)
        target = tools.call("Target.createTarget", url="about:blank")["targetId"]
        session = tools.call("Target.attachToTarget", targetId=target, flatten=True)["sessionId"]
        tools.call(
            "Emulation.setDeviceMetricsOverride",
            session,
            width=width,
            height=height,
            deviceScaleFactor=1,
            mobile=phone,
        )
        tools.call("Page.enable", session)
        tools.call("Page.navigate", session, url=page.as_uri())
        tools.wait("Page.loadEventFired")
        result = tools.call(
            "Runtime.evaluate", session, expression=MEASURE, awaitPromise=True, returnByValue=True
        )
        if "exceptionDetails" in result:
            raise RuntimeError(f"the measuring script failed: {result['exceptionDetails']}")
        with contextlib.suppress(RuntimeError):  # it may close the pipe before it answers
            tools.call("Browser.close")
        proc.wait(timeout=10)
        return result["result"]["value"]
    finally:
        os.close(commands)
        os.close(answers)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        stop = time.monotonic() + 10
        while (left := _leftovers(proc.pid, home)) and time.monotonic() < stop:
            time.sleep(0.1)
        for pid in left:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        assert not left, f"chromium processes left running: {left}"


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A report with every section: two runtimes, the PID and a peer, and perturbed rigs."""
    v = verify(certified_table(), runtimes="reference,python", episodes=30, seed=2, perturb=0.05,
               peers="pwc")  # fmt: skip
    return write_report(v, tmp_path_factory.mktemp("report") / "r")


@needs_chromium
@pytest.mark.parametrize(
    ("width", "height", "phone"), [(1280, 900, False), (390, 844, True)], ids=["1280", "390"]
)
def test_no_word_breaks_in_a_browser(
    report: Path, tmp_path: Path, width: int, height: int, phone: bool
) -> None:
    layout = _layout(report, width, height, phone, tmp_path)
    # The viewport is the requested width: on the phone <meta name="viewport"> is honoured (the
    # layout would be 980 px wide without it); the desktop may spend a scrollbar of it.
    assert layout["innerWidth"] == width
    assert width - 20 <= layout["clientWidth"] <= width
    if phone:
        assert layout["clientWidth"] == width
    assert layout["words"] > 500
    broken = sorted({f"{w['word']} ({w['in']})" for w in layout["broken"]})
    assert not broken, f"{len(broken)} words break across lines at {width} px: {broken}"
    # What wraps: only digests and paths inside <code>, and only those too long for the page.
    for w in layout["wrapped"]:
        assert re.fullmatch(r"[0-9a-f]{64}", w["word"]) or "/" in w["word"], w
        assert w["width"] > w["room"], w
    # Nothing widens the page; each table fits its box or the box scrolls sideways.
    assert layout["scrollWidth"] <= layout["clientWidth"], layout["wide"]
    assert not layout["wide"]
    assert len(layout["tables"]) == 8
    for t in layout["tables"]:
        assert t["in_scroll"] and t["right"] <= layout["clientWidth"] + 0.5, t
        assert t["table"] <= t["client"] + 0.5 or (
            t["scroll"] > t["client"] and t["overflow"] == "auto"
        ), t
    # The figures load and scale down to the page, never beyond it.
    shown = sorted(i["src"] for i in layout["images"])
    assert shown == sorted(name for name, _ in (*FIGURES, PEERS_FIGURE))
    for i in layout["images"]:
        assert i["natural"] > 0 and 0 <= i["left"] and i["right"] <= layout["clientWidth"], i
    if phone:
        assert any(i["right"] - i["left"] < i["natural"] for i in layout["images"])
