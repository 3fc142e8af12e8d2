r"""Contact events of :func:`~softtip_pin.simulate` (``kernel/include/softtip/events.hpp``).

* :func:`start_of_step`: the tangential mode for the coming step. Touchdown rolls at once when the
  tip is (nearly) not sliding, after an energy-decreasing projection of the slip velocity; a slip
  ends only when the slip velocity reverses (never by a speed threshold: that would be stiction);
  rolling turns into slip when the whole tangential force leaves Coulomb's cone.
* :func:`step_with_events`: one step with that mode frozen, where the slip-stop instant inside the
  step is located (linear interpolation of the slip velocity) and the step is finished rolling;
  a step in which contact is made or broken is redone in ``SUBSTEPS`` pieces (the force law is only
  C¹ at p = 0), and a stiff moment of contact (an impact) in up to ``MAX_PIECES`` pieces from the
  step's own error estimate :math:`\tfrac12 h\,\|a_{end} - a_{start}\|` (docs/integrator.md).
"""

from __future__ import annotations

import math

import numpy as np

from .._linalg import dot, norm2
from .integrators import step
from .plant import FREE, SLIP, STICK

__all__ = ["SUBSTEPS", "SUBSTEP_TOL", "MAX_PIECES", "cone_broken", "cone_ratio", "start_of_step",
           "step_with_events"]

SUBSTEPS = 10  # steps in which contact is made or broken are redone in this many pieces
SUBSTEP_TOL = 3e-4  # [rad/s] a contact step whose error estimate 0.5 dt |a_end - a_start| exceeds it is split
MAX_PIECES = 64  # at most this many pieces of one step


def cone_broken(ev, mu: float) -> np.ndarray | None:
    """The slip direction when the whole tangential force leaves Coulomb's cone |T| <= mu N, else None."""
    T = ev.tangent
    T_norm = norm2(T[0], T[1])
    if T_norm > mu * ev.normal * (1.0 + 1e-9) + 1e-12:
        return -T / T_norm  # the tip slips against the force the surface would have to supply
    return None


def cone_ratio(ev, mu: float) -> float:
    """|T| / (mu N): at most 1 while Coulomb's law holds (0/0 counts as 0: nothing to transmit)."""
    T_norm = norm2(ev.tangent[0], ev.tangent[1])
    if T_norm <= 1e-12 or mu == math.inf:
        return 0.0
    return T_norm / (mu * ev.normal) if mu * ev.normal > 0.0 else math.inf


def start_of_step(plant, q: np.ndarray, v: np.ndarray, tau: np.ndarray, mode: int, slip_dir: np.ndarray):
    """The mode at the start of a step: returns ``(ev, v, mode, slip_dir)`` (v projected on touchdown)."""
    mu = plant.mu
    ev = plant.evaluate(q, v, tau, mode, slip_dir)
    if ev.p <= 0.0:
        return ev, v, FREE, slip_dir
    if mode == FREE or mode == SLIP:
        vs = ev.v_slip
        speed = norm2(vs[0], vs[1])
        if mode == FREE:
            to_stick = speed <= plant.stick_velocity or mu == math.inf
        else:
            to_stick = dot(vs, slip_dir) <= 0.0
        if mu > 0.0 and to_stick:
            v = plant.project_to_rolling(q, v)
            mode = STICK
        elif mode == FREE:
            mode, slip_dir = SLIP, vs / speed if speed > 0.0 else np.array([1.0, 0.0])
        ev = plant.evaluate(q, v, tau, mode, slip_dir)
    if mode == STICK and math.isfinite(mu):
        new_dir = cone_broken(ev, mu)
        if new_dir is not None:
            mode, slip_dir = SLIP, new_dir
            ev = plant.evaluate(q, v, tau, mode, slip_dir)
    return ev, v, mode, slip_dir


def step_with_events(plant, integrator: str, q: np.ndarray, v: np.ndarray, tau: np.ndarray, ev, mode: int,
                     slip_dir: np.ndarray, dt: float, in_contact: bool, substep_tol: float):
    """One step from (q, v), ``ev`` the start-of-step evaluation: ``(q_new, v_new, mode, slip_dir, extra_pieces)``."""
    mu = plant.mu
    vs_start = dot(ev.v_slip, slip_dir) if mode == SLIP else 0.0
    ev_qdd = ev.qdd.copy()
    q_new, v_new = step(plant, integrator, q, v, tau, mode, slip_dir, ev_qdd, dt)
    split = False  # the slip stopped inside the step, which was split there
    if mode == SLIP and integrator != "euler" and mu > 0.0:  # frictionless: the tip never sticks
        vs_end = dot(plant.state.v_slip, slip_dir)  # last stage: the end of the step
        if vs_start > 0.0 and vs_end <= 0.0:
            # the slip stops inside the step: integrate to the (linearly interpolated) instant,
            # switch to rolling there, and finish the step in the new mode
            h1 = dt * vs_start / (vs_start - vs_end)
            q1, v1 = step(plant, integrator, q, v, tau, mode, slip_dir, None, h1)
            v1 = plant.project_to_rolling(q1, v1)
            mode = STICK
            split = True
            ev1 = plant.evaluate(q1, v1, tau, mode, slip_dir)
            new_dir = cone_broken(ev1, mu) if math.isfinite(mu) else None
            if new_dir is not None:
                mode, slip_dir = SLIP, new_dir
            q_new, v_new = step(plant, integrator, q1, v1, tau, mode, slip_dir, None, dt - h1)
    p_new = plant.penetration_at(plant.state.o4) if integrator != "euler" else None
    pieces = 1
    if p_new is not None and not split:
        if (p_new > 0.0) != in_contact:
            pieces = SUBSTEPS  # contact made or broken inside the step
        if in_contact or p_new > 0.0:
            # an impact: the velocity change between the step's first and last stage
            da = plant.state.qdd - ev_qdd
            est = 0.5 * dt * math.sqrt(dot(da, da))
            if est > substep_tol:
                pieces = max(pieces, min(MAX_PIECES, math.ceil(math.sqrt(est / substep_tol))))
    if pieces > 1:
        qs, vs = q, v
        hs = dt / pieces
        for _ in range(pieces):
            qs, vs = step(plant, integrator, qs, vs, tau, mode, slip_dir, None, hs)
        q_new, v_new = qs, vs
    return q_new, v_new, mode, slip_dir, pieces - 1
