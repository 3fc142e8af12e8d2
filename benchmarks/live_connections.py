"""`softtip live` under idle connections: does the token holder get `GET /state` within 1 s? (issue 27, item 3)

One ``softtip live --no-browser --port 0`` runs with its descriptor limit lowered to ``--nofile`` (1024, a
common default of ``ulimit -n``), as the attack had it. Then ``--connections`` TCP connections to its port
are opened and held, sending nothing (no token needed for that); while they are held, ``GET /state`` with
the token is timed ``--probes`` times (each with a 10 s timeout), and the process's stderr is counted for
"Too many open files" and tracebacks. Everything goes to 127.0.0.1 only, and every loop is bounded in count
and time; the connections are closed and the process is ended at the end.

    python benchmarks/live_connections.py [--connections 1100] [--nofile 1024] [--probes 10]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.request


def start(nofile: int):
    """The live process with RLIMIT_NOFILE = nofile; returns (proc, port, token, stderr lines)."""
    def limit():
        resource.setrlimit(resource.RLIMIT_NOFILE, (nofile, nofile))

    proc = subprocess.Popen([sys.executable, "-m", "softtip_pin", "live", "--no-browser", "--port", "0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=limit,
                            env=dict(os.environ, PYTHONUNBUFFERED="1"))
    url = proc.stdout.readline().strip()
    m = re.fullmatch(r"http://127\.0\.0\.1:(\d+)/\?token=([A-Za-z0-9_-]+)", url)
    if not m:
        proc.kill()
        raise SystemExit(f"no URL: {url!r} {proc.stderr.read()}")
    lines: list[str] = []

    def drain():  # a reader, so a flood of tracebacks never blocks the server on a full pipe
        for line in proc.stderr:
            lines.append(line)

    threading.Thread(target=drain, daemon=True).start()
    return proc, int(m.group(1)), m.group(2), lines


def hold(port: int, n: int, deadline: float) -> tuple[list[socket.socket], int]:
    """Open up to n idle connections to 127.0.0.1:port before the deadline; returns them and the failures."""
    socks, failed = [], 0
    for _ in range(n):
        if time.monotonic() > deadline:
            break
        s = socket.socket()
        s.settimeout(5.0)
        try:
            s.connect(("127.0.0.1", port))
            socks.append(s)
        except OSError:
            failed += 1
            s.close()
    return socks, failed


def probe(port: int, token: str) -> float | None:
    t0 = time.perf_counter()
    try:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/state?token={token}", timeout=10) as r:
            json.load(r)
        return time.perf_counter() - t0
    except OSError:
        return None


def closed_by_server(socks: list[socket.socket]) -> int:
    """How many of the held connections the server has closed (end of file or a reset)."""
    n = 0
    for s in socks:
        s.setblocking(False)
        try:
            if s.recv(1) == b"":
                n += 1
        except BlockingIOError:
            pass
        except OSError:
            n += 1
    return n


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--connections", type=int, default=1100)
    ap.add_argument("--nofile", type=int, default=1024, help="the live process's RLIMIT_NOFILE")
    ap.add_argument("--probes", type=int, default=10)
    a = ap.parse_args()
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if soft < a.connections + 64:  # this process holds them all
        resource.setrlimit(resource.RLIMIT_NOFILE, (min(hard, a.connections + 256), hard))
    proc, port, token, lines = start(a.nofile)
    socks: list[socket.socket] = []
    try:
        print(f"load average {os.getloadavg()[0]:.1f}; the live process's RLIMIT_NOFILE {a.nofile}", flush=True)
        base = probe(port, token)
        print(f"GET /state before: {base * 1000:.1f} ms" if base else "GET /state before: no answer", flush=True)
        t0 = time.monotonic()
        socks, failed = hold(port, a.connections, t0 + 120.0)
        print(f"{len(socks)} idle connections held ({failed} failed to connect) in {time.monotonic() - t0:.1f} s",
              flush=True)
        n0 = len(lines)
        times = [probe(port, token) for _ in range(a.probes)]
        time.sleep(1.0)
        err = lines[n0:]
        ok = [t for t in times if t is not None]
        print(f"GET /state with the token under them: {len(ok)}/{len(times)} answered; "
              + (f"median {sorted(ok)[len(ok) // 2] * 1000:.1f} ms, max {max(ok) * 1000:.1f} ms" if ok else ""))
        print(f"closed by the server: {closed_by_server(socks)} of {len(socks)}")
        allerr = "".join(lines)
        print(f"stderr: {allerr.count('Too many open files')} 'Too many open files', "
              f"{allerr.count('Traceback')} tracebacks, {len(lines)} lines ({len(err)} during the probes)")
        for line in lines[-3:]:
            print("  stderr: " + line.rstrip()[:160])
        return 0 if ok and len(ok) == len(times) and max(ok) < 1.0 else 1
    finally:
        for s in socks:
            s.close()
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


if __name__ == "__main__":
    raise SystemExit(main())
