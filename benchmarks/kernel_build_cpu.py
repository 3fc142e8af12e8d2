"""The CPU time of each translation unit of the compiled kernel's build (and of its link).

Configures a fresh build of CMakeLists.txt in a temporary folder with this interpreter's build
requirements (``pip install scikit-build-core nanobind cmeel-eigen libpinocchio==<pin's version>``),
builds it with one job, and wraps every compile and link command in this script, which records the
child's user + system CPU time (``os.wait4``: the compiler alone, not this wrapper). Prints one row a
command and the total.

    python benchmarks/kernel_build_cpu.py [--keep DIR] [--json FILE] [-D VAR=VALUE ...]

Run it alone on the machine: a parallel build or test inflates every number.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _launch(log: str, argv: list[str]) -> int:
    t0 = time.perf_counter()
    pid = os.fork()
    if pid == 0:  # the compiler itself
        try:
            os.execvp(argv[0], argv)
        finally:
            os._exit(127)
    _, status, ru = os.wait4(pid, 0)
    wall = time.perf_counter() - t0
    out = next((argv[i + 1] for i, a in enumerate(argv[:-1]) if a == "-o"), argv[-1])
    src = next((a for a in argv if a.endswith((".cpp", ".cc", ".cxx", ".c"))), "")
    row = {"out": out, "src": src, "cpu": ru.ru_utime + ru.ru_stime, "wall": wall,
           "rss_mb": ru.ru_maxrss / 1024, "rc": os.waitstatus_to_exitcode(status)}
    with open(log, "a") as f:
        f.write(json.dumps(row) + "\n")
    return row["rc"]


def main() -> int:
    if len(sys.argv) > 2 and sys.argv[1] == "--launch":
        return _launch(sys.argv[2], sys.argv[3:])
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--keep", help="build in this folder (kept) instead of a temporary one")
    ap.add_argument("--json", help="write the rows to this file")
    ap.add_argument("-D", action="append", default=[], help="an extra CMake definition")
    a = ap.parse_args()
    build = Path(a.keep) if a.keep else Path(tempfile.mkdtemp(prefix="softtip-build-cpu-"))
    if build.exists():
        shutil.rmtree(build)
    build.mkdir(parents=True)
    log = build / "cpu.jsonl"
    launcher = f"{sys.executable};{Path(__file__).resolve()};--launch;{log}"
    cfg = ["cmake", "-S", str(ROOT), "-B", str(build), "-G", "Ninja", f"-DPython_EXECUTABLE={sys.executable}",
           "-DCMAKE_BUILD_TYPE=Release", f"-DCMAKE_CXX_COMPILER_LAUNCHER={launcher}",
           f"-DCMAKE_CXX_LINKER_LAUNCHER={launcher}"] + [f"-D{d}" for d in a.D]
    # the kernel cache off (kernel/cmake/cache.cmake): a cached kernel would compile nothing
    subprocess.run(cfg, check=True, stdout=subprocess.DEVNULL, env={**os.environ, "SOFTTIP_KERNEL_CACHE": "off"})
    t0 = time.perf_counter()
    subprocess.run(["cmake", "--build", str(build), "-j1"], check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    rows = [json.loads(line) for line in log.read_text().splitlines()]
    total = sum(r["cpu"] for r in rows)
    print(f"{'command output':58s} {'CPU s':>7s} {'wall s':>7s} {'RSS MB':>7s}")
    for r in sorted(rows, key=lambda r: -r["cpu"]):
        name = Path(r["src"]).name if r["src"] else Path(r["out"]).name + " (link)"
        print(f"{name:58s} {r['cpu']:7.2f} {r['wall']:7.2f} {r['rss_mb']:7.0f}")
    print(f"{'total (' + str(len(rows)) + ' commands)':58s} {total:7.2f} {wall:7.2f}")
    if a.json:
        Path(a.json).write_text(json.dumps({"rows": rows, "total_cpu": total, "wall": wall}, indent=1))
    if not a.keep:
        shutil.rmtree(build)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
