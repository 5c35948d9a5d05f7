"""A real headless Chromium, driven over the DevTools protocol, for the report's page tests.

Why this way: Chromium's ``--remote-debugging-pipe`` speaks the DevTools
protocol (NUL-terminated JSON) over file descriptors 3 and 4, so no TCP port,
no websocket library and no network are needed. Chromium runs inside its own
empty network namespace (``unshare -n``: not even loopback is up), so the
page *cannot* reach anything; on top of that, every request the page makes
is recorded (``Network.requestWillBeSent``) and every failure
(``Network.loadingFailed``), console error (``Runtime.consoleAPICalled``,
``Log.entryAdded``) and uncaught exception (``Runtime.exceptionThrown``) is
collected. A report page passes when it made no request but its own
``file://`` load and produced none of those.

The tests here are the controls that show the checks can fail: a page that
fetches an image over http and logs a console error must be caught.
The last test opens the report of a record-built run; the report pages of real
runs are checked the same way in ``tests/test_report.py``.
"""

from __future__ import annotations

import base64
import contextlib
import fcntl
import json
import os
import select
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

pytestmark = pytest.mark.heavy  # JAX compilations or real runs: not in --fast

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
needs_chromium = pytest.mark.skipif(
    CHROMIUM is None,
    reason="Debian's chromium is not installed (apt-get install chromium; .ci/run and "
           "scripts/bootstrap install it)")

_HIGH_FD = 100  # parent's pipe ends are moved here so they never collide with 3 and 4


def _unshare_works() -> bool:
    if shutil.which("unshare") is None:
        return False
    return subprocess.run(["unshare", "-n", "true"], capture_output=True).returncode == 0


@dataclass
class PageLoad:
    """What happened while a page loaded."""

    url: str
    requests: list[str] = field(default_factory=list)
    failed: list[dict[str, Any]] = field(default_factory=list)
    failed_urls: list[str] = field(default_factory=list)
    console_errors: list[dict[str, Any]] = field(default_factory=list)
    exceptions: list[dict[str, Any]] = field(default_factory=list)
    loaded: bool = False

    @property
    def foreign_requests(self) -> list[str]:
        """Every request but the page's own file (data: URLs are inline, not fetches)."""
        return [u for u in self.requests if u != self.url and not u.startswith("data:")]


class Chromium:
    """Headless Chromium in an empty network namespace, one page, DevTools over a pipe."""

    def __init__(self, width_px: int = 1366, height_px: int = 900,
                 timeout_s: float = 60.0) -> None:
        assert CHROMIUM is not None
        self.timeout_s = timeout_s
        self.profile = tempfile.mkdtemp(prefix="hil-chromium-")
        cmd_r, cmd_w = os.pipe()
        out_r, out_w = os.pipe()
        child_r = fcntl.fcntl(cmd_r, fcntl.F_DUPFD, _HIGH_FD)
        child_w = fcntl.fcntl(out_w, fcntl.F_DUPFD, _HIGH_FD)
        for fd in (cmd_r, out_w):
            os.close(fd)
        self._send_fd, self._recv_fd = cmd_w, out_r
        argv = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu",
                "--disable-background-networking", "--disable-component-update",
                "--disable-sync", "--no-first-run", "--no-default-browser-check",
                "--disable-extensions", "--disable-dev-shm-usage", "--mute-audio",
                "--remote-debugging-pipe", f"--user-data-dir={self.profile}",
                f"--window-size={width_px},{height_px}", "about:blank"]
        if _unshare_works():
            argv = ["unshare", "-n", *argv]
        else:  # still keep every name from resolving
            argv.insert(1, "--host-resolver-rules=MAP * ~NOTFOUND")
        # put the pipe ends on fds 3 and 4 (what --remote-debugging-pipe uses), then exec
        wrapper = ("import os, sys; r, w = int(sys.argv[1]), int(sys.argv[2]); "
                   "os.dup2(r, 3); os.dup2(w, 4); os.close(r); os.close(w); "
                   "os.execvp(sys.argv[3], sys.argv[3:])")
        self.proc = subprocess.Popen(
            [sys.executable, "-c", wrapper, str(child_r), str(child_w), *argv],
            pass_fds=(child_r, child_w), stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        os.close(child_r)
        os.close(child_w)
        self._buf = b""
        self._next_id = 0
        self._events: list[dict[str, Any]] = []
        self.session = ""
        self.width_px, self.height_px = width_px, height_px
        try:
            target = self.call("Target.createTarget", {"url": "about:blank"})["targetId"]
            self.session = self.call("Target.attachToTarget",
                                     {"targetId": target, "flatten": True})["sessionId"]
            for domain in ("Page", "Network", "Runtime", "Log"):
                self.call(f"{domain}.enable")
            self.call("Emulation.setDeviceMetricsOverride",
                      {"width": width_px, "height": height_px, "deviceScaleFactor": 1,
                       "mobile": False})
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------ protocol
    def _read_message(self, deadline: float) -> dict[str, Any]:
        while b"\0" not in self._buf:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError("chromium did not answer in time")
            ready, _, _ = select.select([self._recv_fd], [], [], left)
            if not ready:
                continue
            chunk = os.read(self._recv_fd, 1 << 20)
            if not chunk:
                err = self.proc.stderr.read().decode(errors="replace") if self.proc.stderr else ""
                raise RuntimeError(f"chromium closed the DevTools pipe; stderr:\n{err[-3000:]}")
            self._buf += chunk
        raw, self._buf = self._buf.split(b"\0", 1)
        msg: dict[str, Any] = json.loads(raw)
        return msg

    def call(self, method: str, params: dict[str, Any] | None = None,
             session: bool = True) -> dict[str, Any]:
        self._next_id += 1
        msg: dict[str, Any] = {"id": self._next_id, "method": method, "params": params or {}}
        if session and self.session:
            msg["sessionId"] = self.session
        data = json.dumps(msg).encode() + b"\0"
        while data:
            data = data[os.write(self._send_fd, data):]
        deadline = time.monotonic() + self.timeout_s
        while True:
            reply = self._read_message(deadline)
            if reply.get("id") == self._next_id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                result: dict[str, Any] = reply.get("result", {})
                return result
            if "method" in reply:
                self._events.append(reply)

    def _pump(self, until: float) -> None:
        while True:
            try:
                self._events.append(self._read_message(until))
            except TimeoutError:
                return

    # ------------------------------------------------------------ page use
    def load(self, path: Path, settle_s: float = 1.0) -> PageLoad:
        """Open ``path`` from disk, wait for the load event, then ``settle_s`` more."""
        url = path.resolve().as_uri()
        self._events.clear()
        self.call("Page.navigate", {"url": url})
        page = PageLoad(url=url)
        deadline = time.monotonic() + self.timeout_s
        while not any(e.get("method") == "Page.loadEventFired" for e in self._events):
            if time.monotonic() > deadline:
                break
            self._events.append(self._read_message(deadline))
        page.loaded = any(e.get("method") == "Page.loadEventFired" for e in self._events)
        self._pump(time.monotonic() + settle_s)
        url_of: dict[str, str] = {}
        for e in self._events:
            method, params = e.get("method"), e.get("params", {})
            if method == "Network.requestWillBeSent":
                page.requests.append(params["request"]["url"])
                url_of[params["requestId"]] = params["request"]["url"]
            elif method == "Network.loadingFailed":
                page.failed.append(params)
                page.failed_urls.append(url_of.get(params.get("requestId", ""), "?"))
            elif method == "Runtime.consoleAPICalled" and params.get("type") in ("error",
                                                                                 "assert"):
                page.console_errors.append(params)
            elif method == "Log.entryAdded" and params.get("entry", {}).get("level") == "error":
                page.console_errors.append(params["entry"])
            elif method == "Runtime.exceptionThrown":
                page.exceptions.append(params)
        return page

    def evaluate(self, expression: str) -> Any:
        res = self.call("Runtime.evaluate", {"expression": expression, "returnByValue": True})
        if "exceptionDetails" in res:
            raise RuntimeError(f"{expression}: {res['exceptionDetails']}")
        return res["result"].get("value")

    def screenshot(self, out: Path, full_page: bool = False) -> Path:
        params: dict[str, Any] = {"format": "png"}
        if full_page:
            size = self.call("Page.getLayoutMetrics")["cssContentSize"]
            params["captureBeyondViewport"] = True
            params["clip"] = {"x": 0, "y": 0, "width": size["width"],
                              "height": size["height"], "scale": 1}
        data = self.call("Page.captureScreenshot", params)["data"]
        out.write_bytes(base64.b64decode(data))
        return out

    def print_pdf(self) -> bytes:
        data = self.call("Page.printToPDF", {"printBackground": True})["data"]
        return base64.b64decode(data)

    def close(self) -> None:
        try:
            if self.proc.poll() is None:
                with contextlib.suppress(RuntimeError, TimeoutError, OSError):
                    self.call("Browser.close", session=False)
                try:
                    self.proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    self.proc.kill()
                    self.proc.wait(timeout=10)
        finally:
            for fd in (self._send_fd, self._recv_fd):
                with contextlib.suppress(OSError):
                    os.close(fd)
            if self.proc.stderr is not None:
                self.proc.stderr.close()
            shutil.rmtree(self.profile, ignore_errors=True)


@pytest.fixture
def chromium() -> Iterator[Chromium]:
    browser = Chromium()
    try:
        yield browser
    finally:
        browser.close()


@needs_chromium
def test_control_page_with_a_fetch_and_a_console_error_is_caught(
        chromium: Chromium, tmp_path: Path) -> None:
    """The negative control: the checks used on report.html do see fetches and errors."""
    page_path = tmp_path / "bad.html"
    page_path.write_text(
        "<!DOCTYPE html><html><head><meta charset='utf-8'><title>bad</title></head><body>"
        "<img src='http://192.0.2.1/pixel.png' alt='remote'>"
        "<script>console.error('deliberate console error');</script>"
        "<script>throw new Error('deliberate exception');</script>"
        "</body></html>")
    page = chromium.load(page_path, settle_s=2.0)
    assert page.loaded
    assert "http://192.0.2.1/pixel.png" in page.foreign_requests
    assert "http://192.0.2.1/pixel.png" in page.failed_urls, page.failed
    texts = json.dumps(page.console_errors)
    assert "deliberate console error" in texts
    assert any("deliberate exception" in json.dumps(e) for e in page.exceptions)


@needs_chromium
def test_control_clean_page_reports_nothing(chromium: Chromium, tmp_path: Path) -> None:
    """The positive control: an inline-only page loads with no request, failure or error."""
    page_path = tmp_path / "good.html"
    page_path.write_text(
        "<!DOCTYPE html><html><head><meta charset='utf-8'><title>good</title>"
        "<style>p{color:#123}</style></head><body><p id='x'>inline only</p>"
        "<svg width='10' height='10'><rect width='10' height='10'/></svg></body></html>")
    page = chromium.load(page_path)
    assert page.loaded
    assert page.foreign_requests == []
    assert page.failed == [] and page.console_errors == [] and page.exceptions == []
    assert chromium.evaluate("document.getElementById('x').textContent") == "inline only"
    shot = chromium.screenshot(tmp_path / "good.png")
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@needs_chromium
def test_report_of_a_record_built_run_renders_cleanly(chromium: Chromium,
                                                      tmp_path: Path) -> None:
    from test_report_html import write_synthetic_mcap

    from hil.report import write_reports

    mcap = write_synthetic_mcap(tmp_path / "run.mcap", over_cap=True,
                                command="hil-controller --fault over-cap")
    write_reports(mcap, tmp_path / "out")
    page = chromium.load(tmp_path / "out" / "report.html")
    assert page.loaded
    assert page.foreign_requests == [] and page.failed == []
    assert page.console_errors == [] and page.exceptions == []
    assert chromium.evaluate("document.getElementById('verdict').textContent").startswith("FAIL")
    assert chromium.evaluate("document.querySelectorAll('figure svg').length") == 6
    shot = chromium.screenshot(tmp_path / "report.png")
    assert shot.stat().st_size > 20_000
