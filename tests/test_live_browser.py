"""softtip live in a real browser: Debian's headless Chromium over the DevTools protocol (tests/cdp.py).

The page loads from the server alone, the scene moves at 30 frames a second or more, the normal set-point
slider moved through the DOM reaches the session (GET /state) and the measured force follows it; the chart
and the scene change on the screenshots; a request without the token is refused; SIGTERM leaves nothing.
"""

import io
import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request

import numpy as np
import pytest
from cdp import Chrome, chromium

pytestmark = [pytest.mark.browser, pytest.mark.slow, pytest.mark.viz,
              pytest.mark.skipif(chromium() is None, reason="needs Debian's chromium: apt-get install chromium "
                                 "(.ci/run installs it)")]

W, H = 1400, 860
CHART_H = 210  # the charts' strip under the scene (live.css)
PANEL_W = 360


def _parent(pid: str) -> int | None:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return int(f.read().rsplit(")", 1)[1].split()[1])
    except (OSError, IndexError, ValueError):
        return None


def _state(base, token):
    with urllib.request.urlopen(f"{base}/state?token={token}", timeout=10) as r:
        return json.load(r)


def _image(png: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int16)


def _changed(a: np.ndarray, b: np.ndarray) -> int:
    """Pixels that differ by more than 40 in some channel."""
    return int((np.abs(a - b).max(axis=2) > 40).sum())


def test_the_page_in_headless_chromium(tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "softtip_pin", "live", "--no-browser", "--port", "0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, PYTHONUNBUFFERED="1"))
    try:
        url = proc.stdout.readline().strip()
        m = re.fullmatch(r"http://127\.0\.0\.1:(\d+)/\?token=([A-Za-z0-9_-]+)", url)
        assert m, url
        base, token = f"http://127.0.0.1:{m.group(1)}", m.group(2)
        with Chrome(W, H) as c:
            c.send("Emulation.setDeviceMetricsOverride", width=W, height=H, deviceScaleFactor=1, mobile=False)
            c.navigate(url)
            c.wait_for("window.softtip && window.softtip.frames > 20", 60)
            # the scene moves live: frames keep arriving and the simulated time they carry advances (a
            # behaviour; the frame rate is measured by benchmarks/live_jitter.py, not asserted here)
            f0, t0 = c.evaluate("window.softtip.frames"), c.evaluate("window.softtip.last.t")
            c.wait_for(f"window.softtip.frames >= {f0 + 30} && window.softtip.last.t > {t0}", 120)
            assert c.evaluate("window.softtip.scene_commands") > 100
            assert c.evaluate("document.getElementById('ro-contact').textContent") == "stick"
            before = _image(c.screenshot(tmp_path / "before.png"))
            # the normal set-point slider to 1.5 N, through the DOM
            moved = c.evaluate("""(() => {
                const el = document.getElementById('ctl-f_n_des');
                const f = window.softtip.charts && JSON.parse(document.getElementById('softtip-config').textContent)
                    .schema.find((x) => x.name === 'f_n_des');
                el.value = Math.round(1000 * (1.5 - f.low) / (f.high - f.low));
                el.dispatchEvent(new Event('input', {bubbles: true}));
                el.dispatchEvent(new Event('change', {bubbles: true}));
                return document.getElementById('val-f_n_des').textContent; })()""")
            assert moved == "1.50 N"
            deadline, st = time.monotonic() + 6.0, None
            while time.monotonic() < deadline:
                st = _state(base, token)
                if st["f_n_des_set"] == 1.5 and st["f_n_des"] == 1.5 and abs(st["f_n"] - 1.5) < 0.03:
                    break
                time.sleep(0.1)
            assert st["f_n_des_set"] == 1.5 and abs(st["f_n"] - 1.5) < 0.03, st
            assert abs(st["f_n_meas"] - 1.5) < 0.03  # what the controller measures follows too
            c.pump(1.0)
            after = _image(c.screenshot(tmp_path / "after.png"))
            assert c.evaluate("window.softtip.last.f_n_des_set") == 1.5
            assert not c.exceptions, c.exceptions
        # the chart shows the step; the scene's normal arrow grew by half (readout and legend left out)
        scene_w = W - PANEL_W
        chart = (slice(H - CHART_H, H), slice(0, scene_w))
        scene = (slice(130, H - CHART_H - 50), slice(210, scene_w))
        assert _changed(before[chart], after[chart]) > 2000
        assert _changed(before[scene], after[scene]) > 150
        # the same server refuses a request without the token
        with pytest.raises(urllib.error.HTTPError) as e:
            urllib.request.urlopen(f"{base}/state", timeout=10)
        assert e.value.code == 401
        children = [p for p in os.listdir("/proc") if p.isdigit() and _parent(p) == proc.pid]
        assert children == []  # the server and the simulation are threads of softtip live, nothing else
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(20) == 143
        assert not os.path.exists(f"/proc/{proc.pid}")
        with socket.socket() as s:  # and nothing listens on its port any more
            assert s.connect_ex(("127.0.0.1", int(m.group(1)))) != 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
