#!/usr/bin/env python3
"""Mutation testing of the physics and control code on the pure-Python backend (docs/mutation.md).

Each mutant is one plausible bug, written as an exact snippet of a source file and its replacement
(a sign flip, ``*`` for ``/``, a dropped term, a changed constant, ``<`` for ``<=``, swapped gains).
For each one the script writes the mutated file into a **clean copy** of the repository, runs a
chosen, fast subset of the suite there with ``pytest -x`` and a timeout, and puts the file back
(in a ``finally``). The copy has no compiled kernel, so every rollout runs on the pure-Python
backend and the kernel-versus-Python comparisons skip: a mutant must fail a physics test of its
own, as it would on a pure-Python install. The worktree is never written to; the script checks
that ``git status`` is the same before and after.

    python .ci/mutate.py                        # all mutants (about 15 min on one core)
    python .ci/mutate.py -k events -k gains     # the mutants whose name contains a word
    python .ci/mutate.py --list                 # the mutants and the tests each one runs
    python .ci/mutate.py --tests-ref 7e4f176    # the tests of another commit (the "before" score)
    python .ci/mutate.py --with-reference       # also run tests/test_reference_rollouts.py
    python .ci/mutate.py --cxx                  # the C++ mutants too, each on a kernel built in the copy

``--cxx`` mutates the kernel's headers: the copy's kernel is built once unmutated and once a mutant
(``pip wheel`` of the copy, an incremental CMake build, 1-3 min each; it needs the build tools in the
venv: ``pip install scikit-build-core nanobind cmeel-eigen libpinocchio==<pin's version>``), and the
rollout tests run on that kernel alone: ``tests/test_kernel.py``, which compares it with Python, is not
among them.

``tests/test_reference_rollouts.py`` (the bits of one rollout a controller) is left out by default:
it fails for any mutant that touches the paper rollout, so it would hide which physics check
catches a bug, and which bug no check catches. It is a regression guard, not a physics test.

Exit status: 0 when every mutant was run and the baseline passed, 1 when a survivor is not in
``EXPECTED_SURVIVORS`` (docs/mutation.md says why each of those is equivalent or not worth a test),
2 on a setup problem (a stale snippet, a red baseline, a dirty worktree after the run).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent

# the test files run for a mutant of each area, fastest first (pytest -x stops at the first failure)
PHYSICS_TESTS = ("tests/test_contact.py", "tests/test_events.py", "tests/test_friction.py", "tests/test_sensors.py",
                 "tests/test_3d.py", "tests/test_plant.py", "tests/test_controllers.py")
CONTROL_TESTS = ("tests/test_gains.py", "tests/test_controllers.py", "tests/test_adaptive.py", "tests/test_mifrenn.py",
                 "tests/test_3d.py", "tests/test_sensors.py", "tests/test_stability.py", "tests/test_ik.py")
REFERENCE_TEST = "tests/test_reference_rollouts.py"
# a C++ mutant: the tests whose rollouts run on the kernel by default (the copy has a kernel then), none
# that compares the kernel with the Python backend
KERNEL_TESTS = ("tests/test_events.py", "tests/test_contact.py", "tests/test_friction.py", "tests/test_plant.py",
                "tests/test_3d.py")


@dataclass(frozen=True)
class Mutant:
    """One single-operator bug: ``old`` (exactly once in ``path``) becomes ``new``."""

    name: str
    path: str
    old: str
    new: str
    what: str

    @property
    def cxx(self) -> bool:
        """True for a mutant of the compiled kernel's sources."""
        return self.path.startswith("kernel/")

    @property
    def tests(self) -> tuple[str, ...]:
        """The test files this mutant runs (its area's list)."""
        if self.cxx:
            return KERNEL_TESTS
        control = self.path.startswith(("softtip_pin/control/", "softtip_pin/studies/"))
        return CONTROL_TESTS if control else PHYSICS_TESTS


C, E, P, I, S = ("softtip_pin/physics/contact.py", "softtip_pin/physics/events.py", "softtip_pin/physics/plant.py",
                 "softtip_pin/physics/integrators.py", "softtip_pin/physics/sensors.py")
CT, G, CI, AD, MF = ("softtip_pin/control/controllers.py", "softtip_pin/control/gains.py",
                     "softtip_pin/control/contact_id.py", "softtip_pin/control/adaptive.py",
                     "softtip_pin/control/mifrenn.py")
ST = "softtip_pin/studies/stability.py"

MUTANTS = (
    # --- the seven that the pure-Python suite missed (issue 18) ---------------------------------------
    Mutant("contact-energy-clamp-dropped", C,
           "f = E * math.pi * p * p / c2 + xi * pdot\n    f = f if f > 0.0 else 0.0\n",
           "f = E * math.pi * p * p / c2 + xi * pdot\n",
           "the energy law may pull (no clamp at f > 0)"),
    Mutant("events-slip-stop-minus-vs-end", E,
           "h1 = dt * vs_start / (vs_start - vs_end)", "h1 = dt * -vs_end / (vs_start - vs_end)",
           "the slip-stop instant interpolated from the wrong end"),
    Mutant("controllers-nominal-row-no-lever", CT,
           "return tmv(J[:3], self.t1_hat) + self.nominal.radius * tmv(J[3:], self._t1_nskew)",
           "return tmv(J[:3], self.t1_hat)",
           "the nominal rolling row without its lever term"),
    Mutant("gains-dn-one-mass", G,
           "d_n = m_n * m_n * float(", "d_n = m_n * float(",
           "the effective damping with m_n in place of m_n squared"),
    Mutant("gains-stiffness-times-cos", G,
           "math.sqrt(math.pi * young_modulus * f_d / math.cos(theta_p))",
           "math.sqrt(math.pi * young_modulus * f_d * math.cos(theta_p))",
           "the contact stiffness with cos theta multiplied, not divided"),
    Mutant("controllers-tangent-ki-n", CT,
           "Lam = l_d + G.kp_t * e_t + G.ki_t * self.I_t", "Lam = l_d + G.kp_t * e_t + G.ki_n * self.I_t",
           "the tangent loop's integral with the normal loop's gain"),
    Mutant("events-cone-tolerance-1e-6", E,
           "mu * ev.normal * (1.0 + 1e-9)", "mu * ev.normal * (1.0 + 1e-6)",
           "the friction cone's tolerance widened from 1e-9 to 1e-6 (the Python twin of events.hpp's)"),
    # --- contact.py -------------------------------------------------------------------------------------
    Mutant("contact-seed-clamp-dropped", C,
           "f = E * math.pi * p * p / cos_theta + xi * pdot\n        f = f if f > 0.0 else 0.0\n",
           "f = E * math.pi * p * p / cos_theta + xi * pdot\n",
           "the seed law may pull"),
    Mutant("contact-seed-times-cos", C,
           "f = E * math.pi * p * p / cos_theta + xi * pdot", "f = E * math.pi * p * p * cos_theta + xi * pdot",
           "eq. (2) in the plant with cos theta multiplied"),
    Mutant("contact-viscous-sign", C,
           "f = E * math.pi * p * p / c2 + xi * pdot", "f = E * math.pi * p * p / c2 - xi * pdot",
           "the energy law's viscous term with the wrong sign"),
    Mutant("contact-energy-torque-constant", C,
           "k = 2.0 * math.pi * E * p**3 / (3.0 * c2 * cos_theta)\n",
           "k = math.pi * E * p**3 / (3.0 * c2 * cos_theta)\n",
           "the energy law's torque without its factor 2"),
    Mutant("contact-energy-torque-component-sign", C,
           "torque_out[1] = k * (n[2] * u[0] - n[0] * u[2])", "torque_out[1] = k * (n[0] * u[2] - n[2] * u[0])",
           "one component of n x u with its sign flipped"),
    Mutant("contact-seed-normal-part", C,
           "return f, f * cos_theta", "return f, f",
           "the seed force's normal part taken as its magnitude"),
    Mutant("contact-inverse-eq2-divides", C,
           "return math.sqrt(f * c / (E * math.pi))", "return math.sqrt(f / c / (E * math.pi))",
           "the inverse of eq. (2) with cos theta divided"),
    Mutant("contact-op-times-cos", C,
           "op = o4 + (d / cos_theta) * u", "op = o4 + (d * cos_theta) * u",
           "Op, where link 3 meets the plane, with cos theta multiplied"),
    Mutant("contact-signed-angle-sign", C,
           "return -ang if cx * b[0] + cy * b[1] + cz * b[2] < 0.0 else ang",
           "return -ang if cx * b[0] + cy * b[1] + cz * b[2] > 0.0 else ang",
           "theta_p signed the wrong way about the bend axis"),
    # --- plant.py --------------------------------------------------------------------------------------
    Mutant("plant-rolling-lever-sign", P,
           "return mm(T, J[:3]) + dist * mm(TNx, J[3:])", "return mm(T, J[:3]) - dist * mm(TNx, J[3:])",
           "the rolling rows with the lever's sign flipped"),
    Mutant("plant-friction-along-slip", P,
           "s.tangent *= -self.mu * s.normal / speed", "s.tangent *= self.mu * s.normal / speed",
           "sliding friction pushing along the slip"),
    Mutant("plant-slip-lambda-sign", P,
           "s.lam[:] = s.tangent - T_F", "s.lam[:] = s.tangent + T_F",
           "the friction multiplier adds the law's tangential part instead of removing it"),
    Mutant("plant-drift-pdot-sign", P,
           "dist * acc.angular - pdot * w)", "dist * acc.angular + pdot * w)",
           "the rolling drift's lever-rate term with the wrong sign"),
    Mutant("plant-drift-gain-sign", P,
           "gamma = -drift - self.drift_gain * vs - mv(A, a_free)",
           "gamma = -drift + self.drift_gain * vs - mv(A, a_free)",
           "the drift stabilisation feeding the slip back with the wrong sign"),
    Mutant("plant-energy-torque-seed", P,
           'if self.law != "seed":\n            rhs += tmv(Jw, self._Tq)',
           'if self.law == "seed":\n            rhs += tmv(Jw, self._Tq)',
           "the energy law's torque left out of the dynamics"),
    Mutant("plant-kkt-offdiagonal-sign", P,
           "l1 = (s00 * g1 - s01 * g0) / det", "l1 = (s00 * g1 + s01 * g0) / det",
           "the 3-D rolling multipliers with a sign slip in the 2x2 inverse"),
    Mutant("plant-oracle-energy-lever", P,
           "k = 2 * p / (3 * c)", "k = 2 * p / (3 * c * c)",
           "the oracle's energy-law direction with an extra cos theta"),
    Mutant("plant-projection-sign", P,
           "return v - (m0 * x0 + m1 * x1)",
           "return v + (m0 * x0 + m1 * x1)",
           "the touchdown projection doubling the slip instead of removing it"),
    # --- events.py, integrators.py, sensors.py -----------------------------------------------------------
    Mutant("events-slip-direction-sign", E,
           "return -T / T_norm", "return T / T_norm",
           "the slip starts along the force, not against it"),
    Mutant("events-slip-end-strict", E,
           "to_stick = dot(vs, slip_dir) <= 0.0", "to_stick = dot(vs, slip_dir) < 0.0",
           "a slip ends on a strict sign change of the slip velocity"),
    Mutant("events-touchdown-stick-speed", E,
           "to_stick = speed <= plant.stick_velocity or mu == math.inf",
           "to_stick = speed >= plant.stick_velocity or mu == math.inf",
           "touchdown rolls when the tip is fast, slips when it is slow"),
    Mutant("events-substeps-1", E,
           "SUBSTEPS = 10", "SUBSTEPS = 1",
           "a step in which contact is made or broken is not redone in pieces"),
    Mutant("integrators-heun-position", I,
           "return advance(plant, q, 0.5 * (v + v2), h), v + 0.5 * h * (a1 + a2)",
           "return advance(plant, q, v2, h), v + 0.5 * h * (a1 + a2)",
           "Heun's position update with the end velocity only"),
    Mutant("integrators-rk4-weight", I,
           "(a1 + 2 * a2 + 2 * a3 + a4)", "(a1 + 2 * a2 + a3 + a4)",
           "a wrong RK4 weight"),
    Mutant("sensors-lever-cross-sign", S,
           "r[0] * f_lam[1] - r[1] * f_lam[0]])", "r[1] * f_lam[0] - r[0] * f_lam[1]])",
           "the multiplier's moment about O4 with one component's sign flipped"),
    Mutant("sensors-lowpass-alpha", S,
           "1.0 - math.exp(-2 * math.pi * sensor.cutoff * self.period)",
           "1.0 - math.exp(-math.pi * sensor.cutoff * self.period)",
           "the low-pass with the cutoff in rad/s taken as Hz/2"),
    # --- control ---------------------------------------------------------------------------------------
    Mutant("controllers-tangent-command-sign", CT,
           "tau = tau - j_n * F - a * Lam", "tau = tau - j_n * F + a * Lam",
           "the tangent force commanded with the wrong sign"),
    Mutant("controllers-tangent-kp-n", CT,
           "Lam = l_d + G.kp_t * e_t + G.ki_t * self.I_t", "Lam = l_d + G.kp_n * e_t + G.ki_t * self.I_t",
           "the tangent loop's proportional gain taken from the normal loop"),
    Mutant("controllers-measure-transpose", CT,
           "F = mv(R, sensors.force)", "F = tmv(R, sensors.force)",
           "the wrist reading turned into world axes with the inverse rotation"),
    Mutant("controllers-windup", CT,
           "if in_contact:\n            self.I_n += e_n * dt", "if True:\n            self.I_n += e_n * dt",
           "the integrators run out of contact (no anti-windup)"),
    Mutant("controllers-smoothstep", CT,
           "w = s * s * (3.0 - 2.0 * s)", "w = s * (3.0 - 2.0 * s)",
           "the set-point ramp's smoothstep with a factor s dropped"),
    Mutant("gains-kv-max-to-min", G,
           "K = np.maximum(kv, diag / TAU_MAX)", "K = np.minimum(kv, diag / TAU_MAX)",
           "the per-joint damping floor taken as a ceiling"),
    Mutant("gains-pole-envelope", G,
           "pole = min(d_n / (2.0 * m_n), k_c / d_n)", "pole = min(d_n / m_n, k_c / d_n)",
           "the contact mode's envelope rate without its 1/2"),
    Mutant("contact-id-residual-lever-sign", CI,
           "- d_hat * omega_b\n", "+ d_hat * omega_b\n",
           "the rolling residual with the lever's sign flipped"),
    Mutant("contact-id-plane-rotation-sign", CI,
           "return c * n0 + s * t10, c * t10 - s * n0", "return c * n0 + s * t10, c * t10 + s * n0",
           "the learned tangent not orthogonal to the learned normal"),
    Mutant("contact-id-prior-no-cos", CI,
           "c = max(math.cos(theta), 0.0)", "c = 1.0",
           "the lever prior's penetration without cos theta"),
    Mutant("adaptive-delta-ascent", AD,
           "self._theta[1] -= eta * eps * s[1]", "self._theta[1] += eta * eps * s[1]",
           "the lever estimate climbing the residual instead of descending it"),
    Mutant("adaptive-friction-gate", AD,
           "abs(self.f_t_meas) > st.friction * self.f_n_meas", "abs(self.f_t_meas) < st.friction * self.f_n_meas",
           "the learning gate inverted: learns only outside the nominal cone"),
    Mutant("mifrenn-end-set-sign", MF,
           "mu_all[i0] = min(1.0, 2.0 / (1.0 + math.exp(min(700.0, 2.0 * float(d[i0])))))",
           "mu_all[i0] = min(1.0, 2.0 / (1.0 + math.exp(min(700.0, -2.0 * float(d[i0])))))",
           "the low end set's sigmoid facing the wrong way"),
    Mutant("mifrenn-descent-sign", MF,
           "self.beta -= eta * r * (np.outer(s, phi)", "self.beta += eta * r * (np.outer(s, phi)",
           "the network's consequents climbing the residual"),
    # --- issue 18: the cone hold, the plane angle that ignores the force, the robust spectral radius -----
    Mutant("adaptive-cone-hold-margin-plus", AD,
           "margin = math.atan(st.friction) - self.plane_uncertainty()",
           "margin = math.atan(st.friction) + self.plane_uncertainty()",
           "the cone hold widening the cone by the prior's uncertainty instead of narrowing it"),
    Mutant("adaptive-travel-never-learned", AD,
           "self._travel += abs(s_psi) * dt", "self._travel += 0.0 * dt",
           "the cone hold never released (the learned travel not counted)"),
    Mutant("contact-id-plane-reads-force", CI,
           'plane_inputs: tuple[str, ...] = ("angle", "path")',
           'plane_inputs: tuple[str, ...] = ("angle", "force", "path")',
           "the network's plane angle reading the force again (the -0.8 stall)"),
    Mutant("mifrenn-marginal-not-summed", MF,
           "acc[g] += p", "acc[g] = p",
           "the marginal firing of an output that ignores inputs not summed over their sets"),
    Mutant("mifrenn-descent-norm-phi", MF,
           "q = [_dot(g, phi) for g in self.descent_directions(x)]",
           "q = [_dot(phi, phi) for g in self.descent_directions(x)]",
           "the bound of a tied output from |phi|^2 instead of g . phi"),
    Mutant("stability-neutral-both-sides", ST,
           "return (np.abs(eig - 1.0) < tol) & (np.abs(eig) <= 1.0)", "return np.abs(eig - 1.0) < tol",
           "a slightly unstable eigenvalue near 1 dropped as neutral"),
    Mutant("stability-filter-dropped", ST,
           "w_next = w + self.alpha * (self._w + self.bias - w)", "w_next = self._w + self.bias + 0.0 * w",
           "the sensor's low-pass left out of the one-period map"),
)

KE, KC = "kernel/include/softtip/events.hpp", "kernel/include/softtip/contact.hpp"
CXX_MUTANTS = (
    Mutant("kernel-cone-tolerance-1e-6", KE,
           "pm.mu * s.normal * (1.0 + 1e-9)", "pm.mu * s.normal * (1.0 + 1e-6)",
           "the kernel's friction-cone tolerance widened from 1e-9 to 1e-6"),
    Mutant("kernel-slip-stop-minus-vs-end", KE,
           "const double h1 = dt * vs_start / (vs_start - vs_end);",
           "const double h1 = dt * -vs_end / (vs_start - vs_end);",
           "the kernel's slip-stop instant interpolated from the wrong end"),
    Mutant("kernel-energy-clamp-dropped", KC,
           "double f = E * M_PI * p * p / c2 + xi * pdot;\n  f = f > 0.0 ? f : 0.0;\n",
           "double f = E * M_PI * p * p / c2 + xi * pdot;\n",
           "the kernel's energy law may pull"),
)

# survivors docs/mutation.md explains (equivalent, or not worth a test); any other survivor fails the run
EXPECTED_SURVIVORS = {
    "events-slip-end-strict",
}

BOOT = r"""
import sys
root, want_kernel = sys.argv[1], sys.argv[2] == "kernel"
# the editable install's finder maps softtip_pin to the worktree ahead of sys.path: drop it, so the copy is imported
sys.meta_path[:] = [f for f in sys.meta_path if not type(f).__module__.startswith("_editable")]
sys.path.insert(0, root)
import softtip_pin
from softtip_pin.sim import kernel
if not softtip_pin.__file__.startswith(root):
    sys.exit(f"mutate: imported softtip_pin from {softtip_pin.__file__}, not from the copy {root}")
if kernel.available() != want_kernel:
    sys.exit(f"mutate: the compiled kernel is {'not ' if want_kernel else ''}importable in the copy "
             f"({kernel.unavailable_reason() or 'it is'}); this run needs it {'' if want_kernel else 'absent'}")
if want_kernel and not kernel._load().__file__.startswith(root):
    sys.exit(f"mutate: the kernel came from {kernel._load().__file__}, not from the copy {root}")
import pytest
sys.exit(pytest.main(sys.argv[3:]))
"""


def git(*args: str, cwd: Path = REPO) -> str:
    """The output of a git command in the repository."""
    return subprocess.run(["git", *args], cwd=cwd, check=True, capture_output=True, text=True).stdout


def make_copy(dest: Path, ref: str | None, tests_ref: str | None) -> None:
    """The repository's files (the working tree's, or those of ``ref``) in ``dest``; ``tests/`` from ``tests_ref``."""
    if ref is None:
        files = [f for f in git("ls-files", "-co", "--exclude-standard", "-z").split("\0") if f]
        for f in files:
            src = REPO / f
            if src.is_file():
                (dest / f).parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(src, dest / f)
    else:
        archive = subprocess.run(["git", "archive", ref], cwd=REPO, check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
    if tests_ref is not None:
        shutil.rmtree(dest / "tests")
        archive = subprocess.run(["git", "archive", tests_ref, "tests"], cwd=REPO, check=True,
                                 capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
    # the editable install maps these packages onto other folders; in the copy, links do it
    (dest / "softtip_pin" / "urdf").symlink_to("../urdf")
    (dest / "softtip_viz").symlink_to("viz")


def run_tests(root: Path, tests: list[str], timeout: float, with_kernel: bool = False) -> tuple[str, float, str]:
    """``(outcome, seconds, first failure)``: outcome passed, failed, error or timeout."""
    args = [sys.executable, "-c", BOOT, str(root), "kernel" if with_kernel else "python",
            "-x", "-q", "-p", "no:cacheprovider", "-m", "not slow",
            "-rfE", "--no-header", "-W", "ignore::DeprecationWarning", *tests]
    t0 = time.perf_counter()
    env = {**os.environ, "MPLBACKEND": "Agg", "PYTHONDONTWRITEBYTECODE": "1"}
    proc = subprocess.Popen(args, cwd=root, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
                            start_new_session=True)
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)  # the whole group: pytest and anything it started
        proc.communicate()
        return "timeout", time.perf_counter() - t0, f"no result within {timeout:g} s"
    dt = time.perf_counter() - t0
    first = next((m.group(1) for m in re.finditer(r"^(?:FAILED|ERROR) (\S+)", out, re.M)), "")
    if proc.returncode == 0:
        return "passed", dt, ""
    if proc.returncode == 1:
        return "failed", dt, first
    tail = " | ".join(out.strip().splitlines()[-3:])
    return "error", dt, first or f"pytest exit {proc.returncode}: {tail}"


def build_kernel(root: Path) -> float:
    """Build the copy's kernel (``pip wheel``, incremental after the first) and put it into the copy; seconds."""
    t0 = time.perf_counter()
    wheels = root / "build" / "mutate-wheels"
    shutil.rmtree(wheels, ignore_errors=True)
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-build-isolation", "--no-deps", "-q",
                           "-w", str(wheels), str(root)], cwd=root, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError("the kernel did not build: " + " | ".join(proc.stderr.strip().splitlines()[-5:]))
    import zipfile

    (wheel,) = wheels.glob("*.whl")
    with zipfile.ZipFile(wheel) as z:
        (name,) = [n for n in z.namelist() if re.fullmatch(r"softtip_pin/sim/_kernel\..*\.so", n)]
        (root / name).write_bytes(z.read(name))
    return time.perf_counter() - t0


def baseline(root: Path, tests: tuple[str, ...], timeout: float, with_kernel: bool = False) -> bool:
    """Run the unmutated tests; False (with a message) when they do not pass."""
    outcome, secs, first = run_tests(root, list(tests), timeout, with_kernel)
    where = "kernel" if with_kernel else "python"
    print(f"baseline  {outcome:7s} {secs:6.1f} s  {where}, {len(tests)} files: {' '.join(Path(t).stem for t in tests)}")
    if outcome != "passed":
        print(f"mutate: the unmutated suite does not pass ({first}); fix it first", file=sys.stderr)
    return outcome == "passed"


def run_mutant(root: Path, m: Mutant, extra: list[str], timeout: float, i: int, n: int) -> dict:
    """Apply ``m`` in the copy, run its tests (rebuilding the kernel for a C++ mutant), restore the file."""
    path = root / m.path
    original = path.read_text()
    tests = [t for t in m.tests + tuple(extra) if (root / t).is_file()]
    build = 0.0
    try:
        path.write_text(original.replace(m.old, m.new))
        if m.cxx:
            try:
                build = build_kernel(root)
            except RuntimeError as e:
                outcome, secs, first = "error", 0.0, str(e)
            else:
                outcome, secs, first = run_tests(root, tests, timeout, with_kernel=True)
        else:
            outcome, secs, first = run_tests(root, tests, timeout)
    finally:
        path.write_text(original)
    killed = outcome != "passed"
    verdict = "KILLED " if killed else "SURVIVED"
    built = f" (+{build:.0f} s build)" if m.cxx else ""
    print(f"[{i:2d}/{n}] {verdict} {secs:6.1f} s  {m.name:40s} {first if killed else m.what}{built}", flush=True)
    return {"name": m.name, "path": m.path, "what": m.what, "outcome": outcome, "killed": killed, "by": first,
            "seconds": round(secs + build, 1)}


def select(args) -> list[Mutant]:
    """The mutants ``-k`` picks (all by default)."""
    pool = MUTANTS + (CXX_MUTANTS if args.cxx else ())
    chosen = [m for m in pool if not args.k or any(k in m.name for k in args.k)]
    if not chosen:
        raise SystemExit(f"mutate: no mutant matches {args.k}; --list shows them")
    return chosen


def main(argv=None) -> int:
    """Run the mutants (module docstring); returns the exit status."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="\n\n".join(__doc__.split("\n\n")[2:3]))
    ap.add_argument("-k", action="append", default=[], metavar="WORD", help="only the mutants whose name has WORD")
    ap.add_argument("--list", action="store_true", help="list the mutants and their tests, run nothing")
    ap.add_argument("--ref", help="mutate the files of this commit (default: the working tree as it is)")
    ap.add_argument("--tests-ref", help="take tests/ from this commit (the score of an older suite)")
    ap.add_argument("--with-reference", action="store_true", help=f"also run {REFERENCE_TEST}")
    ap.add_argument("--cxx", action="store_true", help="also the C++ mutants (builds the kernel in the copy)")
    ap.add_argument("--timeout", type=float, default=300.0, help="seconds a mutant's tests may take (default 300)")
    ap.add_argument("--json", type=Path, help="write the results here")
    ap.add_argument("--keep", action="store_true", help="keep the copy (its path is printed)")
    args = ap.parse_args(argv)
    mutants = select(args)
    extra = [REFERENCE_TEST] if args.with_reference else []
    if args.list:
        for m in mutants:
            print(f"{m.name:42s} {m.path}: {m.what}")
        print(f"\nphysics mutants run: {' '.join(PHYSICS_TESTS + tuple(extra))}")
        print(f"control mutants run: {' '.join(CONTROL_TESTS + tuple(extra))}")
        if args.cxx:
            print(f"C++ mutants run (on the copy's kernel): {' '.join(KERNEL_TESTS + tuple(extra))}")
        return 0

    status_before = git("status", "--porcelain")
    tmp = Path(tempfile.mkdtemp(prefix="softtip-mutate-"))
    results = []
    t_start = time.perf_counter()
    try:
        make_copy(tmp, args.ref, args.tests_ref)
        stale = [m for m in mutants if (tmp / m.path).read_text().count(m.old) != 1]
        for m in stale:
            n = (tmp / m.path).read_text().count(m.old)
            print(f"STALE  {m.name}: its snippet occurs {n} times in {m.path} (it must occur once); update MUTANTS",
                  file=sys.stderr)
        if stale:
            return 2
        py_mutants = [m for m in mutants if not m.cxx]
        cxx_mutants = [m for m in mutants if m.cxx]
        suites = {}
        for m in py_mutants:
            tests = [t for t in m.tests + tuple(extra) if (tmp / t).is_file()]
            suites.setdefault(tuple(tests), []).append(m)
        print(f"clean copy: {tmp} (no compiled kernel: the Python mutants run on the pure-Python backend)")
        for tests in suites:
            if not baseline(tmp, tests, args.timeout * 2):
                return 2
        for m in py_mutants:
            results.append(run_mutant(tmp, m, extra, args.timeout, len(results) + 1, len(mutants)))
        if cxx_mutants:
            secs = build_kernel(tmp)
            print(f"built the copy's kernel in {secs:.0f} s; the C++ mutants run on it alone")
            if not baseline(tmp, KERNEL_TESTS, args.timeout * 2, with_kernel=True):
                return 2
            for m in cxx_mutants:
                results.append(run_mutant(tmp, m, extra, args.timeout, len(results) + 1, len(mutants)))
    finally:
        if args.keep:
            print(f"kept the copy: {tmp}")
        else:
            shutil.rmtree(tmp, ignore_errors=True)
        status_after = git("status", "--porcelain")
    total = time.perf_counter() - t_start
    killed = [r for r in results if r["killed"]]
    survivors = [r for r in results if not r["killed"]]
    print(f"\nkill rate: {len(killed)}/{len(results)} = {len(killed) / len(results):.0%} "
          f"in {total / 60:.1f} min (Python mutants on the pure-Python backend"
          f"{', C++ on the kernel' if args.cxx else ''}{', reference rollouts included' if extra else ''})")
    if survivors:
        print("survivors:")
        for r in survivors:
            note = "expected (docs/mutation.md)" if r["name"] in EXPECTED_SURVIVORS else "NOT EXPECTED"
            print(f"  {r['name']:40s} {r['path']}: {r['what']}  [{note}]")
    if args.json:
        args.json.write_text(json.dumps({"minutes": round(total / 60, 1), "results": results}, indent=1) + "\n")
    if status_after != status_before:
        # the copy was mutated, never the worktree; a change here was made by someone else during the run
        print("mutate: the worktree's git status changed during the run (edited meanwhile?):\n" + status_after,
              file=sys.stderr)
        return 2
    print(f"worktree untouched: git status is as before ({len(status_before.splitlines())} entries)")
    return 1 if any(r["name"] not in EXPECTED_SURVIVORS for r in survivors) else 0


if __name__ == "__main__":
    sys.exit(main())
