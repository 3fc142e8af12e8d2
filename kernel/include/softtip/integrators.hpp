// Fixed-step explicit integrators with the tangential mode frozen over a step (simulate.py `step`):
// semi-implicit Euler, Heun (RK2) and classical RK4. Each stage is one plant evaluation.
#pragma once
#include "softtip/plant.hpp"

namespace softtip {

enum class Integrator { euler = 1, heun = 2, rk4 = 4 };

// q + h dq (vector space) or pinocchio::integrate(q, h dq) (e.g. continuous joints).
inline void advance(const PlantModel &pm, const VecX &q, const VecX &dq, double h, VecX &out) {
  if (pm.vector_space) {
    out = q + h * dq;
  } else {
    const VecX step = h * dq;
    pinocchio::integrate(pm.model, q, step, out);
  }
}

// Scratch for one step (allocated once per rollout).
struct StepWork {
  VecX a1, a2, a3, a4, q2, v2, q3, v3, q4, v4, vm;
  explicit StepWork(int nq, int nv)
      : a1(nv), a2(nv), a3(nv), a4(nv), q2(nq), v2(nv), q3(nq), v3(nv), q4(nq), v4(nv), vm(nv) {}
};

struct StepContext {
  const PlantModel &pm;
  PlantData &pd;
  Integrator integrator;
  int mode;
  Vec2 slip_dir;
};

inline void stage(StepContext &c, const VecX &q, const VecX &v, const VecX &tau, VecX &a) {
  a = evaluate(c.pm, c.pd, q, v, tau, c.mode, c.slip_dir).qdd;
}

// One step of size h from (q, v); a1: the first stage when already evaluated (have_a1).
inline void step(StepContext &c, StepWork &w, const VecX &q, const VecX &v, const VecX &tau, bool have_a1,
                 double h, VecX &q_out, VecX &v_out) {
  if (!have_a1) stage(c, q, v, tau, w.a1);
  if (c.integrator == Integrator::rk4) {
    const double h2 = 0.5 * h;
    advance(c.pm, q, v, h2, w.q2);
    w.v2 = v + h2 * w.a1;
    stage(c, w.q2, w.v2, tau, w.a2);
    advance(c.pm, q, w.v2, h2, w.q3);
    w.v3 = v + h2 * w.a2;
    stage(c, w.q3, w.v3, tau, w.a3);
    advance(c.pm, q, w.v3, h, w.q4);
    w.v4 = v + h * w.a3;
    stage(c, w.q4, w.v4, tau, w.a4);
    w.vm = (v + 2 * w.v2 + 2 * w.v3 + w.v4) / 6.0;
    advance(c.pm, q, w.vm, h, q_out);
    v_out = v + (h / 6.0) * (w.a1 + 2 * w.a2 + 2 * w.a3 + w.a4);
    return;
  }
  if (c.integrator == Integrator::heun) {
    advance(c.pm, q, v, h, w.q2);
    w.v2 = v + h * w.a1;
    stage(c, w.q2, w.v2, tau, w.a2);
    w.vm = 0.5 * (v + w.v2);
    advance(c.pm, q, w.vm, h, q_out);
    v_out = v + 0.5 * h * (w.a1 + w.a2);
    return;
  }
  v_out = v + h * w.a1;  // semi-implicit (symplectic) Euler
  advance(c.pm, q, v_out, h, q_out);
}

}  // namespace softtip
