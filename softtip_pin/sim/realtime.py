r"""Real time: a thread that steps a :class:`~softtip_pin.sim.live.LiveSession` against the wall clock.

At each wake-up the thread advances the loop to the simulated time the wall clock asks for,
:math:`t^* = t_a + s\,(w - w_a)` (speed *s*, an anchor :math:`(w_a, t_a)` reset on a pause, a change
of speed and a reset), a whole number of steps, then sleeps until the state *k* steps on is due, *k* the
fewest steps that span :data:`TICK` of wall time (1 at real time with 1 ms steps; 10 at 10×). The
wake-ups keep to that schedule: a late one does not delay the next. A session that cannot keep up (a
slow robot at a high speed) gives up the missed time after :data:`MAX_BEHIND` and says so in its
real-time factor; it never queues work.

**Lag** (the benchmark's measure, ``benchmarks/live_jitter.py``): the state after step *j* of a chunk
stands for the wall time :math:`w(t_j) = w_a + (t_j - t_a)/s`; it exists from the moment the chunk
ends, :math:`w_{end}`. The lag of that step is :math:`w_{end} - w(t_j)` (positive: late). Each step's
lag is kept for the last :data:`LAG_WINDOW` seconds; :meth:`RealTimeRunner.timing` gives its
percentiles.

The thread is a daemon: it ends with the process, whatever ends it.
"""

from __future__ import annotations

import collections
import math
import threading
import time

import numpy as np

__all__ = ["RealTimeRunner", "TICK", "MAX_BEHIND", "LAG_WINDOW"]

TICK = 1e-3
"""[s] the least wall time one wake-up of the pacing thread steps for (the chunk: at least one step)."""

MAX_BEHIND = 0.25
"""[s] of wall time the session may fall behind before it gives the time up (re-anchors)."""

LAG_WINDOW = 120.0
"""[s] of wall time whose step lags are kept."""

_CAPACITY = 1 << 18  # step lags kept (262 144: two minutes at 2 kHz of steps)


class RealTimeRunner:
    """Steps ``session`` at ``session.speed`` × real time in a daemon thread (module docstring).

    Args:
        session: A :class:`~softtip_pin.sim.live.LiveSession`.
        clock: The wall clock [s] (``time.perf_counter``).

    """

    def __init__(self, session, *, clock=time.perf_counter) -> None:
        self.session = session
        self.clock = clock
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lag = np.zeros(_CAPACITY)
        self._lag_wall = np.full(_CAPACITY, -np.inf)
        self._n_lag = 0  # lags written so far (the ring's head is _n_lag % _CAPACITY)
        self._lag_lock = threading.Lock()
        self._clock_log: collections.deque = collections.deque(maxlen=4096)  # (wall, t) after each chunk
        self.overruns = 0  # times the session fell more than MAX_BEHIND behind and gave the time up
        self.wakeups = 0
        self.failure: str | None = None

    # --- lifetime -----------------------------------------------------------------------------------
    def start(self) -> RealTimeRunner:
        """Start the thread (a daemon: it dies with the process)."""
        self._thread = threading.Thread(target=self._run, name="softtip-live-sim", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout: float = 5.0) -> None:
        """Ask the thread to stop and wait for it."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)

    @property
    def alive(self) -> bool:
        """True while the thread runs."""
        return self._thread is not None and self._thread.is_alive()

    # --- the loop -----------------------------------------------------------------------------------
    def _run(self) -> None:
        try:
            self._pace()
        except Exception as e:  # noqa: BLE001 - a bug ends the stepping, not the server: the page says why
            self.failure = f"internal error in the simulation thread ({type(e).__name__}: {e})"
            self.session.error = self.failure

    def _pace(self) -> None:
        s, clock = self.session, self.clock
        dt = s.dt
        wall_a, t_a, speed, epoch = clock(), s.t, s.speed, s.epoch
        while not self._stop.is_set():
            woke = clock()
            self.wakeups += 1
            if s.paused or s.error is not None:
                s.apply_pending()  # a resume or a reset arrives here
                wall_a, t_a, speed, epoch = clock(), s.t, s.speed, s.epoch
                self._clock_log.append((wall_a, t_a, False))
                self._stop.wait(0.01)
                continue
            if s.speed != speed or s.epoch != epoch:
                wall_a, t_a, speed, epoch = woke, s.t, s.speed, s.epoch
            behind = t_a + (woke - wall_a) * speed - s.t
            if behind > MAX_BEHIND * speed:  # cannot keep up: give the missed time up, say so
                self.overruns += 1
                t_a, wall_a = s.t, woke
                behind = 0.0
            n = int(math.floor(behind / dt + 1e-9))
            t0 = s.t
            s.step(n)  # applies the queued changes first (even when n == 0)
            end = clock()
            if s.epoch != epoch or s.speed != speed or s.paused:
                wall_a, t_a, speed, epoch = end, s.t, s.speed, s.epoch  # a reset, a new speed, a pause
            elif n > 0:
                self._record(end, end - (wall_a + (t0 + dt * np.arange(1, n + 1) - t_a) / speed))
                self._clock_log.append((end, s.t, True))
            # the next wake-up: when the state k steps on is due, k the fewest steps that make TICK of wall
            # time; on the schedule, not TICK after this wake-up (a late wake-up would push every later one
            # late: the lag would saw-tooth up to a step)
            k = max(1, math.ceil(TICK * speed / dt - 1e-9))
            due = wall_a + (s.t + k * dt - t_a) / speed
            wait = due - clock()
            if wait > 0:
                self._stop.wait(wait)

    def _record(self, wall: float, lags: np.ndarray) -> None:
        with self._lag_lock:
            n = len(lags)
            if n > _CAPACITY:
                lags = lags[-_CAPACITY:]
                n = _CAPACITY
            i = self._n_lag % _CAPACITY
            first = min(n, _CAPACITY - i)
            self._lag[i:i + first] = lags[:first]
            self._lag_wall[i:i + first] = wall
            if first < n:
                self._lag[:n - first] = lags[first:]
                self._lag_wall[:n - first] = wall
            self._n_lag += n

    # --- what it measured ---------------------------------------------------------------------------
    def lags(self, window: float = 10.0) -> np.ndarray:
        """[s] the lag of every step of the last ``window`` seconds of wall time (module docstring)."""
        now = self.clock()
        with self._lag_lock:
            keep = self._lag_wall >= now - min(window, LAG_WINDOW)
            return self._lag[keep].copy()

    def timing(self, window: float = 10.0) -> dict:
        """The step lags of the last ``window`` seconds: percentiles [ms], steps counted, overruns."""
        lags = self.lags(window)
        out = {"window_s": float(window), "steps": int(len(lags)), "overruns": self.overruns}
        if len(lags):
            p50, p99 = np.percentile(lags, [50, 99])
            out.update(lag_p50_ms=float(p50 * 1e3), lag_p99_ms=float(p99 * 1e3), lag_max_ms=float(lags.max() * 1e3))
        else:
            out.update(lag_p50_ms=None, lag_p99_ms=None, lag_max_ms=None)
        return out

    def realtime_factor(self, span: float = 1.0) -> float:
        """Simulated seconds per wall second over the last ``span`` seconds (0 while paused or stopped)."""
        log = list(self._clock_log)
        if len(log) < 2 or not log[-1][2] or self.clock() - log[-1][0] > 0.2:
            return 0.0
        w1, t1, _ = log[-1]
        w0, t0 = w1, t1
        for w, t, running in reversed(log):  # back to `span` ago, or to the last pause
            if not running:
                break
            w0, t0 = w, t
            if w1 - w >= span:
                break
        return (t1 - t0) / (w1 - w0) if w1 > w0 else 0.0
