// The rigid surface: signed distance phi, outward normal n = grad phi, curvature H = hess phi, and the
// tangent basis at a normal (softtip_pin/physics/surface.py). Plane, sphere and cylinder in closed form,
// convex or concave (inside a bowl or a pipe). The arithmetic is written out in surface.py's order
// (plain products and sums, no FMA), so both backends give the same bits on the same inputs.
#pragma once
#include <cmath>
#include <memory>

#include <Eigen/Core>

#include "softtip/mesh_surface.hpp"

namespace softtip {

using Vec3 = Eigen::Vector3d;
using Mat23 = Eigen::Matrix<double, 2, 3, Eigen::RowMajor>;

enum class SurfaceKind { plane = 0, sphere = 1, cylinder = 2, mesh = 3 };  // mesh: a mesh or a height map

constexpr double PARALLEL_TOL = 1e-6;  // |b x n| under which the basis falls back to a world axis
constexpr double RHO_MIN = 1e-9;       // [m] no normal closer than this to a centre (axis)

struct SurfaceModel {
  SurfaceKind kind = SurfaceKind::plane;
  Vec3 center = Vec3::Zero(), axis = Vec3::UnitY(), ref_normal = Vec3::UnitZ();
  Vec3 ref_point = Vec3::Zero();  // P = c + sigma R n0: where the outward normal is ref_normal
  double radius = 0.0;
  bool inside = false;
  std::shared_ptr<const MeshModel> mesh;  // kind mesh: the triangles and coal's tree (mesh_surface.hpp)
};

// phi, n and H at a point (surface.py's Sphere.local / Cylinder.local).
struct SurfaceLocal {
  double phi = 0.0;
  Vec3 n = Vec3::UnitZ();
  double H[3][3] = {{0, 0, 0}, {0, 0, 0}, {0, 0, 0}};
};

// w: the radial vector from the centre (the axis), rho = |w|, and phi = sigma (rho^2 - R^2) / (rho + R) with
// rho^2 - R^2 = 2 sigma R n0 . e + |e_perp|^2, e = x - P (surface.py's _radial: no cancellation near P).
inline double surface_radial(const SurfaceModel &s, const Vec3 &x, double w[3], double &rho) {
  const Vec3 &c = s.center, &P = s.ref_point, &n0 = s.ref_normal;
  const double R = s.radius;
  w[0] = x[0] - c[0];
  w[1] = x[1] - c[1];
  w[2] = x[2] - c[2];
  double e0 = x[0] - P[0], e1 = x[1] - P[1], e2 = x[2] - P[2];
  if (s.kind == SurfaceKind::cylinder) {
    const Vec3 &a = s.axis;
    const double da = w[0] * a[0] + w[1] * a[1] + w[2] * a[2];
    w[0] = w[0] - da * a[0];
    w[1] = w[1] - da * a[1];
    w[2] = w[2] - da * a[2];
    const double ea = e0 * a[0] + e1 * a[1] + e2 * a[2];
    e0 = e0 - ea * a[0];
    e1 = e1 - ea * a[1];
    e2 = e2 - ea * a[2];
  }
  rho = std::sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]);
  const double ne = n0[0] * e0 + n0[1] * e1 + n0[2] * e2;
  const double ee = e0 * e0 + e1 * e1 + e2 * e2;
  return s.inside ? (2.0 * R * ne - ee) / (rho + R) : (2.0 * R * ne + ee) / (rho + R);
}

inline double surface_phi(const SurfaceModel &s, const Vec3 &x) {
  if (s.kind == SurfaceKind::mesh) return mesh_phi(*s.mesh, x);
  double w[3], rho;
  return surface_radial(s, x, w, rho);
}

inline void surface_local(const SurfaceModel &s, const Vec3 &x, SurfaceLocal &out) {
  if (s.kind == SurfaceKind::mesh) return mesh_local(*s.mesh, x, out);
  double w[3], rho;
  out.phi = surface_radial(s, x, w, rho);
  if (!(rho > RHO_MIN)) {
    out.n = s.ref_normal;
    for (auto &row : out.H)
      for (double &h : row) h = 0.0;
    return;
  }
  double inv;
  if (s.inside) {
    for (int i = 0; i < 3; ++i) out.n[i] = -(w[i] / rho);
    inv = -1.0 / rho;
  } else {
    for (int i = 0; i < 3; ++i) out.n[i] = w[i] / rho;
    inv = 1.0 / rho;
  }
  const bool cyl = s.kind == SurfaceKind::cylinder;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      double h = (i == j ? 1.0 : 0.0) - out.n[i] * out.n[j];
      if (cyl) h = h - s.axis[i] * s.axis[j];
      out.H[i][j] = h * inv;
    }
}

// H x, written out in index order (plant.py's _matvec).
inline Vec3 matvec3(const double H[3][3], const Vec3 &x) {
  return Vec3(H[0][0] * x[0] + H[0][1] * x[1] + H[0][2] * x[2], H[1][0] * x[0] + H[1][1] * x[1] + H[1][2] * x[2],
              H[2][0] * x[0] + H[2][1] * x[1] + H[2][2] * x[2]);
}

// The tangents at the unit normal n (Surface.tangents): t1 = e x n / |e x n|, t2 = n x t1, e the bend axis
// (or the world axis least aligned with n where they are parallel); TNx rows t_i x n = t_i^T [n]x.
inline void tangent_basis(const Vec3 &bend, const Vec3 &n, Mat23 &T, Mat23 &TNx, Vec3 &e) {
  e = bend;
  double m0 = e[1] * n[2] - e[2] * n[1], m1 = e[2] * n[0] - e[0] * n[2], m2 = e[0] * n[1] - e[1] * n[0];
  double mm = std::sqrt(m0 * m0 + m1 * m1 + m2 * m2);
  if (mm < PARALLEL_TOL) {
    const double a0 = std::abs(n[0]), a1 = std::abs(n[1]), a2 = std::abs(n[2]);
    const int k = (a0 <= a1 && a0 <= a2) ? 0 : (a1 <= a2 ? 1 : 2);
    e = Vec3::Zero();
    e[k] = 1.0;
    m0 = e[1] * n[2] - e[2] * n[1];
    m1 = e[2] * n[0] - e[0] * n[2];
    m2 = e[0] * n[1] - e[1] * n[0];
    mm = std::sqrt(m0 * m0 + m1 * m1 + m2 * m2);
  }
  T(0, 0) = m0 / mm;
  T(0, 1) = m1 / mm;
  T(0, 2) = m2 / mm;
  T(1, 0) = n[1] * T(0, 2) - n[2] * T(0, 1);
  T(1, 1) = n[2] * T(0, 0) - n[0] * T(0, 2);
  T(1, 2) = n[0] * T(0, 1) - n[1] * T(0, 0);
  for (int i = 0; i < 2; ++i) {
    TNx(i, 0) = T(i, 1) * n[2] - T(i, 2) * n[1];
    TNx(i, 1) = T(i, 2) * n[0] - T(i, 0) * n[2];
    TNx(i, 2) = T(i, 0) * n[1] - T(i, 1) * n[0];
  }
}

// The rolling drift's curved-surface terms for both tangents (plant.py's _curvature_drift):
// -dist t_i . (w x ndot) + tdot_i . v_Cs, ndot = H v4, v_Cs = v4 + dist (n x w).
inline void curvature_drift(const Mat23 &T, const Vec3 &n, const Vec3 &e, const double H[3][3], const Vec3 &v4,
                            const Vec3 &w, double dist, double out[2]) {
  const Vec3 nd = matvec3(H, v4);
  const double a0 = w[1] * nd[2] - w[2] * nd[1], a1 = w[2] * nd[0] - w[0] * nd[2], a2 = w[0] * nd[1] - w[1] * nd[0];
  const double c0 = v4[0] + dist * (n[1] * w[2] - n[2] * w[1]), c1 = v4[1] + dist * (n[2] * w[0] - n[0] * w[2]),
               c2 = v4[2] + dist * (n[0] * w[1] - n[1] * w[0]);
  const double m0 = e[1] * n[2] - e[2] * n[1], m1 = e[2] * n[0] - e[0] * n[2], m2 = e[0] * n[1] - e[1] * n[0];
  const double mm = std::sqrt(m0 * m0 + m1 * m1 + m2 * m2);
  const double md0 = e[1] * nd[2] - e[2] * nd[1], md1 = e[2] * nd[0] - e[0] * nd[2], md2 = e[0] * nd[1] - e[1] * nd[0];
  const double t10 = T(0, 0), t11 = T(0, 1), t12 = T(0, 2), t20 = T(1, 0), t21 = T(1, 1), t22 = T(1, 2);
  const double tm = t10 * md0 + t11 * md1 + t12 * md2;
  const double d10 = (md0 - tm * t10) / mm, d11 = (md1 - tm * t11) / mm, d12 = (md2 - tm * t12) / mm;
  const double d20 = (nd[1] * t12 - nd[2] * t11) + (n[1] * d12 - n[2] * d11);
  const double d21 = (nd[2] * t10 - nd[0] * t12) + (n[2] * d10 - n[0] * d12);
  const double d22 = (nd[0] * t11 - nd[1] * t10) + (n[0] * d11 - n[1] * d10);
  out[0] = -dist * (t10 * a0 + t11 * a1 + t12 * a2) + (d10 * c0 + d11 * c1 + d12 * c2);
  out[1] = -dist * (t20 * a0 + t21 * a1 + t22 * a2) + (d20 * c0 + d21 * c1 + d22 * c2);
}

}  // namespace softtip
