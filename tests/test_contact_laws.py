"""The seed law against closed forms (issue 22): Drake's hydroelastic sphere, Hertz, and MuJoCo's calibrated tip.

The hydroelastic force of a compliant ball (pressure E (1 - ρ/R), ρ the distance from its centre) on a
rigid plane is integrated here numerically, independently of the closed form πE p²(1 − 2p/3R) the
bench's docs quote; the seed law N = πE p² is its small-penetration limit, with the relative gap
exactly 2p/3R to first order. The plant's force is read from both backends at a tip pressed straight
down (cos θ = 1), so a changed law fails on either one alone.
"""

import math
from dataclasses import replace

import numpy as np
import pytest

from softtip_pin.physics.contact import SoftTip, Surface
from softtip_pin.physics.plant import STICK, Plant
from softtip_pin.robot.kinematics import planar_ik
from softtip_pin.sim import kernel
from softtip_pin.studies.bench import hertz_force, hydroelastic_force, seed_force

E, R = 1.0e5, 0.015


def _hydroelastic_by_quadrature(p: float, n: int = 200001) -> float:
    """∫ E (1 - ρ/R) dA over the disc where the plane cuts the ball, ρ = sqrt((R - p)² + s²)."""
    a = math.sqrt(2 * R * p - p * p)
    s = np.linspace(0.0, a, n)
    pressure = E * (1.0 - np.sqrt((R - p) ** 2 + s * s) / R)
    return float(np.trapezoid(pressure * 2 * np.pi * s, s))


@pytest.mark.parametrize("p", [1e-4, 5e-4, 1e-3, 2e-3, 3e-3, 1e-2])
def test_hydroelastic_closed_form_is_the_integral_of_its_pressure(p):
    assert float(hydroelastic_force(p, E, R)) == pytest.approx(_hydroelastic_by_quadrature(p), rel=1e-8)


def _plant_force(backend: str, arm, p: float) -> float:
    q = planar_ik(0.55, R - p, -math.pi / 2)  # link 3 along the normal: cos θ = 1, O4 at depth p
    plant = Plant(arm, SoftTip(law="seed", young_modulus=E, radius=R, damping=0.0), Surface())
    v = np.zeros(arm.nv)
    if backend == "python":
        s = plant.evaluate(q, v, arm.gravity(q), STICK)
        assert s.p == pytest.approx(p, rel=1e-9)
        return s.f_c
    if not kernel.available():
        pytest.skip(f"compiled kernel unavailable: {kernel.unavailable_reason()}")
    s = kernel.kernel_plant(plant).evaluate(q, v, arm.gravity(q), STICK, np.zeros(2))
    assert s["p"] == pytest.approx(p, rel=1e-9)
    return s["f_c"]


@pytest.mark.parametrize("backend", ["python", "kernel"])
def test_the_seed_law_is_the_hydroelastic_small_penetration_limit(arm, backend):
    for p in (1e-6, 1e-5, 1e-4, 1e-3, 2e-3):
        seed = _plant_force(backend, arm, p)
        hydro = _hydroelastic_by_quadrature(p)
        # N_hydro / N_seed = 1 - 2p/3R exactly: the leading terms agree, the gap is first order in p/R
        assert hydro / seed == pytest.approx(1.0 - 2.0 * p / (3.0 * R), rel=1e-7)
    assert abs(_hydroelastic_by_quadrature(1e-6) / _plant_force(backend, arm, 1e-6) - 1.0) < 1e-4


def test_the_issue_table():
    """Issue 22's table of N at 0.5/1/2/3 mm (E = 100 kPa, R = 15 mm; Hertz with ν = 0.5), to its digits."""
    p = np.array([0.5e-3, 1e-3, 2e-3, 3e-3])
    np.testing.assert_allclose(seed_force(p, E), [0.0785, 0.314, 1.257, 2.827], atol=6e-4)
    np.testing.assert_allclose(hydroelastic_force(p, E, R), [0.0768, 0.300, 1.145, 2.450], atol=6e-4)
    np.testing.assert_allclose(hertz_force(p, E, R, 0.5), [0.243, 0.689, 1.948, 3.578], atol=6e-4)
    # Hertz by hand at 1 mm: 4/3 · E/(1 - 1/4) · sqrt(R) · p^1.5
    assert float(hertz_force(1e-3, E, R)) == pytest.approx(4 / 3 * E / 0.75 * math.sqrt(R) * 1e-3**1.5, rel=1e-12)


def test_mujoco_tip_is_calibrated_per_model(arm):
    pytest.importorskip("mujoco", reason="pip install 'softtip-pin[bench]'")
    from softtip_pin.robot.arm_params import DEFAULT_ARM
    from softtip_pin.sim.scenario import PAPER
    from softtip_pin.studies.bench import calibrate_mujoco, calibrated_solref, mujoco_static_curve

    sc, arm, _ = PAPER.prepared(arm)
    q0, _ = sc.initial_state(arm)
    k = calibrate_mujoco(arm, q0)
    p, n, speed = mujoco_static_curve(arm, q0, [float(seed_force(2e-3))], calibrated_solref(k), "0.9 0.9")[0]
    assert p == pytest.approx(2e-3, rel=2e-3) and n == pytest.approx(float(seed_force(2e-3)), rel=2e-3)
    assert speed < 1e-3  # a static equilibrium
    assert 35.0 < k < 50.0  # issue 22 measured 40.84 after a shorter settle
    # the same tip on a twin with heavier links needs another stiffness: MuJoCo's force depends on the mass
    heavy = replace(DEFAULT_ARM, m3=4 * DEFAULT_ARM.m3)
    k_heavy = calibrate_mujoco(arm, q0, params=heavy)
    assert abs(k_heavy / k - 1.0) > 0.05, (k, k_heavy)
