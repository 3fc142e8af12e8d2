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
(``recovered_radius``, ``recovered_center``, against ``true_radius``, ``true_center``): the shape a
controller would take for the object.

**On a plane** there is no radius to recover or to compare with: the block reports a flat fit instead,
the least-squares plane through the points (a line when they lie in one plane, the planar arm's:
:func:`fit_plane`) against the true plane, ``recovered_tilt`` [rad] (the angle between the fitted and
the true normal) and ``recovered_offset`` [m] (the fitted plane's height above the true one at the
points' centroid, along the true normal), with ``fit = "plane"``. On every surface
``recovered_curvature`` [1/m] is the fitted circle's (sphere's) 1/R against ``true_curvature``
(0 on a plane): a few 1/m over a traverse of centimetres is flat to the recovery's accuracy (the
sagitta of a 4 cm chord at 1/R = 1 /m is 0.2 mm).

**The traverse's own criterion** (``held``): a traverse is not a step response, nothing about it has
to settle (on a curved surface the normal turns all along, so the force loop sees a disturbance
that grows with the path), so it is judged over the traverse: the RMS normal error at most
:data:`TRAVERSE_BAND` of f_d, no lift-off, and the commanded speed held at the end (the summary's
``slide_speed_held``, within ``SPEED_BAND``). 5 % is the bar the contour scenario was designed to
(docs/scenario.md: 3.1 % for the oracle at 1 cm/s, 5.7 % at 1.5 cm/s, when the damping's resistance
to the motion is too large); ``criterion`` states it in words.
"""

from __future__ import annotations

import math

import numpy as np

from ..physics.surface import Surface
from ..sim.rollout import Rollout

__all__ = ["traverse_mask", "recover_contact_points", "fit_circle_or_sphere", "fit_plane", "contour_summary",
           "traverse_held", "MIN_SPEED", "TRAVERSE_BAND", "TRAVERSE_CRITERION"]

MIN_SPEED = 1e-3
"""[m/s] the tip centre's speed under which a sample gives no recovered point (no direction of motion)."""

TRAVERSE_BAND = 0.05
"""A traverse holds its force when the RMS normal error over it is at most this fraction of f_d."""

TRAVERSE_CRITERION = "RMS |e_n| over the traverse <= 5 % of f_d, no lift-off, speed within 5 % at the end"
"""The traverse's criterion in words (summary.json's ``contour.criterion``, the summary table)."""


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
        return {"radius": None, "center": None, "rms": None, "kind": None}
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
    return {"radius": R, "center": [float(x) for x in center], "rms": rms, "kind": "circle" if planar else "sphere"}


def fit_plane(points: np.ndarray, true_normal) -> dict:
    """The least-squares plane through ``points`` (a line when they lie in one plane): ``{"normal", "point", "rms"}``.

    The normal is the direction of least spread (the second when the points span only a plane, so the
    fitted line's normal lies in the points' plane), signed to agree with ``true_normal``.
    """
    P = np.asarray(points, float)
    if len(P) < 3:
        return {"normal": None, "point": None, "rms": None}
    mean = P.mean(axis=0)
    _, S, Vt = np.linalg.svd(P - mean, full_matrices=False)
    planar = len(S) < 3 or S[-1] < 1e-6 * max(S[0], 1e-300)
    n = Vt[1] if planar else Vt[2]
    if float(n @ np.asarray(true_normal, float)) < 0:
        n = -n
    rms = float(np.sqrt(np.mean(((P - mean) @ n) ** 2)))
    return {"normal": [float(x) for x in n], "point": [float(x) for x in mean], "rms": rms}


def traverse_held(block: dict, f_d: float, speed_held: bool | None) -> bool:
    """The traverse's criterion (module docstring): RMS normal error, lift-off, the speed held."""
    rms = block.get("rms_normal_error")
    return bool(rms is not None and math.isfinite(rms) and rms <= TRAVERSE_BAND * abs(f_d)
                and block.get("lift_off_fraction", 1.0) == 0.0 and speed_held)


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
    f_d = float(np.nanmax(np.abs(r.f_n_des[mask]))) if np.any(np.isfinite(r.f_n_des[mask])) else float("nan")
    block = {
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
        "recovered_curvature": (1.0 / fit["radius"]) if fit["radius"] else None,
        "true_curvature": ((1.0 / float(surface.radius)) if hasattr(surface, "center") else None)
        if surface.curved else 0.0,  # a mesh: no one curvature to compare with
    }
    if surface.curved and hasattr(surface, "center"):
        block.update(fit=fit["kind"], recovered_radius=fit["radius"], recovered_center=fit["center"],
                     true_radius=float(surface.radius), true_center=[float(x) for x in surface.center])
    elif surface.curved:  # a mesh or a height map: the circle fitted, no true radius or centre to hold it to
        block.update(fit=fit["kind"], recovered_radius=fit["radius"], recovered_center=fit["center"],
                     true_radius=None, true_center=None)
    else:  # a plane: no radius to recover, a flat fit against the true plane
        n_true = np.asarray(surface.normal, float)
        flat = fit_plane(pts, n_true)
        tilt = offset = None
        if flat["normal"] is not None:
            tilt = float(np.arccos(np.clip(np.asarray(flat["normal"]) @ n_true, -1.0, 1.0)))
            offset = float(surface.phi(np.asarray(flat["point"])))
        block.update(fit="plane", recovered_normal=flat["normal"], recovered_point=flat["point"],
                     recovered_tilt=tilt, recovered_offset=offset,
                     true_normal=[float(x) for x in n_true], true_point=[float(x) for x in surface.point])
    from .metrics import summarize

    speed_held = summarize(r).get("slide_speed_held")
    block["held"] = traverse_held(block, f_d, speed_held)
    block["criterion"] = TRAVERSE_CRITERION
    return block
