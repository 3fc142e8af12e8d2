"""The step timing of ``softtip live``: how late each simulated step is behind the wall clock, with and
without a client streaming the scene, on the shipped arm and on UR5 (issue 19: p99 < 5 ms at 30 fps).

For each robot one ``softtip live --no-browser --port 0 --fps 30`` runs; side by side in that process:
first nobody watches for ``--seconds`` (the baseline), then one websocket client (in this process, reading
every message as a browser would) streams the scene for ``--seconds``. At the end of each phase
``GET /state?window=S`` gives the lag percentiles of every step of the phase (softtip_pin/sim/realtime.py:
the lag of a step is the wall time its state came into being minus the wall time it stands for). The
machine's load average, the live process's CPU share and a probe are printed with them: the probe is a
process beside it that paces 1 ms steps that cost nothing, as realtime.py does, and measures their lag the
same way; it is the lag this machine allows any paced thread at that moment, and the live session's lag
above it is the session's own.

    python benchmarks/live_jitter.py [--seconds 20] [--robots arm3 ur5]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
import urllib.request


def _state(base: str, token: str, window: float) -> dict:
    with urllib.request.urlopen(f"{base}/state?token={token}&window={window}", timeout=10) as r:
        return json.load(r)


def _cpu_seconds(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class Client(threading.Thread):
    """A websocket client that reads every frame (a browser tab that keeps up)."""

    def __init__(self, port: int, token: str) -> None:
        super().__init__(daemon=True)
        self.url = f"ws://127.0.0.1:{port}/ws?token={token}"
        self.frames = 0
        self.bytes = 0
        self.stop = False

    def run(self) -> None:
        from tornado.websocket import websocket_connect

        async def read():
            conn = await websocket_connect(self.url, max_message_size=1 << 28)
            while not self.stop:
                msg = await conn.read_message()
                if msg is None:
                    break
                self.bytes += len(msg)
                if isinstance(msg, bytes):
                    self.frames += 1
            conn.close()

        asyncio.run(read())


PROBE = """
import math, sys, threading, time
import numpy as np
dt, seconds = 1e-3, float(sys.argv[1])
stop, clock = threading.Event(), time.perf_counter
w_a = clock()
t, lags = 0.0, []
while clock() < w_a + seconds:  # realtime.py's pacing of 1 ms steps, with steps that cost nothing
    woke = clock()
    n = int(math.floor((woke - w_a - t) / dt + 1e-9))
    end = clock()
    lags.extend(end - (w_a + t + dt * np.arange(1, n + 1)))
    t += n * dt
    wait = w_a + t + dt - clock()
    if wait > 0:
        stop.wait(wait)
lags = np.array(lags) * 1e3
p50, p99 = np.percentile(lags, [50, 99])
print(f"{p50:.3f} {p99:.3f} {lags.max():.3f}")
"""


def probe(seconds: float) -> subprocess.Popen:
    """The machine's own timing, side by side: a process that paces 1 ms steps that cost nothing, as
    realtime.py does, and measures their lag the same way (what this machine allows any paced thread)."""
    return subprocess.Popen([sys.executable, "-c", PROBE, str(seconds)], stdout=subprocess.PIPE, text=True)


def measure(robot: str, seconds: float, fps: float) -> list[dict]:
    proc = subprocess.Popen([sys.executable, "-m", "softtip_pin", "live", "--no-browser", "--port", "0", "--robot",
                             robot, "--fps", str(fps)], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                            env=dict(os.environ, PYTHONUNBUFFERED="1"))
    rows = []
    try:
        url = proc.stdout.readline().strip()
        m = re.fullmatch(r"http://127\.0\.0\.1:(\d+)/\?token=([A-Za-z0-9_-]+)", url)
        if not m:
            raise SystemExit(f"softtip live printed no URL for {robot}")
        port, token = int(m.group(1)), m.group(2)
        base = f"http://127.0.0.1:{port}"
        time.sleep(3.0)  # warm up
        for streaming in (False, True):
            client = None
            if streaming:
                client = Client(port, token)
                client.start()
                time.sleep(1.0)  # the scene's first message
            f0 = client.frames if client else 0
            cpu0, w0, load0 = _cpu_seconds(proc.pid), time.perf_counter(), os.getloadavg()[0]
            pr = probe(seconds)
            time.sleep(seconds)
            wall = time.perf_counter() - w0
            probe_p50, probe_p99, probe_max = (float(x) for x in pr.communicate(timeout=30)[0].split())
            cpu = (_cpu_seconds(proc.pid) - cpu0) / wall
            st = _state(base, token, seconds)
            tm = st["timing"]
            rows.append({"robot": robot, "streaming": streaming, "fps": (client.frames - f0) / wall if client else 0.0,
                         "steps": tm["steps"], "p50": tm["lag_p50_ms"], "p99": tm["lag_p99_ms"],
                         "max": tm["lag_max_ms"], "overruns": tm["overruns"], "rtf": st["realtime_factor"],
                         "dropped": st["server"]["frames_dropped"], "cpu": cpu, "probe_p99": probe_p99,
                         "probe_max": probe_max,
                         "load": 0.5 * (load0 + os.getloadavg()[0])})
            if client:
                client.stop = True
        proc.send_signal(signal.SIGTERM)
        proc.wait(20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="wall seconds of each phase (default 20)")
    ap.add_argument("--robots", nargs="+", default=["arm3", "ur5"])
    ap.add_argument("--fps", type=float, default=30.0)
    args = ap.parse_args()
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} at the start; "
          f"{args.seconds:g} s a phase, {args.fps:g} fps", flush=True)
    rows = []
    for robot in args.robots:
        rows += measure(robot, args.seconds, args.fps)
    head = ("robot", "streaming", "frames/s", "steps", "lag p50 [ms]", "p99 [ms]", "max [ms]", "overruns",
            "real time", "CPU", "load avg", "probe p99 / max [ms]")
    print(" | ".join(head))
    for r in rows:
        print(" | ".join([r["robot"], "yes" if r["streaming"] else "no", f"{r['fps']:.1f}", str(r["steps"]),
                          f"{r['p50']:.2f}", f"{r['p99']:.2f}", f"{r['max']:.1f}", str(r["overruns"]),
                          f"{r['rtf']:.3f}", f"{100 * r['cpu']:.0f} %", f"{r['load']:.2f}",
                          f"{r['probe_p99']:.2f} / {r['probe_max']:.1f}"]))
    for r in rows:
        if r["streaming"]:
            print(f"{r['robot']}: p99 lag while streaming at {args.fps:g} fps: {r['p99']:.2f} ms (target < 5 ms): "
                  f"{'met' if r['p99'] < 5.0 else 'NOT met'}; an idle pacer beside it: {r['probe_p99']:.2f} ms")


if __name__ == "__main__":
    main()
