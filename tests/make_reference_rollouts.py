"""Writes tests/data/reference_rollouts.json: the bits of one short rollout of each controller on each backend.

Run once before a change that must not change any result (the layers move of issue 16 was one);
tests/test_reference_rollouts.py recomputes the same rollouts and compares them bit for bit.
Regenerate it, in a commit that says why, only when a result is meant to change.
"""

from __future__ import annotations

import hashlib
import json
import sys
from importlib.metadata import version
from pathlib import Path

import numpy as np

CONTROLLERS = ("mifrenn", "adaptive", "oracle", "nominal", "damping")
DURATION = 0.8  # [s] the ramp (0.5 s) and the start of learning
OUT = Path(__file__).parent / "data" / "reference_rollouts.json"


def rollout_bits(controller: str, backend: str) -> dict:
    """SHA-256 of every logged array of the paper scenario's first DURATION seconds, and the last sample."""
    import softtip_pin as st  # noqa: F401 - the package must import
    from softtip_pin.sim.rollout import ARRAY_FIELDS
    from softtip_pin.sim.scenario import PAPER, run_scenario

    r = run_scenario(PAPER, controller, duration=DURATION, backend=backend, raise_on_error=True)
    fields = {f: np.ascontiguousarray(getattr(r, f)) for f in ARRAY_FIELDS}
    fields.update({f"internals.{k}": np.ascontiguousarray(v) for k, v in r.internals.items()})
    return {
        "sha256": {k: hashlib.sha256(a.tobytes()).hexdigest() for k, a in sorted(fields.items())},
        "last": {k: np.asarray(getattr(r, k)[-1], float).tolist() for k in ("q", "v", "tau", "f_n", "f_t", "lam")},
    }


def machine() -> str:
    """What the last bits depend on besides the versions: the CPU (glibc's libm picks its exp, sin, pow by the
    CPU's features, and OpenBLAS its kernels) and the C library. A rollout's bits are stable on one machine,
    not across machines: the same code gave 1e-10 to 1e-9 different last samples on two CPUs."""
    import platform

    model = ""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as fh:
            for line in fh:
                if line.startswith(("model name", "flags")):
                    model += line.split(":", 1)[1].strip() + "|"
    except OSError:
        pass
    sig = "|".join([platform.machine(), "-".join(platform.libc_ver()), model])
    return hashlib.sha256(sig.encode()).hexdigest()[:16]


def versions() -> dict:
    return {**{p: version(p) for p in ("numpy", "pin")}, "machine": machine()}


if __name__ == "__main__":
    from softtip_pin.sim import kernel

    backends = ["python"] + (["kernel"] if kernel.available() else [])
    data = {"versions": versions(), "duration": DURATION,
            "rollouts": {f"{b}/{c}": rollout_bits(c, b) for b in backends for c in CONTROLLERS}}
    OUT.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
    print(f"wrote {OUT} ({len(data['rollouts'])} rollouts)", file=sys.stderr)
