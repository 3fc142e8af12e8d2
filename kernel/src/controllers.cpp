// The controllers' binding (softtip_pin/controllers.py, adaptive.py): make_controller builds the compiled
// twin of a built-in controller after its reset (softtip_pin/kernel.py::_compiled_controller); its
// state is read back through the Controller's properties.
#include <array>
#include <vector>

#include <nanobind/eigen/dense.h>
#include <nanobind/stl/array.h>
#include <nanobind/stl/unique_ptr.h>
#include <nanobind/stl/vector.h>

#include "expose.hpp"
#include "objects.hpp"

namespace softtip::python {

using namespace nb::literals;

namespace {

Vec3 vec3_of(nb::handle h) {
  const VecX v = nb::cast<VecX>(h);
  if (v.size() != 3) throw nb::value_error("expected a 3-vector");
  return Vec3(v[0], v[1], v[2]);
}

// geo: the geometry-learning controllers' settings and their state after reset (softtip_pin/kernel.py)
std::unique_ptr<Controller> make_controller(nb::object plant_obj, int kind, std::array<double, 10> gains,
                                            std::array<double, 7> setpoints, std::vector<std::array<double, 3>> steps,
                                            Arr1 n_hat, Arr1 t1_hat, Arr1 b_hat, Arr1 axis, Arr1 t1_nskew,
                                            double radius, nb::dict geo, std::vector<int> sizes, Arr1 c_all,
                                            Arr1 inv_s, bool normalize, double beta_lo, double beta_hi,
                                            double rate_safety, Arr1 beta0, int n_outputs) {
  Plant &plant = nb::cast<Plant &>(plant_obj);
  auto c = std::make_unique<Controller>();
  c->plant_ref = plant_obj;
  ControllerModel &m = c->m;
  m.kind = static_cast<ControllerKind>(kind);
  m.plant = &plant.m;
  m.kv = gains[0];
  m.kp_n = gains[1];
  m.ki_n = gains[2];
  m.kp_t = gains[3];
  m.ki_t = gains[4];
  m.contact_threshold = gains[5];
  m.approach_gain = gains[6];
  m.slide_gain = gains[7];
  m.slide_integral = gains[8];
  m.hold_gain = gains[9];
  if (geo.contains("kv_joint")) m.kv_joint = nb::cast<Eigen::VectorXd>(geo["kv_joint"]);
  m.sp.f_n = setpoints[0];
  m.sp.f_t = setpoints[1];
  m.sp.ramp = setpoints[2];
  m.sp.approach_speed = setpoints[3];
  m.sp.slide_speed = setpoints[4];
  m.sp.slide_start = setpoints[5];
  m.sp.slide_period = setpoints[6];
  m.sp.steps = steps;
  m.n_hat = vec3(n_hat);
  m.t1_hat = vec3(t1_hat);
  m.b_hat = vec3(b_hat);
  m.axis_local = vec3(axis);
  m.t1_nskew = vec3(t1_nskew);
  m.radius = radius;
  if (learns_geometry(m)) {
    auto num = [&geo](const char *k) { return nb::cast<double>(geo[k]); };
    GeometrySettings &g = m.geo;
    g.rate = num("rate");
    g.rate_safety = num("rate_safety");
    g.psi_max = num("psi_max");
    g.min_speed = num("min_speed");
    g.learn_force = num("learn_force");
    g.friction = num("friction");
    g.consistency = num("consistency");
    g.posture_gain = num("posture_gain");
    g.clip = nb::cast<bool>(geo["clip"]);
    g.learn = nb::cast<bool>(geo["learn"]);
    g.slide_learning = nb::cast<bool>(geo["slide_learning"]);
    g.slide_time = num("slide_time");
    g.young_modulus = num("young_modulus");
    g.normal_prior_bound = num("normal_prior_bound");
    g.learn_travel = num("learn_travel");
    g.slide_identify = nb::cast<bool>(geo["slide_identify"]);
    g.slide_speed = num("slide_speed");
    g.slide_ratio = num("slide_ratio");
    m.travel0 = num("travel");
    m.rejected0 = num("rejected");
    const auto inputs = nb::cast<std::vector<int>>(geo["inputs"]);
    if (inputs.empty() || inputs.size() > 3) throw nb::value_error("one to three network inputs");
    m.n_inputs = static_cast<int>(inputs.size());
    for (int i = 0; i < m.n_inputs; ++i) m.inputs[i] = inputs[i];
    m.path0 = num("path");
    m.n_l0 = vec3_of(geo["n_hat"]);
    m.t1_l0 = vec3_of(geo["t1_hat"]);
    m.t1_nskew_l0 = vec3_of(geo["t1_nskew"]);
    m.psi0 = num("psi");
    m.delta0 = num("delta");
    m.d_hat0 = num("d_hat");
    m.theta0[0] = num("theta0");
    m.theta0[1] = num("theta1");
  }
  if (m.kind == ControllerKind::mifrenn) {
    m.net.sizes = sizes;
    m.net.c_all = Eigen::Map<const VecX>(c_all.data(), c_all.shape(0));
    m.net.inv_s = Eigen::Map<const VecX>(inv_s.data(), inv_s.shape(0));
    m.net.normalize = normalize;
    m.net.beta_lo = beta_lo;
    m.net.beta_hi = beta_hi;
    m.net.rate_safety = rate_safety;
    m.net.n_outputs = n_outputs;
    long n = 1;
    long total = 0;
    for (int s : sizes) {
      n *= s;
      total += s;
    }
    if (total != m.net.c_all.size() || total != m.net.inv_s.size() || n * n_outputs != static_cast<long>(beta0.shape(0)))
      throw nb::value_error("MiFRENN sizes do not match its centres and beta");
    m.net.n_rules = static_cast<int>(n);
    // copied here, not by nanobind's Eigen caster: for the empty beta of a controller without a network that
    // caster memcpy'd from a null pointer (UBSan, .ci/sanitize)
    m.beta0.resize(static_cast<Eigen::Index>(beta0.shape(0)));
    if (beta0.shape(0) > 0) std::copy(beta0.data(), beta0.data() + beta0.shape(0), m.beta0.data());
    if (geo.contains("groups")) {  // MiFRENN.groups: per output, each rule's group (an output ignoring inputs)
      m.net.groups = nb::cast<std::vector<int>>(geo["groups"]);
      if (static_cast<long>(m.net.groups.size()) != n * n_outputs)
        throw nb::value_error("MiFRENN groups do not match its rules and outputs");
      m.net.n_groups.assign(n_outputs, 0);
      for (int j = 0; j < n_outputs; ++j)
        for (long r = 0; r < n; ++r) {
          const int gr = m.net.groups[j * n + r];
          if (gr < 0 || gr >= n) throw nb::value_error("a MiFRENN group outside 0..n_rules-1");
          m.net.n_groups[j] = std::max(m.net.n_groups[j], gr + 1);
        }
    }
  }
  c->d = std::make_unique<ControllerData>(m);
  return c;
}

}  // namespace

void expose_controllers(nb::module_ &m) {
  nb::class_<Controller>(m, "Controller")
      .def_prop_ro("I_n", [](const Controller &c) { return c.d->I_n; })
      .def_prop_ro("I_t", [](const Controller &c) { return c.d->I_t; })
      .def_prop_ro("t_last", [](const Controller &c) { return c.d->started ? nb::cast(c.d->t_last) : nb::none(); })
      .def_prop_ro("psi", [](const Controller &c) { return c.d->psi; })
      .def_prop_ro("geometry", [](const Controller &c) {
        const ControllerData &d = *c.d;
        nb::dict g;
        g["psi"] = d.psi;
        g["delta"] = d.delta;
        g["d_hat"] = d.d_hat;
        g["n_hat"] = Eigen::Vector3d(d.n_l);
        g["t1_hat"] = Eigen::Vector3d(d.t1_l);
        g["t1_nskew"] = Eigen::Vector3d(d.t1_nskew_l);
        g["theta"] = Eigen::Vector2d(d.theta[0], d.theta[1]);
        g["eps"] = d.eps;
        g["eta"] = d.eta;
        g["m_hold"] = d.m_hold;
        g["hold"] = d.holding_posture ? nb::cast(d.hold) : nb::none();
        g["path"] = d.path;
        g["travel"] = d.travel;
        g["rejected"] = d.rejected;
        g["p_roll"] = std::isnan(d.p_roll) ? nb::none() : nb::cast(d.p_roll);
        g["slide_mu"] = d.slide_mu;
        g["omega"] = Eigen::Vector3d(d.omega);
        g["F_world"] = Eigen::Vector3d(d.F_world);
        g["p_hat"] = std::isnan(d.p_hat) ? nb::none() : nb::cast(d.p_hat);
        return g;
      })
      .def_prop_ro("beta", [](const Controller &c) { return VecX(c.d->net.beta); })
      .def_prop_ro("targets", [](const Controller &c) { return nb::make_tuple(c.d->targets[0], c.d->targets[1]); })
      // a live session's changes at a step boundary (softtip_pin/sim/live.py); the state is kept
      .def("set_gains",
           [](Controller &c, double kv, const VecX &kv_joint, double kp_n, double ki_n, double kp_t, double ki_t) {
             if (kv_joint.size() != 0 && kv_joint.size() != c.m.plant->nv)
               throw nb::value_error("kv_joint: one Kv a joint, or none");
             c.m.kv = kv;
             c.m.kv_joint = kv_joint;
             c.m.kp_n = kp_n;
             c.m.ki_n = ki_n;
             c.m.kp_t = kp_t;
             c.m.ki_t = ki_t;
           },
           "kv"_a, "kv_joint"_a, "kp_n"_a, "ki_n"_a, "kp_t"_a, "ki_t"_a)
      .def("set_setpoints",
           [](Controller &c, double f_n, double f_t, double ramp, std::vector<std::array<double, 3>> steps) {
             c.m.sp.f_n = f_n;
             c.m.sp.f_t = f_t;
             c.m.sp.ramp = ramp;
             c.m.sp.steps = steps;
           },
           "f_n"_a, "f_t"_a, "ramp"_a, "steps"_a)
      .def("set_plane",  // the plane the controller splits the reading along (the oracle: the true one)
           [](Controller &c, const Eigen::Vector3d &n_hat, const Eigen::Vector3d &t1_hat, const Eigen::Vector3d &t1_nskew) {
             c.m.n_hat = n_hat;
             c.m.t1_hat = t1_hat;
             c.m.t1_nskew = t1_nskew;
           },
           "n_hat"_a, "t1_hat"_a, "t1_nskew"_a)
      .def("set_force_state",  // the force loop's integrators and touchdown (a bumpless switch of controller)
           [](Controller &c, double I_n, double I_t, nb::object t_touch) {
             ControllerData &d = *c.d;
             d.I_n = I_n;
             d.I_t = I_t;
             d.touched = !t_touch.is_none();
             d.t_touch = d.touched ? nb::cast<double>(t_touch) : 0.0;
           },
           "I_n"_a, "I_t"_a, "t_touch"_a.none())
      .def_prop_ro("t_touch", [](const Controller &c) { return c.d->touched ? nb::cast(c.d->t_touch) : nb::none(); })
      .def("__call__",
           [](Controller &c, double t, const VecX &q, const VecX &v, const Eigen::Matrix<double, 6, 1> &wrench) {
             Sensors s;
             s.wrench = wrench;
             VecX tau(c.m.plant->nv);
             softtip::control(c.m, *c.d, t, q, v, s, tau);
             return tau;
           });

  m.def("make_controller", &make_controller);
}

}  // namespace softtip::python
