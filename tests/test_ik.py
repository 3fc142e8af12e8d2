"""The start pose by inverse kinematics: checked against the contact constraint and Pinocchio's FK."""

import math

import numpy as np
import pinocchio as pin
import pytest
from planar_urdf import planar_urdf

import softtip_pin as st
from softtip_pin.control.gains import model_gains
from softtip_pin.physics.contact import signed_angle
from softtip_pin.robot.ik import IKError, place_tip, solve_contact_pose
from softtip_pin.robot.kinematics import planar_ik
from softtip_pin.robot.robots import load_robot, parse_tip_axis
from softtip_pin.sim.scenario import PAPER

N0, B = np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0])


def _fk(arm, q, axis):
    """Tip centre and tip axis from Pinocchio's forward kinematics (independent of the IK's own calls)."""
    data = arm.model.createData()
    pin.framesForwardKinematics(arm.model, data, q)
    oMf = data.oMf[arm.tip_frame_id]
    return np.array(oMf.translation), oMf.rotation @ (np.asarray(axis) / np.linalg.norm(axis))


@pytest.fixture(scope="module")
def planar4(tmp_path_factory):
    path = tmp_path_factory.mktemp("urdf") / "arm4.urdf"
    path.write_text(planar_urdf([0.3, 0.25, 0.2, 0.15]))
    return st.load_arm(path, tip_frame="TIP")


@pytest.fixture(scope="module")
def planar2(tmp_path_factory):
    path = tmp_path_factory.mktemp("urdf") / "arm2.urdf"
    path.write_text(planar_urdf([0.35, 0.3]))
    return st.load_arm(path, tip_frame="TIP")


def test_shipped_arm_matches_the_closed_form(arm):
    place = place_tip(arm, (1, 0, 0), theta_p=0.3, distance=0.015, reach_x=0.55)
    assert not place.moved
    q_closed = planar_ik(0.55, 0.015, -math.pi / 2 - 0.3)
    assert np.allclose(place.pose.q, q_closed, atol=1e-9)


@pytest.mark.parametrize("robot", ["ur5", "panda", "arm3"])
@pytest.mark.parametrize("theta", [0.0, 0.3, -0.4])
def test_named_robots_touch_at_theta(robot, theta):
    arm, spec = load_robot(robot)
    r = 0.015
    place = place_tip(arm, spec.tip_axis, theta_p=theta, distance=r, reach_x=0.5, q_seed=spec.home)
    o4, u = _fk(arm, place.pose.q, spec.tip_axis)
    s0 = place.contact_point
    assert float(N0 @ (o4 - s0)) == pytest.approx(r, abs=1e-9)  # tip distance = r along the normal
    assert signed_angle(u, N0, B) == pytest.approx(theta, abs=1e-8)  # theta_p = theta_p0
    assert np.allclose(o4 - r * N0, s0, atol=1e-9)  # the contact point is under the tip centre
    lo, hi = arm.lower_limits, arm.upper_limits
    assert np.all(place.pose.q >= lo - 1e-12) and np.all(place.pose.q <= hi + 1e-12)
    if not place.moved:  # reached the wished place: x0 = 0.5 m from the first joint, on the base's plane
        assert s0[2] == pytest.approx(0.0, abs=1e-9)


def test_generated_four_link_arm(planar4):
    place = place_tip(planar4, (1, 0, 0), theta_p=0.3, distance=0.015, reach_x=0.55)
    o4, u = _fk(planar4, place.pose.q, (1, 0, 0))
    assert not place.moved and np.allclose(o4, [0.55, 0.0, 0.015], atol=1e-9)
    assert signed_angle(u, N0, B) == pytest.approx(0.3, abs=1e-9)


def test_two_link_arm_gets_the_plane_under_its_tip(planar2):
    # 2 joints: the angle and the distance use them up, x0 = 0.55 is out of reach with the tip at 0.3 rad
    place = place_tip(planar2, (1, 0, 0), theta_p=0.3, distance=0.015, reach_x=0.55)
    assert place.moved and np.linalg.norm(place.contact_point - place.wished) > 0.1
    o4, u = _fk(planar2, place.pose.q, (1, 0, 0))
    assert float(N0 @ (o4 - place.contact_point)) == pytest.approx(0.015, abs=1e-9)
    assert signed_angle(u, N0, B) == pytest.approx(0.3, abs=1e-9)
    # the elbow stays above the plane
    data = planar2.model.createData()
    pin.forwardKinematics(planar2.model, data, place.pose.q)
    assert all(float(N0 @ (data.oMi[j].translation - place.contact_point)) > 0 for j in (1, 2))


def test_tilted_plane_start_touches_the_true_plane():
    sc, arm, _ = PAPER.with_(robot="ur5", surface_tilt=0.2, surface_height=0.003).prepared()
    surf = sc.surface()
    o4, u = _fk(arm, np.array(sc.q0), sc.tip.axis)
    assert float(surf.n @ (o4 - surf.s0)) == pytest.approx(sc.z0, abs=1e-9)
    # theta_p0 is measured from the nominal (vertical) normal, as it always was for the paper scenario
    assert signed_angle(u, N0, B) == pytest.approx(sc.theta_p0, abs=1e-8)


def test_no_hard_coded_lengths(tmp_path):
    # a 3-link variant with other lengths starts exactly where asked (it started 8 cm off before)
    path = st.write_arm_urdf(tmp_path / "long.urdf", st.ArmParams(l1=0.5, l2=0.35, l3=0.25))
    sc, arm, _ = PAPER.with_(urdf=str(path)).prepared()
    o4, _ = _fk(arm, np.array(sc.q0), (1, 0, 0))
    assert np.allclose(o4, [0.55, 0.0, 0.015], atol=1e-9)


def test_impossible_axis_is_an_error(arm):
    # the shipped arm's y axis is its joints' axis: it can never point down at the plane
    with pytest.raises(IKError, match="--tip-axis"):
        place_tip(arm, (0, 1, 0), theta_p=0.3, distance=0.015, reach_x=0.55)


def test_solver_reports_unconverged(arm):
    pose = solve_contact_pose(arm, (0, 1, 0), theta_p=0.3, max_iter=20)
    assert not pose.converged and pose.contact_error > 0.1


@pytest.mark.parametrize("text,vec", [("x", (1, 0, 0)), ("-z", (0, 0, -1)), ("0 0 2", (0, 0, 1)),
                                      ("1,1,0", (2**-0.5, 2**-0.5, 0)),
                                      # huge and tiny components: the direction, not (0, 0, 0) or a refusal
                                      ("1e308 1e308 0", (2**-0.5, 2**-0.5, 0)), ("-1e-300 0 0", (-1, 0, 0)),
                                      ("-y", (0, -1, 0)), (" +Z ", (0, 0, 1))])
def test_parse_tip_axis(text, vec):
    assert np.allclose(parse_tip_axis(text), vec)


@pytest.mark.parametrize("text", ["w", "0 0 0", "1 2", "nan 0 1", "inf 0 0", "1e999 0 0", "--z", "-w"])
def test_parse_tip_axis_rejects(text):
    with pytest.raises(st.ParameterError, match="tip-axis"):
        parse_tip_axis(text)


@pytest.mark.parametrize("robot", ["arm3", "ur5", "panda", "ur10", "xarm7"])
def test_model_gains_respect_the_sampled_data_bound(robot):
    sc, arm, _ = PAPER.with_(robot=robot).prepared()
    rep = model_gains(arm, np.array(sc.q0), young_modulus=1e5, f_d=1.0, theta_p=0.3, control_period=1e-3)
    M = arm.mass_matrix(np.array(sc.q0))
    K = np.diag(np.broadcast_to(np.asarray(rep.gains.kv, float), (arm.nv,)))
    # the damping's one-period map v+ = (I - T M^-1 K) v neither flips nor grows any joint mode
    eig = np.linalg.eigvals(np.eye(arm.nv) - 1e-3 * np.linalg.solve(M, K))
    assert np.all(eig.real > 0) and np.max(np.abs(eig)) < 1.0
    # and no joint is left with a damping time constant M_ii / K_i above 0.35 s
    assert np.all(np.diag(M) / np.diag(K) <= 0.35 + 1e-9)
    assert 0 < rep.gains.ki_n <= 4.0
    # the integral loop is slower than the contact mode's rate
    assert rep.gains.ki_n / (1 + rep.gains.kp_n) < rep.contact_pole
