"""The kernel-equality claim, as it stands: the compiled kernel and the Python reference give the same
bits on every logged field, across a seeded random set of configurations.

Why it holds (docs/kernel.md, "Bit for bit"): the Python reference writes its small products out
(``softtip_pin._linalg``: dot, mv, tmv, mm, norm2; each product rounded, then summed in index order)
instead of numpy's ``@``, whose OpenBLAS kernels are chosen by CPU at run time; the kernel writes the
same sums in the same order and is built with ``-ffp-contract=off``; both call libm's ``exp``, ``pow``,
``sqrt`` and ``atan2`` on the same arguments, and the same Pinocchio library for the dynamics.
A configuration drawn here that differs in one bit fails with the field and the first sample.
"""

import math

import numpy as np
import pytest

from softtip_pin.control.controllers import ForceGains, Setpoints
from softtip_pin.physics.contact import SoftTip
from softtip_pin.physics.sensors import WristSensor
from softtip_pin.sim import kernel
from softtip_pin.sim.rollout import ARRAY_FIELDS
from softtip_pin.sim.scenario import PAPER, run_scenario

pytestmark = pytest.mark.skipif(not kernel.available(), reason="compiled kernel unavailable")

CONTROLLERS = ("mifrenn", "adaptive", "oracle", "nominal")
MUS = (0.0, 0.3, 1.0, math.inf)


def _draw(seed: int):
    """One configuration: robot, controller, law, mu, tilt, surface, sensor, integrator, set-points."""
    rng = np.random.default_rng(seed)
    robot = "arm3" if rng.random() < 0.6 else "ur5"
    shape = str(rng.choice(["plane", "plane", "sphere", "cylinder"]))
    sensor = WristSensor(noise=float(rng.choice([0.0, 0.01, 0.03])), bias=float(rng.choice([0.0, 0.01])),
                         cutoff=float(rng.choice([0.0, 100.0])), seed=int(rng.integers(1000)))
    tip = SoftTip(radius=0.015, young_modulus=float(rng.choice([5e4, 1e5, 3e5])), friction=float(rng.choice(MUS)),
                  law=str(rng.choice(["seed", "energy"])), damping=float(rng.choice([0.0, 2.0])))
    sc = PAPER.with_(robot=robot, tip=tip, sensor=sensor, surface_shape=shape,
                     surface_tilt=float(rng.uniform(-0.3, 0.3)) if shape == "plane" else 0.0,
                     surface_radius=float(rng.uniform(0.04, 0.1)),
                     surface_inside=bool(shape != "plane" and rng.random() < 0.3),
                     setpoints=Setpoints(f_n=float(rng.uniform(0.5, 1.5)), f_t=float(rng.uniform(-0.4, 0.4)), ramp=0.2),
                     gains=ForceGains(kv=None if rng.random() < 0.5 else float(rng.uniform(0.5, 3.0)),
                                      ki_n=None, ki_t=None))
    controller = str(rng.choice(CONTROLLERS))
    integrator = str(rng.choice(["euler", "heun", "rk4"]))
    return sc, controller, integrator


def _first_difference(a, b) -> str | None:
    """The first field (and sample) where the two rollouts differ in any bit, or None."""
    if (a.success, a.message) != (b.success, b.message):
        return f"outcome: {a.message!r} vs {b.message!r}"
    fields = [(f, getattr(a, f), getattr(b, f)) for f in ARRAY_FIELDS]
    fields += [(f"internals[{k}]", a.internals[k], b.internals[k]) for k in sorted(b.internals)]
    if sorted(a.internals) != sorted(b.internals):
        return "internals' keys"
    for name, x, y in fields:
        x, y = np.asarray(x), np.asarray(y)
        if x.shape != y.shape:
            return f"{name}: shape {x.shape} vs {y.shape}"
        same = (x == y) | (np.isnan(x) & np.isnan(y)) if x.dtype.kind == "f" else (x == y)
        if not same.all():
            k = int(np.argwhere(~same)[0][0])
            return f"{name} at sample {k}: {x.reshape(len(x), -1)[k]} vs {y.reshape(len(y), -1)[k]}"
    return None


@pytest.mark.parametrize("seed", range(30))
def test_random_configuration_bit_identical(seed):
    sc, controller, integrator = _draw(seed)
    out = [run_scenario(sc, controller, backend=bk, duration=0.4, integrator=integrator) for bk in ("kernel", "python")]
    assert out[0].meta["backend"] == "kernel" and out[1].meta["backend"] == "python"
    assert out[1].success or "surface" in out[1].message or "hemisphere" in out[1].message, out[1].message
    diff = _first_difference(out[0], out[1])
    what = f"{sc.robot} {controller} {sc.tip.law} mu={sc.tip.friction} {sc.surface_shape} {integrator}"
    assert diff is None, f"{what}: {diff}"


def test_the_grazing_start_touches_down_on_the_same_step():
    """UR5, oracle, seed law, mu 0.3, bias 0.01 N through a 100 Hz low-pass, rk4: it starts grazing
    (p ~ 1e-17 m). It touched down one step apart on the two backends (1e-3 N in f_t2) before the
    reference stopped using numpy's @ for the small products."""
    sc = PAPER.with_(robot="ur5", tip=SoftTip(radius=0.015, young_modulus=1e5, friction=0.3),
                     sensor=WristSensor(bias=0.01, cutoff=100.0))
    out = [run_scenario(sc, "oracle", backend=bk, duration=0.6, integrator="rk4") for bk in ("kernel", "python")]
    assert out[1].contact.any() and out[1].success
    assert _first_difference(out[0], out[1]) is None
