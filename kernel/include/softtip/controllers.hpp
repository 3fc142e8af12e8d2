// The built-in force controllers, compiled (softtip_pin/controllers.py):
//   tau = g(q) - Kv v - j_n_hat F - a_hat Lambda,
//   F = f_d + kp_n e_n + ki_n int e_n,   Lambda = lambda_d + kp_t e_t + ki_t int e_t,
// differing in the directions (j_n_hat, a_hat): damping (no force loop), oracle (the plant's true
// directions), nominal (rigid tip on the assumed plane), mifrenn (the direction turned by psi_hat,
// a self-tuned MiFRENN). ControllerModel is what a controller is; ControllerData its state.
#pragma once
#include <array>
#include <cmath>
#include <vector>

#include "pinocchio/algorithm/rnea.hpp"

#include "softtip/mifrenn.hpp"
#include "softtip/plant.hpp"
#include "softtip/sensor.hpp"

namespace softtip {

enum class ControllerKind { damping = 0, oracle = 1, nominal = 2, mifrenn = 3 };

struct Setpoints {
  double f_n = 1.0, f_t = 0.3, ramp = 0.5;
  std::vector<std::array<double, 3>> steps;  // (t0, f_n, f_t)
};

inline void setpoints_at(const Setpoints &sp, double t, double &fn, double &ft) {
  fn = sp.f_n;
  ft = sp.f_t;
  for (const auto &st : sp.steps)
    if (t >= st[0]) {
      fn = st[1];
      ft = st[2];
    }
  if (sp.ramp > 0.0 && t < sp.ramp) {
    const double s = t / sp.ramp;
    const double w = s * s * (3.0 - 2.0 * s);
    fn = fn * w;
    ft = ft * w;
  }
}

struct MiFRENNSettings {
  double rate = 100.0, dead_zone = 0.002;
  bool learn = true;
};

struct ControllerModel {
  ControllerKind kind = ControllerKind::damping;
  const PlantModel *plant = nullptr;  // the arm model, frame; the oracle also reads the true geometry
  double kv = 1.0, kp_n = 0.5, ki_n = 4.0, kp_t = 0.5, ki_t = 4.0;
  Setpoints sp;
  Vec3 n_hat, t1_hat, b_hat, axis_local, t1_nskew;  // the assumed plane, tip axis, t1^T [n]x
  double radius = 0.015;                               // nominal tip radius
  MiFRENNSettings net_settings;
  MiFRENNModel net;
  Eigen::VectorXd beta0;
};

// What a controller logs each sample (Rollout.internals).
struct ControllerLog {
  double e_n = NaN, e_t = NaN, F_cmd = NaN, Lam_cmd = NaN, I_n = NaN, I_t = NaN, psi_hat = NaN;
};

struct ControllerData {
  pinocchio::Data data, oracle_data;
  Mat6X J, J2;
  Mat2X A;
  VecX j_n, a, j_psi;
  double I_n = 0.0, I_t = 0.0, t_last = 0.0;
  bool started = false;
  MiFRENNData net;
  double x[2] = {0.0, 0.0};
  double psi = 0.0;
  Vec3 d_hat = Vec3::Zero();
  ControllerLog log;
  explicit ControllerData(const ControllerModel &cm)
      : data(cm.plant->model), oracle_data(cm.plant->model), J(6, cm.plant->nv), J2(6, cm.plant->nv),
        A(2, cm.plant->nv), j_n(cm.plant->nv), a(cm.plant->nv), j_psi(cm.plant->nv) {
    if (cm.kind == ControllerKind::mifrenn) net = MiFRENNData(cm.net, cm.beta0);
    J.setZero();
  }
};

inline double dot_nv(const VecX &a, const VecX &b) {
  double s = a[0] * b[0];
  for (long i = 1; i < a.size(); ++i) s = std::fma(a[i], b[i], s);
  return s;
}

// Rolling row of the rigid nominal tip: t1^T (J_O4 + r_hat [n]x J_w).
inline void nominal_rolling_row(const ControllerModel &cm, const Mat6X &J, VecX &a) {
  for (int j = 0; j < a.size(); ++j)
    a[j] = col_dot3(J.topRows<3>(), j, cm.t1_hat) + cm.radius * col_dot3(J.bottomRows<3>(), j, cm.t1_nskew);
}

// MiFRENN self-tuning (MiFRENNController.learn).
inline void mifrenn_learn(const ControllerModel &cm, ControllerData &cd, double e_n, double e_t, double F, double dt) {
  const auto &st = cm.net_settings;
  if (!st.learn || dt <= 0.0 || std::max(std::abs(e_n), std::abs(e_t)) < st.dead_zone) return;
  const Vec3 &b = cm.b_hat, &d = cd.d_hat;
  const Vec3 turn(b[1] * d[2] - b[2] * d[1], b[2] * d[0] - b[0] * d[2], b[0] * d[1] - b[1] * d[0]);
  for (int j = 0; j < cd.j_psi.size(); ++j) cd.j_psi[j] = col_dot3(cd.J.topRows<3>(), j, turn);
  const double nn = dot_nv(cd.j_n, cd.j_n), na = dot_nv(cd.j_n, cd.a), aa = dot_nv(cd.a, cd.a);
  const double det = nn * aa - na * na;
  if (det <= 1e-12 * std::max(nn * aa, 1e-300)) return;
  const double rn = dot_nv(cd.j_n, cd.j_psi) * F, ra = dot_nv(cd.a, cd.j_psi) * F;
  const double s0 = (aa * rn - na * ra) / det;
  const double s1 = (nn * ra - na * rn) / det;
  const double pseudo = e_n * s0 + e_t * s1;
  mifrenn_update(cm.net, cd.net, cd.x, pseudo, st.rate * dt);
}

// tau = controller(t, q, v, sensors) (ForceController.__call__ and its directions).
inline void control(const ControllerModel &cm, ControllerData &cd, double t, const VecX &q, const VecX &v,
                    const Sensors &sensors, VecX &tau) {
  const PlantModel &pm = *cm.plant;
  const auto &g = pinocchio::computeGeneralizedGravity(pm.model, cd.data, q);
  tau = g - cm.kv * v;
  const double dt = cd.started ? t - cd.t_last : 0.0;
  cd.t_last = t;
  cd.started = true;
  double f_d, l_d;
  setpoints_at(cm.sp, t, f_d, l_d);
  const double e_n = f_d - sensors.f_n, e_t = l_d - sensors.f_t;
  cd.log = ControllerLog();
  cd.log.e_n = e_n;
  cd.log.e_t = e_t;
  if (cm.kind == ControllerKind::damping) return;
  if (sensors.in_contact) {
    cd.I_n += e_n * dt;
    cd.I_t += e_t * dt;
  }
  const double F = f_d + cm.kp_n * e_n + cm.ki_n * cd.I_n;
  const double Lam = l_d + cm.kp_t * e_t + cm.ki_t * cd.I_t;
  cd.J.setZero();
  pinocchio::computeFrameJacobian(pm.model, cd.data, q, pm.fid, pinocchio::LOCAL_WORLD_ALIGNED, cd.J);
  const auto &R = cd.data.oMf[pm.fid].rotation();
  Vec3 u;
  for (int i = 0; i < 3; ++i)
    u[i] = std::fma(R(i, 2), cm.axis_local[2], std::fma(R(i, 1), cm.axis_local[1], R(i, 0) * cm.axis_local[0]));
  switch (cm.kind) {
    case ControllerKind::oracle:
      contact_directions(pm, cd.oracle_data, cd.J2, cd.A, q, cd.j_n, cd.a);
      break;
    case ControllerKind::nominal:
      for (int j = 0; j < cd.j_n.size(); ++j) cd.j_n[j] = col_dot3(cd.J.topRows<3>(), j, cm.n_hat);
      nominal_rolling_row(cm, cd.J, cd.a);
      break;
    case ControllerKind::mifrenn: {
      cd.x[0] = signed_angle(u, cm.n_hat, cm.b_hat);
      cd.x[1] = std::max(-1.0, std::min(1.0, (f_d - sensors.f_n) / std::max(f_d, 1e-9)));
      const double psi = mifrenn_output(cm.net, cd.net, cd.x);
      cd.psi = psi;
      const double cp = std::cos(psi), sp = std::sin(psi);
      for (int i = 0; i < 3; ++i) cd.d_hat[i] = cp * cm.n_hat[i] + sp * cm.t1_hat[i];
      for (int j = 0; j < cd.j_n.size(); ++j) cd.j_n[j] = col_dot3(cd.J.topRows<3>(), j, cd.d_hat);
      nominal_rolling_row(cm, cd.J, cd.a);
      if (sensors.in_contact) mifrenn_learn(cm, cd, e_n, e_t, F, dt);
      cd.log.psi_hat = cd.psi;
      break;
    }
    default:
      break;
  }
  for (int j = 0; j < tau.size(); ++j) tau[j] = tau[j] - cd.j_n[j] * F - cd.a[j] * Lam;
  cd.log.F_cmd = F;
  cd.log.Lam_cmd = Lam;
  cd.log.I_n = cd.I_n;
  cd.log.I_t = cd.I_t;
}

}  // namespace softtip
