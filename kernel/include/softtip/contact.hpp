// The soft hemispherical tip on a rigid plane: geometry and the contact laws.
// Mirrors softtip_pin/contact.py (contact_wrench, signed_angle, contact_points); see docs/model.md.
#pragma once
#include <cmath>

#include <Eigen/Core>

namespace softtip {

using Vec3 = Eigen::Vector3d;

enum class Law { seed = 0, energy = 1 };

// COS_THETA_MIN of contact.py: cos(75 deg); past it the hemisphere model does not hold.
inline double cos_theta_min() { return std::cos(75.0 * M_PI / 180.0); }

// a * b + c with the product rounded, then the sum (no fused multiply-add; the build has
// -ffp-contract=off). The Python reference writes its small products the same way
// (softtip_pin/_linalg.py: dot, mv, tmv, mm), not through numpy's @: OpenBLAS picks its dot and
// gemv kernels by CPU, some with FMA, some without, so the reference's bits, and a grazing
// touchdown's step, would depend on the machine.
inline double madd(double a, double b, double c) { return a * b + c; }

// |(x, y)| as sqrt(x x + y y), correctly rounded square root of a plain sum (_linalg.norm2): not
// std::hypot, whose algorithm (glibc's) is not CPython's math.hypot.
inline double norm2(double x, double y) { return std::sqrt(x * x + y * y); }

// Dot product of 3-vectors in index order, (a0 b0 + a1 b1) + a2 b2 (_linalg.dot).
inline double dot3(const double *a, const double *b) {
  return madd(a[2], b[2], madd(a[1], b[1], a[0] * b[0]));
}

// theta_p: the angle from -n to u, signed by ((-n) x u) . b  (contact.signed_angle).
inline double signed_angle(const Vec3 &u, const Vec3 &n, const Vec3 &b) {
  const double cx = -(n[1] * u[2] - n[2] * u[1]);
  const double cy = -(n[2] * u[0] - n[0] * u[2]);
  const double cz = -(n[0] * u[1] - n[1] * u[0]);
  const double nu = n[0] * u[0] + n[1] * u[1] + n[2] * u[2];  // written out (no FMA), as contact.py
  const double ang = std::atan2(std::sqrt(cx * cx + cy * cy + cz * cz), -nu);
  return (cx * b[0] + cy * b[1] + cz * b[2] < 0.0) ? -ang : ang;
}

// The law's force and torque on the tip at O4 (world). Returns f, the law's magnitude [N]
// (clamped at zero: the tip never pulls on the surface). contact.contact_wrench.
inline double contact_wrench(Law law, double E, double xi, double p, double cos_theta, double pdot,
                             const Vec3 &u, const Vec3 &n, Vec3 &force, Vec3 &torque) {
  if (p <= 0.0) {
    force.setZero();
    torque.setZero();
    return 0.0;
  }
  if (law == Law::seed) {
    double f = E * M_PI * p * p / cos_theta + xi * pdot;
    f = f > 0.0 ? f : 0.0;
    const double mf = -f;
    for (int i = 0; i < 3; ++i) force[i] = u[i] * mf;
    torque.setZero();
    return f;
  }
  const double c2 = cos_theta * cos_theta;
  double f = E * M_PI * p * p / c2 + xi * pdot;
  f = f > 0.0 ? f : 0.0;
  for (int i = 0; i < 3; ++i) force[i] = n[i] * f;
  const double k = 2.0 * M_PI * E * std::pow(p, 3.0) / (3.0 * c2 * cos_theta);
  torque[0] = k * (n[1] * u[2] - n[2] * u[1]);
  torque[1] = k * (n[2] * u[0] - n[0] * u[2]);
  torque[2] = k * (n[0] * u[1] - n[1] * u[0]);
  return f;
}

// The law's potential pi E p^3 / (3 cos^2) [J] (energy law), 0 out of contact.
inline double elastic_energy(double E, double p, double cos_theta) {
  return p > 0.0 ? M_PI * E * std::pow(p, 3.0) / (3.0 * (cos_theta * cos_theta)) : 0.0;
}

}  // namespace softtip
