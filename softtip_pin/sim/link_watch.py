"""The links against the surface over a run (docs/scene.md): recorded after it, or watched to stop it.

* :func:`rollout_link_contacts` checks a rollout's logged configurations at its control instants (every
  control period the log kept) against the surface it ran on: the same on both backends, since it reads
  only the logged q, and nothing in the loop changes.
* :func:`simulate_watched` runs the loop in chunks (:func:`~softtip_pin.sim.simulate.start_loop`'s
  ``advance``), checks each chunk's control instants, and with ``stop=True`` ends the rollout at the first
  control instant where a link other than the tip touches: the rollout is the one a loop stopped there
  would have logged (the chunks give the same bits as one call, ``tests/test_live.py``), its message says why.
"""

from __future__ import annotations

import time

import numpy as np

from ..physics.link_contacts import LinkCheck, LinkContacts
from ..physics.surface import Surface
from .rollout import Rollout

__all__ = ["rollout_link_contacts", "control_rows", "simulate_watched", "CHUNK_PERIODS", "link_stop_message"]

CHUNK_PERIODS = 100
"""Control periods a chunk of :func:`simulate_watched` (100 ms at 1 kHz): at most this much is simulated
past the first contact and dropped."""


def control_rows(t: np.ndarray, dt: float, control_period: float) -> np.ndarray:
    """The indices of the logged samples at control instants (k a multiple of the control period in steps)."""
    every = max(1, int(round(control_period / dt)))
    k = np.rint(np.asarray(t, float) / dt).astype(np.int64)
    return np.flatnonzero(k % every == 0)


def rollout_link_contacts(r: Rollout, arm, surface=None, check: LinkCheck | None = None) -> list[dict]:
    """``[{"link", "t_first", "max_depth"}, ...]``: the links other than the tip that touched in the rollout.

    Checked at every logged control instant; ``surface`` defaults to the one the rollout ran on
    (``meta["surface"]``), ``check`` to a new :class:`~softtip_pin.physics.link_contacts.LinkCheck`.
    """
    if check is None:
        surface = surface if surface is not None else Surface.from_description(r.meta.get("surface", {}))
        check = LinkCheck(arm, surface)
    watch = LinkContacts(check)
    if len(r):
        dt = float(r.meta.get("dt", r.t[1] - r.t[0] if len(r) > 1 else 1e-3))
        rows = control_rows(r.t, dt, float(r.meta.get("control_period", dt)))
        watch.update_many(r.t[rows], r.q[rows])
    return watch.events()


def link_stop_message(t: float, links) -> str:
    """The rollout's message when it stopped at a link contact."""
    names = ", ".join(f"'{n}'" for n in links)
    return f"stopped at t = {t:.4f} s: link {names} touched the surface (--stop-on-link-contact)"


def simulate_watched(arm, plant, controller, q0, v0=None, duration: float = 1.0, dt: float = 1e-3, *,
                     integrator: str = "heun", control_period: float | None = None, sensor=None,
                     substep_tol: float | None = None, backend: str | None = None, log_every: int = 1,
                     meta: dict | None = None, progress=None, raise_on_error: bool = True, stop: bool = True,
                     check: LinkCheck | None = None, chunk_periods: int = CHUNK_PERIODS) -> Rollout:
    """:func:`~softtip_pin.simulate` in chunks, its links checked at each control instant as it goes.

    The arguments are ``simulate``'s. ``stop``: end the rollout at the first control instant where a link
    touches (``success`` False, the message :func:`link_stop_message`); otherwise run to the end. The events
    are in ``meta["link_contacts"]`` either way. Failures raise (or return) as ``simulate``'s do.
    """
    from ..exceptions import SimulationError, SimulationInterrupted
    from ..physics.events import SUBSTEP_TOL
    from .messages import final_progress
    from .rollout_log import build_rollout, thinned
    from .simulate import start_loop

    check = check if check is not None else LinkCheck(arm, plant.surface)
    loop = start_loop(arm, plant, controller, q0, v0, dt, integrator=integrator, control_period=control_period,
                      sensor=sensor, substep_tol=SUBSTEP_TOL if substep_tol is None else substep_tol,
                      backend=backend, log_every=1)
    every, dt = loop.every, loop.dt
    kernel = type(loop).__name__ == "KernelLoop"
    n_steps = int(round(duration / dt))
    chunk = max(1, int(chunk_periods)) * every
    watch = LinkContacts(check)
    recs, ints, kept = [], [], 0
    status, message, k, stopped = "ok", "ok", 0, None
    wall = time.perf_counter()
    while k < n_steps:
        n = min(chunk, n_steps - k)
        final = k + n == n_steps
        ch = loop.advance(n, final=final)
        m = ch.n_logged
        rec = {key: np.array(val[:m]) for key, val in ch.rec.items()}
        internals = {key: np.array(val[:m]) for key, val in ch.internals.items()}
        rows = control_rows(rec["t"], dt, every * dt)
        D = check.depths_many(rec["q"][rows])
        hit = np.flatnonzero((D >= 0.0).any(axis=1))
        if stop and len(hit):
            first = int(rows[hit[0]])
            sel = rows[: hit[0] + 1]
            watch.update_depths(rec["t"][sel], D[: hit[0] + 1])
            m = first + 1
            rec = {key: val[:m] for key, val in rec.items()}
            internals = {key: val[:m] for key, val in internals.items()}
            touching = [n_ for n_, d in zip(check.link_names, D[hit[0]], strict=True) if d >= 0.0]
            stopped = (float(rec["t"][first]), touching)
        else:
            watch.update_depths(rec["t"][rows], D)
        recs.append(rec)
        ints.append(internals)
        kept += m
        if progress is not None:
            progress(min(1.0, (k + n) / n_steps))
        if stopped is not None:
            status, message = "stopped", link_stop_message(*stopped)
            break
        if not ch.ok:
            status, message = ch.status, ch.message
            break
        k += n
    if kernel:
        loop.sync_controller()
    rec = {key: np.concatenate([r_[key] for r_ in recs]) for key in recs[0]} if recs else {}
    keys = list(dict.fromkeys(key for i in ints for key in i))
    internals = {}
    for key in keys:
        parts = []
        for r_, i in zip(recs, ints, strict=True):
            if key in i:
                parts.append(i[key])
            else:
                shape = next(i2[key].shape[1:] for i2 in ints if key in i2)
                parts.append(np.full((len(r_["t"]),) + shape, np.nan))
        internals[key] = np.concatenate(parts)
    for key in ("F_cmd", "Lam_cmd", "I_n", "I_t"):  # signals the Python path logs only once they occur
        if key in internals and np.isnan(internals[key]).all():
            del internals[key]
    args = (arm, plant.tip, plant.surface, dt, integrator, meta, controller, every, loop.sensor)
    ok = status == "ok"
    out = build_rollout(rec, internals, kept, ok, message, *args)
    out.meta["backend"] = "kernel" if kernel else "python"
    out.meta["controller_compiled"] = bool(getattr(loop, "compiled", False))
    out.meta["extra_pieces"] = int(loop.state.extra_pieces if kernel else loop.extra_pieces)
    out.meta["wall_time"] = time.perf_counter() - wall
    out.meta["real_time_factor"] = out.duration / max(out.meta["wall_time"], 1e-12)
    out.meta["link_contacts"] = watch.events()
    out.meta["link_check"] = "watched" + (", stop at the first" if stop else "")
    if log_every > 1:
        out = thinned(out, int(log_every))
    if ok:
        final_progress(progress, out, duration)
    if status == "interrupted":
        raise SimulationInterrupted(f"interrupted by the user at t = {out.duration:.3f} s", out.duration, out)
    if status not in ("ok", "stopped") and raise_on_error:
        raise SimulationError(message, float(out.t[-1]) if len(out) else 0.0, out)
    return out


def run_scenario_watched(scenario, controller="mifrenn", *, arm=None, progress=None, raise_on_error: bool = False,
                         integrator: str = "heun", backend: str | None = None, log_every: int = 1, stop: bool = True,
                         **controller_kw) -> Rollout:
    """:func:`~softtip_pin.sim.scenario.run_scenario` through :func:`simulate_watched` (``stop``: at the first)."""
    from .scenario import scenario_run

    run = scenario_run(scenario, controller, arm=arm, integrator=integrator, log_every=log_every, **controller_kw)
    return simulate_watched(run.arm, run.plant, run.controller, run.q0, run.v0, run.duration, run.dt,
                            integrator=run.integrator, control_period=run.control_period, sensor=run.sensor,
                            substep_tol=run.substep_tol, backend=backend, log_every=run.log_every, meta=run.meta,
                            progress=progress, raise_on_error=raise_on_error, stop=stop)
