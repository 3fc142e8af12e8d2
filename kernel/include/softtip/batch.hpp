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
        {&Log::rate_used, &ControllerLog::rate_used}, {&Log::posture_moment, &ControllerLog::posture_moment}};
    for (const auto &c : cols)
      if (double *column = L.*c.first) column[row] = g.*c.second;
    if (L.beta)
      for (long k = 0; k < L.n_beta; ++k) L.beta[row * L.n_beta + k] = cd.net.beta[k];
  };
  TickFn tick = [&stop](long) { return !stop.load(std::memory_order_relaxed); };
  const auto t0 = std::chrono::steady_clock::now();
  try {
    j.result = run_loop(*j.pm, *j.pd, j.cfg, j.q0, j.v0, L, j.sm, j.sd, control, log_control, tick, {});
  } catch (const std::exception &e) {
    j.error = e.what();
    j.result.status = -1;
  }
  j.loop_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// Runs `jobs` on `threads` threads (jobs taken in order, each by the first free thread). The calling
// thread runs none: it waits, and calls `poll(finished)` every `poll_ms` milliseconds and whenever jobs
// finish, with the indices finished since its last call (in the order they finished). `poll` returning
// false stops the batch: the running jobs end INTERRUPTED, the jobs not started are not run (their
// result.status stays -2), and `poll` is called once more with the jobs that finished meanwhile.
template <class Poll>
void run_batch_jobs(std::vector<BatchJob> &jobs, int threads, Poll &&poll, int poll_ms = 20) {
  const long n = static_cast<long>(jobs.size());
  for (BatchJob &j : jobs) j.result.status = -2;  // not run
  std::atomic<long> next{0};
  std::atomic<bool> stop{false};
  std::mutex mu;
  std::condition_variable cv;
  std::deque<long> finished;
  long running = 0;
  auto worker = [&]() {
    while (!stop.load(std::memory_order_relaxed)) {
      const long i = next.fetch_add(1);
      if (i >= n) break;
      run_batch_job(jobs[i], stop);
      {
        std::lock_guard<std::mutex> lock(mu);
        finished.push_back(i);
      }
      cv.notify_one();
    }
    {
      std::lock_guard<std::mutex> lock(mu);
      --running;
    }
    cv.notify_one();
  };
  const int n_threads = static_cast<int>(std::max(1L, std::min<long>(threads, n)));
  std::vector<std::thread> pool;
  running = n_threads;
  pool.reserve(n_threads);
  for (int t = 0; t < n_threads; ++t) pool.emplace_back(worker);
  std::vector<long> batch;
  bool go = true;
  for (;;) {
    bool all_done;
    {
      std::unique_lock<std::mutex> lock(mu);
      cv.wait_for(lock, std::chrono::milliseconds(poll_ms), [&] { return !finished.empty() || running == 0; });
      batch.assign(finished.begin(), finished.end());
      finished.clear();
      all_done = running == 0;
    }
    if (go) {
      go = poll(batch);
      if (!go) stop.store(true);
    } else if (!batch.empty()) {
      poll(batch);  // after a stop: report what finished meanwhile
    }
    if (all_done) break;
  }
  for (std::thread &t : pool) t.join();
  std::lock_guard<std::mutex> lock(mu);
  if (!finished.empty()) {
    batch.assign(finished.begin(), finished.end());
    poll(batch);
  }
}

}  // namespace softtip
