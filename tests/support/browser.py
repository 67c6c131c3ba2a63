"""A real headless Chromium, driven over the DevTools protocol: open a page, run a script in it
and wait for the script's promise, take a screenshot.

Chromium prints its DevTools websocket address on stderr when it is ready; the page's own
websocket is then listed on that port's /json/list. Everything waits on what Chromium reports,
never on a fixed sleep (READY_S is a safety net for a broken install, not a speed limit).
"""

from __future__ import annotations

import base64
import itertools
import json
import queue
import re
import shutil
import subprocess
import tempfile
import threading
import urllib.request
from pathlib import Path
from typing import Any

import websocket

from tests.support.live import clean_env

NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
READY_S = 120.0


class BrowserError(RuntimeError):
    pass


def find_chromium() -> str | None:
    for name in NAMES:
        path = shutil.which(name)
        if path:
            return path
    return None


class Chromium:
    """One headless Chromium showing one page (a file:// URL)."""

    def __init__(self, executable: str, url: str, width: int = 1400, height: int = 1100) -> None:
        self._profile = tempfile.mkdtemp(prefix="gazelink-chromium-")
        self._proc = subprocess.Popen(
            [executable, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
             "--no-default-browser-check", "--disable-extensions", "--mute-audio",
             # a page opened from a file may read its own folder's videos into a canvas
             "--allow-file-access-from-files",
             "--autoplay-policy=no-user-gesture-required", "--remote-debugging-port=0",
             f"--user-data-dir={self._profile}", f"--window-size={width},{height}", "about:blank"],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=clean_env())
        self._lines: queue.Queue[str | None] = queue.Queue()
        threading.Thread(target=self._read_stderr, daemon=True).start()
        self.log: list[str] = []
        port = self._devtools_port()
        self._ws = websocket.create_connection(self._page_websocket(port), timeout=READY_S,
                                               suppress_origin=True)
        self._ids = itertools.count(1)
        self._width = width
        self._open(url)

    def _read_stderr(self) -> None:
        assert self._proc.stderr is not None
        for line in self._proc.stderr:
            self._lines.put(line)
        self._lines.put(None)

    def _devtools_port(self) -> int:
        while True:
            try:
                line = self._lines.get(timeout=READY_S)
            except queue.Empty:
                raise BrowserError("Chromium never said where its DevTools listen") from None
            if line is None:
                raise BrowserError("Chromium exited before it was ready:\n" + "".join(self.log))
            self.log.append(line)
            m = re.search(r"DevTools listening on ws://[^:]+:(\d+)/", line)
            if m:
                return int(m.group(1))

    @staticmethod
    def _page_websocket(port: int) -> str:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=READY_S) as r:
            targets = json.load(r)
        pages = [t for t in targets if t.get("type") == "page"]
        if not pages:
            raise BrowserError(f"no page among Chromium's targets: {targets}")
        return pages[0]["webSocketDebuggerUrl"]

    def _open(self, url: str) -> None:
        """Navigate to `url` and return once its load event has fired."""
        self.call("Page.enable")
        msg_id = next(self._ids)
        self._ws.send(json.dumps({"id": msg_id, "method": "Page.navigate", "params": {"url": url}}))
        navigated = loaded = False
        while not (navigated and loaded):
            msg = json.loads(self._ws.recv())
            if msg.get("id") == msg_id:
                if "error" in msg or msg["result"].get("errorText"):
                    raise BrowserError(f"cannot open {url}: {msg.get('error') or msg['result']['errorText']}")
                navigated = True
            loaded |= navigated and msg.get("method") == "Page.loadEventFired"

    def call(self, method: str, **params: Any) -> dict[str, Any]:
        """Send one DevTools command and return its result (events on the way are skipped)."""
        msg_id = next(self._ids)
        self._ws.send(json.dumps({"id": msg_id, "method": method, "params": params}))
        while True:
            reply = json.loads(self._ws.recv())
            if reply.get("id") == msg_id:
                if "error" in reply:
                    raise BrowserError(f"{method}: {reply['error']}")
                return reply["result"]

    def evaluate(self, expression: str) -> Any:
        """The value of a script (a promise is awaited), as JSON; a thrown error raises."""
        result = self.call("Runtime.evaluate", expression=expression, awaitPromise=True, returnByValue=True)
        if "exceptionDetails" in result:
            details = result["exceptionDetails"]
            raise BrowserError(details.get("exception", {}).get("description") or details.get("text"))
        return result["result"].get("value")

    def screenshot(self, path: Path) -> Path:
        """The whole page as a PNG: the viewport is stretched to the page's height first."""
        size = self.call("Page.getLayoutMetrics")["cssContentSize"]
        self.call("Emulation.setDeviceMetricsOverride", width=self._width, height=int(size["height"]) + 1,
                  deviceScaleFactor=1, mobile=False)
        data = self.call("Page.captureScreenshot", format="png")["data"]
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(base64.b64decode(data))
        return path

    def close(self) -> None:
        try:
            self._ws.close()
        finally:
            self._proc.terminate()
            try:
                self._proc.wait(timeout=READY_S)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
            shutil.rmtree(self._profile, ignore_errors=True)

    def __enter__(self) -> Chromium:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
