// Contact events of the fixed-step simulator (simulate.py): the tangential mode decided at the start
// of a step (touchdown projection, slip start and end, the friction cone), the slip-stop instant
// located inside a step, and the SUBSTEPS redo of a step in which contact is made or broken.
#pragma once
#include <cmath>

#include "softtip/integrators.hpp"

namespace softtip {

constexpr int SUBSTEPS = 10;    // steps in which contact is made or broken are redone in this many pieces
constexpr int MAX_PIECES = 64;  // at most this many pieces of one step

// |T| > mu N beyond rounding (T the whole tangential force): the cone is left (simulate._cone_broken).
inline bool outside_cone(const PlantModel &pm, const PlantState &s, Vec2 &slip_dir) {
  if (!std::isfinite(pm.mu)) return false;
  const Vec2 &T = s.t_total;
  const double norm = norm2(T[0], T[1]);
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
    const double speed = norm2(vs[0], vs[1]);
    bool to_stick;
    if (c.mode == FREE)
      to_stick = speed <= pm.stick_velocity || pm.mu == INF;
    else
      to_stick = madd(vs[1], c.slip_dir[1], vs[0] * c.slip_dir[0]) <= 0.0;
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
// step, the contact-change substeps and the pieces an impact asks for (the step's error estimate
// 0.5 dt |a_end - a_start| above substep_tol). in_contact: p > 0 at the start. Returns the extra pieces.
inline int step_with_events(StepContext &c, StepWork &w, VecX &q1, VecX &v1, VecX &a0, const VecX &q,
                            const VecX &v, const VecX &tau, double dt, bool in_contact, double substep_tol,
                            VecX &q_new, VecX &v_new) {
  const PlantModel &pm = c.pm;
  const PlantState &s = c.pd.s;
  const double vs_start = c.mode == SLIP ? madd(s.v_slip[1], c.slip_dir[1], s.v_slip[0] * c.slip_dir[0]) : 0.0;
  a0 = s.qdd;
  w.a1 = s.qdd;
  step(c, w, q, v, tau, true, dt, q_new, v_new);
  bool split = false;  // the slip stopped inside the step, which was split there
  if (c.mode == SLIP && c.integrator != Integrator::euler && pm.mu > 0.0) {  // frictionless: never sticks
    const double vs_end = madd(s.v_slip[1], c.slip_dir[1], s.v_slip[0] * c.slip_dir[0]);  // last stage
    if (vs_start > 0.0 && vs_end <= 0.0) {
      // the slip stops inside the step: integrate to the interpolated instant, roll from there
      const double h1 = dt * vs_start / (vs_start - vs_end);
      step(c, w, q, v, tau, false, h1, q1, v1);
      project_to_rolling(pm, c.pd, q1, v1);
      c.mode = STICK;
      split = true;
      evaluate(pm, c.pd, q1, v1, tau, c.mode, c.slip_dir);
      if (outside_cone(pm, s, c.slip_dir)) c.mode = SLIP;
      step(c, w, q1, v1, tau, false, dt - h1, q_new, v_new);
    }
  }
  int pieces = 1;
  if (c.integrator != Integrator::euler && !split) {
    const double p_new = penetration_at(pm, s.o4);
    // contact made or broken inside the step: the force law is only C1 at p = 0
    if ((p_new > 0.0) != in_contact) pieces = SUBSTEPS;
    if (in_contact || p_new > 0.0) {
      // an impact: the velocity change between the step's first and last stage
      double dd = 0.0;
      for (long i = 0; i < a0.size(); ++i) {
        const double da = s.qdd[i] - a0[i];
        dd = i ? madd(da, da, dd) : da * da;
      }
      const double est = 0.5 * dt * std::sqrt(dd);
      if (est > substep_tol)
        pieces = std::max(pieces, std::min(MAX_PIECES, static_cast<int>(std::ceil(std::sqrt(est / substep_tol)))));
    }
  }
  if (pieces > 1) {
    const double hs = dt / pieces;
    q1 = q;
    v1 = v;
    for (int i = 0; i < pieces; ++i) {
      step(c, w, q1, v1, tau, false, hs, q_new, v_new);
      q1 = q_new;
      v1 = v_new;
    }
  }
  return pieces - 1;
}

}  // namespace softtip
