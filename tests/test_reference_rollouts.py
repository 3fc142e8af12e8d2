"""The results do not move when the code does: one rollout of each controller, bit for bit, against a stored reference.

tests/data/reference_rollouts.json holds the SHA-256 of every logged array of a 0.8 s paper
rollout of each controller on each backend, written by tests/make_reference_rollouts.py before the
layers move (issue 16). A refactor must leave every bit in place; a change meant to change results
regenerates the file in a commit that says why. With other numpy or Pinocchio versions than the
reference's, or on another machine (another CPU: glibc's libm and OpenBLAS pick their code by the
CPU's features), the last bits move, so the test then compares the last sample instead: within 1e-9
relative, and 1e-8 absolute in the file's units (rad, rad/s, N·m, N: 1e-8 of the paper's 1 N set-point).
Measured between two CPUs on the same versions: 1.6e-9 N on λ (0.015 N, so 1e-7 of itself), at most
1.2e-9 elsewhere; a bug moves them by orders of magnitude more.
"""

import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from make_reference_rollouts import CONTROLLERS, DURATION, OUT, rollout_bits, versions  # noqa: E402

from softtip_pin.sim import kernel  # noqa: E402

REF = json.loads(OUT.read_text())


@pytest.mark.parametrize("backend", ["python", "kernel"])
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_rollout_bits_unchanged(controller, backend):
    if backend == "kernel" and not kernel.available():
        pytest.skip(f"the compiled kernel is not available: {kernel.unavailable_reason()}")
    assert REF["duration"] == DURATION
    ref = REF["rollouts"][f"{backend}/{controller}"]
    got = rollout_bits(controller, backend)
    if REF["versions"] == versions():
        changed = sorted(k for k in ref["sha256"] if got["sha256"].get(k) != ref["sha256"][k])
        assert not changed, f"these arrays changed: {changed}; last sample now {got['last']}, was {ref['last']}"
        assert set(got["sha256"]) == set(ref["sha256"])
    else:  # another numpy or Pinocchio, or another machine: the same physics to rounding
        for key, val in ref["last"].items():
            np.testing.assert_allclose(got["last"][key], val, rtol=1e-9, atol=1e-8, err_msg=key)


def test_reference_hashes_are_of_real_arrays():
    """The reference is not vacuous: distinct controllers give distinct torques, and a hash sees one flipped bit."""
    taus = {REF["rollouts"][f"python/{c}"]["sha256"]["tau"] for c in CONTROLLERS}
    assert len(taus) == len(CONTROLLERS)
    a = np.linspace(0.0, 1.0, 7)
    b = a.copy()
    b.view(np.uint64)[3] ^= 1  # one bit of one float
    assert hashlib.sha256(a.tobytes()).hexdigest() != hashlib.sha256(b.tobytes()).hexdigest()
