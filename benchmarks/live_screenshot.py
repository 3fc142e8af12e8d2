"""The screenshot of ``softtip live`` in docs/figures/live.png: the page in Debian's headless Chromium.

It starts ``softtip live --no-browser --port 0``, loads the page (tests/cdp.py), lets the paper scenario
settle, moves the normal set-point slider to 1.5 N through the DOM, tilts the surface by 0.1 rad after
3 s more, and takes the screenshot 3 s later, so the strip charts show both steps.

    python benchmarks/live_screenshot.py [--out docs/figures/live.png] [--robot arm3]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import urllib.request
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from cdp import Chrome  # noqa: E402

W, H = 1400, 860

SLIDE = """(() => {
    const el = document.getElementById('ctl-%(name)s');
    const f = JSON.parse(document.getElementById('softtip-config').textContent).schema
        .find((x) => x.name === '%(name)s');
    el.value = Math.round(1000 * (%(value)s - f.low) / (f.high - f.low));
    el.dispatchEvent(new Event('input', {bubbles: true}));
    el.dispatchEvent(new Event('change', {bubbles: true}));
    return document.getElementById('val-%(name)s').textContent; })()"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="docs/figures/live.png")
    ap.add_argument("--robot", default="arm3")
    args = ap.parse_args()
    proc = subprocess.Popen([sys.executable, "-m", "softtip_pin", "live", "--no-browser", "--port", "0",
                             "--robot", args.robot], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                            env=dict(os.environ, PYTHONUNBUFFERED="1"))
    try:
        url = proc.stdout.readline().strip()
        m = re.fullmatch(r"http://127\.0\.0\.1:(\d+)/\?token=([A-Za-z0-9_-]+)", url)
        if not m:
            raise SystemExit("softtip live printed no URL")
        with Chrome(W, H) as c:
            c.send("Emulation.setDeviceMetricsOverride", width=W, height=H, deviceScaleFactor=1, mobile=False)
            c.navigate(url)
            c.wait_for("window.softtip && window.softtip.frames > 20", 60)
            c.pump(2.0)
            print("f_n_des slider:", c.evaluate(SLIDE % {"name": "f_n_des", "value": 1.5}))
            c.pump(3.0)
            print("surface_tilt slider:", c.evaluate(SLIDE % {"name": "surface_tilt", "value": 0.1}))
            c.pump(3.0)
            c.screenshot(args.out)
            with urllib.request.urlopen(f"http://127.0.0.1:{m.group(1)}/state?token={m.group(2)}", timeout=10) as r:
                st = json.load(r)
            print(f"t = {st['t']:.2f} s, N = {st['f_n']:.3f} N (set-point {st['f_n_des_set']}), "
                  f"real time {st['realtime_factor']:.3f}; wrote {args.out}")
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


if __name__ == "__main__":
    main()
