"""Shared by the plant tests: a push controller, and velocities by finite differences of positions."""

import numpy as np
import pinocchio as pin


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
