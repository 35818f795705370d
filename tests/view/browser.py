"""Headless Debian chromium driven over the DevTools protocol (websockets, which viser already needs): open a
page, evaluate JavaScript, take screenshots, collect console errors and uncaught exceptions.

Software WebGL (swiftshader) as design.md section 8 says. The chromium binary must exist: scripts/_venv.sh
installs it when missing, so a missing browser is a failure here, not a skip.
"""

from __future__ import annotations

import base64
import contextlib
import io
import json
import os
import shutil
import subprocess
import tempfile
import time
import urllib.request

from websockets.sync.client import connect

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"


def _read(path: str) -> str:
    try:
        with open(path) as f:
            return f.read()
    except OSError:
        return ""


class Browser:
    def __init__(self, width: int = 960, height: int = 640) -> None:
        assert os.path.exists(CHROMIUM), "chromium is missing: scripts/_venv.sh installs it (apt-get install chromium)"
        self._dir = tempfile.mkdtemp(prefix="am-chromium-")
        self.proc = subprocess.Popen(
            [CHROMIUM, "--headless", "--no-sandbox", "--use-gl=angle", "--use-angle=swiftshader",
             "--enable-unsafe-swiftshader", "--disable-gpu-sandbox", "--disable-background-timer-throttling",
             "--disable-renderer-backgrounding", "--disable-backgrounding-occluded-windows", "--no-first-run",
             "--no-default-browser-check",
             f"--window-size={width},{height}", "--remote-debugging-port=0", f"--user-data-dir={self._dir}",
             "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
        )
        port_file = os.path.join(self._dir, "DevToolsActivePort")
        deadline = time.monotonic() + 30
        while not _read(port_file).strip():
            assert self.proc.poll() is None, "chromium exited at start"
            assert time.monotonic() < deadline, "chromium did not open its DevTools port"
            time.sleep(0.1)
        port = int(_read(port_file).split()[0])
        deadline = time.monotonic() + 10
        while True:
            try:
                targets = json.loads(urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=5).read())
                page = next(t for t in targets if t.get("type") == "page")
                break
            except (OSError, StopIteration):
                assert time.monotonic() < deadline, "no page target in chromium"
                time.sleep(0.1)
        self.ws = connect(page["webSocketDebuggerUrl"], max_size=64 << 20, open_timeout=10)
        self._id = 0
        self.errors: list[str] = []
        self.console: list[str] = []
        for m in ("Runtime.enable", "Log.enable", "Page.enable"):
            self.call(m)
        self.call("Emulation.setDeviceMetricsOverride", width=width, height=height, deviceScaleFactor=1, mobile=False)
        # a page that is not focused gets no animation frames in headless chromium: the view would not redraw
        self.call("Emulation.setFocusEmulationEnabled", enabled=True)
        self.call("Page.bringToFront")

    def _note(self, ev: dict) -> None:
        m, p = ev.get("method"), ev.get("params", {})
        if m == "Runtime.consoleAPICalled":
            text = " ".join(str(a.get("value", a.get("description", ""))) for a in p.get("args", []))
            self.console.append(f"{p.get('type')}: {text}")
            if p.get("type") in ("error", "assert"):
                self.errors.append(f"console.{p.get('type')}: {text}")
        elif m == "Runtime.exceptionThrown":
            d = p.get("exceptionDetails", {})
            self.errors.append(f"exception: {d.get('text')} {d.get('exception', {}).get('description', '')}")
        elif m == "Log.entryAdded" and p.get("entry", {}).get("level") == "error":
            e = p["entry"]
            self.errors.append(f"log: {e.get('source')}: {e.get('text')} {e.get('url', '')}")

    def call(self, method: str, timeout_s: float = 30.0, **params) -> dict:
        self._id += 1
        mid = self._id
        self.ws.send(json.dumps({"id": mid, "method": method, "params": params}))
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            assert left > 0, f"no answer to {method}"
            msg = json.loads(self.ws.recv(timeout=left))
            if msg.get("id") == mid:
                assert "error" not in msg, (method, msg["error"])
                return msg.get("result", {})
            self._note(msg)

    def pump(self, seconds: float) -> None:
        """Let the page run for `seconds`, collecting its events."""
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            try:
                self._note(json.loads(self.ws.recv(timeout=left)))
            except TimeoutError:
                break

    def goto(self, url: str) -> None:
        self.call("Page.navigate", url=url)

    def eval(self, js: str):
        r = self.call("Runtime.evaluate", expression=js, returnByValue=True)
        return r.get("result", {}).get("value")

    def wait_for(self, js: str, timeout_s: float = 60.0):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            v = self.eval(js)
            if v:
                return v
            self.pump(0.2)
        raise AssertionError(f"timed out waiting for {js}")

    def screenshot(self, path: str | os.PathLike | None = None):
        """PNG of the page; returns it as an (h, w, 3) uint8 array (matplotlib reads the PNG)."""
        data = base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])
        if path is not None:
            with open(path, "wb") as f:
                f.write(data)
        import matplotlib.image as mpimg  # noqa: PLC0415

        img = mpimg.imread(io.BytesIO(data), format="png")
        return (img[..., :3] * 255).astype("uint8")

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.ws.close()
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
        shutil.rmtree(self._dir, ignore_errors=True)
