"""Headless Chromium driven by the Chrome DevTools protocol (Debian's ``chromium``; no browser download).

A small synchronous client over tornado's websocket (already installed with meshcat): load a page,
evaluate JavaScript, take screenshots, read the console. Used by tests/test_live_browser.py and
benchmarks/live_screenshot.py. Chromium runs with a fresh profile, makes no outside connections
(background networking, updates and sync off) and renders WebGL with SwiftShader (ECOSYSTEM.md).
"""

from __future__ import annotations

import asyncio
import base64
import json
import shutil
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path

__all__ = ["Chrome", "chromium"]


def chromium() -> str | None:
    """Debian's chromium on PATH, or None."""
    return shutil.which("chromium") or shutil.which("chromium-browser")


class Chrome:
    """One headless Chromium with one page; ``with Chrome() as c: c.navigate(url)``."""

    def __init__(self, width: int = 1280, height: int = 760, exe: str | None = None, timeout: float = 60.0) -> None:
        from tornado.websocket import websocket_connect

        exe = exe or chromium()
        if exe is None:
            raise RuntimeError("needs Debian's chromium: apt-get install chromium")
        self.profile = Path(tempfile.mkdtemp(prefix="softtip-chrome-"))
        args = [exe, "--headless", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                "--hide-scrollbars", f"--window-size={width},{height}", "--remote-debugging-port=0",
                f"--user-data-dir={self.profile}", "--disable-background-networking", "--disable-component-update",
                "--no-first-run", "--disable-sync", "--disable-default-apps", "--mute-audio",
                "--disable-features=Translate,MediaRouter,OptimizationHints", "about:blank"]
        self.proc = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.DEVNULL)
        self.console: list[str] = []
        self.exceptions: list[str] = []
        self._id = 0
        try:
            port_file = self.profile / "DevToolsActivePort"
            deadline = time.monotonic() + timeout
            while not port_file.is_file() or not port_file.read_text().strip():
                if time.monotonic() > deadline or self.proc.poll() is not None:
                    raise RuntimeError("chromium did not start its DevTools endpoint")
                time.sleep(0.1)
            port = int(port_file.read_text().split()[0])
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as r:
                pages = [t for t in json.load(r) if t.get("type") == "page"]
            self.loop = asyncio.new_event_loop()

            async def connect():
                return await websocket_connect(pages[0]["webSocketDebuggerUrl"], max_message_size=1 << 28)

            self.ws = self.loop.run_until_complete(connect())
            for domain in ("Page", "Runtime"):
                self.send(f"{domain}.enable")
        except BaseException:
            self.close()
            raise

    # --- the protocol -------------------------------------------------------------------------------
    def _event(self, msg: dict) -> None:
        method = msg.get("method")
        if method == "Runtime.consoleAPICalled":
            args = msg["params"].get("args", [])
            self.console.append(" ".join(str(a.get("value", a.get("description", ""))) for a in args))
        elif method == "Runtime.exceptionThrown":
            d = msg["params"]["exceptionDetails"]
            self.exceptions.append(d.get("exception", {}).get("description") or d.get("text", ""))

    def send(self, method: str, timeout: float = 60.0, **params):
        """One command; returns its result (raises on a protocol error)."""
        self._id += 1
        mid = self._id
        self.ws.write_message(json.dumps({"id": mid, "method": method, "params": params}))

        async def reply():
            while True:
                raw = await self.ws.read_message()
                if raw is None:
                    raise RuntimeError("chromium closed the DevTools connection")
                msg = json.loads(raw)
                if msg.get("id") == mid:
                    return msg
                self._event(msg)

        msg = self.loop.run_until_complete(asyncio.wait_for(reply(), timeout))
        if "error" in msg:
            raise RuntimeError(f"{method}: {msg['error']}")
        return msg.get("result", {})

    def pump(self, seconds: float) -> None:
        """Let time pass while collecting console messages and exceptions."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.evaluate("0")
            time.sleep(min(0.1, max(0.0, end - time.monotonic())))

    def navigate(self, url: str, wait: float = 30.0) -> None:
        """Load ``url`` and wait for its load event."""
        self.send("Page.navigate", url=url)
        deadline = time.monotonic() + wait
        while self.evaluate("document.readyState") != "complete":
            if time.monotonic() > deadline:
                raise RuntimeError(f"{url} did not load within {wait:g} s")
            time.sleep(0.1)

    def evaluate(self, expression: str):
        """The value of a JavaScript expression (awaited when it is a promise)."""
        r = self.send("Runtime.evaluate", expression=expression, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in r:
            raise RuntimeError(f"{expression[:80]}: {r['exceptionDetails'].get('text')} "
                               f"{r['exceptionDetails'].get('exception', {}).get('description', '')}")
        return r.get("result", {}).get("value")

    def wait_for(self, expression: str, timeout: float = 30.0, poll: float = 0.1):
        """Poll until the expression is truthy; returns its value."""
        deadline = time.monotonic() + timeout
        while True:
            value = self.evaluate(expression)
            if value:
                return value
            if time.monotonic() > deadline:
                raise TimeoutError(f"not true within {timeout:g} s: {expression}")
            time.sleep(poll)

    def screenshot(self, path: str | Path | None = None) -> bytes:
        """A PNG of the page (written to ``path`` when given)."""
        png = base64.b64decode(self.send("Page.captureScreenshot", format="png")["data"])
        if path is not None:
            Path(path).write_bytes(png)
        return png

    # --- lifetime -------------------------------------------------------------------------------------
    def close(self) -> None:
        """End chromium (terminate, then kill) and remove its profile."""
        ws = getattr(self, "ws", None)
        if ws is not None:
            ws.close()
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        loop = getattr(self, "loop", None)
        if loop is not None:
            loop.close()
        shutil.rmtree(self.profile, ignore_errors=True)

    def __enter__(self) -> Chrome:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
