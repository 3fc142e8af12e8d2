// What a controller measures at a control instant (simulate.Sensors): the force sample of the
// previous sample instant (sample-and-hold, one step of delay) and the contact flag.
// Issue 8 replaces this with a 6-axis wrist force/torque sensor in the tip frame (noise, bias,
// first-order low-pass, its own rate): its state and update function belong in this header.
#pragma once
#include "softtip/plant.hpp"

namespace softtip {

struct Sensors {
  double f_n = 0.0, f_t = 0.0, f_t2 = 0.0;
  bool in_contact = false;
};

// The sample taken from the plant state at a control instant (the true split along the surface).
inline void sample_sensors(const PlantModel &pm, const PlantState &s, Sensors &out) {
  const bool in_contact = s.p > 0.0;
  if (pm.coulomb_total) {
    out.f_n = s.normal;
    out.f_t = s.t_total[0];
    out.f_t2 = s.t_total[1];
  } else {
    out.f_n = s.f_c;
    out.f_t = s.lam[0];
    out.f_t2 = s.lam[1];
  }
  out.in_contact = in_contact;
}

}  // namespace softtip
