r"""Tactile exploration: what a traverse along a surface achieved, and the surface recovered from it.

**The traverse** is the exploring part of a rollout: the samples where the controller regulates a
tangential speed instead of a tangent force (``f_t_des`` is NaN while ``f_n_des`` is set). Over it:

* ``arc_length`` [m]: the length of the path of the true contact point Cs (the logged ``o5``) on the
  surface; ``arc_extent`` [m]: the span of that path along the surface (a there-and-back traverse
  walks its extent twice each round);
* ``rms_normal_error`` [N]: the RMS of f_d − N, N the true normal force (evaluation only);
* ``lift_off_fraction``: the fraction of the traverse's samples out of contact.

**The recovered surface** comes from what a controller reads, never the true shape: the encoders
(q, q̇ through the rigid model: the tip centre :math:`\hat O_4`, its velocity, the tip frame's
rotation R), the nominal tip (radius r̂, modulus Ê) and the wrist reading f (tip frame):

.. math::

    F = R f,\quad \hat s = \frac{v_{O_4}}{\|v_{O_4}\|},\quad
    \hat n = \frac{F - (F\cdot\hat s)\hat s}{\|\cdot\|},\quad \hat N = F\cdot\hat n,\quad
    \hat p = \sqrt{\hat N/(\pi\hat E)},\quad \hat C_s = \hat O_4 - (\hat r - \hat p)\,\hat n.

While the tip slides, friction acts along the motion and the rest of the whole contact force is
normal: removing the part of F along the motion leaves the normal (the seed law's force along link
3 included: its tangential part is along the motion too on the planar arm). The depth is eq. (2)'s
inverse with the nominal modulus (for the seed law N = EπP², whatever θp). Samples where the tip
centre moves slower than 1 mm/s (the direction of motion, hence of friction, is not known there) or
with no measured force are left out. ``shape_error_rms`` [m] is the RMS distance of the recovered
points to the true surface (|φ|: exact for a plane, a sphere and a cylinder), and a circle (or a
sphere, when the points are not in one plane) is fitted to them by linear least squares
(``recovered_radius``, ``recovered_center``): the shape a controller would take for the object.
"""

from __future__ import annotations

import math

import numpy as np

from ..physics.surface import Surface
from ..sim.rollout import Rollout

__all__ = ["traverse_mask", "recover_contact_points", "fit_circle_or_sphere", "contour_summary", "MIN_SPEED"]

MIN_SPEED = 1e-3
"""[m/s] the tip centre's speed under which a sample gives no recovered point (no direction of motion)."""


def traverse_mask(r: Rollout) -> np.ndarray:
    """The exploring samples: the tangential speed is regulated (``f_t_des`` NaN, ``f_n_des`` set)."""
    return np.isnan(r.f_t_des) & np.isfinite(r.f_n_des)


def recover_contact_points(r: Rollout, arm, radius: float, young_modulus: float,
                           mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(points, index)``: the contact points recovered from encoders, nominal tip and wrist (module docstring)."""
    import pinocchio as pin

    model, data, fid = arm.model, arm.model.createData(), arm.tip_frame_id
    sel = np.ones(len(r), bool) if mask is None else np.asarray(mask, bool)
    pts, idx = [], []
    for k in np.flatnonzero(sel):
        J = pin.computeFrameJacobian(model, data, r.q[k], fid, pin.LOCAL_WORLD_ALIGNED)
        M = data.oMf[fid]
        o4, R = np.array(M.translation), np.array(M.rotation)
        v4 = J[:3] @ r.v[k]
        speed = float(np.linalg.norm(v4))
        F = R @ r.wrench[k, :3]
        if speed < MIN_SPEED or not np.linalg.norm(F) > 1e-6:
            continue
        s = v4 / speed
        normal = F - float(F @ s) * s
        nn = float(np.linalg.norm(normal))
        if nn < 1e-9:
            continue
        n_hat = normal / nn
        N_hat = float(F @ n_hat)
        p_hat = math.sqrt(max(N_hat, 0.0) / (math.pi * young_modulus))
        pts.append(o4 - (radius - p_hat) * n_hat)
        idx.append(k)
    return np.array(pts).reshape(-1, 3), np.array(idx, int)


def fit_circle_or_sphere(points: np.ndarray) -> dict:
    r"""The least-squares circle (points in a plane) or sphere through ``points``: ``{"radius", "center", "rms"}``.

    Linear in (c, k): :math:`\|x\|^2 = 2c\cdot x + k`, :math:`R^2 = k + \|c\|^2` (Kåsa), in the
    points' own plane when they span only two dimensions (the planar arm's).
    """
    P = np.asarray(points, float)
    if len(P) < 4:
        return {"radius": None, "center": None, "rms": None}
    mean = P.mean(axis=0)
    U, S, Vt = np.linalg.svd(P - mean, full_matrices=False)
    planar = S[-1] < 1e-6 * max(S[0], 1e-300)
    basis = Vt[:2] if planar else np.eye(3)
    X = (P - mean) @ basis.T
    A = np.column_stack([2.0 * X, np.ones(len(X))])
    sol, *_ = np.linalg.lstsq(A, np.einsum("ij,ij->i", X, X), rcond=None)
    c, k = sol[:-1], sol[-1]
    R = math.sqrt(max(k + float(c @ c), 0.0))
    center = mean + c @ basis
    rms = float(np.sqrt(np.mean((np.linalg.norm(P - center, axis=1) - R) ** 2)))
    return {"radius": R, "center": [float(x) for x in center], "rms": rms}


def contour_summary(r: Rollout, arm, radius: float, young_modulus: float) -> dict | None:
    """The ``"contour"`` block of ``summary.json`` (module docstring), or None without a traverse."""
    mask = traverse_mask(r)
    if not mask.any():
        return None
    surface = Surface.from_description(r.meta.get("surface", {}))
    cs = r.o5[mask & r.contact]
    steps = np.diff(cs, axis=0) if len(cs) > 1 else np.zeros((0, 3))
    length = float(np.sum(np.linalg.norm(steps, axis=1)))
    # the extent: the cumulative travel, signed along the true tangent t1 at each step
    along = []
    for a, d in zip(cs[:-1], steps, strict=False):
        t1 = surface.tangents(surface.normal_at(a))[0] if surface.curved else surface.t1
        along.append(float(t1 @ d))
    s = np.concatenate([[0.0], np.cumsum(along)]) if along else np.zeros(1)
    e_n = r.f_n_des[mask] - r.f_n[mask]
    pts, idx = recover_contact_points(r, arm, radius, young_modulus, mask & r.contact)
    err = np.array([surface.phi(p) for p in pts]) if len(pts) else np.zeros(0)
    fit = fit_circle_or_sphere(pts)
    return {
        "traverse_duration": float(np.sum(mask)) * (float(r.t[1] - r.t[0]) if len(r) > 1 else 0.0),
        "arc_length": length,
        "arc_extent": float(np.ptp(s)),
        "rms_normal_error": float(np.sqrt(np.mean(e_n ** 2))),
        "max_normal_error": float(np.max(np.abs(e_n))),
        "lift_off_fraction": float(np.mean(~r.contact[mask])),
        "slip_fraction": float(np.mean(r.slip[mask])),
        "shape_error_rms": float(np.sqrt(np.mean(err ** 2))) if len(err) else None,
        "shape_error_max": float(np.max(np.abs(err))) if len(err) else None,
        "recovered_points": int(len(pts)),
        "recovered_radius": fit["radius"],
        "recovered_center": fit["center"],
        "true_radius": getattr(surface, "radius", None) if hasattr(surface, "center") else None,  # not a mesh's
        "true_center": list(surface.center) if hasattr(surface, "center") else None,
    }
