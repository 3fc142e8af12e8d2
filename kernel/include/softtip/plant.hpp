// The constrained plant: rigid arm (Pinocchio), soft normal force, rolling tangent force, stick and slip.
// Model/Data split: PlantModel is what the plant is (immutable), PlantData its scratch (one per thread).
// Mirrors softtip_pin/plant.py (evaluate, rolling_rows, project_to_rolling, contact_directions);
// the equations are in docs/model.md.
#pragma once
#include <cmath>
#include <limits>
#include <vector>

#include <Eigen/Core>

#include "pinocchio/algorithm/cholesky.hpp"
#include "pinocchio/algorithm/frames.hpp"
#include "pinocchio/algorithm/jacobian.hpp"
#include "pinocchio/algorithm/joint-configuration.hpp"
#include "pinocchio/multibody.hpp"

#include "softtip/contact.hpp"
#include "softtip/dynamics.hpp"
#include "softtip/surface.hpp"

namespace softtip {

using VecX = Eigen::VectorXd;
using Vec2 = Eigen::Vector2d;
using Mat6X = Eigen::Matrix<double, 6, Eigen::Dynamic>;
using Mat2X = Eigen::Matrix<double, 2, Eigen::Dynamic>;

enum Mode { FREE = 0, STICK = 1, SLIP = 2 };
constexpr double NaN = std::numeric_limits<double>::quiet_NaN();
constexpr double INF = std::numeric_limits<double>::infinity();

struct PlantModel {
  pinocchio::Model model;
  pinocchio::FrameIndex fid = 0;
  int nq = 0, nv = 0;
  bool vector_space = true;
  Vec3 axis_local, n, s0, bend;
  Mat23 T, TNx;            // tangents t1, t2 (rows) and T [n]x
  std::vector<int> rows;   // active rolling rows (a planar arm drops t2)
  double c0 = 0.0;         // n . s0
  double E = 0.0, xi = 0.0, mu = 1.0, r = 0.015;
  double drift_gain = 20.0, stick_velocity = 1e-3;
  Law law = Law::seed;
  SurfaceModel surf;     // the shape (plane: n, s0, T, TNx above are the surface)
  bool curved = false;   // a sphere or cylinder: phi, n, H and the tangents are evaluated at O4
};

// What one evaluation computed (plant.PlantState), plus the Coulomb split.
struct PlantState {
  VecX qdd;
  Vec2 lam = Vec2::Zero();      // rolling multiplier (stick) or the friction it carries (slip)
  Vec2 v_slip = Vec2::Zero();   // tangential velocity of the material point at O5
  Vec2 t_law = Vec2::Zero();    // the law's own tangential part [t1 t2]^T F_law
  Vec2 t_total = Vec2::Zero();  // T: the total tangential force on the tip
  Vec3 o4 = Vec3::Zero(), u = Vec3::Zero(), force = Vec3::Zero(), torque = Vec3::Zero();
  double p = 0.0, cos_theta = 1.0, dist = 0.0;
  double f_c = 0.0;     // the law's magnitude f
  double normal = 0.0;  // N
  int mode = FREE;
  // the surface at O4 (curved: evaluated each time; plane: copies of the model's)
  Vec3 n = Vec3::UnitZ(), e = Vec3::UnitY();
  Mat23 T = Mat23::Zero(), TNx = Mat23::Zero();
  SurfaceLocal local;
};

struct PlantData {
  pinocchio::Data data;
  PlantState s;
  Mat6X J;
  Mat2X A;       // rolling rows (active rows first: A.row(i) is rows[i])
  VecX rhs, a_free, m0, m1, tmp;
  explicit PlantData(const PlantModel &pm)
      : data(pm.model), J(6, pm.nv), A(2, pm.nv), rhs(pm.nv), a_free(pm.nv), m0(pm.nv), m1(pm.nv), tmp(pm.nv) {
    s.qdd = VecX::Zero(pm.nv);
    s.n = pm.n;
    s.T = pm.T;
    s.TNx = pm.TNx;
    J.setZero();
    A.setZero();
  }
};

// out_j = sum_k M(k, j) x_k over k = 0..2 in index order (_linalg.tmv: M[:3].T @ x).
template <typename Block>
inline double col_dot3(const Block &M, int j, const Vec3 &x) {
  return madd(M(2, j), x[2], madd(M(1, j), x[1], M(0, j) * x[0]));
}

template <typename VA, typename VB>
inline double dotn(const VA &a, const VB &b, int n) {
  double s = a[0] * b[0];
  for (int i = 1; i < n; ++i) s = madd(a[i], b[i], s);
  return s;
}

// A = T (J_O4 + dist [n]x J_w), the active rows (plant.rolling_rows), with the tangents T, TNx at O4.
inline void rolling_rows(const PlantModel &pm, const Mat23 &T, const Mat23 &TNx, const Mat6X &J, double dist,
                         Mat2X &A) {
  const int nv = pm.nv;
  for (size_t i = 0; i < pm.rows.size(); ++i) {
    const int r = pm.rows[i];
    for (int j = 0; j < nv; ++j) {
      const double a = madd(T(r, 2), J(2, j), madd(T(r, 1), J(1, j), T(r, 0) * J(0, j)));
      const double b = madd(TNx(r, 2), J(5, j), madd(TNx(r, 1), J(4, j), TNx(r, 0) * J(3, j)));
      A(i, j) = a + dist * b;
    }
  }
}

// The surface at a tip centre into s (n, T, TNx, e, local; returns phi): the plane's constants
// (dist = n . o4 - c0, written out as plant.py), or the curved shape's at O4 (plant.Plant._local).
inline double surface_at(const PlantModel &pm, const Vec3 &o4, PlantState &s) {
  if (!pm.curved) {
    const Vec3 &n = pm.n;
    return n[0] * o4[0] + n[1] * o4[1] + n[2] * o4[2] - pm.c0;
  }
  surface_local(pm.surf, o4, s.local);
  s.n = s.local.n;
  tangent_basis(pm.bend, s.n, s.T, s.TNx, s.e);
  return s.local.phi;
}

// p = r - phi(O4) (plant.penetration_at): the plane's r - n . (O4 - s0) as events.py computes it.
inline double penetration_at(const PlantModel &pm, const Vec3 &o4) {
  if (pm.curved) return pm.r - surface_phi(pm.surf, o4);
  const Vec3 rel = o4 - pm.s0;
  return pm.r - dot3(pm.n.data(), rel.data());
}

// Tip centre, tip axis, signed distance, penetration and cos(theta_p) from data.oMf (after kinematics).
inline void tip_geometry(const PlantModel &pm, PlantData &pd) {
  const auto &oMf = pd.data.oMf[pm.fid];
  PlantState &s = pd.s;
  s.o4 = oMf.translation();
  const auto &R = oMf.rotation();
  for (int i = 0; i < 3; ++i)
    s.u[i] = madd(R(i, 2), pm.axis_local[2], madd(R(i, 1), pm.axis_local[1], R(i, 0) * pm.axis_local[0]));
  s.dist = surface_at(pm, s.o4, s);
  const Vec3 &n = pm.curved ? s.n : pm.n;
  s.p = pm.r - s.dist;
  s.cos_theta = -(n[0] * s.u[0] + n[1] * s.u[1] + n[2] * s.u[2]);
}

// Accelerations and contact forces at (q, v) under tau in mode (plant.Plant.evaluate).
// slip_dir: the slip direction held by the simulator (used when the slip velocity is negligible);
// has_slip_dir = false is Python's slip_dir=None.
template <typename VQ, typename VV, typename VT>
const PlantState &evaluate(const PlantModel &pm, PlantData &pd, const VQ &q, const VV &v, const VT &tau,
                           int mode, const Vec2 &slip_dir, bool has_slip_dir = true) {
  auto &d = pd.data;
  const auto &m = pm.model;
  PlantState &s = pd.s;
  dynamics_terms(m, d, q, v);
  pinocchio::updateFramePlacement(m, d, pm.fid);
  tip_geometry(pm, pd);
  const double p = s.p, c = s.cos_theta, dist = s.dist;
  const Vec3 &n = pm.curved ? s.n : pm.n;
  const Mat23 &T = pm.curved ? s.T : pm.T, &TNx = pm.curved ? s.TNx : pm.TNx;
  pinocchio::cholesky::decompose(m, d);
  pd.rhs = tau - d.nle;
  s.lam.setZero();
  s.v_slip.setZero();
  s.t_law.setZero();
  s.t_total.setZero();
  s.force.setZero();
  s.torque.setZero();
  if (p <= 0.0) {
    s.f_c = s.normal = 0.0;
    s.mode = FREE;
    s.qdd = pd.rhs;
    pinocchio::cholesky::solve(m, d, s.qdd);
    return s;
  }
  if (c <= cos_theta_min()) {  // outside the hemisphere model: a NaN the simulator reports
    s.qdd.setConstant(NaN);
    s.f_c = s.normal = NaN;
    return s;
  }
  pd.J.setZero();
  pinocchio::getFrameJacobian(m, d, pm.fid, pinocchio::LOCAL_WORLD_ALIGNED, pd.J);
  const auto vel = pinocchio::getFrameVelocity(m, d, pm.fid, pinocchio::LOCAL_WORLD_ALIGNED);
  const Vec3 v4 = vel.linear(), w = vel.angular();
  const double pdot = -(n[0] * v4[0] + n[1] * v4[1] + n[2] * v4[2]);
  // Coulomb on the whole contact force (MODEL.md §2): N the normal part, T_law = [t1 t2]^T F the law's
  // tangential part, T = lambda + T_law the total tangential force, |T| <= mu N while rolling.
  s.f_c = contact_wrench(pm.law, pm.E, pm.xi, p, c, pdot, s.u, n, s.force, s.torque);
  s.normal = pm.law == Law::seed ? s.f_c * c : s.f_c;
  for (int i = 0; i < 2; ++i)
    s.t_law[i] = madd(T(i, 2), s.force[2], madd(T(i, 1), s.force[1], T(i, 0) * s.force[0]));
  if (pm.curved && pm.law != Law::seed) {
    // the energy law's curvature force (dP/dc) H u: the curved patch's normal pressures carry it, not friction
    const Vec3 hu = matvec3(s.local.H, s.u);
    const double c2 = c * c;
    const double k = 2.0 * M_PI * pm.E * std::pow(p, 3.0) / (3.0 * c2 * c);
    for (int i = 0; i < 3; ++i) s.force[i] = s.force[i] - k * hu[i];
  }
  const int nv = pm.nv;
  for (int j = 0; j < nv; ++j) pd.tmp[j] = col_dot3(pd.J.topRows<3>(), j, s.force);
  pd.rhs += pd.tmp;
  if (pm.law != Law::seed) {
    for (int j = 0; j < nv; ++j) pd.tmp[j] = col_dot3(pd.J.bottomRows<3>(), j, s.torque);
    pd.rhs += pd.tmp;
  }
  rolling_rows(pm, T, TNx, pd.J, dist, pd.A);
  const int nr = static_cast<int>(pm.rows.size());
  Vec2 vs;
  for (int i = 0; i < nr; ++i) {
    vs[i] = dotn(pd.A.row(i), v, nv);
    s.v_slip[pm.rows[i]] = vs[i];
  }
  if (mode == SLIP || (mode == STICK && pm.mu == 0.0)) {
    // slip: T = -mu N s_hat, so lambda = T - T_law
    const double speed = norm2(s.v_slip[0], s.v_slip[1]);
    if (speed > 1e-9) {
      const double k = -pm.mu * s.normal / speed;
      s.t_total = s.v_slip * k;
    } else if (has_slip_dir) {
      const double k = -pm.mu * s.normal;
      s.t_total = slip_dir * k;
    }
    s.lam = s.t_total - s.t_law;
    for (int j = 0; j < nv; ++j) {
      double acc = pd.A(0, j) * s.lam[pm.rows[0]];
      for (int i = 1; i < nr; ++i) acc = madd(pd.A(i, j), s.lam[pm.rows[i]], acc);
      pd.tmp[j] = acc;
    }
    pd.rhs += pd.tmp;
    s.qdd = pd.rhs;
    pinocchio::cholesky::solve(m, d, s.qdd);
    s.mode = SLIP;
    return s;
  }
  if (mode == FREE) {
    s.qdd = pd.rhs;
    pinocchio::cholesky::solve(m, d, s.qdd);
    s.mode = FREE;
    s.t_total = s.t_law;
    return s;
  }
  // stick: KKT through the Schur complement S = A M^-1 A^T (plant.py)
  const auto acc = pinocchio::getFrameClassicalAcceleration(m, d, pm.fid, pinocchio::LOCAL_WORLD_ALIGNED);
  const Vec3 al = acc.linear(), aw = acc.angular();
  Vec3 e;
  for (int k = 0; k < 3; ++k) e[k] = dist * aw[k] - pdot * w[k];
  pd.a_free = pd.rhs;
  pinocchio::cholesky::solve(m, d, pd.a_free);
  double curv[2] = {0.0, 0.0};
  if (pm.curved) curvature_drift(T, n, s.e, s.local.H, v4, w, dist, curv);
  Vec2 gamma;
  for (int i = 0; i < nr; ++i) {
    const int r = pm.rows[i];
    double drift = madd(T(r, 2), al[2], madd(T(r, 1), al[1], T(r, 0) * al[0])) +
                   madd(TNx(r, 2), e[2], madd(TNx(r, 1), e[1], TNx(r, 0) * e[0]));
    if (pm.curved) drift = drift + curv[r];
    gamma[i] = -drift - pm.drift_gain * vs[i] - dotn(pd.A.row(i), pd.a_free, nv);
  }
  if (nr == 1) {
    pd.m0 = pd.A.row(0).transpose();
    pinocchio::cholesky::solve(m, d, pd.m0);
    const double l0 = gamma[0] / dotn(pd.A.row(0), pd.m0, nv);
    s.lam[pm.rows[0]] = l0;
    s.qdd = pd.a_free + l0 * pd.m0;
  } else {
    pd.m0 = pd.A.row(0).transpose();
    pinocchio::cholesky::solve(m, d, pd.m0);
    pd.m1 = pd.A.row(1).transpose();
    pinocchio::cholesky::solve(m, d, pd.m1);
    const double s00 = dotn(pd.A.row(0), pd.m0, nv), s01 = dotn(pd.A.row(0), pd.m1, nv),
                 s11 = dotn(pd.A.row(1), pd.m1, nv);
    const double det = s00 * s11 - s01 * s01;
    const double g0 = gamma[0], g1 = gamma[1];
    const double l0 = (s11 * g0 - s01 * g1) / det;
    const double l1 = (s00 * g1 - s01 * g0) / det;
    s.lam[0] = l0;
    s.lam[1] = l1;
    s.qdd = pd.a_free + l0 * pd.m0 + l1 * pd.m1;
  }
  s.mode = STICK;
  s.t_total = s.lam + s.t_law;
  return s;
}

// Remove the slip velocity with the M-orthogonal projection v - M^-1 A^T (A M^-1 A^T)^-1 A v.
template <typename VQ>
void project_to_rolling(const PlantModel &pm, PlantData &pd, const VQ &q, VecX &v) {
  auto &d = pd.data;
  const auto &m = pm.model;
  const int nv = pm.nv;
  dynamics_terms(m, d, q, v);
  const auto &oMf = pinocchio::updateFramePlacement(m, d, pm.fid);
  PlantState &s = pd.s;
  const double dist = pm.curved ? surface_at(pm, oMf.translation(), s)
                                : dot3(pm.n.data(), oMf.translation().data()) - pm.c0;
  pd.J.setZero();
  pinocchio::getFrameJacobian(m, d, pm.fid, pinocchio::LOCAL_WORLD_ALIGNED, pd.J);
  rolling_rows(pm, pm.curved ? s.T : pm.T, pm.curved ? s.TNx : pm.TNx, pd.J, dist, pd.A);
  pinocchio::cholesky::decompose(m, d);
  const int nr = static_cast<int>(pm.rows.size());
  pd.m0 = pd.A.row(0).transpose();
  pinocchio::cholesky::solve(m, d, pd.m0);
  if (nr == 1) {
    const double S = dotn(pd.A.row(0), pd.m0, nv);
    const double b = dotn(pd.A.row(0), v, nv);
    const double x = b / S;
    for (int j = 0; j < nv; ++j) v[j] = v[j] - pd.m0[j] * x;
    return;
  }
  pd.m1 = pd.A.row(1).transpose();
  pinocchio::cholesky::solve(m, d, pd.m1);
  // (A M^-1 A^T) x = A v by Cramer's rule, as plant.py (S is symmetric positive definite)
  const double s00 = dotn(pd.A.row(0), pd.m0, nv), s01 = dotn(pd.A.row(0), pd.m1, nv),
               s10 = dotn(pd.A.row(1), pd.m0, nv), s11 = dotn(pd.A.row(1), pd.m1, nv);
  const double b0 = dotn(pd.A.row(0), v, nv), b1 = dotn(pd.A.row(1), v, nv);
  const double det = s00 * s11 - s01 * s10;
  const double x0 = (s11 * b0 - s01 * b1) / det, x1 = (s00 * b1 - s10 * b0) / det;
  for (int j = 0; j < nv; ++j) v[j] = v[j] - madd(pd.m1[j], x1, pd.m0[j] * x0);
}

// The true generalized directions at q (plant.contact_directions): j_n (nv) and the first rolling row.
// Uses its own Data (the oracle controller's).
template <typename VQ>
void contact_directions(const PlantModel &pm, pinocchio::Data &d, Mat6X &J, Mat2X &A, PlantState &geo,
                        const VQ &q, VecX &j_n, VecX &a0) {
  const auto &m = pm.model;
  const int nv = pm.nv;
  J.setZero();
  frame_jacobian(m, d, q, pm.fid, J);  // computeFrameJacobian, LOCAL_WORLD_ALIGNED
  const auto &oMf = d.oMf[pm.fid];
  const auto &R = oMf.rotation();
  Vec3 u;
  for (int i = 0; i < 3; ++i)
    u[i] = madd(R(i, 2), pm.axis_local[2], madd(R(i, 1), pm.axis_local[1], R(i, 0) * pm.axis_local[0]));
  const double dist = pm.curved ? surface_at(pm, oMf.translation(), geo)
                                : dot3(pm.n.data(), oMf.translation().data()) - pm.c0;
  const Mat23 &T = pm.curved ? geo.T : pm.T, &TNx = pm.curved ? geo.TNx : pm.TNx;
  const Vec3 &n = pm.curved ? geo.n : pm.n;
  rolling_rows(pm, T, TNx, J, dist, A);
  a0 = A.row(0).transpose();
  const double c = -dot3(u.data(), n.data());
  Vec3 F_hat;
  double per_n;
  if (pm.law == Law::seed) {
    F_hat = -u;
    per_n = 1.0 / c;
    for (int j = 0; j < nv; ++j) j_n[j] = col_dot3(J.topRows<3>(), j, F_hat);
  } else {
    const double p = std::max(pm.r - dist, 0.0);
    F_hat = n;
    per_n = 1.0;
    const Vec3 nxu(n[1] * u[2] - n[2] * u[1], n[2] * u[0] - n[0] * u[2], n[0] * u[1] - n[1] * u[0]);
    const double k = (2 * p / (3 * c));
    for (int j = 0; j < nv; ++j) j_n[j] = col_dot3(J.topRows<3>(), j, n) + k * col_dot3(J.bottomRows<3>(), j, nxu);
    if (pm.curved) {  // the curvature force per newton of N: -(2p / 3c) H u
      const Vec3 hu = matvec3(geo.local.H, u);
      for (int j = 0; j < nv; ++j) j_n[j] = j_n[j] - k * col_dot3(J.topRows<3>(), j, hu);
    }
  }
  const int nr = static_cast<int>(pm.rows.size());
  double sv[2];
  for (int i = 0; i < nr; ++i) {
    const int r = pm.rows[i];
    sv[i] = madd(T(r, 2), F_hat[2], madd(T(r, 1), F_hat[1], T(r, 0) * F_hat[0]));
  }
  for (int j = 0; j < nv; ++j) {
    double ats = A(0, j) * sv[0];
    for (int i = 1; i < nr; ++i) ats = madd(A(i, j), sv[i], ats);
    j_n[j] = per_n * (j_n[j] - ats);
  }
}

// Compiled once, in src/plant.cpp; the other files call them.
extern template const PlantState &evaluate<VecX, VecX, VecX>(const PlantModel &, PlantData &, const VecX &, const VecX &,
                                                             const VecX &, int, const Vec2 &, bool);
extern template void project_to_rolling<VecX>(const PlantModel &, PlantData &, const VecX &, VecX &);
extern template void contact_directions<VecX>(const PlantModel &, pinocchio::Data &, Mat6X &, Mat2X &, PlantState &,
                                              const VecX &, VecX &, VecX &);

}  // namespace softtip
