"""The planar 3-link arm's soft tip on a circle, derived by hand (independent of the plant and of Pinocchio).

A cylinder along y is a circle of centre C = (cx, cz) and radius R in the arm's x–z plane
(MODEL.md §6). Everything here is written from the model's statement, in 2-D scalars, with the
closed-form arm of planar_closed_form.py (M, C, g hand-derived; test_model.py holds them to
Pinocchio):

* tip centre O4 = Σ l_j e(θ_j), e(t) = (cos t, sin t), θ_j = q1 + ... + qj; its Jacobian
  J[:, k] = Σ_{j≥k} l_j e'(θ_j); the tip axis u = e(θ_3); the link's angular rate θ̇_3 = q̇1 + q̇2 + q̇3;
* the circle: ρ = |O4 − C|, σ = +1 outside (a cylinder), −1 inside (a pipe); φ = σ(ρ − R),
  n = σ (O4 − C)/ρ, the tangent t = (n_z, −n_x); p = r − φ, c = cos θp = −u·n;
* the contact point Cs = O4 − φ n is a point of link 3; it rotates with θ̇_3 in the plane, so the
  velocity of that material point is v_O4 + φ θ̇_3 t and the rolling row is a = tᵀJ + φ (1, 1, 1);
* seed law: the force −u E π p²/c at O4; its normal part N = E π p², its tangential part
  T_F = t·(−u) E π p²/c;
* energy law: the potential P(q) = π E p³/(3c²) and the generalized force −∇P, by complex-step
  differentiation of P(q) written above (no curvature term written by hand: it comes out of ∇P);
  N = π E p²/c², and no part of it needs friction (a frictionless contact transmits −∇P whole);
* rolling (μ = ∞): M q̈ + h = τ + Q + a λ with a q̈ = −ȧ q̇ − κ a q̇, ȧ q̇ the derivative of a(q)
  along q̇ by complex step, κ the plant's drift gain; T = λ + T_F;
* frictionless (μ = 0): nothing tangential is transmitted: λ = −T_F, T = 0.

:func:`integrate` is a plain RK4 with the torque held over each step (as the simulator holds it).
"""

from __future__ import annotations

import math

import numpy as np
from planar_closed_form import G0

H_CS = 1e-20  # complex step


class ArmOnCircle:
    """The soft-tip planar arm against a circle (module docstring)."""

    def __init__(self, cf, center_xz, radius, inside, tip_radius, E, law, mu, kappa=20.0):
        self.cf = cf
        self.l = np.asarray(cf.l, float)
        self.C = np.asarray(center_xz, float)
        self.R, self.sigma = float(radius), (-1.0 if inside else 1.0)
        self.r, self.E, self.law, self.mu, self.kappa = tip_radius, E, law, mu, kappa

    # --- geometry (complex-safe: no abs, no in-place real arrays) --------------------------------
    def o4(self, q):
        th = np.cumsum(q)
        return np.array([sum(self.l[j] * np.cos(th[j]) for j in range(3)),
                         sum(self.l[j] * np.sin(th[j]) for j in range(3))])

    def jac(self, q):
        th = np.cumsum(q)
        cols = [np.array([-sum(self.l[j] * np.sin(th[j]) for j in range(k, 3)),
                          sum(self.l[j] * np.cos(th[j]) for j in range(k, 3))]) for k in range(3)]
        return np.column_stack(cols)

    def geometry(self, q):
        """(O4, J, u, phi, n, t, p, c)."""
        o4 = self.o4(q)
        th3 = q[0] + q[1] + q[2]
        u = np.array([np.cos(th3), np.sin(th3)])
        d = o4 - self.C
        rho = np.sqrt(d[0] * d[0] + d[1] * d[1])
        phi = self.sigma * (rho - self.R)
        n = self.sigma * d / rho
        t = np.array([n[1], -n[0]])
        p = self.r - phi
        c = -(u[0] * n[0] + u[1] * n[1])
        return o4, self.jac(q), u, phi, n, t, p, c

    def rolling_row(self, q):
        _, J, _, phi, _, t, _, _ = self.geometry(q)
        return t @ J + phi * np.ones(3)

    def adot_qd(self, q, qd):
        """ȧ q̇ = d/dε [a(q + ε q̇)] q̇ at ε = 0, by complex step."""
        return float(np.imag(self.rolling_row(q + 1j * H_CS * np.asarray(qd)) @ qd) / H_CS)

    def potential(self, q):
        _, _, _, _, _, _, p, c = self.geometry(q)
        return math.pi * self.E * p ** 3 / (3.0 * c * c)

    def grad_potential(self, q):
        out = np.zeros(3)
        for k in range(3):
            dq = np.zeros(3, complex)
            dq[k] = 1j * H_CS
            out[k] = np.imag(self.potential(q + dq)) / H_CS
        return out

    # --- the law -------------------------------------------------------------------------------
    def law_terms(self, q):
        """(Q, N, T_F): the law's generalized force, its normal part, its tangential part friction carries."""
        _, J, u, _, n, t, p, c = self.geometry(q)
        if p <= 0.0:
            return np.zeros(3), 0.0, 0.0
        if self.law == "seed":
            f = self.E * math.pi * p * p / c
            F = -u * f
            return J.T @ F, float(n @ F), float(t @ F)
        return -self.grad_potential(q), self.E * math.pi * p * p / (c * c), 0.0

    # --- dynamics ------------------------------------------------------------------------------
    def rigid(self, q, qd):
        """M(q) and h = C(q, q̇) q̇ + g(q) of planar_closed_form.Planar3, each link's Jacobians computed once."""
        cf = self.cf
        M, g, dM = np.zeros((3, 3)), np.zeros(3), np.zeros((3, 3, 3))
        for i in range(3):
            J, H = cf.com_jacobian(q, i), cf.com_hessian(q, i)
            w = np.array([1.0 if k <= i else 0.0 for k in range(3)])
            M += cf.m[i] * J.T @ J + cf.I[i] * np.outer(w, w)
            g += G0 * cf.m[i] * J[1]
            for k in range(3):
                dJ = H[:, k, :].T
                dM[k] += cf.m[i] * (dJ.T @ J + J.T @ dJ)
        # C_ij = sum_k (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) qd_k / 2, as Planar3.C
        C = 0.5 * (np.einsum("kij,k->ij", dM, qd) + np.einsum("jik,k->ij", dM, qd) - np.einsum("ijk,k->ij", dM, qd))
        return M, C @ qd + g

    def accel(self, q, qd, tau):
        """(q̈, N, T) at (q, q̇) under τ."""
        M, h = self.rigid(q, qd)
        rhs = tau - h
        Q, N, T_F = self.law_terms(q)
        rhs = rhs + Q
        if N == 0.0 and T_F == 0.0 and not np.any(Q):
            return np.linalg.solve(M, rhs), 0.0, 0.0
        a = self.rolling_row(q)
        if self.mu == 0.0:
            return np.linalg.solve(M, rhs - a * T_F), N, 0.0
        gamma = -self.adot_qd(q, qd) - self.kappa * float(a @ qd)
        Mi_rhs, Mi_a = np.linalg.solve(M, rhs), np.linalg.solve(M, a)
        lam = (gamma - a @ Mi_rhs) / (a @ Mi_a)
        return Mi_rhs + lam * Mi_a, N, lam + T_F


def integrate(model, controller, q0, qd0, dt, n_steps):
    """Plain RK4 with the torque held over a step: (t, q, q̇, N, T) at every sample (N, T from its start)."""
    q, qd = np.asarray(q0, float).copy(), np.asarray(qd0, float).copy()
    ts, qs, qds, Ns, Ts = [], [], [], [], []
    for k in range(n_steps + 1):
        t = k * dt
        tau = controller(t, q, qd)
        a1, N, T = model.accel(q, qd, tau)
        ts.append(t)
        qs.append(q.copy())
        qds.append(qd.copy())
        Ns.append(N)
        Ts.append(T)
        if k == n_steps:
            break
        h2 = 0.5 * dt
        q2, v2 = q + h2 * qd, qd + h2 * a1
        a2 = model.accel(q2, v2, tau)[0]
        q3, v3 = q + h2 * v2, qd + h2 * a2
        a3 = model.accel(q3, v3, tau)[0]
        q4, v4 = q + dt * v3, qd + dt * a3
        a4 = model.accel(q4, v4, tau)[0]
        q = q + (dt / 6.0) * (qd + 2 * v2 + 2 * v3 + v4)
        qd = qd + (dt / 6.0) * (a1 + 2 * a2 + 2 * a3 + a4)
    return np.array(ts), np.array(qs), np.array(qds), np.array(Ns), np.array(Ts)
