"""The marginal speed of ``softtip run --no-html``: a 10 s run minus a 2 s run, in one process.

    python benchmarks/run_marginal.py [--repeat 7] [--short 2] [--long 10] [--resolve 60]

Runs the CLI's ``main`` in this process (imports paid once), alternating the durations, best of
``--repeat`` each, each into a fresh output folder. Everything a run does is timed: the simulation,
rollout.npz, summary.json, the figures. The difference divided by the extra simulated time is the
marginal cost; its inverse the marginal real-time factor (target >= 200x). The figures' cost does
not depend on the duration (plotted lines are thinned to a fixed number of points), so it cancels,
but matplotlib's layout varies by about 0.1 s a run: take the best of several. The 8 s between
the issue's 2 s and 10 s runs cost about 30 ms, the size of that variation, so the 2 s to
``--resolve`` (60 s) difference is printed beside it: the same quantity, measurable.
"""
from __future__ import annotations

import argparse
import contextlib
import io
import sys
import tempfile
import time
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=7, help="runs of each duration, best kept (default 7)")
    ap.add_argument("--short", type=float, default=2.0, help="the short run [s] (default 2)")
    ap.add_argument("--long", type=float, default=10.0, help="the long run [s] (default 10)")
    ap.add_argument("--resolve", type=float, default=60.0, help="a run long enough to resolve (default 60)")
    a = ap.parse_args(argv)
    if a.repeat < 2:
        raise SystemExit("run_marginal: --repeat must be at least 2 (the first runs pay the imports)")
    from softtip_pin.cli import main as softtip

    durations = (a.short, a.long, a.resolve)
    best = dict.fromkeys(durations, float("inf"))
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(a.repeat):
            for d in durations:
                out = Path(tmp) / f"r{i}_{d:g}"
                with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
                    t0 = time.perf_counter()
                    rc = softtip(["run", "--no-html", "--duration", f"{d:g}", "--out", str(out)])
                    wall = time.perf_counter() - t0
                if rc != 0:
                    raise SystemExit(f"run_marginal: softtip run --duration {d:g} exited {rc}")
                best[d] = min(best[d], wall)
            print(f"  repetition {i + 1}/{a.repeat} done", file=sys.stderr)
    print(f"run_marginal: softtip run --no-html, best of {a.repeat}, in one process")
    print("  " + ";  ".join(f"{d:g} s run: {best[d]:.3f} s wall" for d in durations))
    for d in (a.long, a.resolve):
        marginal = (best[d] - best[a.short]) / (d - a.short)
        factor = f"{1.0 / marginal:.0f}x real time" if marginal > 0 else "not resolved (noise)"
        print(f"  {d:g} s minus {a.short:g} s: {marginal * 1e3:.2f} ms a simulated second = {factor} (target >= 200x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
