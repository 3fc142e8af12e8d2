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
  double approach_speed = 0.0, slide_speed = 0.0, slide_start = INF;
};

inline void setpoints_at(const Setpoints &sp, double t, double &fn, double &ft) {
  fn = sp.f_n;
  ft = sp.f_t;
  for (const auto &st : sp.steps)
    if (t >= st[0]) {
      fn = st[1];
      ft = st[2];
    }
  if (sp.slide_speed != 0.0 && t >= sp.slide_start) ft = NaN;  // exploring: a speed, not a force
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
  double contact_threshold = 0.02, approach_gain = 20.0, slide_gain = 20.0, slide_integral = 200.0, hold_gain = 0.2;
  Setpoints sp;
  Vec3 n_hat, t1_hat, b_hat, axis_local, t1_nskew;  // the assumed plane, tip axis, t1^T [n]x
  double radius = 0.015;                               // nominal tip radius
  MiFRENNSettings net_settings;
  MiFRENNModel net;
  Eigen::VectorXd beta0;
};

// What a controller logs each sample (Rollout.internals).
struct ControllerLog {
  double e_n = NaN, e_t = NaN, f_n_meas = NaN, f_t_meas = NaN, F_cmd = NaN, Lam_cmd = NaN, I_n = NaN, I_t = NaN,
         psi_hat = NaN;
};

struct ControllerData {
  pinocchio::Data data, oracle_data;
  Mat6X J, J2;
  Mat2X A;
  VecX j_n, a, j_psi;
  double I_n = 0.0, I_t = 0.0, t_last = 0.0;
  bool started = false;
  bool touched = false;  // the approach ended (or there is none)
  double t_touch = 0.0;
  bool holding = false;  // exploring: the angle held
  double theta_hold = 0.0;
  double targets[2] = {NaN, NaN};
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
    touched = !(cm.sp.approach_speed > 0.0);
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

// J[:3] v along a direction: d . (J_O4 v)
inline double along(const Mat6X &J, const VecX &v, const Vec3 &d) {
  Vec3 vel;
  for (int i = 0; i < 3; ++i) vel[i] = dotn(J.row(i), v, static_cast<int>(v.size()));
  return dot3(d.data(), vel.data());
}

// tau = controller(t, q, v, sensors) (ForceController.__call__, measure and the directions).
inline void control(const ControllerModel &cm, ControllerData &cd, double t, const VecX &q, const VecX &v,
                    const Sensors &sensors, VecX &tau) {
  const PlantModel &pm = *cm.plant;
  const int nv = pm.nv;
  const auto &g = pinocchio::computeGeneralizedGravity(pm.model, cd.data, q);
  tau = g - cm.kv * v;
  const double dt = cd.started ? t - cd.t_last : 0.0;
  cd.t_last = t;
  cd.started = true;
  cd.J.setZero();
  pinocchio::computeFrameJacobian(pm.model, cd.data, q, pm.fid, pinocchio::LOCAL_WORLD_ALIGNED, cd.J);
  const Eigen::Matrix3d R = cd.data.oMf[pm.fid].rotation();
  Vec3 u, F;
  for (int i = 0; i < 3; ++i) {
    u[i] = std::fma(R(i, 2), cm.axis_local[2], std::fma(R(i, 1), cm.axis_local[1], R(i, 0) * cm.axis_local[0]));
    F[i] = std::fma(R(i, 2), sensors.wrench[2], std::fma(R(i, 1), sensors.wrench[1], R(i, 0) * sensors.wrench[0]));
  }
  // measure: the wrist force split along the assumed plane
  const Vec3 &nh = cm.n_hat, &t1 = cm.t1_hat;
  const double f_n = nh[0] * F[0] + nh[1] * F[1] + nh[2] * F[2];
  const double f_t = t1[0] * F[0] + t1[1] * F[1] + t1[2] * F[2];
  const bool in_contact = std::sqrt(F[0] * F[0] + F[1] * F[1] + F[2] * F[2]) > cm.contact_threshold;
  const double lam_before = std::isnan(cd.log.Lam_cmd) ? 0.0 : cd.log.Lam_cmd;
  cd.log = ControllerLog();
  cd.log.f_n_meas = f_n;
  cd.log.f_t_meas = f_t;
  if (cm.kind == ControllerKind::mifrenn) cd.log.psi_hat = cd.psi;
  if (!cd.touched) {
    if (!in_contact) {  // approach: a velocity loop towards the assumed plane
      const double v_n = along(cd.J, v, nh);
      const double push = cm.approach_gain * (cm.sp.approach_speed + v_n);
      cd.targets[0] = cd.targets[1] = NaN;
      cd.log.F_cmd = push;
      for (int j = 0; j < nv; ++j) tau[j] = tau[j] - col_dot3(cd.J.topRows<3>(), j, nh) * push;
      return;
    }
    cd.touched = true;
    cd.t_touch = t;
  }
  const double ts = t - cd.t_touch;
  double f_d, l_d;
  setpoints_at(cm.sp, ts, f_d, l_d);
  cd.targets[0] = f_d;
  cd.targets[1] = l_d;
  const bool exploring = std::isnan(l_d);
  const double e_n = f_d - f_n;
  const double e_t = exploring ? 0.0 : l_d - f_t;
  cd.log.e_n = e_n;
  cd.log.e_t = e_t;
  if (cm.kind == ControllerKind::damping) return;
  if (in_contact) {
    cd.I_n += e_n * dt;
    cd.I_t += e_t * dt;
  }
  const double Fc = f_d + cm.kp_n * e_n + cm.ki_n * cd.I_n;
  double Lam;
  if (exploring) {
    const double v_t = along(cd.J, v, t1);
    const double e_v = cm.sp.slide_speed - v_t;
    const double theta = signed_angle(u, cm.n_hat, cm.b_hat);
    if (!cd.holding) {  // bumpless switch
      cd.holding = true;
      cd.theta_hold = theta;
      cd.I_t = cm.slide_integral > 0 ? (-lam_before - cm.slide_gain * e_v) / cm.slide_integral : 0.0;
    } else if (in_contact) {
      cd.I_t += e_v * dt;
    }
    Lam = -(cm.slide_gain * e_v + cm.slide_integral * cd.I_t);
    const double k = cm.hold_gain * (cd.theta_hold - theta);
    for (int j = 0; j < nv; ++j) tau[j] = tau[j] + col_dot3(cd.J.bottomRows<3>(), j, cm.b_hat) * k;
  } else {
    Lam = l_d + cm.kp_t * e_t + cm.ki_t * cd.I_t;
  }
  switch (cm.kind) {
    case ControllerKind::oracle:
      contact_directions(pm, cd.oracle_data, cd.J2, cd.A, q, cd.j_n, cd.a);
      break;
    case ControllerKind::nominal:
      for (int j = 0; j < nv; ++j) cd.j_n[j] = col_dot3(cd.J.topRows<3>(), j, cm.n_hat);
      nominal_rolling_row(cm, cd.J, cd.a);
      break;
    case ControllerKind::mifrenn: {
      double fd_abs, ld_abs;
      setpoints_at(cm.sp, t, fd_abs, ld_abs);  // MiFRENNController.directions reads setpoints(t)
      cd.x[0] = signed_angle(u, cm.n_hat, cm.b_hat);
      cd.x[1] = std::max(-1.0, std::min(1.0, (fd_abs - f_n) / std::max(fd_abs, 1e-9)));
      const double psi = mifrenn_output(cm.net, cd.net, cd.x);
      cd.psi = psi;
      const double cp = std::cos(psi), sp = std::sin(psi);
      for (int i = 0; i < 3; ++i) cd.d_hat[i] = cp * cm.n_hat[i] + sp * cm.t1_hat[i];
      for (int j = 0; j < nv; ++j) cd.j_n[j] = col_dot3(cd.J.topRows<3>(), j, cd.d_hat);
      nominal_rolling_row(cm, cd.J, cd.a);
      if (in_contact && !exploring) mifrenn_learn(cm, cd, e_n, e_t, Fc, dt);
      cd.log.psi_hat = cd.psi;
      break;
    }
    default:
      break;
  }
  for (int j = 0; j < nv; ++j) tau[j] = tau[j] - cd.j_n[j] * Fc - cd.a[j] * Lam;
  cd.log.F_cmd = Fc;
  cd.log.Lam_cmd = Lam;
  cd.log.I_n = cd.I_n;
  cd.log.I_t = cd.I_t;
}

}  // namespace softtip
