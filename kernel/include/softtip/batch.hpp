// Many closed-loop rollouts at once (softtip_pin/sim/batch.py `simulate_batch`): each job is one
// run_loop (loop.hpp) with a compiled controller, run on a pool of C++ threads. A job owns everything it
// writes: its plant's data (pinocchio::Data and the contact state), its controller's data, its log
// arrays, its sensor; the models are only read. So a job's bits are those of the same rollout run alone.
#pragma once
#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <deque>
#include <exception>
#include <mutex>
#include <stdexcept>
#include <system_error>
#include <utility>
#include <string>
#include <thread>
#include <vector>

#include "softtip/loop.hpp"

namespace softtip {

struct BatchJob {
  const PlantModel *pm = nullptr;
  PlantData *pd = nullptr;
  const ControllerModel *cm = nullptr;
  ControllerData *cd = nullptr;
  LoopConfig cfg;
  VecX q0, v0;
  Log log;
  WristSensorModel sm;
  WristSensorData sd;
  // out
  Result result;
  VecX bad_tau;              // the torque a BAD_TAU status names
  double loop_seconds = 0.0;
  std::string error;         // a C++ exception in the job (then result.status is -1)
};

// One job's rollout, on the calling thread; `stop` turns into the INTERRUPTED status within TICK_EVERY steps.
inline void run_batch_job(BatchJob &j, const std::atomic<bool> &stop) {
  const ControllerModel &cm = *j.cm;
  ControllerData &cd = *j.cd;
  VecX &bad_tau = j.bad_tau;
  ControlFn control = [&cm, &cd, &bad_tau](long, double t, const VecX &q, const VecX &v, const Sensors &s, VecX &tau,
                                           double &fn, double &ft) {
    softtip::control(cm, cd, t, q, v, s, tau);
    fn = cd.targets[0];
    ft = cd.targets[1];
    if (!std::isfinite(dot_nv(tau, tau))) {
      bad_tau = tau;
      return 1;
    }
    return 0;
  };
  Log &L = j.log;
  LogControlFn log_control = [&cd, &L](long row) {
    // the columns of softtip/loop.hpp's Log the compiled controllers fill (simulate.cpp's INTERNALS)
    const ControllerLog &g = cd.log;
    const std::pair<double *Log::*, double ControllerLog::*> cols[] = {
        {&Log::e_n, &ControllerLog::e_n},         {&Log::e_t, &ControllerLog::e_t},
        {&Log::f_n_meas, &ControllerLog::f_n_meas}, {&Log::f_t_meas, &ControllerLog::f_t_meas},
        {&Log::F_cmd, &ControllerLog::F_cmd},     {&Log::Lam_cmd, &ControllerLog::Lam_cmd},
        {&Log::I_n, &ControllerLog::I_n},         {&Log::I_t, &ControllerLog::I_t},
        {&Log::psi_hat, &ControllerLog::psi_hat}, {&Log::d_hat, &ControllerLog::d_hat},
        {&Log::rolling_residual, &ControllerLog::rolling_residual},
        {&Log::rate_used, &ControllerLog::rate_used}, {&Log::posture_moment, &ControllerLog::posture_moment},
        {&Log::learned_travel, &ControllerLog::learned_travel}, {&Log::rejected_travel, &ControllerLog::rejected_travel},
        {&Log::slide_friction, &ControllerLog::slide_friction}};
    for (const auto &c : cols)
      if (double *column = L.*c.first) column[row] = g.*c.second;
    if (L.beta)
      for (long k = 0; k < L.n_beta; ++k) L.beta[row * L.n_beta + k] = cd.net.beta[k];
  };
  TickFn tick = [&stop](long) { return !stop.load(std::memory_order_relaxed); };
  const auto t0 = std::chrono::steady_clock::now();
  try {
    LoopState st(j.q0, j.v0);  // a fresh loop, run whole in one call (cfg.final_sample: simulate's last row)
    st.sensor = j.sd;
    j.result = run_loop(*j.pm, *j.pd, j.cfg, st, L, j.sm, control, log_control, tick, {});
  } catch (const std::exception &e) {
    j.error = e.what();
    j.result.status = -1;
  }
  j.loop_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// Runs the jobs `supply` gives on `threads` threads, each job taken by the first free thread. The calling
// thread runs none: it keeps up to `threads` jobs waiting (`supply(job)` fills one and returns 1, returns
// 0 when there are no more, -1 on an error, which stops the batch), and calls `poll(finished)` every
// `poll_ms` milliseconds and whenever jobs finish, with the jobs finished since its last call (their index
// in the order supplied, and the job), in the order they finished. So a job is prepared while the others
// run. At most 2 × `threads` jobs are supplied and not yet polled (waiting, running or finished): when
// preparing a job is slower than running one, the finished ones are still reported as they finish, and a
// batch's memory stays that of a few jobs whatever its length (each job polled is dropped from `jobs`
// once those before it are too: `jobs` holds the window in flight, not the whole batch).
// `poll` returning false stops the batch: the running jobs end INTERRUPTED, those waiting are not run
// (status -2), and `poll` is called once more with the jobs that finished meanwhile. A std::deque, grown
// and shrunk at its ends under the lock: the jobs running stay in place.
// A thread that cannot be started (std::system_error: no memory for its stack, a process limit) stops
// the batch before any job is supplied: the threads started are joined and BatchThreadError is thrown
// (never std::terminate, which a std::thread destroyed unjoined calls).
struct BatchThreadError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

using BatchDone = std::vector<std::pair<long, BatchJob *>>;

template <class Supply, class Poll>
void run_batch_jobs(std::deque<BatchJob> &jobs, int threads, Supply &&supply, Poll &&poll, int poll_ms = 20) {
  jobs.clear();
  std::atomic<bool> stop{false};
  std::mutex mu;
  std::condition_variable work_cv, done_cv;
  std::deque<long> waiting, finished;
  std::deque<char> polled;  // for each job in `jobs`: polled already (dropped when those before it are too)
  long base = 0;            // the index of jobs.front() in the order supplied
  long in_flight = 0;       // supplied and not yet polled (the caller's only)
  bool supplied_all = false;
  const int n_threads = std::max(1, threads);
  const long max_in_flight = 2L * n_threads;
  long running = 0;
  auto worker = [&]() {
    for (;;) {
      long i;
      BatchJob *job;
      {
        std::unique_lock<std::mutex> lock(mu);
        work_cv.wait(lock, [&] { return stop.load() || !waiting.empty() || supplied_all; });
        if (stop.load() || waiting.empty()) break;
        i = waiting.front();
        waiting.pop_front();
        job = &jobs[i - base];  // under the lock: the caller appends to and drops from the deque
      }
      done_cv.notify_one();  // one fewer waiting: the caller may supply another
      run_batch_job(*job, stop);
      {
        std::lock_guard<std::mutex> lock(mu);
        finished.push_back(i);
      }
      done_cv.notify_one();
    }
    {
      std::lock_guard<std::mutex> lock(mu);
      --running;
    }
    done_cv.notify_one();
  };
  std::vector<std::thread> pool;
  pool.reserve(n_threads);
  std::string thread_error;
  for (int t = 0; t < n_threads; ++t) {
    try {
      {
        std::lock_guard<std::mutex> lock(mu);
        ++running;
      }
      pool.emplace_back(worker);
    } catch (const std::system_error &e) {
      std::lock_guard<std::mutex> lock(mu);
      --running;
      thread_error = "cannot start thread " + std::to_string(t + 1) + " of " + std::to_string(n_threads) + " (" +
                     e.what() + ")";
      break;
    }
  }
  if (!thread_error.empty()) {
    {
      std::lock_guard<std::mutex> lock(mu);
      stop.store(true);
      supplied_all = true;
    }
    work_cv.notify_all();
    for (std::thread &t : pool) t.join();
    throw BatchThreadError(thread_error);
  }
  BatchDone batch;
  bool go = true;
  for (;;) {
    // keep `threads` jobs waiting; supply() runs while the workers run (jobs grows only here)
    while (go && !supplied_all && in_flight < max_in_flight) {
      long n_waiting;
      bool any_finished;
      {
        std::lock_guard<std::mutex> lock(mu);
        n_waiting = static_cast<long>(waiting.size());
        any_finished = !finished.empty();
      }
      if (n_waiting >= n_threads || any_finished) break;  // report the finished before preparing more
      BatchJob next;
      int got = 0;
      try {
        got = supply(next);  // 1: a job; 0: no more; -1: an error (stop)
      } catch (...) {
        got = -1;
      }
      std::lock_guard<std::mutex> lock(mu);
      if (got == 1) {
        next.result.status = -2;  // not run (yet)
        jobs.push_back(std::move(next));
        polled.push_back(0);
        waiting.push_back(base + static_cast<long>(jobs.size()) - 1);
        ++in_flight;
      } else {
        supplied_all = true;
        if (got < 0) {
          go = false;
          stop.store(true);
        }
      }
      work_cv.notify_all();
    }
    bool all_done;
    batch.clear();
    {
      std::unique_lock<std::mutex> lock(mu);
      done_cv.wait_for(lock, std::chrono::milliseconds(poll_ms), [&] {
        return !finished.empty() || running == 0 ||
               (!supplied_all && in_flight < max_in_flight && static_cast<long>(waiting.size()) < n_threads);
      });
      for (long i : finished) batch.emplace_back(i, &jobs[i - base]);
      finished.clear();
      all_done = running == 0;
    }
    if (go) {
      go = poll(batch);
      if (!go) {
        std::lock_guard<std::mutex> lock(mu);
        stop.store(true);
        supplied_all = true;
        work_cv.notify_all();
      }
    } else if (!batch.empty()) {
      poll(batch);  // after a stop: report what finished meanwhile
    }
    {
      std::lock_guard<std::mutex> lock(mu);  // drop the polled jobs at the front (none is running)
      in_flight -= static_cast<long>(batch.size());
      for (const auto &d : batch) polled[d.first - base] = 1;
      while (!polled.empty() && polled.front()) {
        polled.pop_front();
        jobs.pop_front();
        ++base;
      }
    }
    if (all_done) break;
  }
  for (std::thread &t : pool) t.join();
}

}  // namespace softtip
