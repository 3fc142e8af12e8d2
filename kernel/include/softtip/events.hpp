// Contact events of the fixed-step simulator (simulate.py): the tangential mode decided at the start
// of a step (touchdown projection, slip start and end, the friction cone), the slip-stop instant
// located inside a step, and the SUBSTEPS redo of a step in which contact is made or broken.
#pragma once
#include <cmath>

#include "softtip/integrators.hpp"

namespace softtip {

constexpr int SUBSTEPS = 10;

// |T| > mu N beyond rounding (T the whole tangential force): the cone is left (simulate._cone_broken).
inline bool outside_cone(const PlantModel &pm, const PlantState &s, Vec2 &slip_dir) {
  if (!std::isfinite(pm.mu)) return false;
  const Vec2 &T = s.t_total;
  const double norm = std::hypot(T[0], T[1]);
  if (norm > pm.mu * s.normal * (1.0 + 1e-9) + 1e-12) {
    slip_dir = -T / norm;
    return true;
  }
  return false;
}

// The mode at the start of a step at (q, v); may project v onto rolling. Leaves pd.s evaluated at the
// final (q, v, mode).
inline void start_of_step(StepContext &c, const VecX &q, VecX &v, const VecX &tau) {
  const PlantModel &pm = c.pm;
  const PlantState &ev = evaluate(pm, c.pd, q, v, tau, c.mode, c.slip_dir);
  if (ev.p <= 0.0) {
    c.mode = FREE;
    return;
  }
  if (c.mode == FREE || c.mode == SLIP) {
    const Vec2 vs = ev.v_slip;
    const double speed = std::hypot(vs[0], vs[1]);
    bool to_stick;
    if (c.mode == FREE)
      to_stick = speed <= pm.stick_velocity || pm.mu == INF;
    else
      to_stick = std::fma(vs[1], c.slip_dir[1], vs[0] * c.slip_dir[0]) <= 0.0;
    if (pm.mu > 0.0 && to_stick) {
      project_to_rolling(pm, c.pd, q, v);
      c.mode = STICK;
    } else if (c.mode == FREE) {
      c.mode = SLIP;
      c.slip_dir = speed > 0.0 ? Vec2(vs / speed) : Vec2(1.0, 0.0);
    }
    evaluate(pm, c.pd, q, v, tau, c.mode, c.slip_dir);
  }
  if (c.mode == STICK && outside_cone(pm, c.pd.s, c.slip_dir)) {
    c.mode = SLIP;
    evaluate(pm, c.pd, q, v, tau, c.mode, c.slip_dir);
  }
}

// The step from (q, v) with the start-of-step evaluation in pd.s; handles the slip stop inside the
// step and the contact-change substeps. in_contact: p > 0 at the start.
inline void step_with_events(StepContext &c, StepWork &w, VecX &q1, VecX &v1, const VecX &q, const VecX &v,
                             const VecX &tau, double dt, bool in_contact, VecX &q_new, VecX &v_new) {
  const PlantModel &pm = c.pm;
  const PlantState &s = c.pd.s;
  const double vs_start = c.mode == SLIP ? std::fma(s.v_slip[1], c.slip_dir[1], s.v_slip[0] * c.slip_dir[0]) : 0.0;
  w.a1 = s.qdd;
  step(c, w, q, v, tau, true, dt, q_new, v_new);
  if (c.mode == SLIP && c.integrator != Integrator::euler) {
    const double vs_end = std::fma(s.v_slip[1], c.slip_dir[1], s.v_slip[0] * c.slip_dir[0]);  // last stage
    if (vs_start > 0.0 && vs_end <= 0.0) {
      // the slip stops inside the step: integrate to the interpolated instant, roll from there
      const double h1 = dt * vs_start / (vs_start - vs_end);
      step(c, w, q, v, tau, false, h1, q1, v1);
      project_to_rolling(pm, c.pd, q1, v1);
      c.mode = STICK;
      evaluate(pm, c.pd, q1, v1, tau, c.mode, c.slip_dir);
      if (outside_cone(pm, s, c.slip_dir)) c.mode = SLIP;
      step(c, w, q1, v1, tau, false, dt - h1, q_new, v_new);
    }
  }
  if (c.integrator != Integrator::euler) {
    const Vec3 rel = s.o4 - pm.s0;
    const double p_new = pm.r - dot3(pm.n.data(), rel.data());
    if ((p_new > 0.0) != in_contact) {
      // contact made or broken inside the step: redo it in SUBSTEPS pieces (mode frozen)
      const double hs = dt / SUBSTEPS;
      q1 = q;
      v1 = v;
      for (int i = 0; i < SUBSTEPS; ++i) {
        step(c, w, q1, v1, tau, false, hs, q_new, v_new);
        q1 = q_new;
        v1 = v_new;
      }
    }
  }
}

}  // namespace softtip
