"""SIGTERM at random moments of ``softtip live``'s start-up: is every one honoured within 1 s? (issue 27, item 2)

Each trial starts ``softtip live --no-browser --port 0``, sends SIGTERM after a delay drawn uniformly from
``[0, --window]`` seconds (seeded: the same delays every run), and waits ``--grace`` seconds for the process
to end. A trial is *honoured* when it ends within the grace with exit 143 or killed by SIGTERM (the
default handler, before Python reached softtip's code: a shell shows that as 143 too); it is *lost* when
it is still running (it is then killed). Printed per trial: the delay, whether the URL had been printed,
the exit status and how long the process took to end after the signal.

With ``--from preparing`` the delays count from the moment softtip prints "preparing..." (its code is
running, its handlers are in: the phases the fix is about, the imports of trimesh, the kernel, the preview,
the server's start), instead of from the process's start (on a loaded machine most of the first 3 s are
the interpreter's start and ``import softtip_pin``, where the default handler acts).

    python benchmarks/live_sigterm.py [--trials 20] [--window 3] [--grace 1] [--seed 27] [--from preparing]
"""

from __future__ import annotations

import argparse
import os
import random
import selectors
import signal
import subprocess
import sys
import threading
import time


def trial(delay: float, grace: float, start: str = "start") -> dict:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "softtip_pin", "live", "--no-browser", "--port", "0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE if start == "preparing" else
                            subprocess.DEVNULL, env=env)
    if start == "preparing":
        for line in proc.stderr:
            if b"preparing" in line:
                break
        threading.Thread(target=lambda: proc.stderr.read(), daemon=True).start()  # never a full pipe
    os.set_blocking(proc.stdout.fileno(), False)
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    out = b""
    t0 = time.monotonic()
    while (left := t0 + delay - time.monotonic()) > 0:
        for _ in sel.select(left):
            out += proc.stdout.read() or b""
    proc.send_signal(signal.SIGTERM)
    sent = time.monotonic()
    try:
        rc = proc.wait(grace)
        took = time.monotonic() - sent
    except subprocess.TimeoutExpired:
        rc, took = None, None
        proc.kill()
        proc.wait()
    try:
        out += proc.stdout.read() or b""
    except (OSError, ValueError):
        pass
    proc.stdout.close()
    return {"delay": delay, "url": b"http" in out, "rc": rc, "took": took,
            "honoured": rc in (143, -signal.SIGTERM)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--window", type=float, default=3.0, help="[s] the delays are drawn in [0, WINDOW]")
    ap.add_argument("--grace", type=float, default=1.0, help="[s] the process must end within this")
    ap.add_argument("--seed", type=int, default=27)
    ap.add_argument("--from", dest="start", choices=("start", "preparing"), default="start",
                    help="count the delays from the process's start or from its 'preparing...' line")
    a = ap.parse_args()
    rng = random.Random(a.seed)
    delays = [rng.uniform(0.0, a.window) for _ in range(a.trials)]
    print(f"load average {os.getloadavg()[0]:.1f}; {a.trials} trials, SIGTERM in [0, {a.window:g}] s from the "
          f"{a.start}, "
          f"grace {a.grace:g} s", flush=True)
    results = []
    for d in delays:
        r = trial(d, a.grace, a.start)
        results.append(r)
        took = "-" if r["took"] is None else f"{r['took'] * 1000:.0f} ms"
        print(f"  delay {d:5.2f} s  url {'yes' if r['url'] else 'no '}  exit {r['rc']!s:>4}  ended after {took}"
              f"  {'ok' if r['honoured'] else 'LOST'}", flush=True)
    ok = sum(r["honoured"] for r in results)
    n143 = sum(r["rc"] == 143 for r in results)
    took = [r["took"] for r in results if r["took"] is not None]
    print(f"honoured {ok}/{len(results)} (exit 143: {n143}, killed by SIGTERM: {ok - n143}); "
          f"longest time to end {max(took) * 1000:.0f} ms" if took else f"honoured 0/{len(results)}")
    return 0 if ok == len(results) else 1


if __name__ == "__main__":
    raise SystemExit(main())
