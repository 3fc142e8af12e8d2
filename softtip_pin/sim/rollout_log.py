"""The log of one rollout: arrays allocated once, one row a sample, and the Rollout built from them.

The kernel's twin is ``Log`` and ``log_sample`` in ``kernel/include/softtip/loop.hpp``.
"""

from __future__ import annotations

import numpy as np

from ..exceptions import ParameterError
from ..physics.contact import signed_angle
from ..physics.events import cone_ratio
from ..physics.plant import SLIP
from .rollout import Rollout, init_fields

__all__ = ["RolloutLog", "build_rollout", "thinned", "MAX_ROLLOUT_MEMORY", "rollout_memory", "rollout_budget"]

SCALARS = ("t", "p", "theta_p", "f_n", "f_t", "f_t2", "f_c", "cone_ratio", "f_n_des", "f_t_des", "kinetic",
           "potential", "elastic")

MAX_ROLLOUT_MEMORY = 4 * 1024**3
"""Most memory a rollout may take [bytes] (also at most half of the memory available)."""


def rollout_budget() -> int:
    """The memory a rollout may take here [bytes]: min(:data:`MAX_ROLLOUT_MEMORY`, half the free memory)."""
    from ..robot.model import _available_memory

    return min(MAX_ROLLOUT_MEMORY, _available_memory() // 2)


def rollout_memory(rows: int, nq: int, nv: int, n_internal: int = 16, copies: float = 2.0) -> float:
    """Memory [bytes] of ``rows`` logged samples.

    The arrays of :class:`RolloutLog` (and the kernel's), the
    controller's ``n_internal`` logged signals, times ``copies`` (the rollout built from them, a thinned or
    saved copy).
    """
    per_row = 8 * (len(SCALARS) + nq + 2 * nv + 2 + 6 + 9 + n_internal) + 2
    return float(rows) * per_row * copies


class RolloutLog:
    """The logged arrays of a rollout of ``rows`` samples (``rec``) and the controller's signals (``internals``)."""

    def __init__(self, rows: int, nq: int, nv: int) -> None:
        self.rows = rows
        rec = {k: np.full(rows, np.nan) for k in SCALARS}
        rec.update(q=np.zeros((rows, nq)), v=np.zeros((rows, nv)), tau=np.zeros((rows, nv)), lam=np.zeros((rows, 2)),
                   wrench=np.zeros((rows, 6)), o4=np.zeros((rows, 3)), o5=np.zeros((rows, 3)),
                   op=np.zeros((rows, 3)), contact=np.zeros(rows, bool), slip=np.zeros(rows, bool))
        self.rec = rec
        self.internals: dict[str, np.ndarray] = {}

    def record(self, k: int, t: float, q, v, tau, ev, mode: int, plant, o5, op, wrench, set_fn: float,
               set_ft: float, controls: dict | None) -> None:
        """Row ``k``: the state, the true split of the whole contact force, the sensor's reading, energies."""
        rec = self.rec
        rec["t"][k] = t
        rec["q"][k] = q
        rec["v"][k] = v
        rec["tau"][k] = tau
        rec["p"][k] = ev.p
        in_contact = ev.p > 0.0
        # the true split of the whole contact force along the true surface (evaluation only)
        rec["f_n"][k] = ev.normal
        rec["f_t"][k] = ev.tangent[0]
        rec["f_t2"][k] = ev.tangent[1]
        rec["f_c"][k] = ev.f_c
        rec["lam"][k] = ev.lam
        rec["contact"][k] = in_contact
        rec["slip"][k] = in_contact and mode == SLIP
        rec["cone_ratio"][k] = cone_ratio(ev, plant.mu) if in_contact else np.nan
        rec["o4"][k] = ev.o4
        rec["op"][k] = op
        rec["o5"][k] = o5
        rec["wrench"][k] = wrench
        rec["theta_p"][k] = signed_angle(ev.u, ev.n, plant.bend)
        rec["kinetic"][k] = plant.data.kinetic_energy  # computeAllTerms of this very evaluation
        rec["potential"][k] = plant.data.potential_energy
        rec["elastic"][k] = plant.elastic_energy()
        rec["f_n_des"][k], rec["f_t_des"][k] = set_fn, set_ft
        if controls is not None:
            for key, val in controls.items():
                arr = self.internals.get(key)
                if arr is None:
                    arr = self.internals[key] = np.full((self.rows,) + np.shape(val), np.nan)
                arr[k] = val

    def rollout(self, n: int, success: bool, message: str, *args) -> Rollout:
        """The first ``n`` rows as a :class:`~softtip_pin.Rollout` (``args``: :func:`build_rollout`'s)."""
        return build_rollout(self.rec, self.internals, n, success, message, *args)


def _robot_name(arm) -> str:
    """The robot's name in a rollout: its URDF's ``<robot name>``, else the file's stem.

    The shipped arm's is ``arm3``, its name in ``softtip robots`` and ``run_scenario``; a scenario's meta
    names the robot as it was asked.
    """
    from pathlib import Path

    summary = getattr(arm, "summary", None)
    name = getattr(summary, "robot_name", "") or ""
    return name or (Path(arm.urdf_path).stem if getattr(arm, "urdf_path", None) else "?")


def build_rollout(rec, internals, n, success, message, arm, tip, surface, dt, integrator, meta, controller,
                  every, sensor) -> Rollout:
    """A :class:`~softtip_pin.Rollout` of the first ``n`` rows of the arrays, with the run's parameters in meta."""
    kw = {k: val[:n] for k, val in rec.items()}
    info = {
        "robot": _robot_name(arm), "urdf": arm.urdf_path, "tip_frame": arm.tip_frame,
        "joint_names": list(arm.joint_names),
        "tip": init_fields(tip), "surface": surface.describe(),
        "dt": dt, "integrator": integrator, "control_period": dt * every, "sensor": init_fields(sensor),
        "controller": getattr(controller, "name", getattr(controller, "__name__", type(controller).__name__)),
    }
    info.update(meta or {})
    return Rollout(**kw, internals={k: v[:n] for k, v in internals.items()}, success=success,
                   message=message, meta=info)


def thinned(r: Rollout, every: int) -> Rollout:
    """Every ``every``-th sample of a rollout."""
    from .rollout import ARRAY_FIELDS

    kw = {f: getattr(r, f)[::every] for f in ARRAY_FIELDS}
    return Rollout(**kw, internals={k: v[::every] for k, v in r.internals.items()}, success=r.success,
                   message=r.message, meta=r.meta)


def _logged_width(controller) -> int:
    """The controller's logged signals a sample (the built-ins' internals; a network's consequents)."""
    net = getattr(controller, "network", None)
    rules = getattr(net, "n_rules", 0) * getattr(net, "n_outputs", 1) if net is not None else 0
    return 16 + (int(rules) if isinstance(rules, (int, np.integer)) else 0)


def check_advance(n_steps, arm, controller, log_every: int, dt: float) -> int:
    """``n_steps`` of a resumable loop's ``advance`` checked on both backends: a whole number >= 0 whose log fits.

    The Python loop took ``advance(-5)`` for "ok" and set its step counter to −5 (the kernel refused it);
    ``advance(10**10)`` allocated until MemoryError (74.5 GiB) on both. Refused here, before anything is
    allocated, with the estimate (one sentence, a remedy).
    """
    if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 0:
        raise ParameterError("n_steps", n_steps, "a whole number of steps >= 0")
    n_steps = int(n_steps)
    rows = n_steps // max(1, int(log_every)) + 2
    need = rollout_memory(rows, arm.nq, arm.nv, _logged_width(controller), copies=1.0)
    if need <= 2**26:  # 64 MB: no budget to read (a live session advances a few steps 60 times a second)
        return n_steps
    budget = rollout_budget()
    if need > budget:
        raise ParameterError("n_steps", n_steps,
                             f"a step count whose log fits in memory: {n_steps} steps ({n_steps * dt:g} s at dt = "
                             f"{dt:g} s) log about {rows:.3g} samples, about {need / 1e9:.3g} GB, over the "
                             f"{budget / 1e9:.2g} GB budget; advance in chunks (a loop resumes where it stopped)")
    return n_steps
