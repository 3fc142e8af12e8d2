"""The robot model as the compiled kernel holds it (kernel/src/model.cpp) against the pin.Model.

The model crosses as the pinocchio::Model behind ``arm.model``, copied in C++: the copy is compared
field by field (sizes, joint types, placements, inertias, limits, frames, gravity) for every robot the
project ships or names, and for hand-built models with every other joint type of Pinocchio. The
kernel's own passes over those joints (the dynamics terms, the frame Jacobian) are compared with
Pinocchio's to the bit, and a passive rollout with contact with the Python backend's. A joint the
kernel was not compiled for (by default: any a URDF cannot make; always composite and mimic) is
refused by name, and simulate() runs such a model on the Python backend.
"""

import math
import warnings

import numpy as np
import pytest

import softtip_pin as st
from softtip_pin.exceptions import ParameterError
from softtip_pin.robot.model import Arm
from softtip_pin.sim import kernel
from softtip_pin.sim.rollout import ARRAY_FIELDS

pin = pytest.importorskip("pinocchio")

pytestmark = pytest.mark.skipif(not kernel.available(), reason=f"compiled kernel unavailable: "
                                f"{kernel.unavailable_reason()} (pip install . with a C++ compiler)")

LIMITS = ("lowerPositionLimit", "upperPositionLimit", "positionLimitMargin", "lowerVelocityLimit",
          "upperVelocityLimit", "lowerEffortLimit", "upperEffortLimit", "lowerDryFrictionLimit",
          "upperDryFrictionLimit", "damping", "armature", "rotorInertia", "rotorGearRatio")


def _inertia(inertia) -> dict:
    return {"mass": inertia.mass, "lever": np.array(inertia.lever), "inertia": np.array(inertia.inertia)}


def python_fields(model) -> dict:
    """The pin.Model read from Python, in the layout of the kernel's model_fields."""
    out = {k: getattr(model, k) for k in ("name", "nq", "nv", "nvExtended", "njoints", "nbodies", "nframes")}
    out.update(names=list(model.names), parents=[int(p) for p in model.parents], idx_qs=list(model.idx_qs),
               nqs=list(model.nqs), idx_vs=list(model.idx_vs), nvs=list(model.nvs))
    out["joints"] = [""] + [j.shortname() for j in list(model.joints)[1:]]
    out["jointPlacements"] = [M.homogeneous for M in model.jointPlacements]
    out["inertias"] = [_inertia(i) for i in model.inertias]
    out["frames"] = [{"name": f.name, "type": int(f.type), "parentJoint": int(f.parentJoint),
                      "parentFrame": int(f.parentFrame), "placement": f.placement.homogeneous,
                      "inertia": _inertia(f.inertia)} for f in model.frames]
    out.update({k: np.array(getattr(model, k)) for k in LIMITS})
    out["gravity"] = model.gravity.vector
    return out


def assert_same(a, b, where="model"):
    """Equal to the bit (NaN and inf included), recursively."""
    if isinstance(b, dict):
        assert sorted(a) == sorted(b), where
        for k in b:
            assert_same(a[k], b[k], f"{where}.{k}")
    elif isinstance(b, list):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{where}[{i}]")
    elif isinstance(b, np.ndarray):
        assert np.shape(a) == b.shape and np.array_equal(a, b, equal_nan=True), where
    else:
        assert a == b or (isinstance(b, float) and math.isnan(b) and math.isnan(a)), (where, a, b)


def _se3(rng):
    return pin.SE3(pin.exp3(rng.standard_normal(3) * 0.7), rng.standard_normal(3) * 0.2)


def _inertia_random(rng):
    return pin.Inertia(0.5 + rng.random(), rng.standard_normal(3) * 0.05, np.diag(0.01 + 0.02 * rng.random(3)))


def chain_model(joints, seed=0):
    """A chain of ``joints`` (pin.JointModel...), random placements and inertias, a 'tip' frame at the end."""
    rng = np.random.default_rng(seed)
    model = pin.Model()
    model.name = "chain"
    parent, frame = 0, 0
    for i, jm in enumerate(joints):
        parent = model.addJoint(parent, jm, _se3(rng), f"j{i}")
        model.appendBodyToJoint(parent, _inertia_random(rng), pin.SE3.Identity())
        frame = model.addJointFrame(parent, frame)
        frame = model.addBodyFrame(f"body{i}", parent, pin.SE3.Identity(), frame)
    model.addFrame(pin.Frame("tip", parent, frame, _se3(rng), pin.FrameType.OP_FRAME))
    model.armature[:] = rng.random(model.nv) * 0.01
    model.damping[:] = rng.random(model.nv)
    model.gravity.linear = np.array([0.3, -0.2, -9.81])
    return model


def hand_arm(model) -> Arm:
    return Arm(model, "<hand-built>", "tip", None)


AXIS = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
HAND_BUILT = {  # every joint type of Pinocchio's default collection but composite and mimic
    "free-flyer": [pin.JointModelFreeFlyer(), pin.JointModelRY()],
    "spherical": [pin.JointModelRZ(), pin.JointModelSpherical(), pin.JointModelSphericalZYX()],
    "planar": [pin.JointModelPlanar(), pin.JointModelRX()],
    "prismatic": [pin.JointModelPX(), pin.JointModelPY(), pin.JointModelPZ(), pin.JointModelPrismaticUnaligned(AXIS)],
    "helical": [pin.JointModelHX(0.1), pin.JointModelHY(-0.2), pin.JointModelHZ(0.05),
                pin.JointModelHelicalUnaligned(AXIS, 0.3)],
    "universal": [pin.JointModelRY(), pin.JointModelUniversal(np.array([1.0, 0, 0]), np.array([0, 0.6, 0.8]))],
    "translation": [pin.JointModelTranslation(), pin.JointModelRevoluteUnaligned(AXIS)],
    "ellipsoid": [pin.JointModelEllipsoid(0.1, 0.2, 0.3), pin.JointModelRZ()],
    "continuous": [pin.JointModelRUBX(), pin.JointModelRUBY(), pin.JointModelRUBZ()],
}

# the unaligned continuous joint (Python cannot set its axis): from a URDF, as Pinocchio's parser makes it
URDF_UNALIGNED = """<robot name="unaligned">
  <link name="base"/>
  <link name="l1"><inertial><mass value="1.2"/><origin xyz="0.1 0.02 0"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.015"/></inertial></link>
  <link name="l2"><inertial><mass value="0.7"/><origin xyz="0.2 0 0.01"/>
    <inertia ixx="0.004" ixy="0" ixz="0" iyy="0.005" iyz="0" izz="0.006"/></inertial></link>
  <joint name="j1" type="continuous"><parent link="base"/><child link="l1"/><axis xyz="0.3 -0.5 0.8"/></joint>
  <joint name="j2" type="prismatic"><parent link="l1"/><child link="l2"/><origin xyz="0.3 0 0"/>
    <axis xyz="0.6 0 0.8"/><limit lower="-0.1" upper="0.2" effort="5" velocity="1"/></joint>
</robot>"""


def _shipped(name):
    from softtip_pin.robot.robots import load_robot

    if name == "continuous-pendulum":
        return st.load_arm(st.example_robot_urdf("double_pendulum_description", "double_pendulum_continuous.urdf"),
                           tip_frame="link2")
    return load_robot(name)[0]


SHIPPED = ("arm3", "ur5", "panda", "continuous-pendulum")


def _unaligned_arm():
    model = pin.buildModelFromXML(URDF_UNALIGNED)
    model.addFrame(pin.Frame("tip", 2, len(model.frames) - 1, pin.SE3(np.eye(3), np.array([0.25, 0, 0])),
                             pin.FrameType.OP_FRAME))
    return hand_arm(model)


def _arm(name):
    if name == "unaligned":
        return _unaligned_arm()
    return _shipped(name) if name in SHIPPED else hand_arm(chain_model(HAND_BUILT[name]))


def _plant(arm):
    return st.Plant(arm, st.SoftTip(radius=0.015, young_modulus=1e5, axis=(1, 0, 0)), st.Surface())


URDF_JOINTS = {"JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned", "JointModelRUBX",
               "JointModelRUBY", "JointModelRUBZ", "JointModelRevoluteUnboundedUnaligned", "JointModelPX",
               "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned", "JointModelFreeFlyer",
               "JointModelPlanar"}


def _kernel_plant_or_refused(arm):
    """The kernel's plant, or (a joint it was not built for) the refusal checked and the test skipped."""
    joints = {j.shortname() for j in list(arm.model.joints)[1:]}
    built = set(kernel._load().KERNEL_JOINTS)
    assert URDF_JOINTS <= built and not built & {"JointModelComposite", "JointModelMimic"}
    if joints <= built:
        assert kernel.unsupported_reason(arm) == ""
        return kernel.kernel_plant(_plant(arm))
    missing = sorted(joints - built)[0]
    assert missing in kernel.unsupported_reason(arm)
    with pytest.raises(ParameterError, match=missing):
        kernel.kernel_plant(_plant(arm))
    pytest.skip(f"{missing}: this kernel was built without it (-Ccmake.define.SOFTTIP_ALL_JOINTS=ON); refused")


@pytest.mark.parametrize("name", SHIPPED + tuple(HAND_BUILT) + ("unaligned",))
def test_kernel_model_is_the_pin_model_field_by_field(name):
    arm = _arm(name)
    kp = _kernel_plant_or_refused(arm)
    assert_same(kernel._load().model_fields(kp), python_fields(arm.model), name)


@pytest.mark.parametrize("name", tuple(HAND_BUILT) + ("unaligned", "panda"))
def test_kernel_passes_are_pinocchio_to_the_bit_on_every_joint(name):
    """dynamics_terms against computeAllTerms, frame_jacobian against computeFrameJacobian."""
    arm = _arm(name)
    model, data = arm.model, arm.model.createData()
    kp = _kernel_plant_or_refused(arm)
    rng = np.random.default_rng(7)
    for _ in range(10):
        q = pin.randomConfiguration(model, -np.ones(model.nq), np.ones(model.nq))
        v = rng.standard_normal(model.nv)
        M, nle, J, kinetic, potential = kp.rigid_terms(q, v)
        pin.computeAllTerms(model, data, q, v)
        assert np.array_equal(M, np.triu(data.M)) and np.array_equal(nle, data.nle)
        assert np.array_equal(J, data.J)
        assert kinetic == data.kinetic_energy and potential == data.potential_energy
        Jf, oMf = kp.frame_jacobian(q)
        d2 = model.createData()
        Jp = pin.computeFrameJacobian(model, d2, q, arm.tip_frame_id, pin.LOCAL_WORLD_ALIGNED)
        assert np.array_equal(Jf, Jp) and np.array_equal(oMf, d2.oMf[arm.tip_frame_id].homogeneous)


def _close(a, b, tol):
    """|a - b| <= tol max(1, max |b|) (radians, m/s, newtons: an absolute floor at the unit)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert a.shape == b.shape and np.array_equal(np.isnan(a), np.isnan(b))
    if not b.size or np.isnan(b).all():
        return True
    return float(np.nanmax(np.abs(a - b))) <= tol * max(1.0, float(np.nanmax(np.abs(b))))


@pytest.mark.parametrize("name", ["free-flyer", "spherical", "planar", "helical", "universal", "ellipsoid"])
def test_passive_rollout_on_every_joint_agrees_with_the_python_backend(name):
    """A passive chain dropped onto a plane (contact at start or on the way) under both backends.

    Revolute, prismatic and continuous chains agree to the bit (tests/test_kernel.py); a free-flyer,
    spherical or helical joint differs in the last bits (1e-16 in q, the same before the model crossed
    as the C++ object), so the agreement asked here is 1e-10 relative.
    """
    arm = _arm(name)
    _kernel_plant_or_refused(arm)
    q0 = pin.neutral(arm.model)
    down = arm.tip_rotation(q0).T @ np.array([0.0, 0.0, -1.0])  # the tip axis points at the plane
    tip = st.SoftTip(radius=0.015, young_modulus=1e5, friction=0.3, axis=tuple(down))
    height = float(arm.tip_position(q0)[2])
    surface = st.Surface(point=(0, 0, height - 0.012), normal=(0, 0, 1))
    runs = [st.simulate(arm, tip, surface, st.zero_torque, q0, duration=0.3, dt=1e-3, backend=bk,
                        raise_on_error=False) for bk in ("kernel", "python")]
    a, b = runs
    assert a.success == b.success and a.message == b.message and b.contact.any()
    assert np.array_equal(a.contact, b.contact) and np.array_equal(a.slip, b.slip)
    for f in ARRAY_FIELDS:
        assert _close(getattr(a, f), getattr(b, f), 1e-10), (name, f)


def _composite_arm():
    comp = pin.JointModelComposite(2)
    comp.addJoint(pin.JointModelRX())
    comp.addJoint(pin.JointModelRY(), pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.1])))
    return hand_arm(chain_model([pin.JointModelRZ(), comp]))


def _mimic_arm():
    model = chain_model([pin.JointModelRZ(), pin.JointModelRY()])
    rng = np.random.default_rng(1)
    jid = model.addJoint(2, pin.JointModelMimic(model.joints[2], 2.0, 0.1), _se3(rng), "mimic")
    model.appendBodyToJoint(jid, _inertia_random(rng), pin.SE3.Identity())
    model.addFrame(pin.Frame("tip", jid, 0, _se3(rng), pin.FrameType.OP_FRAME))
    return Arm(model, "<hand-built>", "tip", None)


@pytest.mark.parametrize("make, joint", [(_composite_arm, "JointModelComposite"), (_mimic_arm, "JointModelMimic")])
def test_composite_and_mimic_joints_are_refused_by_the_kernel(make, joint):
    """Never compiled for (each holds any joint: the whole collection again); the Python backend runs them."""
    arm = make()
    why = kernel.unsupported_reason(arm)
    assert joint in why and "not built for" in why
    with pytest.raises(ParameterError, match=joint):
        kernel.kernel_plant(_plant(arm))
    q0 = pin.neutral(arm.model)
    tip, surface = st.SoftTip(radius=0.015, young_modulus=1e5), st.Surface(point=(0, 0, -5.0))
    with pytest.raises(ParameterError, match=joint):
        st.simulate(arm, tip, surface, st.zero_torque, q0, duration=0.01, backend="kernel")
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        if joint == "JointModelMimic":  # the Python backend's computeAllTerms refuses it in turn
            with pytest.raises(RuntimeError, match="Mimic"):
                st.simulate(arm, tip, surface, st.zero_torque, q0, duration=0.01)
        else:
            r = st.simulate(arm, tip, surface, st.zero_torque, q0, duration=0.01)
            assert r.meta["backend"] == "python" and r.success
    assert any(joint in str(w.message) and "Python backend" in str(w.message) for w in seen)


def test_the_kernel_takes_only_a_pin_model():
    with pytest.raises(TypeError, match="pinocchio.Model"):
        kernel._load().unsupported_joint("not a model")
