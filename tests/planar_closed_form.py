"""Closed-form dynamics of a planar 3-link arm, derived by hand (independent of Pinocchio).

Angles from +x towards +z: theta_j = q_1 + ... + q_j; unit vectors e(t) = (cos t, sin t)
in the (x, z) plane; link i's centre of mass at c_i along it.
  p_ci = sum_{j<i} l_j e(theta_j) + c_i e(theta_i)
  dp_ci/dq_k = sum_{k<=j<i} l_j e'(theta_j) + [k<=i] c_i e'(theta_i),  e' = (-sin, cos)
  M = sum_i m_i Jc_i^T Jc_i + I_i w_i w_i^T,  w_i = [1 .. 1 (i ones), 0 ..]
  C_ij = sum_k Gamma_ijk qd_k,  Gamma_ijk = (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) / 2
  g_k = g0 sum_i m_i dp_ci,z/dq_k
with dM/dq from the closed-form second derivatives (e'' = -e).
"""

import numpy as np

G0 = 9.81


def _e(t):
    return np.array([np.cos(t), np.sin(t)])


def _de(t):
    return np.array([-np.sin(t), np.cos(t)])


class Planar3:
    def __init__(self, lengths, masses, coms, inertias):
        self.l = np.asarray(lengths, float)
        self.m = np.asarray(masses, float)
        self.c = np.asarray(coms, float)
        self.I = np.asarray(inertias, float)

    def com_jacobian(self, q, i):
        th = np.cumsum(q)
        J = np.zeros((2, 3))
        for k in range(3):
            if k > i:
                continue
            col = sum((self.l[j] * _de(th[j]) for j in range(k, i)), np.zeros(2))
            J[:, k] = col + self.c[i] * _de(th[i])
        return J

    def com_hessian(self, q, i):
        """H[a, k] = d^2 p_ci / dq_a dq_k (2-vectors)."""
        th = np.cumsum(q)
        H = np.zeros((3, 3, 2))
        for a in range(3):
            for k in range(3):
                s = max(a, k)
                if s > i:
                    continue
                val = sum((-self.l[j] * _e(th[j]) for j in range(s, i)), np.zeros(2))
                H[a, k] = val - self.c[i] * _e(th[i])
        return H

    def M(self, q):
        M = np.zeros((3, 3))
        for i in range(3):
            J = self.com_jacobian(q, i)
            w = np.array([1.0 if k <= i else 0.0 for k in range(3)])
            M += self.m[i] * J.T @ J + self.I[i] * np.outer(w, w)
        return M

    def dM(self, q):
        """dM[k] = dM/dq_k."""
        out = np.zeros((3, 3, 3))
        for i in range(3):
            J = self.com_jacobian(q, i)
            H = self.com_hessian(q, i)
            for k in range(3):
                dJ = H[:, k, :].T  # 2x3: column a is d^2 p / dq_a dq_k
                out[k] += self.m[i] * (dJ.T @ J + J.T @ dJ)
        return out

    def C(self, q, qd):
        dM = self.dM(q)
        C = np.zeros((3, 3))
        for i in range(3):
            for j in range(3):
                C[i, j] = sum(0.5 * (dM[k][i, j] + dM[j][i, k] - dM[i][j, k]) * qd[k] for k in range(3))
        return C

    def g(self, q):
        return np.array([G0 * sum(self.m[i] * self.com_jacobian(q, i)[1, k] for i in range(3)) for k in range(3)])

    def tip(self, q):
        th = np.cumsum(q)
        x, z = sum(self.l[j] * _e(th[j]) for j in range(3))
        return np.array([x, 0.0, z])

    def tip_jacobian(self, q):
        """World-aligned 6x3: linear (x, y, z) then angular; joints turn about -y."""
        th = np.cumsum(q)
        J = np.zeros((6, 3))
        for k in range(3):
            d = sum(self.l[j] * _de(th[j]) for j in range(k, 3))
            J[0, k], J[2, k] = d
            J[4, k] = -1.0
        return J


def from_params(p):
    return Planar3(p.lengths, p.masses, p.lengths / 2, [p.link_inertia(i)[1, 1] for i in range(3)])
