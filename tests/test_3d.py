"""The soft tip and the controllers on a 6-DoF URDF in 3-D: UR5's tool0 as the tip frame."""

import numpy as np
import pytest
from plant_helpers import material_point_velocity

import softtip_pin as st
from softtip_pin.control.controllers import ForceGains, NominalContact, Setpoints
from softtip_pin.control.factory import make_controller
from softtip_pin.studies.metrics import summarize

Q0 = np.array([0.3, -1.7, 1.9, -1.77, -1.5708, 0.0])  # tool0's z axis points down


@pytest.fixture(scope="module")
def ur5():
    arm = st.load_arm(st.example_robot_urdf("ur_description", "ur5_robot.urdf"), tip_frame="tool0")
    tip = st.SoftTip(radius=0.015, young_modulus=1e5, axis=(0, 0, 1))  # tool0's z axis plays link 3's role
    o4 = arm.tip_position(Q0)
    surface = st.Surface(point=(0, 0, o4[2] - 0.015), normal=(0, 0, 1))  # touching
    return arm, tip, surface, st.Plant(arm, tip, surface)


def test_two_rolling_rows_in_3d(ur5):
    _, _, _, plant = ur5
    assert list(plant.rows) == [0, 1]


def test_rolling_holds_both_tangents(ur5):
    arm, tip, surface, plant = ur5
    ctrl = make_controller("nominal", arm, nominal=NominalContact(axis=(0, 0, 1)), setpoints=Setpoints(1.0, 0.0),
                           gains=ForceGains(kv=6.0))
    r = st.simulate(arm, tip, surface, ctrl, Q0, duration=1.0, plant=plant, control_period=1e-3, integrator="heun")
    rolling = r.contact & ~r.slip
    assert rolling.sum() > 500
    for q, v, o5 in zip(r.q[rolling], r.v[rolling], r.o5[rolling], strict=True):
        v_mat = material_point_velocity(arm, q, v, o5)  # finite differences of its position
        assert np.abs(v_mat[:2]).max() < 1e-6  # both tangents (t1 = x, t2 = y) hold


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["oracle", "mifrenn"])
def test_force_regulation_on_ur5(ur5, controller):
    arm, tip, surface, plant = ur5
    ctrl = make_controller(controller, arm, plant, nominal=NominalContact(axis=(0, 0, 1)),
                           setpoints=Setpoints(1.0, 0.2), gains=ForceGains(kv=6.0))
    r = st.simulate(arm, tip, surface, ctrl, Q0, duration=5.0, plant=plant, control_period=1e-3, integrator="heun")
    s = summarize(r)
    assert s["converged"] and s["settling"] < 4.0, s
    assert abs(r.f_t2[-1]) < 0.02  # the second tangent (not regulated) stays near zero
