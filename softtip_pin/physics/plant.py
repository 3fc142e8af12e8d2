r"""The constrained plant: rigid arm, soft normal force, rolling tangent force, stick and slip.

Equations of motion (MODEL.md §2), in contact (p > 0):

.. math::

    M(q)\ddot q + h(q,\dot q) = \tau + J_{O_4}^\top F + J_{\omega}^\top T + A(q)^\top\lambda

with :math:`(F, T)` the contact law's force and torque at O4 (:mod:`softtip_pin.physics.contact`)
and :math:`A = [t_1\ t_2]^\top J_{O_5}` the rows of the rolling constraint: the velocity
of the tip's material point at O5 along the surface tangents,

.. math::

    J_{O_5} = J_{O_4} - [O_5 - O_4]_\times J_\omega, \qquad A\dot q = 0
    \quad(\text{planar: } \dot D_x + (r-p)\,\dot q_{123} = 0).

**Stick** (rolling): :math:`\lambda` is the Lagrange multiplier (the tangent force), from
:math:`A\ddot q = -\dot A\dot q - \kappa A\dot q` with the drift (sign derived in docs/model.md)

.. math::

    \dot A\dot q = T\,(\dot J_{O_4}\dot q - [r]_\times\dot J_\omega\dot q + \omega\times\dot r),
    \quad r = O_5 - O_4 = -d\,n,\ \dot r = -(n\cdot v_{O_4})\,n

and :math:`\kappa` (``drift_gain``) the velocity-level drift stabilisation.
**Coulomb on the whole contact force** (MODEL.md §2): the surface carries the law's force
too, so with :math:`N = n\cdot F` its normal part and :math:`T_F = [t_1\ t_2]^\top F` its
tangential part, the total tangential force is :math:`T = \lambda + T_F`. Rolling holds while
:math:`\|T\| \le \mu N`. **Slip**: :math:`T = -\mu N\,\hat s` with :math:`\hat s` the slip
direction, so :math:`\lambda = -\mu N\hat s - T_F` (on a frictionless plane the law's tangential
part is not transmitted at all). **Free**: no contact force.
Rows of *A* that vanish identically (the out-of-plane tangent of a planar arm) are dropped.
"""

from __future__ import annotations

import contextlib
import functools
import math
import threading
from dataclasses import dataclass

import numpy as np

from .._linalg import cross3, skew
from .._validate import check_range
from ..exceptions import SofttipError
from ..robot.model import Arm
from .contact import COS_THETA_MIN, SoftTip, Surface, contact_geometry, contact_wrench

__all__ = ["Plant", "PlantState", "PlantBusyError", "FREE", "STICK", "SLIP", "MODE_NAMES"]


class PlantBusyError(SofttipError, RuntimeError):
    """A second thread used a :class:`Plant` while another was inside it (a Plant is one thread's)."""


def one_thread(method):
    """Refuse a second thread inside a Plant's evaluation at once, with :class:`PlantBusyError`.

    A Plant computes in one Pinocchio ``Data`` and one ``PlantState``: two threads interleaving in
    them gave wrong results silently (q off by 1e-5 after 0.5 s). The guard is a re-entrant lock taken
    without waiting: the thread inside (and a rollout that claimed the plant, :func:`claimed`) goes on,
    another is refused.
    """
    @functools.wraps(method)
    def guarded(self, *args, **kwargs):
        guard = self._guard
        if not guard.acquire(blocking=False):
            raise _busy(self)
        try:
            return method(self, *args, **kwargs)
        finally:
            guard.release()

    return guarded


def _busy(plant) -> PlantBusyError:
    return PlantBusyError("this Plant is in use by another thread; a Plant computes in one Pinocchio Data and is "
                          "not thread-safe: give each thread its own (Plant(arm, tip, surface), or simulate() "
                          "without plant=, which builds one)")


@contextlib.contextmanager
def claimed(plant):
    """Hold ``plant`` for this thread for a whole rollout (``simulate`` does): another thread is refused."""
    guard = plant._guard
    if not guard.acquire(blocking=False):
        raise _busy(plant)
    try:
        yield plant
    finally:
        guard.release()

FREE, STICK, SLIP = 0, 1, 2
MODE_NAMES = ("free", "stick", "slip")


@dataclass
class PlantState:
    """What one evaluation of the plant computed (arrays are reused between calls)."""

    qdd: np.ndarray  # [rad/s²] joint accelerations
    lam: np.ndarray  # [N] tangent force along t1, t2 (the rolling multiplier, or friction)
    o4: np.ndarray  # [m]
    u: np.ndarray  # [-] tip axis
    v_slip: np.ndarray  # [m/s] tangential velocity of the material point at O5 (t1, t2)
    tangent: np.ndarray  # [N] total tangential force T = lam + T_F on the tip (t1, t2): what Coulomb bounds
    force: np.ndarray  # [N] the law's force F at O4 (world)
    torque: np.ndarray  # [N·m] the law's torque at O4 (world; zero for the seed law)
    p: float = 0.0  # [m]
    cos_theta: float = 1.0
    f_c: float = 0.0  # [N] the law's force magnitude (eq. 2 for the seed law)
    normal: float = 0.0  # [N] normal part N = n . F of the whole contact force (friction cone)
    mode: int = FREE


class Plant:
    """The soft-tip arm on a plane; :meth:`evaluate` is the continuous dynamics in one mode.

    Args:
        arm: The robot model.
        tip: The soft tip.
        surface: The rigid plane.
        drift_gain: κ [1/s] of the rolling constraint's drift stabilisation.
        stick_velocity: Slip speed [m/s] under which touchdown starts rolling at once
            (the residual is removed by an energy-decreasing M-orthogonal projection).

    **Not thread-safe.** A Plant computes in one Pinocchio ``Data`` and one :class:`PlantState`
    (and the kernel's twin in one C++ data): use one Plant per thread. A second thread that enters
    it while another is inside (its methods, or a ``simulate()`` that was given it) is refused at
    once with :class:`PlantBusyError`, never given a result computed from the other thread's state.

    """

    def __init__(self, arm: Arm, tip: SoftTip, surface: Surface, *, drift_gain: float = 20.0,
                 stick_velocity: float = 1e-3) -> None:
        import pinocchio as pin

        self._pin = pin
        self._guard = threading.RLock()  # one thread at a time (one_thread, claimed)
        self.arm, self.tip, self.surface = arm, tip, surface
        self.model = arm.model
        self.data = arm.model.createData()
        self.fid = arm.tip_frame_id
        self.nv = arm.nv
        self.drift_gain = check_range("drift_gain", drift_gain, 0.0, 1e4, unit="1/s")
        self.stick_velocity = check_range("stick_velocity", stick_velocity, 0.0, 10.0, unit="m/s")
        self.axis_local = np.array(tip.axis)
        self.n = surface.n
        self.s0 = surface.s0
        self.bend = np.array(surface.bend_axis)
        self.T = np.vstack([surface.t1, surface.t2])
        n = self.n
        self.Nx = skew(n)
        self.TNx = self.T @ self.Nx
        self.E, self.xi, self.mu, self.r = tip.young_modulus, tip.damping, tip.friction, tip.radius
        self.law = tip.law
        self._LWA = pin.LOCAL_WORLD_ALIGNED
        # scratch (reused: no per-call allocation of these)
        self._F = np.zeros(3)
        self._Tq = np.zeros(3)
        self.state = PlantState(np.zeros(self.nv), np.zeros(2), np.zeros(3), np.zeros(3), np.zeros(2), np.zeros(2),
                                self._F, self._Tq)
        self.vector_space = self.model.nq == self.model.nv
        self._nf = tuple(float(x) for x in self.n)
        self._c0 = float(self.n @ self.s0)  # n . s0: dist = n . o4 - c0
        self.rows = self._active_rows()
        self._T_act = self.T[self.rows]
        self._TNx_act = self.TNx[self.rows]

    def _active_rows(self) -> np.ndarray:
        """Tangent rows of the rolling constraint that are not identically zero.

        A planar arm cannot move its tip out of its plane, so the row along t2 vanishes at
        every configuration; it is dropped once here (probed at 16 random configurations).
        """
        pin = self._pin
        rng = np.random.default_rng(0)
        d = self.model.createData()
        peak = np.zeros(2)
        for _ in range(16):
            q = pin.randomConfiguration(self.model, np.maximum(self.model.lowerPositionLimit, -np.pi),
                                        np.minimum(self.model.upperPositionLimit, np.pi)) \
                if self.vector_space else pin.randomConfiguration(self.model)
            J = pin.computeFrameJacobian(self.model, d, q, self.fid, pin.LOCAL_WORLD_ALIGNED)
            dist = self.r * rng.uniform(0.2, 1.0)
            A = self.rolling_rows(J, dist, self.T, self.TNx)
            peak = np.maximum(peak, np.abs(A).max(axis=1))
        rows = np.flatnonzero(peak > 1e-12 * max(1.0, peak.max()))
        return rows if rows.size else np.array([0])

    def rolling_rows(self, J: np.ndarray, dist: float, T: np.ndarray | None = None,
                     TNx: np.ndarray | None = None) -> np.ndarray:
        r"""Rows :math:`A = T (J_{O_4} + d\,[n]_\times J_\omega)` of the rolling constraint (active tangents)."""
        T = self._T_act if T is None else T
        TNx = self._TNx_act if TNx is None else TNx
        return T @ J[:3] + dist * (TNx @ J[3:])

    @one_thread
    def contact_geometry(self, q: np.ndarray) -> tuple[float, float, np.ndarray, np.ndarray]:
        """``(p, theta_p, O5, Op)`` for a configuration (world frame)."""
        self._pin.framesForwardKinematics(self.model, self.data, q)
        oMf = self.data.oMf[self.fid]
        g = contact_geometry(np.array(oMf.translation), oMf.rotation @ self.axis_local, self.tip, self.surface)
        return g.p, g.theta_p, g.o5, g.op

    @one_thread
    def evaluate(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray, mode: int,
                 slip_dir: np.ndarray | None = None) -> PlantState:
        r"""Accelerations and contact forces at (q, v) under torque ``tau`` in ``mode``.

        The contact is decided by the state (p > 0); ``mode`` says what the tangential
        contact does while in contact (stick: constraint; slip: Coulomb along
        ``slip_dir``, or along the current slip velocity when it is not negligible).
        """
        pin, d, s, m = self._pin, self.data, self.state, self.model
        pin.computeAllTerms(m, d, q, v)  # M (upper), nle, joint Jacobians, velocities, bias accelerations
        oMf = pin.updateFramePlacement(m, d, self.fid)
        o4 = oMf.translation
        u = oMf.rotation @ self.axis_local
        s.o4[:] = o4
        s.u[:] = u
        nx, ny, nz = self._nf
        ux, uy, uz = u
        dist = nx * o4[0] + ny * o4[1] + nz * o4[2] - self._c0
        p = self.r - dist
        c = -(nx * ux + ny * uy + nz * uz)
        s.p, s.cos_theta = p, c
        pin.cholesky.decompose(m, d)
        rhs = tau - d.nle
        s.lam.fill(0.0)
        s.v_slip.fill(0.0)
        s.tangent.fill(0.0)
        if p <= 0.0:
            s.f_c = s.normal = 0.0
            self._F.fill(0.0)
            self._Tq.fill(0.0)
            s.mode = FREE
            s.qdd[:] = pin.cholesky.solve(m, d, rhs)
            return s
        if c <= COS_THETA_MIN:
            # outside the hemisphere model: report it through a NaN the simulator catches
            s.qdd.fill(np.nan)
            s.f_c = s.normal = float("nan")
            return s
        J = pin.getFrameJacobian(m, d, self.fid, self._LWA)
        Jl, Jw = J[:3], J[3:]
        vel = pin.getFrameVelocity(m, d, self.fid, self._LWA)
        v4, w = vel.linear, vel.angular
        pdot = -(nx * v4[0] + ny * v4[1] + nz * v4[2])
        s.f_c, s.normal = contact_wrench(self.law, self.E, self.xi, p, c, pdot, u, self.n, self._F, self._Tq)
        T_F = self.T @ self._F  # the law's own tangential part (t1, t2)
        rhs += Jl.T @ self._F
        if self.law != "seed":
            rhs += Jw.T @ self._Tq
        # rolling rows: A = T (Jl + dist [n]x Jw)   (r = O5 - O4 = -dist n)
        rows = self.rows
        A = self.rolling_rows(J, dist)
        vs = A @ v
        s.v_slip[rows] = vs
        if mode == SLIP or (mode == STICK and self.mu == 0.0):
            # Coulomb on the whole force: T = lam + T_F = -mu N s_hat
            speed = math.hypot(*s.v_slip)
            if speed > 1e-9:
                s.tangent[:] = s.v_slip
                s.tangent *= -self.mu * s.normal / speed
            elif slip_dir is not None:
                s.tangent[:] = slip_dir
                s.tangent *= -self.mu * s.normal
            s.lam[:] = s.tangent - T_F
            rhs += A.T @ s.lam[rows]
            s.qdd[:] = pin.cholesky.solve(m, d, rhs)
            s.mode = SLIP
            return s
        if mode == FREE:
            s.tangent[:] = T_F
            s.qdd[:] = pin.cholesky.solve(m, d, rhs)
            s.mode = FREE
            return s
        # stick: KKT through the Schur complement S = A M^-1 A^T. Drift of the O5 material point:
        # a4 + dist [n]x wdot + w x rdot, with rdot = pdot n (r = -dist n, d(dist)/dt = -pdot),
        # and w x n = -[n]x w, so T (a4 + [n]x (dist wdot - pdot w)).
        acc = pin.getFrameClassicalAcceleration(m, d, self.fid, self._LWA)
        drift = self._T_act @ acc.linear + self._TNx_act @ (dist * acc.angular - pdot * w)
        a_free = pin.cholesky.solve(m, d, rhs)
        gamma = -drift - self.drift_gain * vs - A @ a_free
        if rows.size == 1:
            a0 = A[0]
            m0 = pin.cholesky.solve(m, d, a0)
            l0 = float(gamma[0]) / float(a0 @ m0)
            s.lam[rows[0]] = l0
            s.qdd[:] = a_free + l0 * m0
        else:
            m0 = pin.cholesky.solve(m, d, A[0])
            m1 = pin.cholesky.solve(m, d, A[1])
            s00, s01, s11 = float(A[0] @ m0), float(A[0] @ m1), float(A[1] @ m1)
            det = s00 * s11 - s01 * s01
            g0, g1 = float(gamma[0]), float(gamma[1])
            l0 = (s11 * g0 - s01 * g1) / det
            l1 = (s00 * g1 - s01 * g0) / det
            s.lam[0], s.lam[1] = l0, l1
            s.qdd[:] = a_free + l0 * m0 + l1 * m1
        s.tangent[:] = s.lam + T_F
        s.mode = STICK
        return s

    @one_thread
    def contact_directions(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r"""The true generalized directions at q: ``(g_n, A)``, per newton of N and of T.

        With the law's force :math:`f\,\hat F` (:math:`\hat F = -u` for ``seed``, :math:`n` for
        ``energy``, whose torque per newton is :math:`\tfrac{2p}{3\cos\theta_p}(n\times u)`),
        its generalized direction :math:`j = J_{O_4}^\top\hat F + J_\omega^\top\hat\tau`, its normal
        part :math:`N = f\,(n\cdot\hat F)` and its tangential part :math:`f\,s`, :math:`s = T\hat F`,
        the contact's generalized force is :math:`f j + A^\top\lambda` with :math:`\lambda = T - f s`:

        .. math:: Q = \frac{N}{n\cdot\hat F}\,(j - A^\top s) + A^\top T = g_n N + A^\top T.

        ``A`` (rows, nv) are the rolling rows. Only the ``oracle`` controller may call this.
        """
        pin, d = self._pin, self.data
        J = pin.computeFrameJacobian(self.model, d, q, self.fid, self._LWA)
        oMf = d.oMf[self.fid]
        u = oMf.rotation @ self.axis_local
        dist = float(self.n @ oMf.translation) - self._c0
        A = self.rolling_rows(J, dist)
        c = -float(u @ self.n)
        if self.law == "seed":
            F_hat, j, per_n = -u, J[:3].T @ (-u), 1.0 / c
        else:
            p = max(self.r - dist, 0.0)
            F_hat, per_n = self.n, 1.0
            j = J[:3].T @ self.n + (2 * p / (3 * c)) * (J[3:].T @ cross3(self.n, u))
        s = self._T_act @ F_hat
        return per_n * (j - A.T @ s), A

    @one_thread
    def project_to_rolling(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        r"""Remove the slip velocity with the M-orthogonal projection, which never adds kinetic energy.

        :math:`v^+ = v - M^{-1}A^\top (A M^{-1} A^\top)^{-1} A v`.
        """
        pin, d = self._pin, self.data
        pin.computeAllTerms(self.model, d, q, v)
        o4 = pin.updateFramePlacement(self.model, d, self.fid).translation
        dist = float(self.n @ o4) - self._c0
        J = pin.getFrameJacobian(self.model, d, self.fid, self._LWA)
        A = self.rolling_rows(J, dist)
        pin.cholesky.decompose(self.model, d)
        MinvAT = np.column_stack([pin.cholesky.solve(self.model, d, row) for row in A])
        return v - MinvAT @ np.linalg.solve(A @ MinvAT, A @ v)

    def elastic_energy(self) -> float:
        """The ``energy`` law's potential at the last evaluated state [J] (NaN for ``seed``)."""
        s = self.state
        if self.law != "energy":
            return float("nan")
        return math.pi * self.E * s.p**3 / (3 * s.cos_theta**2) if s.p > 0 else 0.0
