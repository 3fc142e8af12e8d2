// The batch's binding (softtip_pin/sim/batch.py `simulate_batch`): run_batch, many rollouts with compiled
// controllers on C++ threads with the GIL released (softtip/batch.hpp). Each job is the arguments of
// simulate.cpp's `run` for a compiled controller; the calling thread keeps the GIL only to report
// finished jobs to Python (`on_done`) and to check for Ctrl-C/SIGTERM, every 20 ms.
#include <string>
#include <unordered_map>
#include <unordered_set>
#include <vector>

#include <nanobind/eigen/dense.h>
#include <nanobind/stl/vector.h>

#include "softtip/batch.hpp"

#include "expose.hpp"
#include "objects.hpp"

namespace softtip::python {

using namespace nb::literals;

namespace {

double *column(const nb::dict &logs, const char *key, long rows, long cols, bool required = true) {
  if (!logs.contains(key)) {
    if (required) throw nb::value_error((std::string("log array ") + key + " is missing").c_str());
    return nullptr;
  }
  auto a = nb::cast<nb::ndarray<double, nb::c_contig, nb::device::cpu>>(logs[key]);
  if (static_cast<long>(a.size()) != rows * cols)
    throw nb::value_error((std::string("log array ") + key + " has the wrong size").c_str());
  return a.data();
}

bool *flags(const nb::dict &logs, const char *key, long rows) {
  auto a = nb::cast<nb::ndarray<bool, nb::c_contig, nb::device::cpu>>(logs[key]);
  if (static_cast<long>(a.size()) != rows) throw nb::value_error("bool log array has the wrong size");
  return a.data();
}

// One job from its Python dict (the keys softtip_pin/sim/batch.py writes), with the GIL held.
BatchJob make_job(const nb::dict &spec) {
  nb::object plant_obj = spec["plant"], ctrl_obj = spec["controller"];
  if (!nb::isinstance<Controller>(ctrl_obj)) throw nb::type_error("a batch job needs a compiled controller");
  Plant &plant = nb::cast<Plant &>(plant_obj);
  Controller &ctrl = nb::cast<Controller &>(ctrl_obj);
  if (ctrl.m.plant != &plant.m) throw nb::value_error("the controller was built for another plant");
  BatchJob j;
  j.pm = &plant.m;
  j.pd = plant.d.get();
  j.cm = &ctrl.m;
  j.cd = ctrl.d.get();
  j.q0 = nb::cast<VecX>(spec["q0"]);
  j.v0 = nb::cast<VecX>(spec["v0"]);
  if (j.q0.size() != j.pm->nq || j.v0.size() != j.pm->nv) throw nb::value_error("q0/v0 sizes");
  LoopConfig &cfg = j.cfg;
  cfg.dt = nb::cast<double>(spec["dt"]);
  cfg.n_steps = nb::cast<long>(spec["n_steps"]);
  cfg.every = nb::cast<long>(spec["every"]);
  cfg.log_every = nb::cast<long>(spec["log_every"]);
  cfg.substep_tol = nb::cast<double>(spec["substep_tol"]);
  const int integrator = nb::cast<int>(spec["integrator"]);
  cfg.integrator = integrator == 1 ? Integrator::euler : integrator == 4 ? Integrator::rk4 : Integrator::heun;
  if (cfg.n_steps < 0 || cfg.every < 1 || cfg.log_every < 1) throw nb::value_error("n_steps, every, log_every");
  const long rows = (cfg.n_steps + 1 + cfg.log_every - 1) / cfg.log_every;
  const int nq = j.pm->nq, nv = j.pm->nv;
  nb::dict logs = nb::cast<nb::dict>(spec["logs"]);
  Log &L = j.log;
  L.n_rows = rows;
  L.t = column(logs, "t", rows, 1);
  L.q = column(logs, "q", rows, nq);
  L.v = column(logs, "v", rows, nv);
  L.tau = column(logs, "tau", rows, nv);
  L.p = column(logs, "p", rows, 1);
  L.theta_p = column(logs, "theta_p", rows, 1);
  L.f_n = column(logs, "f_n", rows, 1);
  L.f_t = column(logs, "f_t", rows, 1);
  L.f_t2 = column(logs, "f_t2", rows, 1);
  L.f_c = column(logs, "f_c", rows, 1);
  L.lam = column(logs, "lam", rows, 2);
  L.wrench = column(logs, "wrench", rows, 6);
  L.cone_ratio = column(logs, "cone_ratio", rows, 1);
  L.o4 = column(logs, "o4", rows, 3);
  L.o5 = column(logs, "o5", rows, 3);
  L.op = column(logs, "op", rows, 3);
  L.f_n_des = column(logs, "f_n_des", rows, 1);
  L.f_t_des = column(logs, "f_t_des", rows, 1);
  L.kinetic = column(logs, "kinetic", rows, 1);
  L.potential = column(logs, "potential", rows, 1);
  L.elastic = column(logs, "elastic", rows, 1);
  L.contact = flags(logs, "contact", rows);
  L.slip = flags(logs, "slip", rows);
  L.e_n = column(logs, "e_n", rows, 1, false);
  L.e_t = column(logs, "e_t", rows, 1, false);
  L.f_n_meas = column(logs, "f_n_meas", rows, 1, false);
  L.f_t_meas = column(logs, "f_t_meas", rows, 1, false);
  L.F_cmd = column(logs, "F_cmd", rows, 1, false);
  L.Lam_cmd = column(logs, "Lam_cmd", rows, 1, false);
  L.I_n = column(logs, "I_n", rows, 1, false);
  L.I_t = column(logs, "I_t", rows, 1, false);
  L.psi_hat = column(logs, "psi_hat", rows, 1, false);
  L.d_hat = column(logs, "d_hat", rows, 1, false);
  L.rolling_residual = column(logs, "rolling_residual", rows, 1, false);
  L.rate_used = column(logs, "rate_used", rows, 1, false);
  L.posture_moment = column(logs, "posture_moment", rows, 1, false);
  L.learned_travel = column(logs, "learned_travel", rows, 1, false);
  L.rejected_travel = column(logs, "rejected_travel", rows, 1, false);
  L.slide_friction = column(logs, "slide_friction", rows, 1, false);
  L.n_beta = ctrl.m.kind == ControllerKind::mifrenn ? ctrl.m.net.n_rules * ctrl.m.net.n_outputs : 0;
  L.beta = L.n_beta ? column(logs, "beta", rows, L.n_beta) : nullptr;
  j.sm.period = nb::cast<double>(spec["sensor_period"]);
  auto bias = nb::cast<Arr1>(spec["sensor_bias"]);
  auto std_ = nb::cast<Arr1>(spec["sensor_noise_std"]);
  if (bias.shape(0) != 6 || std_.shape(0) != 6) throw nb::value_error("sensor vectors are 6");
  for (int i = 0; i < 6; ++i) {
    j.sm.bias[i] = bias(i);
    j.sm.noise_std[i] = std_(i);
  }
  j.sm.alpha = nb::cast<double>(spec["sensor_alpha"]);
  auto noise = nb::cast<Arr2>(spec["noise"]);
  j.sm.noisy = noise.shape(0) > 0;
  if (j.sm.noisy && noise.shape(1) != 6) throw nb::value_error("noise is (n, 6)");
  j.sd.noise = noise.data();
  j.sd.n_noise = static_cast<long>(noise.shape(0));
  return j;
}

nb::dict outcome(const BatchJob &j) {
  const Result &r = j.result;
  nb::dict out;
  out["loop_seconds"] = j.loop_seconds;
  put_result(out, r);
  out["error"] = j.error;
  out["tau"] = j.bad_tau.size() ? nb::cast(j.bad_tau) : nb::none();
  return out;
}

// run_batch(supply, threads, on_done): supply() returns the next job's dict, or None when there are no more
// (called in this thread while the others run); on_done(i, outcome) for each job that ran to its end (ok
// or failed), i its place in supply's order, in the order they finish. A Python exception (Ctrl-C,
// SIGTERM's handler, supply's or on_done's own) stops the batch: the jobs running are interrupted, those
// finished meanwhile are still reported, then it is raised.
void run_batch(nb::object supply, int threads, nb::object on_done) {
  std::deque<BatchJob> jobs;
  std::unordered_map<long, nb::object> keep;  // each job's dict: its arrays stay alive while it runs
  std::unordered_set<const void *> owners;  // the running jobs' plant and controller data: no two share one
  PyObject *err_type = nullptr, *err_value = nullptr, *err_tb = nullptr;
  auto hold_error = [&]() {  // with the GIL, a Python error set: keep the first, drop the others
    if (err_type == nullptr)
      PyErr_Fetch(&err_type, &err_value, &err_tb);
    else
      PyErr_Clear();
  };
  long n_supplied = 0;
  auto next_job = [&](BatchJob &out) -> int {
    nb::gil_scoped_acquire locked;
    try {
      nb::object spec = supply();
      if (spec.is_none()) return 0;
      out = make_job(nb::cast<nb::dict>(spec));
      if (!owners.insert(out.pd).second || !owners.insert(out.cd).second)
        throw nb::value_error("two jobs of a batch share a plant or a controller; give each job its own");
      keep[n_supplied++] = spec;
      return 1;
    } catch (nb::python_error &e) {
      e.restore();
    } catch (nb::builtin_exception &e) {
      PyErr_SetString(e.type() == nb::exception_type::type_error ? PyExc_TypeError : PyExc_ValueError, e.what());
    } catch (std::bad_cast &e) {
      PyErr_SetString(PyExc_TypeError, "a batch job's field has the wrong type");
    } catch (std::exception &e) {
      PyErr_SetString(PyExc_RuntimeError, e.what());
    }
    hold_error();
    return -1;
  };
  auto report = [&](const BatchDone &done) {
    nb::gil_scoped_acquire locked;
    bool go = true;
    for (const auto &[i, job] : done) {
      owners.erase(job->pd);  // a finished job's data may be freed, and its address reused
      owners.erase(job->cd);
      if (job->result.status != INTERRUPTED) {
        try {
          on_done(i, outcome(*job));
        } catch (nb::python_error &e) {
          e.restore();
          hold_error();
          go = false;
        }
      }
      keep.erase(i);  // its arrays are the caller's now (or garbage)
    }
    if (go && PyErr_CheckSignals() != 0) {  // Ctrl-C, or SIGTERM's handler raising
      hold_error();
      go = false;
    }
    return go && err_type == nullptr;
  };
  if (threads < 1) throw nb::value_error("threads must be >= 1");
  try {
    nb::gil_scoped_release unlocked;
    run_batch_jobs(jobs, threads, next_job, report);
  } catch (const BatchThreadError &e) {  // no job was supplied: nothing else to report
    if (err_type) {
      Py_XDECREF(err_type);
      Py_XDECREF(err_value);
      Py_XDECREF(err_tb);
    }
    PyErr_SetString(PyExc_RuntimeError, (std::string("softtip batch: ") + e.what()).c_str());
    throw nb::python_error();
  }
  if (err_type) {
    PyErr_Restore(err_type, err_value, err_tb);
    throw nb::python_error();
  }
}

}  // namespace

void expose_batch(nb::module_ &m) {
  m.def("run_batch", &run_batch, "supply"_a, "threads"_a, "on_done"_a,
        "Run many rollouts with compiled controllers on C++ threads, the GIL released (softtip_pin/sim/batch.py).");
}

}  // namespace softtip::python
