// Python bindings of the kernel (softtip_pin._kernel). The Python side (softtip_pin/kernel.py) builds
// the models from the project's objects, allocates the log arrays and turns statuses into the
// project's exceptions with the Python path's messages.
#include <chrono>
#include <string>

#include <nanobind/eigen/dense.h>
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/array.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/unique_ptr.h>
#include <nanobind/stl/vector.h>

#include "softtip/contact.hpp"
#include "softtip/controllers.hpp"
#include "softtip/events.hpp"
#include "softtip/integrators.hpp"
#include "softtip/loop.hpp"
#include "softtip/mifrenn.hpp"
#include "softtip/model_io.hpp"
#include "softtip/plant.hpp"
#include "softtip/sensor.hpp"

namespace nb = nanobind;
using namespace nb::literals;
using namespace softtip;

namespace {

using Arr1 = nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using Arr2 = nb::ndarray<const double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;

Vec3 vec3(const Arr1 &a) {
  if (a.shape(0) != 3) throw nb::value_error("expected a 3-vector");
  return Vec3(a(0), a(1), a(2));
}

struct Plant {
  PlantModel m;
  std::unique_ptr<PlantData> d;
};

struct Controller {
  ControllerModel m;
  std::unique_ptr<ControllerData> d;
  nb::object plant_ref;  // keeps the plant (its model) alive
};

std::unique_ptr<Plant> make_plant(const std::string &model_text, long fid, Arr1 axis, Arr1 n, Arr1 s0, Arr1 bend,
                                  Arr2 T, Arr2 TNx, std::vector<int> rows, double c0, double E, double xi,
                                  double mu, double r, double drift_gain, double stick_velocity, int law,
                                  int surface_kind, Arr1 center, Arr1 surface_axis, double radius, bool inside) {
  auto p = std::make_unique<Plant>();
  PlantModel &m = p->m;
  try {
    m.model = model_from_string(model_text);
  } catch (const std::exception &e) {
    throw nb::value_error((std::string("the kernel could not read the Pinocchio model: ") + e.what()).c_str());
  }
  if (fid < 0 || fid >= static_cast<long>(m.model.nframes)) throw nb::value_error("tip frame index out of range");
  m.fid = static_cast<pinocchio::FrameIndex>(fid);
  m.nq = m.model.nq;
  m.nv = m.model.nv;
  m.vector_space = m.nq == m.nv;
  m.axis_local = vec3(axis);
  m.n = vec3(n);
  m.s0 = vec3(s0);
  m.bend = vec3(bend);
  if (T.shape(0) != 2 || T.shape(1) != 3 || TNx.shape(0) != 2 || TNx.shape(1) != 3)
    throw nb::value_error("T and TNx must be 2x3");
  for (int i = 0; i < 2; ++i)
    for (int j = 0; j < 3; ++j) {
      m.T(i, j) = T(i, j);
      m.TNx(i, j) = TNx(i, j);
    }
  if (rows.empty() || rows.size() > 2) throw nb::value_error("one or two rolling rows");
  m.rows = rows;
  m.c0 = c0;
  m.E = E;
  m.xi = xi;
  m.mu = mu;
  m.r = r;
  m.drift_gain = drift_gain;
  m.stick_velocity = stick_velocity;
  m.law = law == 0 ? Law::seed : Law::energy;
  // the surface's shape (surface.hpp): 0 plane (n, s0, T, TNx above), 1 sphere, 2 cylinder
  if (surface_kind < 0 || surface_kind > 2) throw nb::value_error("surface kind is 0 (plane), 1 or 2");
  m.surf.kind = static_cast<SurfaceKind>(surface_kind);
  m.surf.center = vec3(center);
  m.surf.axis = vec3(surface_axis);
  m.surf.ref_normal = m.n;
  m.surf.ref_point = m.s0;
  m.surf.radius = radius;
  m.surf.inside = inside;
  m.curved = m.surf.kind != SurfaceKind::plane;
  if (m.curved && !(radius > 0.0)) throw nb::value_error("a curved surface needs a radius > 0");
  p->d = std::make_unique<PlantData>(m);
  return p;
}

nb::dict state_dict(const PlantState &s) {
  nb::dict out;
  out["qdd"] = VecX(s.qdd);
  out["lam"] = Eigen::Vector2d(s.lam);
  out["v_slip"] = Eigen::Vector2d(s.v_slip);
  out["t_law"] = Eigen::Vector2d(s.t_law);
  out["t_total"] = Eigen::Vector2d(s.t_total);
  out["o4"] = Eigen::Vector3d(s.o4);
  out["u"] = Eigen::Vector3d(s.u);
  out["p"] = s.p;
  out["cos_theta"] = s.cos_theta;
  out["f_c"] = s.f_c;
  out["normal"] = s.normal;
  out["mode"] = s.mode;
  out["n"] = Eigen::Vector3d(s.n);
  out["T"] = Eigen::MatrixXd(s.T);
  return out;
}

double *ptr(const nb::dict &logs, const char *key, long rows, long cols) {
  if (!logs.contains(key)) return nullptr;
  auto a = nb::cast<nb::ndarray<double, nb::c_contig, nb::device::cpu>>(logs[key]);
  const long size = static_cast<long>(a.size());
  if (size != rows * cols) throw nb::value_error((std::string("log array ") + key + " has the wrong size").c_str());
  return a.data();
}

bool *bptr(const nb::dict &logs, const char *key, long rows) {
  auto a = nb::cast<nb::ndarray<bool, nb::c_contig, nb::device::cpu>>(logs[key]);
  if (static_cast<long>(a.size()) != rows) throw nb::value_error("bool log array has the wrong size");
  return a.data();
}

// The compiled controllers' logged internals: the rollout's key, the log's column, the controller's value
// (the keys softtip_pin/kernel.py's _internal_keys asks for).
struct Internal {
  const char *key;
  double *Log::*column;
  double ControllerLog::*value;
};
constexpr Internal INTERNALS[] = {
    {"e_n", &Log::e_n, &ControllerLog::e_n},
    {"e_t", &Log::e_t, &ControllerLog::e_t},
    {"f_n_meas", &Log::f_n_meas, &ControllerLog::f_n_meas},
    {"f_t_meas", &Log::f_t_meas, &ControllerLog::f_t_meas},
    {"F_cmd", &Log::F_cmd, &ControllerLog::F_cmd},
    {"Lam_cmd", &Log::Lam_cmd, &ControllerLog::Lam_cmd},
    {"I_n", &Log::I_n, &ControllerLog::I_n},
    {"I_t", &Log::I_t, &ControllerLog::I_t},
    {"psi_hat", &Log::psi_hat, &ControllerLog::psi_hat},
    {"d_hat", &Log::d_hat, &ControllerLog::d_hat},
    {"rolling_residual", &Log::rolling_residual, &ControllerLog::rolling_residual},
    {"rate_used", &Log::rate_used, &ControllerLog::rate_used},
    {"posture_moment", &Log::posture_moment, &ControllerLog::posture_moment},
};

nb::dict run(Plant &plant, const VecX &q0, const VecX &v0, double dt, long n_steps, long every, long log_every,
             int integrator, nb::dict logs, nb::object controller, nb::object sensors_obj, nb::object hook,
             nb::object progress, double sensor_period, Arr1 sensor_bias, Arr1 sensor_noise_std, double sensor_alpha,
             Arr2 noise, nb::object q_ro, nb::object v_ro, double substep_tol) {
  const PlantModel &pm = plant.m;
  PlantData &pd = *plant.d;
  if (q0.size() != pm.nq || v0.size() != pm.nv) throw nb::value_error("q0/v0 sizes");
  LoopConfig cfg;
  cfg.dt = dt;
  cfg.n_steps = n_steps;
  cfg.every = every;
  cfg.log_every = log_every;
  cfg.substep_tol = substep_tol;
  cfg.integrator = integrator == 1 ? Integrator::euler : integrator == 4 ? Integrator::rk4 : Integrator::heun;
  const long rows = (n_steps + 1 + log_every - 1) / log_every;
  Log L;
  L.n_rows = rows;
  L.t = ptr(logs, "t", rows, 1);
  L.q = ptr(logs, "q", rows, pm.nq);
  L.v = ptr(logs, "v", rows, pm.nv);
  L.tau = ptr(logs, "tau", rows, pm.nv);
  L.p = ptr(logs, "p", rows, 1);
  L.theta_p = ptr(logs, "theta_p", rows, 1);
  L.f_n = ptr(logs, "f_n", rows, 1);
  L.f_t = ptr(logs, "f_t", rows, 1);
  L.f_t2 = ptr(logs, "f_t2", rows, 1);
  L.f_c = ptr(logs, "f_c", rows, 1);
  L.lam = ptr(logs, "lam", rows, 2);
  L.wrench = ptr(logs, "wrench", rows, 6);
  L.cone_ratio = ptr(logs, "cone_ratio", rows, 1);
  L.o4 = ptr(logs, "o4", rows, 3);
  L.o5 = ptr(logs, "o5", rows, 3);
  L.op = ptr(logs, "op", rows, 3);
  L.f_n_des = ptr(logs, "f_n_des", rows, 1);
  L.f_t_des = ptr(logs, "f_t_des", rows, 1);
  L.kinetic = ptr(logs, "kinetic", rows, 1);
  L.potential = ptr(logs, "potential", rows, 1);
  L.elastic = ptr(logs, "elastic", rows, 1);
  L.contact = bptr(logs, "contact", rows);
  L.slip = bptr(logs, "slip", rows);
  for (double *p : {L.t, L.q, L.v, L.tau, L.p, L.theta_p, L.f_n, L.f_t, L.f_t2, L.f_c, L.lam, L.wrench, L.cone_ratio,
                    L.o4, L.o5, L.op, L.f_n_des, L.f_t_des, L.kinetic, L.potential, L.elastic})
    if (!p) throw nb::value_error("a log array is missing");
  WristSensorModel sm;
  WristSensorData sd;
  sm.period = sensor_period;
  if (sensor_bias.shape(0) != 6 || sensor_noise_std.shape(0) != 6) throw nb::value_error("sensor vectors are 6");
  for (int i = 0; i < 6; ++i) {
    sm.bias[i] = sensor_bias(i);
    sm.noise_std[i] = sensor_noise_std(i);
  }
  sm.alpha = sensor_alpha;
  sm.noisy = noise.shape(0) > 0;
  if (sm.noisy && noise.shape(1) != 6) throw nb::value_error("noise is (n, 6)");
  sd.noise = noise.data();
  sd.n_noise = static_cast<long>(noise.shape(0));

  ControlFn control;
  LogControlFn log_control;
  nb::object bad_tau;
  Controller *compiled = nb::isinstance<Controller>(controller) ? nb::inst_ptr<Controller>(controller) : nullptr;
  if (compiled) {
    if (compiled->m.plant != &plant.m) throw nb::value_error("the controller was built for another plant");
    for (const Internal &f : INTERNALS) L.*f.column = ptr(logs, f.key, rows, 1);
    L.n_beta = compiled->m.kind == ControllerKind::mifrenn ? compiled->m.net.n_rules * compiled->m.net.n_outputs : 0;
    L.beta = L.n_beta ? ptr(logs, "beta", rows, L.n_beta) : nullptr;
    const ControllerModel &cm = compiled->m;
    ControllerData &cd = *compiled->d;
    control = [&cm, &cd, &bad_tau](long, double t, const VecX &q, const VecX &v, const Sensors &s, VecX &tau,
                                   double &fn, double &ft) {
      softtip::control(cm, cd, t, q, v, s, tau);
      fn = cd.targets[0];
      ft = cd.targets[1];
      if (!std::isfinite(dot_nv(tau, tau))) {
        bad_tau = nb::cast(VecX(tau));
        return 1;
      }
      return 0;
    };
    log_control = [&cd, &L](long row) {
      const ControllerLog &g = cd.log;
      for (const Internal &f : INTERNALS)
        if (double *column = L.*f.column) column[row] = g.*f.value;
      if (L.beta)
        for (long j = 0; j < L.n_beta; ++j) L.beta[row * L.n_beta + j] = cd.net.beta[j];
    };
  } else {
    nb::object np_asarray = nb::module_::import_("numpy").attr("array");  // a copy: contiguous
    nb::object np_float = nb::module_::import_("builtins").attr("float");
    const long nv = pm.nv, nq = pm.nq;
    const bool has_hook = !hook.is_none();
    // the controller's read-only copies of the encoders (simulate's q_ro, v_ro): refilled, never reallocated
    auto buffer = [](nb::object o, long n) {
      auto a = nb::cast<nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>>(o);
      if (static_cast<long>(a.shape(0)) != n) throw nb::value_error("q_ro/v_ro sizes");
      return const_cast<double *>(a.data());
    };
    double *qb = buffer(q_ro, nq), *vb = buffer(v_ro, nv);
    control = [controller, sensors_obj, hook, has_hook, np_asarray, np_float, nq, nv, qb, vb, q_ro, v_ro, &bad_tau](
                  long k, double t, const VecX &q, const VecX &v, const Sensors &s, VecX &tau, double &fn,
                  double &ft) {
      try {
        for (long i = 0; i < nq; ++i) qb[i] = q[i];
        for (long i = 0; i < nv; ++i) vb[i] = v[i];
        nb::object out = controller(t, q_ro, v_ro, sensors_obj);
        Arr1 a;
        nb::object arr = out;  // np.array(out, dtype=float) unless it already is a float64 vector
        if (!nb::try_cast<Arr1>(out, a)) {
          arr = np_asarray(out, "dtype"_a = np_float);
          if (!nb::try_cast<Arr1>(arr, a)) a = Arr1();
        }
        bool ok = a.is_valid() && static_cast<long>(a.shape(0)) == nv;
        if (ok) {
          for (long i = 0; i < nv; ++i) tau[i] = a(i);
          ok = std::isfinite(dot_nv(tau, tau));
        }
        if (!ok) {
          bad_tau = arr;
          return 1;
        }
        if (has_hook) {
          nb::tuple sp = nb::cast<nb::tuple>(hook(k, t));
          fn = nb::cast<double>(sp[0]);
          ft = nb::cast<double>(sp[1]);
        }
      } catch (nb::python_error &e) {
        if (e.matches(PyExc_KeyboardInterrupt)) {
          e.restore();  // the interruption is reported as a status: clear it, print nothing
          PyErr_Clear();
          return 2;
        }
        throw;
      }
      return 0;
    };
  }
  const bool has_progress = !progress.is_none();
  long next_report = 0;
  const long report_every = std::max(1L, n_steps / 100);
  TickFn tick = [&](long k) {
    if (has_progress && k >= next_report) {
      progress(static_cast<double>(k) / static_cast<double>(n_steps));
      next_report = k + report_every;
    }
    if ((k & 255) == 0 && PyErr_CheckSignals() != 0) {
      if (PyErr_ExceptionMatches(PyExc_KeyboardInterrupt)) {
        PyErr_Clear();
        return false;
      }
      throw nb::python_error();
    }
    return true;
  };
  // a Python controller's Sensors object: its read-only reading buffer is written here at each sample
  std::function<void(double)> on_sample;
  double *w_py = nullptr;
  if (!compiled) {
    auto w = nb::cast<nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>>(sensors_obj.attr("_w"));
    if (w.shape(0) != 6) throw nb::value_error("Sensors._w must be (6,)");
    w_py = const_cast<double *>(w.data());
  }
  if (!compiled)
    on_sample = [&](double t) {
      for (int i = 0; i < 6; ++i) w_py[i] = sd.y[i];
      nb::setattr(sensors_obj, "t", nb::float_(t));
    };
  const auto t_loop = std::chrono::steady_clock::now();
  Result r = run_loop(pm, pd, cfg, q0, v0, L, sm, sd, control, log_control, tick, on_sample);
  const double loop_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_loop).count();
  nb::dict out;
  out["loop_seconds"] = loop_seconds;  // the compiled loop alone (simulate's wall time adds the Python around it)
  out["status"] = r.status;
  out["k"] = r.k;
  out["n_logged"] = r.n_logged;
  out["extra_pieces"] = r.extra_pieces;
  out["p"] = r.p;
  out["cos_theta"] = r.cos_theta;
  out["in_contact"] = r.in_contact;
  out["q"] = r.q;
  out["v"] = r.v;
  out["tau"] = bad_tau.is_valid() ? bad_tau : nb::none();
  return out;
}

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
                                            double rate_safety, const VecX &beta0, int n_outputs) {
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
    if (total != m.net.c_all.size() || total != m.net.inv_s.size() || n * n_outputs != beta0.size())
      throw nb::value_error("MiFRENN sizes do not match its centres and beta");
    m.net.n_rules = static_cast<int>(n);
    m.beta0 = beta0;
  }
  c->d = std::make_unique<ControllerData>(m);
  return c;
}

// The floor: the Pinocchio calls one closed-loop step makes, timed here. Per step: `stages` plant
// evaluations in stick (dynamics_terms, the frame placement, Cholesky, the frame Jacobian, velocity
// and classical acceleration, two solves), the controller's gravity and frame Jacobian, and the
// energies of the logged sample (logged: every step is logged); the best of `trials` blocks of `reps` steps.
double floor_us_per_step(Plant &plant, const VecX &q, const VecX &v, int stages, long reps, bool logged, int trials) {
  const PlantModel &pm = plant.m;
  PlantData &pd = *plant.d;
  auto &d = pd.data;
  pinocchio::Data dc(pm.model);
  Mat6X Jc = Mat6X::Zero(6, pm.nv);
  VecX x(pm.nv);
  double best = 1e300, sink = 0.0;
  for (int trial = 0; trial < trials; ++trial) {
    const auto t0 = std::chrono::steady_clock::now();
    for (long r = 0; r < reps; ++r) {
      for (int s = 0; s < stages; ++s) {
        dynamics_terms(pm.model, d, q, v);
        pinocchio::updateFramePlacement(pm.model, d, pm.fid);
        pinocchio::cholesky::decompose(pm.model, d);
        pinocchio::getFrameJacobian(pm.model, d, pm.fid, pinocchio::LOCAL_WORLD_ALIGNED, pd.J);
        const auto vel = pinocchio::getFrameVelocity(pm.model, d, pm.fid, pinocchio::LOCAL_WORLD_ALIGNED);
        const auto acc = pinocchio::getFrameClassicalAcceleration(pm.model, d, pm.fid, pinocchio::LOCAL_WORLD_ALIGNED);
        x = d.nle;
        x[0] += vel.linear()[0] + acc.linear()[0];
        pinocchio::cholesky::solve(pm.model, d, x);
        sink += x[0];
        x = pd.J.row(0).transpose();
        pinocchio::cholesky::solve(pm.model, d, x);
        sink += x[0];
      }
      const auto &g = pinocchio::computeGeneralizedGravity(pm.model, dc, q);
      pinocchio::computeFrameJacobian(pm.model, dc, q, pm.fid, pinocchio::LOCAL_WORLD_ALIGNED, Jc);
      sink += g[0] + Jc(0, 0);
      if (logged) {
        terms_energy(pm.model, d);  // of the data the last evaluation left (the loop: the start of the step)
        sink += d.kinetic_energy;
      }
    }
    const double us =
        std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - t0).count() / reps;
    best = std::min(best, us);
  }
  if (!std::isfinite(sink)) best = NaN;  // keeps the work observable
  return best;
}

}  // namespace

NB_MODULE(_kernel, m) {
  m.doc() = "softtip-pin's compiled closed-loop kernel (C++ over Pinocchio). Use it through softtip_pin.simulate.";
  m.attr("PINOCCHIO_VERSION") = SOFTTIP_PINOCCHIO_VERSION;
  m.attr("STATUS") = nb::make_tuple("ok", "bad_tau", "nonfinite", "through", "diverged", "interrupted");

  nb::class_<Plant>(m, "Plant")
      .def_prop_ro("nq", [](const Plant &p) { return p.m.nq; })
      .def_prop_ro("nv", [](const Plant &p) { return p.m.nv; })
      .def("evaluate",
           [](Plant &p, const VecX &q, const VecX &v, const VecX &tau, int mode, const Eigen::Vector2d &slip_dir,
              bool has_slip_dir) {
             return state_dict(evaluate(p.m, *p.d, q, v, tau, mode, slip_dir, has_slip_dir));
           },
           "q"_a, "v"_a, "tau"_a, "mode"_a, "slip_dir"_a, "has_slip_dir"_a = true)
      .def("rigid_terms",  // dynamics_terms and the energies, for tests against computeAllTerms
           [](Plant &p, const VecX &q, const VecX &v) {
             auto &d = p.d->data;
             dynamics_terms(p.m.model, d, q, v);
             terms_energy(p.m.model, d);
             Eigen::MatrixXd M = d.M.triangularView<Eigen::Upper>();
             Eigen::MatrixXd J = d.J;
             return nb::make_tuple(M, VecX(d.nle), J, d.kinetic_energy, d.potential_energy);
           },
           "q"_a, "v"_a)
      .def("project_to_rolling",
           [](Plant &p, const VecX &q, const VecX &v) {
             VecX out = v;
             project_to_rolling(p.m, *p.d, q, out);
             return out;
           })
      .def("floor_us_per_step", &floor_us_per_step, "q"_a, "v"_a, "stages"_a, "reps"_a, "logged"_a = true, "trials"_a = 5);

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
        g["p_hat"] = std::isnan(d.p_hat) ? nb::none() : nb::cast(d.p_hat);
        return g;
      })
      .def_prop_ro("beta", [](const Controller &c) { return VecX(c.d->net.beta); })
      .def_prop_ro("targets", [](const Controller &c) { return nb::make_tuple(c.d->targets[0], c.d->targets[1]); })
      .def("__call__",
           [](Controller &c, double t, const VecX &q, const VecX &v, const Eigen::Matrix<double, 6, 1> &wrench) {
             Sensors s;
             s.wrench = wrench;
             VecX tau(c.m.plant->nv);
             softtip::control(c.m, *c.d, t, q, v, s, tau);
             return tau;
           });

  m.def("make_plant", &make_plant);
  m.def("make_controller", &make_controller);
  m.def("run", &run, "plant"_a, "q0"_a, "v0"_a, "dt"_a, "n_steps"_a, "every"_a, "log_every"_a, "integrator"_a,
        "logs"_a, "controller"_a, "sensors"_a, "hook"_a.none(), "progress"_a.none(), "sensor_period"_a,
        "sensor_bias"_a, "sensor_noise_std"_a, "sensor_alpha"_a, "noise"_a, "q_ro"_a, "v_ro"_a, "substep_tol"_a);
}
