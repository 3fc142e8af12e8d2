// The closed-loop rollout (simulate.py `simulate`, `advance`): control instants, the start-of-step mode,
// the logged sample, one step with its events, resumable (LoopState). The log arrays are allocated by
// the caller (numpy arrays) for the rows of one call and written here; every log_every-th sample is kept.
#pragma once
#include <cmath>
#include <functional>
#include <string>

#include "softtip/controllers.hpp"
#include "softtip/events.hpp"
#include "softtip/sensor.hpp"

namespace softtip {

constexpr long TICK_EVERY = 64;  // steps between progress and Ctrl-C checks (a power of 2)
constexpr double V_MAX = 1e3;  // [rad/s] a joint faster than this means the integration diverged

// Raw views of the caller's log arrays (row-major, n_rows rows); nullptr: not logged.
struct Log {
  long n_rows = 0;
  double *t = nullptr, *q = nullptr, *v = nullptr, *tau = nullptr, *p = nullptr, *theta_p = nullptr;
  double *f_n = nullptr, *f_t = nullptr, *f_t2 = nullptr, *f_c = nullptr, *lam = nullptr, *wrench = nullptr;
  double *cone_ratio = nullptr;
  double *o4 = nullptr, *o5 = nullptr, *op = nullptr, *f_n_des = nullptr, *f_t_des = nullptr;
  double *kinetic = nullptr, *potential = nullptr, *elastic = nullptr;
  bool *contact = nullptr, *slip = nullptr;
  // built-in controller internals
  double *e_n = nullptr, *e_t = nullptr, *f_n_meas = nullptr, *f_t_meas = nullptr, *F_cmd = nullptr, *Lam_cmd = nullptr, *I_n = nullptr, *I_t = nullptr;
  double *psi_hat = nullptr, *beta = nullptr, *d_hat = nullptr, *rolling_residual = nullptr, *rate_used = nullptr;
  double *posture_moment = nullptr, *learned_travel = nullptr, *rejected_travel = nullptr, *slide_friction = nullptr;
  long n_beta = 0;
};

enum Status { OK = 0, BAD_TAU = 1, NONFINITE = 2, THROUGH = 3, DIVERGED = 4, INTERRUPTED = 5, BAD_TARGETS = 6 };

struct Result {
  int status = OK;
  long k = 0;         // the sample where it stopped (the partial rollout has k samples, fail(k))
  long n_logged = 0;  // rows of the log written
  double p = 0.0, cos_theta = 1.0;
  bool in_contact = false;
  long extra_pieces = 0;  // pieces the impacts asked for beyond one a step (the loop's total so far)
  VecX q, v;          // the state the message names
};

struct LoopConfig {
  double dt = 1e-3;
  long n_steps = 0;    // steps of this call
  long every = 1;      // control period in steps
  long log_every = 1;
  Integrator integrator = Integrator::heun;
  double substep_tol = 3e-4;  // [rad/s] simulate's SUBSTEP_TOL (inf: no pieces)
  bool final_sample = true;   // take the sample after the last step (simulate's last row)
};

// ControlFn(k, t, q, v, sensors, tau, f_n_des, f_t_des) -> 0 ok, 1 bad tau, 2 interrupted, 3 bad set-points
using ControlFn = std::function<int(long, double, const VecX &, const VecX &, const Sensors &, VecX &, double &, double &)>;
using LogControlFn = std::function<void(long row)>;  // writes a compiled controller's internals
using TickFn = std::function<bool(long k)>;          // progress and Ctrl-C; false: interrupted

// |T| / (mu N) (simulate._cone_ratio): 0/0 counts as 0.
inline double cone_ratio(const PlantModel &pm, const PlantState &s) {
  const double T = norm2(s.t_total[0], s.t_total[1]);
  if (T <= 1e-12 || pm.mu == INF) return 0.0;
  return pm.mu * s.normal > 0.0 ? T / (pm.mu * s.normal) : INF;
}

inline void log_sample(const PlantModel &pm, PlantData &pd, Log &L, long row, double t, const VecX &q,
                       const VecX &v, const VecX &tau, int mode, double fn_des, double ft_des, const Sensors &sensors) {
  const PlantState &s = pd.s;
  const int nq = pm.nq, nv = pm.nv;
  L.t[row] = t;
  for (int i = 0; i < nq; ++i) L.q[row * nq + i] = q[i];
  for (int i = 0; i < nv; ++i) L.v[row * nv + i] = v[i];
  for (int i = 0; i < nv; ++i) L.tau[row * nv + i] = tau[i];
  L.p[row] = s.p;
  const bool in_contact = s.p > 0.0;
  L.f_n[row] = s.normal;  // the true split of the whole contact force (evaluation only)
  L.f_t[row] = s.t_total[0];
  L.f_t2[row] = s.t_total[1];
  L.f_c[row] = s.f_c;
  L.lam[row * 2] = s.lam[0];
  L.lam[row * 2 + 1] = s.lam[1];
  for (int i = 0; i < 6; ++i) L.wrench[row * 6 + i] = sensors.wrench[i];
  L.contact[row] = in_contact;
  L.slip[row] = in_contact && mode == SLIP;
  L.cone_ratio[row] = in_contact ? cone_ratio(pm, s) : NaN;
  const double dist = pm.r - s.p;
  for (int i = 0; i < 3; ++i) {
    L.o4[row * 3 + i] = s.o4[i];
    L.o5[row * 3 + i] = s.o4[i] - dist * s.n[i];
  }
  const bool par = std::abs(s.cos_theta) > 1e-12;
  const double k = par ? dist / s.cos_theta : 0.0;
  for (int i = 0; i < 3; ++i) L.op[row * 3 + i] = par ? s.o4[i] + k * s.u[i] : NaN;
  L.theta_p[row] = signed_angle(s.u, pm.curved ? s.n : pm.n, pm.bend);
  terms_energy(pm.model, pd.data);  // of this very evaluation (the reference reads computeAllTerms')
  L.kinetic[row] = pd.data.kinetic_energy;
  L.potential[row] = pd.data.potential_energy;
  L.elastic[row] = pm.law == Law::energy ? elastic_energy(pm.E, s.p, s.cos_theta) : NaN;
  L.f_n_des[row] = fn_des;
  L.f_t_des[row] = ft_des;
}

// The loop between two calls (simulate.py LoopState): a plain struct, so a batch of rollouts can hold one
// each. run_loop advances it by n steps; N calls of k steps give the same bits as one call of N k steps
// (then one call of 0 steps with the final sample, as simulate's last row).
struct LoopState {
  long k = 0;  // the next sample (t = k dt)
  VecX q, v;
  VecX tau;      // the controller's torque, held between its instants
  VecX tau_ext;  // an external generalized force added for the plant (softtip live's push); used when has_ext
  bool has_ext = false;
  int mode = FREE;  // the tangential mode and the slip direction the events carry from step to step
  Vec2 slip_dir = Vec2::Zero();
  Sensors sensors;         // the reading the controller is handed
  WristSensorData sensor;  // the sensor's filter, sample clock and noise cursor
  double fn_des = NaN, ft_des = NaN;  // the set-points of the last control instant (logged)
  long extra_pieces = 0;              // pieces the impacts asked for beyond one a step, so far
  LoopState() = default;
  LoopState(const VecX &q0, const VecX &v0)
      : q(q0), v(v0), tau(VecX::Zero(v0.size())), tau_ext(VecX::Zero(v0.size())) {}
};

// Advance the loop by cfg.n_steps steps from st (its log rows go to L from row 0), then, with
// cfg.final_sample, take the sample at the end as simulate's last row (its control instant, its events
// and its log) without stepping. Result.k is the global sample index where it stopped.
inline Result run_loop(const PlantModel &pm, PlantData &pd, const LoopConfig &cfg, LoopState &st, Log &L,
                       const WristSensorModel &sm, const ControlFn &control, const LogControlFn &log_control,
                       const TickFn &tick, const std::function<void(double)> &on_sample) {
  const int nq = pm.nq, nv = pm.nv;
  const long k0 = st.k, k_end = st.k + cfg.n_steps;  // steps k0 .. k_end - 1, then the sample at k_end
  StepContext c{pm, pd, cfg.integrator, st.mode, st.slip_dir};
  StepWork w(nq, nv);
  VecX &q = st.q, &v = st.v, &tau = st.tau;
  VecX q_new(nq), v_new(nv), q1(nq), v1(nv), a0(nv), tau_plant(nv);
  WristSensorData &sd = st.sensor;
  Sensors &sensors = st.sensors;
  Vec6 w_true = Vec6::Zero();
  Result res;
  long row = 0;
  auto stop = [&](int status, long k) {
    st.mode = c.mode;
    st.slip_dir = c.slip_dir;
    res.status = status;
    res.k = k;
    res.n_logged = row;
    res.extra_pieces = st.extra_pieces;
    res.q = q;
    res.v = v;
    return res;
  };
  for (long k = k0; k <= k_end; ++k) {
    if (k == k_end && !cfg.final_sample) break;
    st.k = k;
    const double t = k * cfg.dt;
    const bool control_instant = k % cfg.every == 0;
    if (control_instant) {
      const int status = control(k, t, q, v, sensors, tau, st.fn_des, st.ft_des);
      if (status == 1) return stop(BAD_TAU, k);
      if (status == 2) return stop(INTERRUPTED, k);
      if (status == 3) return stop(BAD_TARGETS, k);
    }
    const VecX *tp = &tau;
    if (st.has_ext) {
      tau_plant = tau + st.tau_ext;
      tp = &tau_plant;
    }
    start_of_step(c, q, v, *tp);
    const PlantState &ev = pd.s;
    if (!std::isfinite(dot_nv(ev.qdd, ev.qdd))) {
      res.p = ev.p;
      res.cos_theta = ev.cos_theta;
      return stop(NONFINITE, k);
    }
    const bool in_contact = ev.p > 0.0;
    if (sensor_due(sm, sd, t)) {  // the wrist sensor samples the true wrench; the controller reads it next
      if (in_contact) {
        const double dist = pm.r - ev.p;
        Vec3 o5;  // contact_points: O5 = O4 - d n; the lever O5 - O4 as simulate computes it
        for (int i = 0; i < 3; ++i) o5[i] = ev.o4[i] - dist * ev.n[i];
        const Vec3 lever = o5 - ev.o4;
        true_wrench(pm, pd.data.oMf[pm.fid].rotation(), ev, lever, w_true);
      } else {
        w_true.setZero();
      }
      sensor_sample(sm, sd, w_true);
      sensors.wrench = sd.y;
      sensors.t = t;
      if (on_sample) on_sample(t);
    }
    if (k % cfg.log_every == 0) {
      log_sample(pm, pd, L, row, t, q, v, tau, c.mode, st.fn_des, st.ft_des, sensors);
      if (log_control) log_control(row);
      ++row;
    }
    if (ev.p > pm.r) {
      res.p = ev.p;
      return stop(THROUGH, k + 1);
    }
    if (k == k_end) break;  // the final sample: not stepped
    st.extra_pieces +=
        step_with_events(c, w, q1, v1, a0, q, v, *tp, cfg.dt, in_contact, cfg.substep_tol, q_new, v_new);
    if (!(std::isfinite(dot_nv(q_new, q_new)) && dot_nv(v_new, v_new) <= V_MAX * V_MAX)) {
      const PlantState &last = pd.s;
      res.p = last.p;
      res.cos_theta = last.cos_theta;
      res.in_contact = in_contact;
      return stop(DIVERGED, k + 1);
    }
    q.swap(q_new);
    v.swap(v_new);
    st.k = k + 1;
    if ((k & (TICK_EVERY - 1)) == 0 && tick && !tick(k)) return stop(INTERRUPTED, k + 1);
  }
  return stop(OK, cfg.final_sample ? k_end + 1 : k_end);
}

}  // namespace softtip
