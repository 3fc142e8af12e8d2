"""Shared by the plant tests: a push controller, and velocities by finite differences of positions."""

import math

import numpy as np
import pinocchio as pin

from softtip_pin.robot.kinematics import planar_ik


def material_point_velocity(arm, q, v, point_world, eps=1e-6):
    """Velocity of the tip-link material point at ``point_world`` (at q), by central differences along v.

    The point is fixed in the tip frame; its world position is evaluated at q -/+ eps v (Pinocchio's
    integrate, so it works on any joint type) and differenced: an O(eps^2) approximation that shares
    nothing with Plant.rolling_rows.
    """
    model, data, fid = arm.model, arm.model.createData(), arm.tip_frame_id

    def placement(qq):
        pin.framesForwardKinematics(model, data, qq)
        M = data.oMf[fid]
        return M.rotation.copy(), M.translation.copy()

    R0, p0 = placement(q)
    body = R0.T @ (np.asarray(point_world) - p0)
    Ra, pa = placement(pin.integrate(model, q, eps * np.asarray(v)))
    Rb, pb = placement(pin.integrate(model, q, -eps * np.asarray(v)))
    return ((pa + Ra @ body) - (pb + Rb @ body)) / (2 * eps)


class PushController:
    """tau = g(q) - Kv v + tau_c: gravity compensation, damping and a constant push."""

    def __init__(self, arm, tau_c, kv=0.5):
        self.arm, self.tau_c, self.kv = arm, np.asarray(tau_c, float), kv

    def __call__(self, t, q, v, sensors):
        return self.arm.gravity(q) - self.kv * v + self.tau_c


def push_along_link3(arm, theta, young_modulus, f=1.0, radius=0.015, x=0.55):
    """``(q0, tau_c)``: the planar arm at theta_p = ``theta`` where eq. (2) balances a push ``f`` along link 3.

    The depth is eq. (2)'s inverse, sqrt(f cos(theta) / (E pi)); ``tau_c`` pushes the tip along link 3 into
    the plane z = 0 (gravity not included), so the rolling multiplier starts near zero.
    """
    depth = math.sqrt(f * math.cos(theta) / (young_modulus * math.pi))
    q0 = planar_ik(x, radius - depth, -math.pi / 2 - theta)
    J = arm.tip_jacobian(q0)
    return q0, J[:3].T @ (f * arm.tip_rotation(q0)[:, 0])
