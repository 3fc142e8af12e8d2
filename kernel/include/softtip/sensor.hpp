// What a controller measures besides the encoders: a 6-axis wrist force/torque sensor in the tip
// frame (softtip_pin/sensors.py). It reads the whole contact wrench on the tip, in the tip frame,
// about O4: force R^T (F + T^T lambda), torque R^T (tau_F + (O5 - O4) x T^T lambda); then a bias,
// white noise (drawn by numpy beforehand, so both backends see the same stream), a first-order
// low-pass, at its own sample rate (sample and hold).
#pragma once
#include <cmath>

#include "softtip/plant.hpp"

namespace softtip {

using Vec6 = Eigen::Matrix<double, 6, 1>;

struct WristSensorModel {
  double period = 1e-3;
  Vec6 bias = Vec6::Zero(), noise_std = Vec6::Zero();
  bool noisy = false;
  double alpha = 1.0;
};

struct WristSensorData {
  Vec6 y = Vec6::Zero();  // the filter's state: the reading
  double next_sample = 0.0;
  const double *noise = nullptr;  // (n_noise, 6) standard normal draws, one row a sample
  long n_noise = 0, i_noise = 0;
};

// What the controller is handed (simulate's Sensors): the latest reading and its instant.
struct Sensors {
  Vec6 wrench = Vec6::Zero();
  double t = -INF;
};

inline bool sensor_due(const WristSensorModel &m, const WristSensorData &d, double t) {
  return t >= d.next_sample - 1e-9 * m.period;
}

// The true wrench (sensors.true_wrench): R = tip rotation, o5 - o4 the lever of the rolling force.
inline void true_wrench(const PlantModel &pm, const Eigen::Matrix3d &R, const PlantState &s, const Vec3 &r, Vec6 &out) {
  Vec3 f_lam, f, tq;
  const Mat23 &T = pm.curved ? s.T : pm.T;  // the tangents at O4
  for (int i = 0; i < 3; ++i) f_lam[i] = madd(T(1, i), s.lam[1], T(0, i) * s.lam[0]);
  f = s.force + f_lam;
  tq[0] = s.torque[0] + (r[1] * f_lam[2] - r[2] * f_lam[1]);
  tq[1] = s.torque[1] + (r[2] * f_lam[0] - r[0] * f_lam[2]);
  tq[2] = s.torque[2] + (r[0] * f_lam[1] - r[1] * f_lam[0]);
  for (int i = 0; i < 3; ++i) {
    out[i] = madd(R(2, i), f[2], madd(R(1, i), f[1], R(0, i) * f[0]));
    out[3 + i] = madd(R(2, i), tq[2], madd(R(1, i), tq[1], R(0, i) * tq[0]));
  }
}

// Take a sample of the true wrench at t; the reading is d.y.
inline void sensor_sample(const WristSensorModel &m, WristSensorData &d, const Vec6 &truth) {
  Vec6 x = truth + m.bias;
  if (m.noisy) {
    const double *z = d.noise + 6 * (d.i_noise < d.n_noise ? d.i_noise : d.n_noise - 1);
    for (int i = 0; i < 6; ++i) x[i] = x[i] + m.noise_std[i] * z[i];
    ++d.i_noise;
  }
  for (int i = 0; i < 6; ++i) d.y[i] = d.y[i] + m.alpha * (x[i] - d.y[i]);
  d.next_sample += m.period;
}

}  // namespace softtip
