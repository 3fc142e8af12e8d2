r"""Inverse kinematics that puts the soft tip on the plane: Pinocchio, damped least squares.

The start of a scenario is a configuration in which the tip touches a plane (normal
:math:`n`, bend axis :math:`b`) at a chosen contact angle. Nothing here knows a link
length; every quantity comes from Pinocchio's forward kinematics of the URDF.

Tasks, in priority order (each solved in the null space of the ones before it):

1. **the contact** — the tip axis :math:`u = R\,u_{local}` equals
   :math:`u^\* = -\cos\theta_{p0}\,n - \sin\theta_{p0}\,t_1` (:math:`t_1 = b\times n`: the
   angle of :mod:`softtip_pin.physics.contact`, signed about *b*), and, when the plane is given,
   the tip centre's signed distance :math:`n\cdot(O_4 - s_0)` equals ``height`` (= r: touching).
   Rows: :math:`\dot u = -[u]_\times J_\omega\dot q` and :math:`n^\top J_{O_4}\dot q`.
2. **the place** — :math:`O_4` at ``target`` (only its tangential part when the plane is given).
3. **the posture** — stay near the seed configuration.

A step is :math:`\delta q_1 = J_1^{+}e_1`,
:math:`\delta q_2 = (J_2N_1)^{+}(e_2 - J_2\delta q_1)` with damped pseudo-inverses
:math:`J^{+} = J^\top(JJ^\top + \lambda^2 I)^{-1}` and :math:`N_1 = I - J_1^{\dagger}J_1`,
limited to 0.2 rad, integrated on the configuration manifold (continuous joints too) and
clipped to the joint limits. The contact task is the constraint the start must meet; the
place is a wish that a robot with too few joints (a 2-link planar arm) cannot honour, and then
the caller puts the plane under the tip wherever it ended (:func:`place_tip`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._linalg import skew
from ..exceptions import ParameterError, SofttipError
from .model import Arm

__all__ = ["ContactPose", "IKError", "solve_contact_pose", "place_tip", "desired_tip_axis", "reach"]

CONTACT_TOL = 1e-9  # [rad, m] the contact task counts as met below this residual
MAX_STEP = 0.2  # [rad] largest joint step of one iteration


class IKError(SofttipError, ValueError):
    """No configuration puts the tip on the plane at the requested angle."""


@dataclass(frozen=True)
class ContactPose:
    """A solution of :func:`solve_contact_pose`.

    Attributes:
        q: Configuration (nq,).
        o4: Tip centre O4 in the world [m].
        u: Tip axis in the world [-].
        contact_error: Residual of the contact task (angle [rad] and distance [m], stacked norm).
        target_error: Distance from O4 to the place wished for [m] (its tangential part when the
            plane is given).
        iterations: Gauss–Newton iterations used.

    """

    q: np.ndarray
    o4: np.ndarray
    u: np.ndarray
    contact_error: float
    target_error: float
    iterations: int

    @property
    def converged(self) -> bool:
        """True when the contact task is met to :data:`CONTACT_TOL`."""
        return self.contact_error < CONTACT_TOL * 10


def desired_tip_axis(normal, bend_axis, theta_p: float) -> np.ndarray:
    r"""The tip axis at contact angle ``theta_p`` [rad]: :math:`-\cos\theta\,n - \sin\theta\,(b\times n)`."""
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    b = np.asarray(bend_axis, float)
    t1 = np.cross(b, n)
    t1 /= np.linalg.norm(t1)
    return -math.cos(theta_p) * n - math.sin(theta_p) * t1


def _dls(J: np.ndarray, e: np.ndarray, damping: float) -> np.ndarray:
    JJt = J @ J.T
    return J.T @ np.linalg.solve(JJt + damping**2 * np.eye(len(JJt)), e)


def _null(J: np.ndarray) -> np.ndarray:
    return np.eye(J.shape[1]) - np.linalg.pinv(J, rcond=1e-8) @ J


def _limits(arm: Arm) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lower, upper limits and a mask of the configuration entries that are real angles/lengths."""
    m = arm.model
    mask = np.zeros(arm.nq, bool)
    for j in m.joints[1:]:
        if j.nq == 1:  # revolute or prismatic; continuous joints carry (cos, sin): no limits
            mask[j.idx_q] = True
    return np.array(m.lowerPositionLimit), np.array(m.upperPositionLimit), mask


def seed_configuration(arm: Arm) -> np.ndarray:
    """The neutral configuration, moved to the middle of any limit range that excludes it."""
    q = arm.neutral()
    lo, hi, mask = _limits(arm)
    bad = mask & ((q < lo) | (q > hi)) & np.isfinite(lo) & np.isfinite(hi)
    q[bad] = 0.5 * (lo[bad] + hi[bad])
    return q


def solve_contact_pose(arm: Arm, tip_axis, *, theta_p: float, normal=(0.0, 0.0, 1.0),
                       bend_axis=(0.0, 1.0, 0.0), plane_point=None, height: float = 0.0, target=None,
                       q_seed=None, u_star=None, damping: float = 1e-3, max_iter: int = 400) -> ContactPose:
    r"""Damped least squares for a tip that meets the plane at contact angle ``theta_p``.

    Args:
        arm: The robot; its tip frame carries the tip.
        tip_axis: Tip axis in the tip frame (3,) [-].
        theta_p: Contact angle θp0 [rad] of the tip axis from :math:`-n`, signed about ``bend_axis``.
        normal: Plane normal n (into free space) [-].
        bend_axis: Signs θp and fixes :math:`t_1 = b\times n` [-].
        plane_point: A point s0 of the plane [m]; ``None``: the plane is not fixed (no distance task).
        height: Wanted signed distance of O4 from the plane [m] (r: touching).
        target: Where O4 should be [m] (3,); ``None``: no place task.
        q_seed: Start and posture reference (default: :func:`seed_configuration`).
        u_star: The wanted tip axis in the world, if not that of ``theta_p`` about this ``normal``
            (a scenario measures θp0 from the nominal normal while the distance is to a tilted plane).
        damping: λ of the damped pseudo-inverses.
        max_iter: Iteration limit.

    Returns:
        The :class:`ContactPose` reached (check :attr:`ContactPose.converged`).

    """
    pin = arm._pin
    model, data, fid = arm.model, arm.model.createData(), arm.tip_frame_id
    a_loc = np.asarray(tip_axis, float)
    a_loc = a_loc / np.linalg.norm(a_loc)
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    u_star = desired_tip_axis(n, bend_axis, theta_p) if u_star is None else np.asarray(u_star, float)
    s0 = None if plane_point is None else np.asarray(plane_point, float)
    tgt = None if target is None else np.asarray(target, float)
    P_tan = np.eye(3) - np.outer(n, n)
    q = np.array(seed_configuration(arm) if q_seed is None else q_seed, float)
    q_ref = q.copy()
    lo, hi, mask = _limits(arm)

    def residuals(q):
        pin.forwardKinematics(model, data, q)
        oMf = pin.updateFramePlacement(model, data, fid)
        o4, u = np.array(oMf.translation), oMf.rotation @ a_loc
        J = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)
        e1, J1 = [u_star - u], [-skew(u) @ J[3:]]
        if s0 is not None:
            e1.append(np.array([height - n @ (o4 - s0)]))
            J1.append((n @ J[:3])[None, :])
        e1, J1 = np.concatenate(e1), np.vstack(J1)
        if tgt is None:
            e2, J2 = np.zeros(0), np.zeros((0, arm.nv))
        elif s0 is not None:
            e2, J2 = P_tan @ (tgt - o4), P_tan @ J[:3]
        else:
            e2, J2 = tgt - o4, J[:3]
        return o4, u, e1, J1, e2, J2

    def step(J1, e1, J2, e2, posture):
        dq = _dls(J1, e1, damping)
        N1 = _null(J1)
        if len(e2):
            dq = dq + N1 @ _dls(J2 @ N1, e2 - J2 @ dq, damping)
            N12 = _null(np.vstack([J1, J2]))
        else:
            N12 = N1
        return dq + 0.1 * N12 @ posture

    # velocity index of each limited configuration entry (joints with nq = nv = 1)
    v_of_q = {j.idx_q: j.idx_v for j in model.joints[1:] if j.nq == 1}
    it = 0
    for it in range(1, max_iter + 1):  # noqa: B007 - it is reported
        o4, u, e1, J1, e2, J2 = residuals(q)
        posture = pin.difference(model, q, q_ref)
        dq = step(J1, e1, J2, e2, posture)
        # active set: a joint held at a limit that the step pushes further out is frozen (its column
        # removed) and the step recomputed, so the other joints take over instead of stalling
        frozen = np.zeros(arm.nv, bool)
        for _ in range(arm.nv):
            out = np.zeros(arm.nv, bool)
            for iq, iv in v_of_q.items():
                if mask[iq] and ((q[iq] <= lo[iq] + 1e-12 and dq[iv] < 0) or (q[iq] >= hi[iq] - 1e-12 and dq[iv] > 0)):
                    out[iv] = True
            if not (out & ~frozen).any():
                break
            frozen |= out
            keep = (~frozen).astype(float)
            dq = step(J1 * keep, e1, J2 * keep, e2, posture * keep) * keep
        big = float(np.max(np.abs(dq))) if dq.size else 0.0
        if big > MAX_STEP:
            dq *= MAX_STEP / big
        q = np.array(pin.integrate(model, q, dq))
        q[mask] = np.clip(q[mask], lo[mask], hi[mask])
        if big < 1e-12 or (big < 1e-9 and float(np.linalg.norm(e1)) < CONTACT_TOL):
            break
    else:
        it = max_iter
    o4, u, e1, _, e2, _ = residuals(q)
    return ContactPose(q=q, o4=o4, u=u, contact_error=float(np.linalg.norm(e1)),
                       target_error=float(np.linalg.norm(e2)) if len(e2) else 0.0, iterations=it)


def _chain_joint_origins(arm: Arm, q) -> list[np.ndarray]:
    """World origins of the joints that move the tip frame, base first."""
    pin = arm._pin
    data = arm.model.createData()
    pin.forwardKinematics(arm.model, data, q)
    j = arm.model.frames[arm.tip_frame_id].parentJoint
    chain = []
    while j > 0:
        chain.append(np.array(data.oMi[j].translation))
        j = arm.model.parents[j]
    return chain[::-1]


def reach(arm: Arm, q=None) -> tuple[float, np.ndarray]:
    """An upper bound of the tip's reach [m] and the origin of the first joint that moves it [m].

    The bound is the sum of the distances between successive joint origins of the tip's chain
    and from the last one to the tip centre (a property of the URDF, not of a pose).
    """
    q = seed_configuration(arm) if q is None else q
    pts = _chain_joint_origins(arm, q)
    if not pts:
        raise ParameterError("tip frame", arm.tip_frame, "a frame moved by at least one joint")
    pts.append(arm.tip_position(q))
    return float(sum(np.linalg.norm(b - a) for a, b in zip(pts[:-1], pts[1:], strict=False))), pts[0]


def clearance(arm: Arm, q, normal, plane_point) -> float:
    """Smallest signed distance of the tip chain's joint origins from the plane [m] (> 0: above it)."""
    n = np.asarray(normal, float)
    s0 = np.asarray(plane_point, float)
    return min(float(n @ (p - s0)) for p in _chain_joint_origins(arm, q))


@dataclass(frozen=True)
class Placement:
    """Where a scenario's tip starts: the pose and the nominal contact point under it.

    Attributes:
        pose: The :class:`ContactPose` on the nominal (untilted, unshifted) plane.
        contact_point: The point of the nominal plane under the tip centre [m] (O5 at the start).
        wished: The contact point asked for [m].
        moved: True when the robot could not reach ``wished`` with the tip at θp0 and the plane
            was put under the tip where the IK left it.

    """

    pose: ContactPose
    contact_point: np.ndarray
    wished: np.ndarray
    moved: bool


def place_tip(arm: Arm, tip_axis, *, theta_p: float, distance: float, reach_x: float | None,
              normal=(0.0, 0.0, 1.0), bend_axis=(0.0, 1.0, 0.0), plane_height: float = 0.0,
              q_seed=None, tol: float = 1e-4) -> Placement:
    """Choose the start: the tip at θp0 above the nominal plane, at a place the robot reaches.

    The wished contact point lies on the plane of height ``plane_height`` [m] along ``normal``,
    ``reach_x`` [m] from the first joint's axis along the robot's forward direction (the
    horizontal direction from that joint to the tip at the seed; +x if the tip is above it).
    ``reach_x = None`` takes 0.6 of :func:`reach`. The IK first tries to touch the plane there;
    a robot that cannot (too few joints, or out of reach) is solved for the angle and the place
    alone, and the plane goes under its tip wherever it came nearest to the wished point
    (``moved``): a 2-link arm then stands with its elbow open instead of folded against a plane at
    its base's height. Among seeds (the given one, the neutral
    one, eight seeded random ones) the first whose joints all stay above the plane wins.

    Raises:
        IKError: No seed gives the contact angle (the tip axis cannot point that way).

    """
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    seeds = [] if q_seed is None else [np.asarray(q_seed, float)]
    seeds.append(seed_configuration(arm))
    rng = np.random.default_rng(0)
    lo, hi, mask = _limits(arm)
    for _ in range(8):
        q = arm._pin.neutral(arm.model).copy()
        q = np.array(arm._pin.integrate(arm.model, q, rng.uniform(-math.pi, math.pi, arm.nv)))
        q[mask] = np.clip(q[mask], np.maximum(lo[mask], -math.pi), np.minimum(hi[mask], math.pi))
        seeds.append(q)
    R, base = reach(arm, seeds[0])
    fwd = P = arm.tip_position(seeds[0]) - base
    fwd = P - (P @ n) * n
    if np.linalg.norm(fwd) < 1e-2:
        fwd = np.cross(bend_axis, n)
    fwd = fwd / np.linalg.norm(fwd)
    dist = 0.6 * R if reach_x is None else float(reach_x)
    base_on_plane = base - (base @ n - plane_height) * n
    wished = base_on_plane + dist * fwd
    plane_point = wished
    best = None
    for fixed in (True, False):
        for q0 in seeds:
            kw = dict(theta_p=theta_p, normal=n, bend_axis=bend_axis, q_seed=q0,
                      target=wished + distance * n)
            pose = solve_contact_pose(arm, tip_axis, plane_point=plane_point if fixed else None,
                                      height=distance, **kw)
            if not pose.converged:
                continue
            cp = pose.o4 - distance * n
            clear = clearance(arm, pose.q, n, cp)
            # joints above the plane first, then the place (a plane at the wished height wins ties)
            score = (clear < -1e-9, pose.target_error > tol, pose.target_error)
            if best is None or score < best[0]:
                best = (score, pose, cp)
            if score[:2] == (False, False):
                break
        if best is not None and best[0][:2] == (False, False):
            break
    if best is None:
        ax = " ".join(f"{float(c):g}" for c in np.asarray(tip_axis, float))
        nn = " ".join(f"{float(c):g}" for c in n)
        raise IKError(f"no configuration of {Path(arm.urdf_path).name} points the tip axis ({ax}) of frame "
                      f"'{arm.tip_frame}' at theta_p0 = {theta_p:g} rad from the plane normal ({nn}); choose another "
                      "--tip-axis, --tip-frame or --theta0")
    _, pose, cp = best
    moved = float(np.linalg.norm(cp - wished)) > tol
    return Placement(pose=pose, contact_point=cp if moved else wished, wished=wished, moved=moved)
