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

// mifrenn and adaptive: the geometry-learning controllers of softtip_pin/adaptive.py (the plane angle
// psi_hat and the lever correction delta_hat, from a MiFRENN pair or as two constants)
// force_velocity: adaptive without the rolling residual, the Yoshikawa-Sudou slide normal only (ForceVelocityController)
enum class ControllerKind { damping = 0, oracle = 1, nominal = 2, mifrenn = 3, adaptive = 4, force_velocity = 5 };

struct Setpoints {
  double f_n = 1.0, f_t = 0.3, ramp = 0.5;
  std::vector<std::array<double, 3>> steps;  // (t0, f_n, f_t)
  double approach_speed = 0.0, slide_speed = 0.0, slide_start = INF;
  double slide_period = INF;  // the commanded speed reverses every period (Setpoints.slide_velocity)
};

inline double slide_velocity(const Setpoints &sp, double t) {
  const double legs = std::floor((t - sp.slide_start) / sp.slide_period);
  return std::fmod(legs, 2.0) != 0.0 ? -sp.slide_speed : sp.slide_speed;
}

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

// contact_id.MiFRENNSettings: how the geometry is learned (the same for adaptive and mifrenn)
struct GeometrySettings {
  double rate = 2.0e4, rate_safety = 0.5, psi_max = 1.0, min_speed = 1e-5, learn_force = 0.5, friction = 0.6,
         consistency = 1.0, posture_gain = 3.0;
  bool clip = true, learn = true;
  bool slide_learning = true;  // while exploring: the sliding residual n_hat . v_O4 + pdot_hat ...
  double slide_time = 0.15;    // [s] ... removing dt / slide_time of it a period (normalised step)
  double young_modulus = 1e5;  // [Pa] the nominal modulus (the depth's rate from the measured force)
  // the user's bound on the normal's error (MiFRENNSettings.normal_prior_bound): the cone hold
  // (GeometryLearningController.tangent_target) and the rolling gate tan(bound)
  double normal_prior_bound = 0.0, learn_travel = 2e-4;
  // learning from the slide (GeometryLearningController.learn_slide): the Yoshikawa-Sudou normal
  bool slide_identify = true;
  double slide_speed = 1e-3, slide_ratio = 2.0;
};

// The network's inputs (MiFRENNSettings.inputs): 0 the angle against the assumed normal, 1 |F|, 2 the path:
// the tip centre's travel along the estimated tangent while in contact, integral of t1_hat . v_O4 dt.
enum InputKind { INPUT_ANGLE = 0, INPUT_FORCE = 1, INPUT_PATH = 2 };

struct ControllerModel {
  ControllerKind kind = ControllerKind::damping;
  const PlantModel *plant = nullptr;  // the arm model, frame; the oracle also reads the true geometry
  double kv = 1.0, kp_n = 0.5, ki_n = 4.0, kp_t = 0.5, ki_t = 4.0;
  Eigen::VectorXd kv_joint;  // per-joint Kv (softtip_pin.control.gains' damping floor); empty: the scalar kv
  double contact_threshold = 0.02, approach_gain = 20.0, slide_gain = 20.0, slide_integral = 200.0, hold_gain = 0.2;
  Setpoints sp;
  Vec3 n_hat, t1_hat, b_hat, axis_local, t1_nskew;  // the assumed plane, tip axis, t1^T [n]x
  double radius = 0.015;                               // nominal tip radius
  GeometrySettings geo;
  MiFRENNModel net;      // mifrenn: the network (n_outputs = 2)
  Eigen::VectorXd beta0;  // its consequents after reset (row-major, n_outputs x n_rules)
  // the geometry estimate after reset (the Python object's state): plane, lever, adaptive's theta
  Vec3 n_l0 = Vec3::Zero(), t1_l0 = Vec3::Zero(), t1_nskew_l0 = Vec3::Zero();
  double psi0 = 0.0, delta0 = 0.0, d_hat0 = 0.0, theta0[2] = {0.0, 0.0};
  int inputs[3] = {INPUT_ANGLE, INPUT_FORCE, INPUT_ANGLE};
  int n_inputs = 2;
  double path0 = 0.0;  // the path input after reset (the Python object's)
  double travel0 = 0.0;  // the cone hold's learned normal travel after reset
  double rejected0 = 0.0;  // the rejected normal travel after reset
};

// What a controller logs each sample (Rollout.internals).
struct ControllerLog {
  double e_n = NaN, e_t = NaN, f_n_meas = NaN, f_t_meas = NaN, F_cmd = NaN, Lam_cmd = NaN, I_n = NaN, I_t = NaN;
  // the geometry-learning controllers' record()
  double psi_hat = NaN, d_hat = NaN, rolling_residual = NaN, rate_used = NaN, posture_moment = NaN;
  double learned_travel = NaN, rejected_travel = NaN, slide_friction = NaN;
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
  double x[3] = {0.0, 0.0, 0.0};
  double theta_hat = 0.0;  // the tip's angle against the assumed normal (the posture hold's)
  double path = 0.0;       // the path input [m]
  double p_hat = NaN;      // the nominal depth at the last sliding step (NaN: none yet)
  double travel = 0.0;     // the identifying motion learned from: |s_psi| dt rolling, |v_c| dt sliding [m]
  double rejected = 0.0;   // the normal motion rejected as no plane within the bound explains it [m]
  double p_roll = NaN;     // the nominal depth at the last rolling sample (NaN: none yet)
  double slide_mu = NaN;   // the friction the last accepted slide measured
  Vec3 F_world = Vec3::Zero(), omega = Vec3::Zero();
  // the geometry-learning state (GeometryLearningController)
  Vec3 n_l, t1_l, t1_nskew_l, v4 = Vec3::Zero();
  double psi = 0.0, delta = 0.0, d_hat = 0.0, theta[2] = {0.0, 0.0};
  VecX jw_b;
  double w_b = 0.0, eps = 0.0, eta = 0.0, m_hold = 0.0, hold = 0.0;
  bool holding_posture = false;
  ControllerLog log;
  Vec3 t1_local = Vec3::Zero();
  PlantState geo;  // the oracle on a curved surface: the true surface at its O4 (the local normal and tangents)
  explicit ControllerData(const ControllerModel &cm)
      : data(cm.plant->model), oracle_data(cm.plant->model), J(6, cm.plant->nv), J2(6, cm.plant->nv),
        A(2, cm.plant->nv), j_n(cm.plant->nv), a(cm.plant->nv), j_psi(cm.plant->nv) {
    if (cm.kind == ControllerKind::mifrenn) net = MiFRENNData(cm.net, cm.beta0);
    J.setZero();
    touched = !(cm.sp.approach_speed > 0.0);
    jw_b = VecX::Zero(cm.plant->nv);
    n_l = cm.n_l0;
    t1_l = cm.t1_l0;
    t1_nskew_l = cm.t1_nskew_l0;
    psi = cm.psi0;
    delta = cm.delta0;
    path = cm.path0;
    travel = cm.travel0;
    rejected = cm.rejected0;
    d_hat = cm.d_hat0;
    theta[0] = cm.theta0[0];
    theta[1] = cm.theta0[1];
  }
};

inline double dot_nv(const VecX &a, const VecX &b) {
  double s = a[0] * b[0];
  for (long i = 1; i < a.size(); ++i) s = madd(a[i], b[i], s);
  return s;
}

// Rolling row of the rigid nominal tip: t1^T (J_O4 + r_hat [n]x J_w).
inline void nominal_rolling_row(const ControllerModel &cm, const Mat6X &J, VecX &a) {
  for (int j = 0; j < a.size(); ++j)
    a[j] = col_dot3(J.topRows<3>(), j, cm.t1_hat) + cm.radius * col_dot3(J.bottomRows<3>(), j, cm.t1_nskew);
}

inline bool learns_geometry(const ControllerModel &cm) {
  return cm.kind == ControllerKind::mifrenn || cm.kind == ControllerKind::adaptive ||
         cm.kind == ControllerKind::force_velocity;
}

// (psi_hat, delta_hat) at the input x: the MiFRENN pair's outputs, or adaptive's constants.
inline void geometry_estimate(const ControllerModel &cm, ControllerData &cd, double &psi, double &delta) {
  if (cm.kind != ControllerKind::mifrenn) {
    psi = cd.theta[0];
    delta = cd.theta[1];
    return;
  }
  double y[2];
  mifrenn_outputs(cm.net, cd.net, cd.x, y);
  psi = y[0];
  delta = y[1];
}

// _apply: the assumed plane turned by psi about the bend axis (plane_from_angle), the lever r (1 + delta).
inline void geometry_apply(const ControllerModel &cm, ControllerData &cd, double psi, double delta) {
  cd.psi = psi;
  cd.delta = delta;
  const double c = std::cos(psi), s = std::sin(psi);
  const Vec3 &n0 = cm.n_hat, &t10 = cm.t1_hat;
  for (int i = 0; i < 3; ++i) {
    cd.n_l[i] = c * n0[i] + s * t10[i];
    cd.t1_l[i] = c * t10[i] - s * n0[i];
  }
  const Vec3 &n = cd.n_l;
  const double S[3][3] = {{0.0, -n[2], n[1]}, {n[2], 0.0, -n[0]}, {-n[1], n[0], 0.0}};  // skew(n)
  for (int j = 0; j < 3; ++j) cd.t1_nskew_l[j] = madd(cd.t1_l[2], S[2][j], madd(cd.t1_l[1], S[1][j], cd.t1_l[0] * S[0][j]));
  cd.d_hat = cm.radius * (1.0 + delta);
}

// GeometryLearningController.tangent_target: the tangential set-point held inside the cone of the worst-case
// prior, |lambda| <= f_d tan(max(0, atan(mu_hat) - u)), u = bound max(0, 1 - travel / learn_travel).
inline double geometry_tangent_target(const ControllerModel &cm, const ControllerData &cd, double f_d, double l_d) {
  const GeometrySettings &st = cm.geo;
  if (st.normal_prior_bound <= 0.0) return l_d;
  const double u = st.normal_prior_bound * std::max(0.0, 1.0 - cd.travel / st.learn_travel);
  const double margin = std::atan(st.friction) - u;
  const double k = margin > 0.0 ? std::tan(margin) * f_d : 0.0;
  return std::min(std::max(l_d, -k), k);
}

// One bounded step of theta = (psi, delta), or the network's, with the rate asked (fraction >= 0: normalised)
// (AdaptiveController / MiFRENNController.step_estimate).
inline double geometry_step(const ControllerModel &cm, ControllerData &cd, double eps, double s_psi, double s_delta,
                            double fraction) {
  const GeometrySettings &st = cm.geo;
  if (cm.kind != ControllerKind::mifrenn) {
    const double ss = s_psi * s_psi + s_delta * s_delta;
    const double rate = fraction < 0.0 ? st.rate : fraction / ss;
    const double eta = st.clip ? std::min(rate, st.rate_safety * 2.0 / ss) : rate;
    cd.theta[0] = cd.theta[0] - eta * eps * s_psi;
    cd.theta[1] = cd.theta[1] - eta * eps * s_delta;
    for (double &th : cd.theta) th = std::min(std::max(th, -st.psi_max), st.psi_max);
    return eta;
  }
  const double sens[2] = {s_psi, s_delta};
  const double rate = fraction < 0.0 ? st.rate : mifrenn_normalized_rate(cm.net, cd.net, cd.x, sens, fraction);
  return mifrenn_descend(cm.net, cd.net, cd.x, eps, sens, rate, st.clip);
}

// Where the tip slides, one step of psi towards the Yoshikawa-Sudou normal (GeometryLearningController.learn_slide,
// contact_id.slide_normal); true when the sample was a slide.
inline bool geometry_learn_from_slide(const ControllerModel &cm, ControllerData &cd, double pdot_hat, double dt) {
  const GeometrySettings &st = cm.geo;
  cd.slide_mu = NaN;
  const Vec3 &n = cd.n_l, &w = cd.omega, &v4 = cd.v4, &F = cd.F_world;
  const double d = cd.d_hat;
  const double wxn[3] = {w[1] * n[2] - w[2] * n[1], w[2] * n[0] - w[0] * n[2], w[0] * n[1] - w[1] * n[0]};
  double vc[3];
  for (int i = 0; i < 3; ++i) vc[i] = v4[i] + pdot_hat * n[i] - d * wxn[i];
  const double speed = std::sqrt(vc[0] * vc[0] + vc[1] * vc[1] + vc[2] * vc[2]);
  const double f_abs = std::sqrt(F[0] * F[0] + F[1] * F[1] + F[2] * F[2]);
  if (speed < std::max(st.slide_speed, st.slide_ratio * std::abs(pdot_hat)) || f_abs < st.learn_force * cd.targets[0])
    return false;
  const double vh[3] = {vc[0] / speed, vc[1] / speed, vc[2] / speed};
  const double fv = F[0] * vh[0] + F[1] * vh[1] + F[2] * vh[2];
  const double wv[3] = {F[0] - fv * vh[0], F[1] - fv * vh[1], F[2] - fv * vh[2]};
  const double nw = std::sqrt(wv[0] * wv[0] + wv[1] * wv[1] + wv[2] * wv[2]);
  const double nm[3] = {wv[0] / nw, wv[1] / nw, wv[2] / nw};
  const double mu = -fv / nw;
  if (!(mu > 0.0)) return false;  // the friction does not oppose the motion: not a Coulomb slide
  cd.slide_mu = mu;
  const Vec3 &n0 = cm.n_hat, &t10 = cm.t1_hat;
  const double psi_m = std::atan2(nm[0] * t10[0] + nm[1] * t10[1] + nm[2] * t10[2],
                                  nm[0] * n0[0] + nm[1] * n0[1] + nm[2] * n0[2]);
  const double eps = cd.psi - psi_m;
  cd.eps = eps;
  cd.eta = geometry_step(cm, cd, eps, 1.0, 0.0, dt / st.slide_time);
  cd.travel += speed * dt;
  return true;
}

// One bounded step: on the slide's normal where the tip slides, else on the rolling residual where it rolls
// (GeometryLearningController.learn).
inline void geometry_learn(const ControllerModel &cm, ControllerData &cd, double f_n_meas, double f_t_meas,
                           double dt) {
  const GeometrySettings &st = cm.geo;
  const Vec3 &n = cd.n_l, &t1 = cd.t1_l, &v4 = cd.v4;
  const double d_hat = cm.radius * (1.0 + cd.delta);
  const double eps = t1[0] * v4[0] + t1[1] * v4[1] + t1[2] * v4[2] - d_hat * cd.w_b;
  const double s_psi = -(n[0] * v4[0] + n[1] * v4[1] + n[2] * v4[2]);
  const double s_delta = -cm.radius * cd.w_b;
  cd.eps = eps;
  cd.eta = 0.0;
  const double p_hat = std::sqrt(std::max(f_n_meas, 0.0) / (M_PI * st.young_modulus));
  const double pdot_hat = (!std::isnan(cd.p_roll) && dt > 0.0) ? (p_hat - cd.p_roll) / dt : 0.0;
  cd.p_roll = p_hat;
  if (!st.learn) return;
  const bool rolling = cm.kind != ControllerKind::force_velocity;
  if ((st.slide_identify || !rolling) && geometry_learn_from_slide(cm, cd, pdot_hat, dt)) return;
  if (!rolling) return;
  const double speed = norm2(s_psi, s_delta);
  if (speed < st.min_speed || f_n_meas < st.learn_force * cm.sp.f_n || std::abs(f_t_meas) > st.friction * f_n_meas)
    return;
  if (std::abs(eps) > std::tan(st.normal_prior_bound) * speed) {
    cd.rejected += std::abs(s_psi) * dt;
    return;
  }
  cd.eta = geometry_step(cm, cd, eps, s_psi, s_delta, -1.0);
  cd.travel += std::abs(s_psi) * dt;
}

// While exploring: one bounded descent step on the sliding residual (GeometryLearningController.learn_sliding).
inline void geometry_learn_slide(const ControllerModel &cm, ControllerData &cd, double f_n_meas, double dt,
                                 double ts) {
  const GeometrySettings &st = cm.geo;
  cd.eta = 0.0;
  if (!(st.learn && st.slide_learning)) return;
  // the depth's rate from the measured force through the nominal stiffness
  const double p_hat = std::sqrt(std::max(f_n_meas, 0.0) / (M_PI * st.young_modulus));
  const double pdot_hat = (!std::isnan(cd.p_hat) && dt > 0.0) ? (p_hat - cd.p_hat) / dt : 0.0;
  cd.p_hat = p_hat;
  const Vec3 &n = cd.n_l, &t1 = cd.t1_l, &v4 = cd.v4;
  double eps = n[0] * v4[0] + n[1] * v4[1] + n[2] * v4[2];
  const double s_psi = t1[0] * v4[0] + t1[1] * v4[1] + t1[2] * v4[2];
  const double s_delta = 0.0;
  eps = eps + pdot_hat;
  cd.eps = eps;
  const double v_cmd = std::abs(slide_velocity(cm.sp, ts));
  if (std::abs(s_psi) < std::max(st.min_speed, 0.5 * v_cmd) || std::abs(eps) > st.consistency * std::abs(s_psi) ||
      f_n_meas < st.learn_force * cm.sp.f_n)
    return;
  const double fraction = dt / st.slide_time;
  if (cm.kind == ControllerKind::adaptive) {
    const double ss = s_psi * s_psi + s_delta * s_delta;
    const double rate = fraction / ss;
    const double eta = st.clip ? std::min(rate, st.rate_safety * 2.0 / ss) : rate;
    cd.theta[0] = cd.theta[0] - eta * eps * s_psi;
    cd.theta[1] = cd.theta[1] - eta * eps * s_delta;
    for (double &th : cd.theta) th = std::min(std::max(th, -st.psi_max), st.psi_max);
    cd.eta = eta;
    return;
  }
  const double sens[2] = {s_psi, s_delta};
  const double rate = mifrenn_normalized_rate(cm.net, cd.net, cd.x, sens, fraction);
  cd.eta = mifrenn_descend(cm.net, cd.net, cd.x, eps, sens, rate, st.clip);
}

// GeometryLearningController.__call__'s tail: hold the tip's orientation from the moment the contact is
// established (not while exploring); re-armed at every touchdown. Also fills the record() fields.
inline void geometry_posture(const ControllerModel &cm, ControllerData &cd, bool in_contact, double f_n_meas,
                             VecX &tau, bool exploring = false) {
  cd.m_hold = 0.0;
  const bool established = in_contact && f_n_meas >= cm.geo.learn_force * cm.sp.f_n;
  if (!established) {
    cd.holding_posture = false;
  } else if (!exploring) {
    const double theta = cd.theta_hat;
    if (!cd.holding_posture) {
      cd.holding_posture = true;
      cd.hold = theta;
    }
    cd.m_hold = cm.geo.posture_gain * (cd.hold - theta);
    for (long j = 0; j < tau.size(); ++j) tau[j] = tau[j] + cd.m_hold * cd.jw_b[j];
  }
  cd.log.psi_hat = cd.psi;
  cd.log.d_hat = cd.d_hat;
  cd.log.rolling_residual = cd.eps;
  cd.log.rate_used = cd.eta;
  cd.log.posture_moment = cd.m_hold;
  cd.log.learned_travel = cd.travel;
  cd.log.rejected_travel = cd.rejected;
  cd.log.slide_friction = cd.slide_mu;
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
  if (cm.kv_joint.size() == v.size())
    tau = g - cm.kv_joint.cwiseProduct(v);  // numpy's kv * v, element by element
  else
    tau = g - cm.kv * v;
  const double dt = cd.started ? t - cd.t_last : 0.0;
  cd.t_last = t;
  cd.started = true;
  cd.J.setZero();
  frame_jacobian(pm.model, cd.data, q, pm.fid, cd.J);  // computeFrameJacobian, LOCAL_WORLD_ALIGNED
  const Eigen::Matrix3d R = cd.data.oMf[pm.fid].rotation();
  Vec3 u, F;
  for (int i = 0; i < 3; ++i) {
    u[i] = madd(R(i, 2), cm.axis_local[2], madd(R(i, 1), cm.axis_local[1], R(i, 0) * cm.axis_local[0]));
    F[i] = madd(R(i, 2), sensors.wrench[2], madd(R(i, 1), sensors.wrench[1], R(i, 0) * sensors.wrench[0]));
  }
  // measure: the wrist force split along the assumed plane (the learned one for mifrenn and adaptive; the
  // oracle on a curved surface: the true normal and tangent at its O4, OracleController._rigid)
  const bool geometry = learns_geometry(cm);
  const bool local = cm.kind == ControllerKind::oracle && pm.curved;
  if (local) {
    surface_local(pm.surf, cd.data.oMf[pm.fid].translation(), cd.geo.local);
    cd.geo.n = cd.geo.local.n;
    tangent_basis(pm.bend, cd.geo.n, cd.geo.T, cd.geo.TNx, cd.geo.e);
    cd.t1_local = cd.geo.T.row(0).transpose();
  }
  const Vec3 &nh = geometry ? cd.n_l : local ? cd.geo.n : cm.n_hat;
  const Vec3 &t1 = geometry ? cd.t1_l : local ? cd.t1_local : cm.t1_hat;
  const double f_n = nh[0] * F[0] + nh[1] * F[1] + nh[2] * F[2];
  const double f_t = t1[0] * F[0] + t1[1] * F[1] + t1[2] * F[2];
  const bool in_contact = std::sqrt(F[0] * F[0] + F[1] * F[1] + F[2] * F[2]) > cm.contact_threshold;
  const double lam_before = std::isnan(cd.log.Lam_cmd) ? 0.0 : cd.log.Lam_cmd;
  cd.log = ControllerLog();
  cd.log.f_n_meas = f_n;
  cd.log.f_t_meas = f_t;
  if (!cd.touched) {
    if (!in_contact) {  // approach: a velocity loop towards the assumed plane
      const double v_n = along(cd.J, v, nh);
      const double push = cm.approach_gain * (cm.sp.approach_speed + v_n);
      cd.targets[0] = cd.targets[1] = NaN;
      cd.log.F_cmd = push;
      for (int j = 0; j < nv; ++j) tau[j] = tau[j] - col_dot3(cd.J.topRows<3>(), j, nh) * push;
      if (geometry) geometry_posture(cm, cd, false, f_n, tau);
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
  if (geometry && !exploring) l_d = geometry_tangent_target(cm, cd, f_d, l_d);  // inside the prior's cone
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
    const double e_v = slide_velocity(cm.sp, ts) - v_t;
    const double theta = signed_angle(u, nh, cm.b_hat);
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
      contact_directions(pm, cd.oracle_data, cd.J2, cd.A, cd.geo, q, cd.j_n, cd.a);
      break;
    case ControllerKind::nominal:
      for (int j = 0; j < nv; ++j) cd.j_n[j] = col_dot3(cd.J.topRows<3>(), j, cm.n_hat);
      nominal_rolling_row(cm, cd.J, cd.a);
      break;
    case ControllerKind::mifrenn:
    case ControllerKind::adaptive:
    case ControllerKind::force_velocity: {  // GeometryLearningController.directions, then learn
      const Vec3 f(sensors.wrench[0], sensors.wrench[1], sensors.wrench[2]);
      cd.F_world = F;  // GeometryLearningController.measure: the wrist force in world axes
      for (int i = 0; i < 3; ++i) cd.v4[i] = dotn(cd.J.row(i), v, nv);
      if (in_contact) {  // the path: its step along the tangent estimated at the last instant
        const Vec3 &t = cd.t1_l;
        cd.path += dt * (t[0] * cd.v4[0] + t[1] * cd.v4[1] + t[2] * cd.v4[2]);
      }
      for (int i = 0; i < cm.n_inputs; ++i) {  // GeometryLearningController.inputs
        if (cm.inputs[i] == INPUT_ANGLE) {
          cd.x[i] = signed_angle(u, cm.n_hat, cm.b_hat);  // against the assumed normal n0
        } else if (cm.inputs[i] == INPUT_FORCE) {
          cd.x[i] = std::sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2]);  // written out (no FMA), as adaptive.py
        } else {
          cd.x[i] = cd.path;
        }
      }
      cd.theta_hat = cm.inputs[0] == INPUT_ANGLE ? cd.x[0] : signed_angle(u, cm.n_hat, cm.b_hat);
      double psi, delta;
      geometry_estimate(cm, cd, psi, delta);
      geometry_apply(cm, cd, psi, delta);
      for (int j = 0; j < nv; ++j) cd.jw_b[j] = col_dot3(cd.J.bottomRows<3>(), j, cm.b_hat);
      cd.w_b = dot_nv(cd.jw_b, v);
      for (int i = 0; i < 3; ++i) cd.omega[i] = dotn(cd.J.row(3 + i), v, nv);
      for (int j = 0; j < nv; ++j) {
        cd.a[j] = col_dot3(cd.J.topRows<3>(), j, cd.t1_l) + cd.d_hat * col_dot3(cd.J.bottomRows<3>(), j, cd.t1_nskew_l);
        cd.j_n[j] = col_dot3(cd.J.topRows<3>(), j, cd.n_l);
      }
      if (in_contact && !exploring)
        geometry_learn(cm, cd, f_n, f_t, dt);
      else if (in_contact)
        geometry_learn_slide(cm, cd, f_n, dt, ts);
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
  if (geometry) geometry_posture(cm, cd, in_contact, f_n, tau, exploring);
}

}  // namespace softtip
