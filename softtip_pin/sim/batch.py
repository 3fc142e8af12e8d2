"""Many rollouts in this process, on C++ threads: :func:`simulate_batch`.

Each run is the arguments of one :func:`~softtip_pin.simulate` call with a built-in controller (those
the kernel runs compiled: damping, oracle, nominal, mifrenn, adaptive). The runs go to the kernel's
``run_batch`` (``kernel/src/batch.cpp``): a pool of C++ threads, the GIL released, each run with its own
``pinocchio::Data``, contact state, controller state, sensor and log arrays. There is no worker process
to start and nothing to pickle; this thread keeps the GIL only to turn finished runs into
:class:`~softtip_pin.Rollout` objects while the others are still running.

Each rollout has the bits of the same :func:`~softtip_pin.simulate` call run alone (tests/test_batch.py):
the loop, its inputs and its order of operations are the same; only the thread differs. A run that
fails (diverged, non-finite, through the surface, a bad torque) is run again alone by
:func:`~softtip_pin.simulate` (the same bits, so the same failure) for its message and its partial
rollout: failures are rare, and their messages stay in one place. A Python controller cannot run on
a thread without the GIL: :func:`~softtip_pin.studies.sweep.run_jobs` keeps its process pool (and Dask)
for those.

The runs are prepared one by one (their log arrays allocated) while the threads run the previous ones:
at most two a thread are prepared and not yet handed back (waiting, running or finished; the finished
are handed back before more are prepared, even when preparing is slower than running), so a batch's
memory is that of the rollouts kept (none with ``keep=False``, as a sweep runs it), not of the whole
batch (before round 4 a generator of short runs was prepared whole before any was handed back: 174 →
557 MB after 1090 runs).

What a caller asks for is capped or estimated up front (docs/reliability.md, round 4): ``threads`` at
:func:`~softtip_pin.sim.resources.thread_cap` (refused above it, in one line); each run's log checked
against the memory budget as :func:`~softtip_pin.simulate` checks it; with ``keep=True`` the rollouts kept
together: a sized input (a list) is estimated whole before anything runs, a generator is refused at the
first run that would pass the budget, the rollouts finished until then on the error's ``rollouts``.

Ctrl-C or SIGTERM stops a batch within about 20 ms: the runs in progress are dropped, those finished
have been handed to ``on_result``, and the interruption is raised.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np

from .._validate import as_vector, check_range
from ..exceptions import ParameterError, SimulationError, SofttipError
from ..physics.events import SUBSTEP_TOL
from ..physics.integrators import INTEGRATORS
from ..physics.plant import Plant
from ..physics.sensors import SensorState, WristSensor
from .rollout import Rollout

__all__ = ["BatchRun", "simulate_batch", "batch_supported"]

@dataclass
class BatchRun:
    """One rollout of a batch: the arguments of :func:`~softtip_pin.simulate` (``backend`` is the kernel)."""

    arm: object
    tip: object
    surface: object
    controller: object
    q0: object
    v0: object = None
    duration: float = 1.0
    dt: float = 1e-3
    integrator: str = "heun"
    meta: dict | None = None
    plant: Plant | None = None
    control_period: float | None = None
    sensor: WristSensor | None = None
    substep_tol: float = SUBSTEP_TOL
    log_every: int = 1
    extra: dict = field(default_factory=dict)  # anything the caller wants back with the rollout

    def simulate_alone(self, raise_on_error: bool = False) -> Rollout:
        """The same rollout through :func:`~softtip_pin.simulate` (the reference the batch matches)."""
        from .simulate import simulate

        return simulate(self.arm, self.tip, self.surface, self.controller, self.q0, self.v0, self.duration, self.dt,
                        integrator=self.integrator, raise_on_error=raise_on_error, meta=self.meta, plant=self.plant,
                        control_period=self.control_period, sensor=self.sensor, substep_tol=self.substep_tol,
                        backend="kernel", log_every=self.log_every)


def batch_supported(controller, arm) -> str:
    """Why ``controller`` on ``arm`` cannot run in a batch ("" when it can)."""
    from . import kernel

    if not kernel.available():
        return kernel.unavailable_reason()
    why = kernel.unsupported_reason(arm)
    if why:
        return why
    if kernel._kind(controller) is None:
        return (f"the controller {type(controller).__name__} is Python code (a batch runs the built-in controllers "
                "compiled; run_jobs' process pool runs Python ones)")
    return ""


class _Prepared:
    """A run turned into the kernel's job: its log arrays, compiled controller and what the rollout needs."""

    def __init__(self, run: BatchRun) -> None:
        from . import kernel

        arm = run.arm
        self.run = run
        self.duration = check_range("duration", run.duration, 0.0, 1e5, low_open=True, unit="s")
        dt = self.dt = check_range("dt", run.dt, 0.0, 0.05, low_open=True, unit="s")
        if run.integrator not in INTEGRATORS:
            raise ParameterError("integrator", run.integrator, f"one of {tuple(INTEGRATORS)}")
        if not run.substep_tol > 0.0:
            raise ParameterError("substep_tol", run.substep_tol, "a tolerance > 0 [rad/s] (math.inf: no pieces)")
        if run.control_period is None:
            every = 1
        else:
            cp = check_range("control_period", run.control_period, dt, 1.0, unit="s")
            every = int(round(cp / dt))
            if abs(every * dt - cp) > 1e-9 * cp:
                raise ParameterError("control_period", cp, f"a whole multiple of dt = {dt:g} s")
        le = run.log_every
        if isinstance(le, bool) or not isinstance(le, (int, np.integer)) or not 1 <= le <= 10**9:
            raise ParameterError("log_every", le, "an integer >= 1")
        why = batch_supported(run.controller, arm)
        if why:
            raise ParameterError("controller", type(run.controller).__name__, f"a built-in controller ({why})")
        from .simulate import _check_memory

        _check_memory(arm, run.controller, self.duration, dt, int(le), "kernel", run.sensor)  # simulate()'s check
        q = as_vector("q0", run.q0, arm.nq)
        v = np.zeros(arm.nv) if run.v0 is None else as_vector("v0", run.v0, arm.nv)
        plant = self.plant = run.plant or Plant(arm, run.tip, run.surface)
        sensor = self.sensor = run.sensor if run.sensor is not None else WristSensor(rate=min(1000.0, 1.0 / dt))
        ss = SensorState(sensor, dt)
        # from here on, what simulate_kernel does before its k.run (softtip_pin/sim/kernel.py)
        kp = kernel.kernel_plant(plant)
        n_steps = int(round(self.duration / dt))
        rows = -(-(n_steps + 1) // int(le))
        nq, nv = arm.nq, arm.nv
        rec = {key: np.empty(rows) for key in ("t", "p", "theta_p", "f_n", "f_t", "f_t2", "f_c", "cone_ratio",
                                               "f_n_des", "f_t_des", "kinetic", "potential", "elastic")}
        rec.update(q=np.empty((rows, nq)), v=np.empty((rows, nv)), tau=np.empty((rows, nv)),
                   lam=np.empty((rows, 2)), wrench=np.empty((rows, 6)), o4=np.empty((rows, 3)),
                   o5=np.empty((rows, 3)), op=np.empty((rows, 3)), contact=np.empty(rows, bool),
                   slip=np.empty(rows, bool))
        n_samples = int(math.floor(self.duration / ss.period + 1e-9)) + 2 if sensor.noise > 0.0 else 0
        noise = ss.rng.standard_normal((n_samples, 6)) if n_samples else np.zeros((0, 6))
        ctrl = run.controller
        if hasattr(ctrl, "reset"):
            ctrl.reset(arm, q.copy(), v.copy())
        kc = kernel._compiled_controller(ctrl, plant, kp)
        if kc is None:
            raise ParameterError("controller", type(ctrl).__name__, "a built-in controller built for this run's plant")
        logs = dict(rec)
        internals: dict[str, np.ndarray] = {}
        for key in kernel._internal_keys(ctrl):
            internals[key] = logs[key] = np.empty(rows)
        self.n_rules = 0
        if kernel._kind(ctrl) == 3:
            self.n_rules = ctrl.network.n_rules * ctrl.network.n_outputs
            internals["beta"] = logs["beta"] = np.empty((rows, self.n_rules))
        self.rec, self.internals, self.kc, self.every, self.rows = rec, internals, kc, every, rows
        self.spec = {"plant": kp, "controller": kc, "q0": q, "v0": v, "dt": dt, "n_steps": n_steps, "every": every,
                     "log_every": int(le), "integrator": INTEGRATORS[run.integrator], "logs": logs,
                     "substep_tol": float(run.substep_tol), "sensor_period": float(ss.period),
                     "sensor_bias": np.ascontiguousarray(ss.bias, float),
                     "sensor_noise_std": np.ascontiguousarray(ss.noise_std, float), "sensor_alpha": float(ss.alpha),
                     "noise": noise}

    def finish(self, out: dict) -> Rollout:
        """The rollout of a finished job (as simulate_kernel builds it); a failed one is run again alone."""
        from . import kernel
        from .rollout_log import build_rollout

        run = self.run
        if out["status"] != 0:  # a failure: simulate() alone gives the same bits, and the message
            if out["status"] == -1:
                raise SimulationError(f"the kernel failed: {out['error']}", 0.0, None)
            return run.simulate_alone(raise_on_error=False)
        n_logged = int(out["n_logged"])
        kernel._sync_back(run.controller, self.kc, self.n_rules, self.internals, n_logged)
        internals = self.internals
        for key in ("F_cmd", "Lam_cmd", "I_n", "I_t"):  # signals the Python path logs only once they occur
            arr = internals.get(key)
            if arr is None:
                continue
            if n_logged and arr.ndim == 1 and not math.isnan(arr[n_logged - 1]):
                continue
            if np.isnan(arr[:n_logged]).all():
                del internals[key]
        r = build_rollout(self.rec, internals, n_logged, True, "ok", run.arm, self.plant.tip, self.plant.surface,
                          self.dt, run.integrator, run.meta, run.controller, self.every, self.sensor)
        loop = float(out["loop_seconds"])
        r.meta.update(backend="kernel", controller_compiled=True, extra_pieces=int(out["extra_pieces"]),
                      wall_time=loop, loop_time=loop, real_time_factor=self.duration / max(loop, 1e-12),
                      batch=True)
        return r


def simulate_batch(runs: Iterable[BatchRun], *, threads: int | None = None,
                   on_result: Callable[[int, Rollout], None] | None = None, keep: bool = True) -> list[Rollout] | None:
    """Run every :class:`BatchRun` on ``threads`` C++ threads (default: all cores); return the rollouts in order.

    Args:
        runs: The rollouts (any iterable: each is prepared, in this thread, while the previous ones run);
            each its own controller object and plant (none shared between two runs).
        threads: Threads (default: the cores, within the cap); above
            :func:`~softtip_pin.sim.resources.thread_cap` (8 a core, at least 64, and what the memory left
            holds) a :class:`~softtip_pin.exceptions.ParameterError`. A thread that cannot start anyway is a
            :class:`~softtip_pin.exceptions.SofttipError`.
        on_result: Called as ``on_result(i, rollout)`` in this thread as each run finishes (in the order they
            finish): a sweep writes each result as it arrives.
        keep: False: return None and keep no rollout (each goes to ``on_result`` only): a long batch's memory
            is then a few rollouts' whatever its length.

    Each item of ``runs`` must be a :class:`BatchRun` (else a ParameterError naming its index). Memory is
    checked up front: each run's log as :func:`~softtip_pin.simulate` checks it; with ``keep=True`` a list's
    kept rollouts together before anything runs, a generator's as they come (at the first run that would
    pass the budget no more runs are pulled, those in flight finish, and the ParameterError carries the
    rollouts finished on ``.rollouts``).

    A run that fails returns its partial rollout with ``success=False`` (as ``simulate(...,
    raise_on_error=False)``). Ctrl-C/SIGTERM: the runs finished have been given to ``on_result``, then the
    interruption is raised (``KeyboardInterrupt``, or the SIGTERM handler's exception).

    Example::

        runs = [scenario_run(PAPER.with_(**{"gains.kv": kv}), "mifrenn") for kv in (0.1, 0.3, 1.0, 3.0)]
        rollouts = simulate_batch(runs)

    """
    from . import kernel
    from .resources import check_threads, thread_cap
    from .rollout_log import rollout_budget

    if not kernel.available():
        raise ParameterError("backend", "kernel", f"'python' here: {kernel.unavailable_reason()}")
    threads = check_threads("threads", threads) if threads is not None else min(os.cpu_count() or 1, thread_cap()[0])
    if not isinstance(keep, (bool, np.bool_)):
        raise ParameterError("keep", keep, "True or False")
    budget = rollout_budget()
    if hasattr(runs, "__len__") and hasattr(runs, "__getitem__"):  # a sized input: checked whole first
        runs = list(runs)
        total = 0.0
        owners: set[int] = set()
        for i, run in enumerate(runs):
            run = _checked_run(i, run)
            for obj, what in ((run.controller, "controller"), (run.plant, "plant")):
                if obj is not None and id(obj) in owners:  # all alive in the list: an id is one object
                    raise ParameterError(what, type(obj).__name__, f"one {what} object per run (runs[{i}] shares "
                                         "one with an earlier run; a batch runs them at once)")
                owners.add(id(obj))
            total += _kept_memory(run) if keep else 0.0
        if total > budget:
            raise ParameterError("runs", f"{len(runs)} runs",
                                 f"a batch whose kept rollouts fit in memory: about {total / 1e9:.3g} GB kept, over "
                                 f"the {budget / 1e9:.2g} GB budget; pass keep=False with on_result (each rollout "
                                 "handed over as it finishes), or fewer runs, a larger log_every or shorter runs")
    source = iter(runs)
    seen: set[int] = set()
    pending: dict[int, _Prepared] = {}
    out: list = []
    kept = [0.0]
    over: list[_OverBudget] = []
    end = object()

    def supply():
        run = next(source, end)
        if run is end:
            return None
        run = _checked_run(len(out), run)
        if keep:
            need = _kept_memory(run)
            if kept[0] + need > budget:  # no more runs: those in flight finish, then the refusal (below)
                over.append(_OverBudget(len(out), kept[0], need, budget))
                return None
            kept[0] += need
        for obj, what in ((run.controller, "controller"), (run.plant, "plant")):
            if obj is None:
                continue
            if id(obj) in seen:
                raise ParameterError(what, type(obj).__name__, f"one {what} object per run (a batch runs them at once)")
            seen.add(id(obj))
        prep = _Prepared(run)
        pending[len(out)] = prep
        out.append(None)
        return prep.spec

    def done(i: int, res: dict) -> None:
        prep = pending.pop(i)
        seen.difference_update((id(prep.run.controller), id(prep.run.plant)))  # ids of the runs in flight only
        r = prep.finish(res)
        if keep:
            out[i] = r
        if on_result is not None:
            on_result(i, r)

    try:
        kernel._load().run_batch(supply, threads, done)
    except RuntimeError as e:
        if str(e).startswith("softtip batch:"):
            raise SofttipError(f"{str(e)[len('softtip batch: '):]}; ask for fewer threads (threads=N)") from None
        raise
    if over:
        e = over[0]
        err = ParameterError(f"runs[{e.index}]", "one run more",
                             f"a batch whose kept rollouts fit in memory: the {e.index} before it keep about "
                             f"{e.kept / 1e9:.3g} GB and it adds {e.need / 1e9:.3g} GB, over the "
                             f"{e.budget / 1e9:.2g} GB budget; pass keep=False with on_result, or split the batch "
                             "(the rollouts finished are on this error's .rollouts)")
        err.rollouts = out  # the rollouts of the runs before it, all finished
        raise err
    return out if keep else None


class _OverBudget(Exception):
    """A generator's next run would take the kept rollouts over the memory budget (simulate_batch turns it)."""

    def __init__(self, index: int, kept: float, need: float, budget: float) -> None:
        super().__init__(index)
        self.index, self.kept, self.need, self.budget = index, kept, need, budget


def _checked_run(i: int, run) -> BatchRun:
    """``run`` when it is a :class:`BatchRun` (else a ParameterError naming its index: None was taken for the end)."""
    if not isinstance(run, BatchRun):
        raise ParameterError(f"runs[{i}]", run if run is None or isinstance(run, (int, float, str)) else
                             type(run).__name__, "a BatchRun (every item of runs)")
    return run


def _kept_memory(run: BatchRun) -> float:
    """[bytes] The rollout ``run`` keeps (its logged samples: simulate's estimate), checked as _Prepared checks it."""
    from .rollout_log import rollout_memory
    from .simulate import _logged_width

    arm = run.arm
    dt = check_range("dt", run.dt, 0.0, 0.05, low_open=True, unit="s")
    duration = check_range("duration", run.duration, 0.0, 1e5, low_open=True, unit="s")
    le = run.log_every
    if isinstance(le, bool) or not isinstance(le, (int, np.integer)) or not 1 <= le <= 10**9:
        raise ParameterError("log_every", le, "an integer >= 1")
    from .simulate import _check_memory

    _check_memory(arm, run.controller, duration, dt, int(le), "kernel", run.sensor)  # one run: simulate()'s check
    samples = int(round(duration / dt)) + 1
    return rollout_memory(-(-samples // int(le)), int(arm.nq), int(arm.nv), _logged_width(run.controller))
