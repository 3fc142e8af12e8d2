"""softtip bench: the JSON has exactly the issue's keys, and the numbers are what they claim."""

import json
import subprocess
import sys

import pytest

from softtip_pin.sim import kernel
from softtip_pin.studies.bench import KEYS, CheapController, mjcf

pytestmark = pytest.mark.skipif(not kernel.available(), reason="compiled kernel unavailable")


def test_bench_json_has_exactly_the_keys():
    res = subprocess.run([sys.executable, "-m", "softtip_pin", "bench", "--json", "--repeat", "1", "--duration", "0.2"],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert tuple(out) == KEYS
    assert out["us_per_step"] > 0 and out["floor_us_per_step"] > 0
    assert out["realtime_factor"] == pytest.approx(1e3 / out["us_per_step"])
    assert out["ratio_to_floor"] == pytest.approx(out["us_per_step"] / out["floor_us_per_step"])
    assert out["python_us_per_step"] > out["us_per_step"]
    try:
        import mujoco  # noqa: F401
    except ImportError:
        assert out["ratio_to_mujoco"] is None and "MuJoCo is not installed" in res.stderr
    else:
        assert out["ratio_to_mujoco"] > 0 and out["ratio_to_mujoco_native"] > 0
    assert out["contact_fraction"] >= 0.95  # case (c) presses the tip on the plane (issue 22)


def test_contact_push_presses_the_tip_at_one_newton(arm):
    """Case (c)'s law (gravity compensation, damping, J^T(q0)(0, -1 N)) ends at rest pressing ~1 N on both backends."""
    import numpy as np

    from softtip_pin.physics.plant import Plant
    from softtip_pin.sim.scenario import PAPER
    from softtip_pin.sim.simulate import simulate
    from softtip_pin.studies.bench import contact_push

    sc, arm, _ = PAPER.prepared(arm)
    q0, v0 = sc.initial_state(arm)
    push = contact_push(arm, q0)
    np.testing.assert_allclose(push, arm.tip_jacobian(q0)[:3].T @ [0.0, 0.0, -1.0], rtol=0, atol=1e-15)
    plant = Plant(arm, sc.tip, sc.surface())
    for backend in ("kernel", "python"):
        r = simulate(arm, sc.tip, sc.surface(), CheapController(arm, push=push), q0, v0, 3.0, plant=plant,
                     backend=backend)
        assert np.mean(r.contact) >= 0.99
        assert r.f_n[-1] == pytest.approx(1.0, abs=0.1)  # the push is along the normal at q0; the arm rolls a bit


def test_cheap_controller_holds_the_arm(arm):
    """Gravity compensation: the torque at rest is g(q) plus the push."""
    import numpy as np

    c = CheapController(arm, kv=1.0, push=(0.0, 0.0, -0.05))
    q = arm.neutral()
    assert np.allclose(c(0.0, q, np.zeros(3), None), arm.gravity(q) + [0, 0, -0.05])


def test_mujoco_model_is_the_shipped_arm(arm):
    mujoco = pytest.importorskip("mujoco", reason="pip install 'softtip-pin[bench]'")
    m = mujoco.MjModel.from_xml_string(mjcf())
    assert m.nv == arm.nv
    assert sum(m.body_mass) == pytest.approx(arm.total_mass, rel=1e-9)
