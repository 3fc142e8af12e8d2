// The loop's binding (softtip_pin/simulate.py): run, the rollout in C++ (softtip/loop.hpp) with a compiled
// controller or a Python one called back, into log arrays allocated by softtip_pin/sim/kernel.py, resumable
// (LoopState: the loop's state between calls, so a live session steps it in chunks);
// and the floor of softtip bench, Plant.floor_us_per_step (the Pinocchio calls of one step, timed).
#include <chrono>
#include <string>

#include <nanobind/eigen/dense.h>

#include "softtip/loop.hpp"

#include "expose.hpp"
#include "objects.hpp"

namespace softtip::python {

using namespace nb::literals;

namespace {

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
    {"learned_travel", &Log::learned_travel, &ControllerLog::learned_travel},
    {"rejected_travel", &Log::rejected_travel, &ControllerLog::rejected_travel},
    {"slide_friction", &Log::slide_friction, &ControllerLog::slide_friction},
};

// The rows one call logs: the samples k0 .. k0 + n_steps - 1 (and k0 + n_steps with the final sample)
// that are multiples of log_every.
long log_rows(long k0, long n_steps, bool final_sample, long log_every) {
  const long last = k0 + n_steps - (final_sample ? 0 : 1);
  if (last < k0) return 0;
  const long first = (k0 + log_every - 1) / log_every;  // the first kept row's index k / log_every
  return last / log_every - first + 1;
}

nb::dict run(Plant &plant, LoopState &state, long n_steps, bool final_sample, double dt, long every, long log_every,
             int integrator, nb::dict logs, nb::object controller, nb::object sensors_obj, nb::object hook,
             nb::object progress, double sensor_period, Arr1 sensor_bias, Arr1 sensor_noise_std, double sensor_alpha,
             Arr2 noise, nb::object q_ro, nb::object v_ro, double substep_tol) {
  const PlantModel &pm = plant.m;
  PlantData &pd = *plant.d;
  if (state.q.size() != pm.nq || state.v.size() != pm.nv) throw nb::value_error("the loop state's q/v sizes");
  if (n_steps < 0 || every < 1 || log_every < 1) throw nb::value_error("n_steps >= 0, every >= 1, log_every >= 1");
  LoopConfig cfg;
  cfg.dt = dt;
  cfg.n_steps = n_steps;
  cfg.final_sample = final_sample;
  cfg.every = every;
  cfg.log_every = log_every;
  cfg.substep_tol = substep_tol;
  cfg.integrator = integrator == 1 ? Integrator::euler : integrator == 4 ? Integrator::rk4 : Integrator::heun;
  const long rows = log_rows(state.k, n_steps, final_sample, log_every);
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
  WristSensorData &sd = state.sensor;
  sm.period = sensor_period;
  if (sensor_bias.shape(0) != 6 || sensor_noise_std.shape(0) != 6) throw nb::value_error("sensor vectors are 6");
  for (int i = 0; i < 6; ++i) {
    sm.bias[i] = sensor_bias(i);
    sm.noise_std[i] = sensor_noise_std(i);
  }
  sm.alpha = sensor_alpha;
  sm.noisy = noise.shape(0) > 0;
  if (sm.noisy && noise.shape(1) != 6) throw nb::value_error("noise is (n, 6)");
  sd.noise = noise.data();  // this call's draws (the caller keeps what is left for the next call)
  sd.n_noise = static_cast<long>(noise.shape(0));
  sd.i_noise = 0;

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
        if (has_hook) {  // the set-points, checked by softtip_pin/sim/kernel.py's hook: (f_n, f_t) or None
          nb::object sp = hook(k, t);
          if (!PyTuple_CheckExact(sp.ptr()) || PyTuple_GET_SIZE(sp.ptr()) != 2)
            return 3;  // never indexed unchecked: a tuple shorter than 2 used to be read past its end
          nb::handle a = PyTuple_GET_ITEM(sp.ptr(), 0), b = PyTuple_GET_ITEM(sp.ptr(), 1);
          if (!PyFloat_CheckExact(a.ptr()) || !PyFloat_CheckExact(b.ptr())) return 3;
          fn = PyFloat_AS_DOUBLE(a.ptr());
          ft = PyFloat_AS_DOUBLE(b.ptr());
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
  const long k_start = state.k;
  TickFn tick = [&](long k) {
    if (has_progress && k - k_start >= next_report) {
      next_report = k - k_start + report_every;
      try {
        progress(static_cast<double>(k - k_start) / static_cast<double>(n_steps));
      } catch (nb::python_error &e) {
        if (e.matches(PyExc_KeyboardInterrupt)) {  // Ctrl-C in the callback: the partial rollout is kept
          e.restore();
          PyErr_Clear();
          return false;
        }
        throw;
      }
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
  // a Python controller's Sensors object: its read-only reading buffer is written here at each sample. The
  // buffer is one the controller cannot reallocate (softtip_pin.physics.sensors.pinned_array: it owns no
  // data, and the bytes under it cannot be resized while it exists), held here for the whole rollout.
  std::function<void(double)> on_sample;
  double *w_py = nullptr;
  nb::object w_obj;
  if (!compiled) {
    w_obj = sensors_obj.attr("_w");
    auto w = nb::cast<nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>>(w_obj);
    if (w.shape(0) != 6) throw nb::value_error("Sensors._w must be (6,)");
    w_py = const_cast<double *>(w.data());
  }
  if (!compiled)
    on_sample = [&](double t) {
      for (int i = 0; i < 6; ++i) w_py[i] = sd.y[i];
      nb::setattr(sensors_obj, "t", nb::float_(t));
    };
  const auto t_loop = std::chrono::steady_clock::now();
  Result r;
  try {
    r = run_loop(pm, pd, cfg, state, L, sm, control, log_control, tick, on_sample);
  } catch (...) {
    sd.noise = nullptr;  // the caller's array: never kept past the call
    sd.n_noise = 0;
    throw;
  }
  const long noise_used = sd.i_noise;
  sd.noise = nullptr;
  sd.n_noise = 0;
  const double loop_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_loop).count();
  nb::dict out;
  out["noise_used"] = noise_used;  // rows of `noise` this call drew
  out["loop_seconds"] = loop_seconds;  // the compiled loop alone (simulate's wall time adds the Python around it)
  put_result(out, r);
  out["tau"] = bad_tau.is_valid() ? bad_tau : nb::none();
  return out;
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
      frame_jacobian(pm.model, dc, q, pm.fid, Jc);  // the controller's computeFrameJacobian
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

void expose_simulate(nb::module_ &m) {
  m.attr("STATUS") = nb::make_tuple("ok", "bad_tau", "nonfinite", "through", "diverged", "interrupted", "bad_targets");
  // a method of the plant's class (plant.cpp, exposed before this file)
  nb::cpp_function_def(&floor_us_per_step, nb::scope(nb::type<Plant>()), nb::name("floor_us_per_step"), nb::is_method(),
                       "q"_a, "v"_a, "stages"_a, "reps"_a, "logged"_a = true, "trials"_a = 5);
  // the loop's state between calls (softtip_pin/sim/kernel.py KernelLoop)
  nb::class_<LoopState>(m, "LoopState")
      .def(nb::init<const VecX &, const VecX &>(), "q0"_a, "v0"_a)
      .def_rw("k", &LoopState::k)
      .def_prop_ro("q", [](const LoopState &s) { return VecX(s.q); })
      .def_prop_ro("v", [](const LoopState &s) { return VecX(s.v); })
      .def_prop_ro("tau", [](const LoopState &s) { return VecX(s.tau); })
      .def_prop_ro("mode", [](const LoopState &s) { return s.mode; })
      .def_prop_ro("slip_dir", [](const LoopState &s) { return Eigen::Vector2d(s.slip_dir); })
      .def_prop_ro("wrench", [](const LoopState &s) { return Eigen::Matrix<double, 6, 1>(s.sensors.wrench); })
      .def_prop_ro("sensor_t", [](const LoopState &s) { return s.sensors.t; })
      .def_prop_ro("next_sample", [](const LoopState &s) { return s.sensor.next_sample; })
      .def_prop_ro("targets", [](const LoopState &s) { return nb::make_tuple(s.fn_des, s.ft_des); })
      .def_prop_ro("extra_pieces", [](const LoopState &s) { return s.extra_pieces; })
      .def_prop_ro("tau_ext", [](const LoopState &s) { return s.has_ext ? nb::cast(VecX(s.tau_ext)) : nb::none(); })
      .def("set_external",  // an external generalized force for the plant (None: none), from the next step on
           [](LoopState &s, nb::object tau_ext) {
             if (tau_ext.is_none()) {
               s.has_ext = false;
               s.tau_ext.setZero();
               return;
             }
             const VecX t = nb::cast<VecX>(tau_ext);
             if (t.size() != s.v.size()) throw nb::value_error("tau_ext has the wrong size");
             s.tau_ext = t;
             s.has_ext = true;
           },
           "tau_ext"_a.none());
  m.def("log_rows", &log_rows, "k0"_a, "n_steps"_a, "final_sample"_a, "log_every"_a);
  m.def("run", &run, "plant"_a, "state"_a, "n_steps"_a, "final_sample"_a, "dt"_a, "every"_a, "log_every"_a,
        "integrator"_a,
        "logs"_a, "controller"_a, "sensors"_a, "hook"_a.none(), "progress"_a.none(), "sensor_period"_a,
        "sensor_bias"_a, "sensor_noise_std"_a, "sensor_alpha"_a, "noise"_a, "q_ro"_a, "v_ro"_a, "substep_tol"_a);
}

}  // namespace softtip::python
