r"""The constrained plant: rigid arm, soft normal force, rolling tangent force, stick and slip.

Equations of motion (docs/model.md), in contact (p > 0):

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
**Coulomb on the whole contact force** (docs/model.md): the surface carries the law's force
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

from .._linalg import cross3, dot, mm, mv, norm2, skew, tmv
from .._validate import check_range
from ..exceptions import SofttipError
from ..robot.model import Arm
from .contact import COS_THETA_MIN, SoftTip, Surface, contact_geometry, contact_wrench, energy_curvature_force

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
    n: np.ndarray | None = None  # [-] the surface normal at O4 (a plane's: the constant one)
    T: np.ndarray | None = None  # [-] (2, 3) the tangents t1, t2 at O4 (rows)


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
        self.TNx = mm(self.T, self.Nx)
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
        self._c0 = dot(self.n, self.s0)  # n . s0: dist = n . o4 - c0
        self.curved = bool(surface.curved)
        if self.curved and not surface.radius > tip.radius:
            from ..exceptions import ParameterError

            raise ParameterError("surface radius", surface.radius,
                                 f"more than the tip radius r = {tip.radius:g} m: the contact model takes the surface "
                                 "as flatter than the tip (docs/model.md); give a larger --surface-radius")
        self.state.n, self.state.T = self.n, self.T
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
            # the basis where the normal at this O4 puts it; a mesh's facets tilt n out of a planar arm's plane
            # (a height map's diagonals break its mirror symmetry), so its reference plane's basis decides
            if self.curved and self.surface.kind not in ("mesh", "heightmap"):
                T, TNx = self.local_basis(self.surface.local(d.oMf[self.fid].translation)[1])[:2]
                A = self.rolling_rows(J, dist, T, TNx)
            else:
                A = self.rolling_rows(J, dist, self.T, self.TNx)
            peak = np.maximum(peak, np.abs(A).max(axis=1))
        rows = np.flatnonzero(peak > 1e-12 * max(1.0, peak.max()))
        return rows if rows.size else np.array([0])

    def local_basis(self, n) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        r"""``(T, TNx, e)`` at the unit normal n: the tangents, :math:`t_i^\top[n]_\times`, the axis used.

        T has the tangents as rows, TNx the rows :math:`t_i^\top[n]_\times = t_i\times n`, and e is the axis
        the basis was built from (:meth:`Surface.tangents`). Written out, as the kernel's.
        """
        t1, t2, e = self.surface.tangents(n)
        T = np.array([t1, t2])
        n0, n1, n2 = n
        TNx = np.array([[t[1] * n2 - t[2] * n1, t[2] * n0 - t[0] * n2, t[0] * n1 - t[1] * n0] for t in (t1, t2)])
        return T, TNx, e

    def penetration_at(self, o4) -> float:
        """The penetration p = r − φ(O4) [m] at a tip centre (a plane: r − n·(O4 − s0), as it always was)."""
        if self.curved:
            return self.r - self.surface.phi(o4)
        return self.r - dot(self.n, o4 - self.s0)

    def rolling_rows(self, J: np.ndarray, dist: float, T: np.ndarray | None = None,
                     TNx: np.ndarray | None = None) -> np.ndarray:
        r"""Rows :math:`A = T (J_{O_4} + d\,[n]_\times J_\omega)` of the rolling constraint (active tangents).

        On a curved surface T and n are those at O4 and d = φ(O4) (:meth:`local_basis`).
        """
        T = self._T_act if T is None else T
        TNx = self._TNx_act if TNx is None else TNx
        return mm(T, J[:3]) + dist * mm(TNx, J[3:])

    @one_thread
    def contact_geometry(self, q: np.ndarray) -> tuple[float, float, np.ndarray, np.ndarray]:
        """``(p, theta_p, O5, Op)`` for a configuration (world frame)."""
        self._pin.framesForwardKinematics(self.model, self.data, q)
        oMf = self.data.oMf[self.fid]
        g = contact_geometry(np.array(oMf.translation), mv(oMf.rotation, self.axis_local), self.tip, self.surface)
        return g.p, g.theta_p, g.o5, g.op

    @one_thread
    def evaluate(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray, mode: int,
                 slip_dir: np.ndarray | None = None) -> PlantState:
        r"""Accelerations and contact forces at (q, v) under torque ``tau`` in ``mode``.

        The contact is decided by the state (p > 0); ``mode`` says what the tangential
        contact does while in contact (stick: constraint; slip: Coulomb along
        ``slip_dir``, or along the current slip velocity when it is not negligible).
        On a curved surface φ, n, H and the tangents are evaluated at O4 first (docs/model.md, curved surfaces).
        """
        pin, d, s, m = self._pin, self.data, self.state, self.model
        pin.computeAllTerms(m, d, q, v)  # M (upper), nle, joint Jacobians, velocities, bias accelerations
        oMf = pin.updateFramePlacement(m, d, self.fid)
        o4 = oMf.translation
        u = mv(oMf.rotation, self.axis_local)
        s.o4[:] = o4
        s.u[:] = u
        ux, uy, uz = u
        if self.curved:
            dist, n, H = self.surface.local(o4)
            T, TNx, e = self.local_basis(n)
            s.n, s.T = n, T
            T_act, TNx_act = T[self.rows], TNx[self.rows]
            nx, ny, nz = n
        else:
            n, T, T_act, TNx_act, H = self.n, self.T, self._T_act, self._TNx_act, None
            nx, ny, nz = self._nf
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
        s.f_c, s.normal = contact_wrench(self.law, self.E, self.xi, p, c, pdot, u, n, self._F, self._Tq)
        T_F = mv(T, self._F)  # the law's own tangential part (t1, t2): what friction must carry
        if H is not None and self.law != "seed":
            # the energy law's curvature force (dP/dc) H u: carried by the normal pressures of the curved
            # patch, not by friction, so it stays out of T_F (docs/model.md, curved surfaces)
            energy_curvature_force(self.E, p, c, _matvec(H, u), self._F)
        rhs += tmv(Jl, self._F)
        if self.law != "seed":
            rhs += tmv(Jw, self._Tq)
        # rolling rows: A = T (Jl + dist [n]x Jw)   (r = O5 - O4 = -dist n)
        rows = self.rows
        A = self.rolling_rows(J, dist, T_act, TNx_act)
        vs = mv(A, v)
        s.v_slip[rows] = vs
        if mode == SLIP or (mode == STICK and self.mu == 0.0):
            # Coulomb on the whole force: T = lam + T_F = -mu N s_hat
            speed = norm2(s.v_slip[0], s.v_slip[1])
            if speed > 1e-9:
                s.tangent[:] = s.v_slip
                s.tangent *= -self.mu * s.normal / speed
            elif slip_dir is not None:
                s.tangent[:] = slip_dir
                s.tangent *= -self.mu * s.normal
            s.lam[:] = s.tangent - T_F
            rhs += tmv(A, s.lam[rows])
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
        drift = mv(T_act, acc.linear) + mv(TNx_act, dist * acc.angular - pdot * w)
        if H is not None:
            # curved: rdot gains -dist ndot (ndot = H v4) and the tangents turn, tdot . v_mat
            drift = drift + _curvature_drift(T, n, e, H, v4, w, dist)[rows]
        a_free = pin.cholesky.solve(m, d, rhs)
        gamma = -drift - self.drift_gain * vs - mv(A, a_free)
        if rows.size == 1:
            a0 = A[0]
            m0 = pin.cholesky.solve(m, d, a0)
            l0 = float(gamma[0]) / dot(a0, m0)
            s.lam[rows[0]] = l0
            s.qdd[:] = a_free + l0 * m0
        else:
            m0 = pin.cholesky.solve(m, d, A[0])
            m1 = pin.cholesky.solve(m, d, A[1])
            s00, s01, s11 = dot(A[0], m0), dot(A[0], m1), dot(A[1], m1)
            det = s00 * s11 - s01 * s01
            g0, g1 = float(gamma[0]), float(gamma[1])
            l0 = (s11 * g0 - s01 * g1) / det
            l1 = (s00 * g1 - s01 * g0) / det
            s.lam[0], s.lam[1] = l0, l1
            s.qdd[:] = a_free + l0 * m0 + l1 * m1
        s.tangent[:] = s.lam + T_F
        s.mode = STICK
        return s

    def _local(self, o4) -> tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
        """``(dist, n, T_act, TNx_act, H)`` at a tip centre: the plane's constants, or the curved surface's at O4."""
        if self.curved:
            dist, n, H = self.surface.local(o4)
            T, TNx, _ = self.local_basis(n)
            return dist, n, T[self.rows], TNx[self.rows], H
        return dot(self.n, o4) - self._c0, self.n, self._T_act, self._TNx_act, None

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
        u = mv(oMf.rotation, self.axis_local)
        dist, n, T_act, TNx_act, H = self._local(oMf.translation)
        A = self.rolling_rows(J, dist, T_act, TNx_act)
        c = -dot(u, n)
        if self.law == "seed":
            F_hat, j, per_n = -u, tmv(J[:3], -u), 1.0 / c
        else:
            p = max(self.r - dist, 0.0)
            F_hat, per_n = n, 1.0
            k = 2 * p / (3 * c)
            j = tmv(J[:3], n) + k * tmv(J[3:], cross3(n, u))
            if H is not None:  # the curvature force per newton of N: -(2p / 3c) H u (not friction's: s keeps n)
                j = j - k * tmv(J[:3], _matvec(H, u))
        s = mv(T_act, F_hat)
        return per_n * (j - tmv(A, s)), A

    @one_thread
    def project_to_rolling(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        r"""Remove the slip velocity with the M-orthogonal projection, which never adds kinetic energy.

        :math:`v^+ = v - M^{-1}A^\top (A M^{-1} A^\top)^{-1} A v`.
        """
        pin, d = self._pin, self.data
        pin.computeAllTerms(self.model, d, q, v)
        o4 = pin.updateFramePlacement(self.model, d, self.fid).translation
        dist, _, T_act, TNx_act, _ = self._local(o4)
        J = pin.getFrameJacobian(self.model, d, self.fid, self._LWA)
        A = self.rolling_rows(J, dist, T_act, TNx_act)
        pin.cholesky.decompose(self.model, d)
        m0 = pin.cholesky.solve(self.model, d, A[0])
        if A.shape[0] == 1:
            return v - m0 * (dot(A[0], v) / dot(A[0], m0))
        m1 = pin.cholesky.solve(self.model, d, A[1])
        # the 2x2 system (A M^-1 A^T) x = A v by Cramer's rule: S is symmetric positive definite
        s00, s01, s10, s11 = dot(A[0], m0), dot(A[0], m1), dot(A[1], m0), dot(A[1], m1)
        b0, b1 = dot(A[0], v), dot(A[1], v)
        det = s00 * s11 - s01 * s10
        x0, x1 = (s11 * b0 - s01 * b1) / det, (s00 * b1 - s10 * b0) / det
        return v - (m0 * x0 + m1 * x1)

    def elastic_energy(self) -> float:
        """The ``energy`` law's potential at the last evaluated state [J] (NaN for ``seed``)."""
        s = self.state
        if self.law != "energy":
            return float("nan")
        p, c = float(s.p), float(s.cos_theta)  # Python floats: libm's pow, as the kernel (not numpy's scalar power)
        return math.pi * self.E * p**3 / (3.0 * (c * c)) if p > 0 else 0.0


def _matvec(H, x) -> np.ndarray:
    """H x for a 3×3 H, written out in index order (the kernel's ``matvec3``)."""
    x0, x1, x2 = float(x[0]), float(x[1]), float(x[2])
    return np.array([H[0, 0] * x0 + H[0, 1] * x1 + H[0, 2] * x2, H[1, 0] * x0 + H[1, 1] * x1 + H[1, 2] * x2,
                     H[2, 0] * x0 + H[2, 1] * x1 + H[2, 2] * x2])


def _curvature_drift(T, n, e, H, v4, w, dist) -> np.ndarray:
    r"""The rolling drift's curved-surface terms, both tangents (docs/model.md, curved surfaces, docs/model.md).

    With :math:`\dot n = H v_{O_4}` and :math:`r = C_s - O_4 = -\varphi n`, :math:`\dot r` gains
    :math:`-\varphi\dot n` and the tangents turn (:math:`t_1 = e\times n/|e\times n|`, :math:`t_2 = n\times t_1`):

    .. math:: \delta_i = -\varphi\,t_i\cdot(\omega\times\dot n) + \dot t_i\cdot v_{C_s},\quad
              v_{C_s} = v_{O_4} + \varphi\,(n\times\omega),

    :math:`\dot t_1 = (\dot m - (t_1\cdot\dot m)\,t_1)/|m|`, :math:`m = e\times n`, :math:`\dot m = e\times\dot n`,
    :math:`\dot t_2 = \dot n\times t_1 + n\times\dot t_1`. Written out, in the kernel's order.
    """
    nd0, nd1, nd2 = _matvec(H, v4)
    n0, n1, n2 = float(n[0]), float(n[1]), float(n[2])
    w0, w1, w2 = float(w[0]), float(w[1]), float(w[2])
    v0, v1, v2 = float(v4[0]), float(v4[1]), float(v4[2])
    e0, e1, e2 = float(e[0]), float(e[1]), float(e[2])
    # w x ndot
    a0, a1, a2 = w1 * nd2 - w2 * nd1, w2 * nd0 - w0 * nd2, w0 * nd1 - w1 * nd0
    # v at Cs: v4 + dist (n x w)
    c0, c1, c2 = v0 + dist * (n1 * w2 - n2 * w1), v1 + dist * (n2 * w0 - n0 * w2), v2 + dist * (n0 * w1 - n1 * w0)
    # m = e x n, |m|, mdot = e x ndot
    m0, m1, m2 = e1 * n2 - e2 * n1, e2 * n0 - e0 * n2, e0 * n1 - e1 * n0
    mm = math.sqrt(m0 * m0 + m1 * m1 + m2 * m2)
    md0, md1, md2 = e1 * nd2 - e2 * nd1, e2 * nd0 - e0 * nd2, e0 * nd1 - e1 * nd0
    t10, t11, t12 = float(T[0, 0]), float(T[0, 1]), float(T[0, 2])
    t20, t21, t22 = float(T[1, 0]), float(T[1, 1]), float(T[1, 2])
    tm = t10 * md0 + t11 * md1 + t12 * md2
    d10, d11, d12 = (md0 - tm * t10) / mm, (md1 - tm * t11) / mm, (md2 - tm * t12) / mm
    d20 = (nd1 * t12 - nd2 * t11) + (n1 * d12 - n2 * d11)
    d21 = (nd2 * t10 - nd0 * t12) + (n2 * d10 - n0 * d12)
    d22 = (nd0 * t11 - nd1 * t10) + (n0 * d11 - n1 * d10)
    x0 = -dist * (t10 * a0 + t11 * a1 + t12 * a2) + (d10 * c0 + d11 * c1 + d12 * c2)
    x1 = -dist * (t20 * a0 + t21 * a1 + t22 * a2) + (d20 * c0 + d21 * c1 + d22 * c2)
    return np.array([x0, x1])
