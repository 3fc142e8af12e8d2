"""Numbers a paper needs from a rollout: settling times, overshoot, final errors, friction cone."""

from __future__ import annotations

import math

import numpy as np

from ..sim.rollout import Rollout

__all__ = ["settling_time", "summarize", "normal_identification", "BAND", "TOUCH", "SPEED_BAND"]

BAND = 0.02
"""Settling band: both force errors within 2 % of the desired normal force f_d."""

TOUCH = 1e-9
"""[m] The penetration that counts as having touched: a start placed exactly at p = 0 by the IK rounds
to ±1e-17 m, which is contact in name only (a force of 1e-29 N)."""


def settling_time(t: np.ndarray, err: np.ndarray, band: float) -> float:
    """First time after which |err| stays within ``band`` to the end; ``inf`` if it never settles."""
    outside = np.flatnonzero(~(np.abs(err) <= band))  # nan counts as outside
    if outside.size == 0:
        return float(t[0])
    if outside[-1] == len(t) - 1:
        return math.inf
    return float(t[outside[-1] + 1])


SPEED_BAND = 0.05
"""Exploration holds its sliding speed when the tail's mean speed is within 5 % of the command."""


def _tail(r: Rollout) -> np.ndarray:
    """The samples of the last 0.5 s (or the last tenth of a shorter rollout)."""
    return r.t >= r.t[-1] - min(0.5, 0.1 * r.duration)


def normal_identification(r: Rollout) -> dict:
    """Whether a plane-learning controller identified the normal (issue 28): ``{}`` for the others.

    ``normal_identified``: the learner saw ``learn_travel`` of identifying motion (pressing in along the
    normal, sliding along the surface: the logged ``learned_travel``); a learner that did not may regulate
    its own split of the wrist reading to zero while the true errors are not (docs/mifrenn.md §10), so its
    converged-looking errors are not evidence. ``normal_identified_why`` says why not.
    """
    ints = r.internals or {}
    if "learned_travel" not in ints or not len(ints["learned_travel"]):
        return {}
    st = (r.meta.get("scenario") or {}).get("mifrenn") or {} if isinstance(r.meta, dict) else {}
    need = float(st.get("learn_travel", 2e-4))
    bound = st.get("normal_prior_bound")
    travel = float(ints["learned_travel"][-1])
    rejected = float(ints["rejected_travel"][-1]) if "rejected_travel" in ints else 0.0
    slides = int(np.isfinite(ints["slide_friction"]).sum()) if "slide_friction" in ints else 0
    ok = bool(travel >= need)
    why = None
    if not ok:
        why = (f"the learner used {travel * 1e3:.3g} mm of identifying motion of the {need * 1e3:.3g} mm it needs "
               f"({slides} slide samples)")
        if st.get("learn") is False:
            why = "learning is off (--no-learning)"
        elif rejected > travel:
            why += (f"; {rejected * 1e3:.3g} mm of pressing was rejected: its rolling residual is larger than any "
                    f"plane within the normal prior bound ({bound} rad) explains — the normal error may exceed it")
        else:
            why += "; the tip did not move enough (pressing in, or sliding) to show where the surface is"
    return {"normal_identified": ok, "normal_identified_why": why, "learned_travel": travel}


def summarize(r: Rollout, band: float = BAND) -> dict:
    """Settling times, overshoot and final errors of a force-control rollout.

    The band is ``band`` × the final desired normal force, for both forces; overshoot is the
    largest excess over the set-point after the ramp, in % of f_d.

    * ``touched``: the tip reached the surface (within :data:`TOUCH` of it) at some sample;
      ``pressed``: it pressed into it (penetration > :data:`TOUCH`). A rollout that never touched
      has ``None`` (not applicable) for every force metric. One that touched without pressing (the
      damping baseline resting on the plane) is measured like any other: N = 0, so its errors are
      f_d and λ_d and it does not converge.
    * Without set-points (a controller of your own passed to :func:`~softtip_pin.simulate`, which
      logs none) the set-point metrics are ``None`` and ``setpoints`` is ``False``; the final forces
      ``final_f_n``/``final_f_t``, the contact and slip fractions and the cone are still given.
    * Tactile exploration (the tangent set-point is NaN while a speed is commanded): the tangent
      force is not regulated there, so ``settling_t`` and the tangent errors cover the force phase only
      (``None`` when there is none); ``slide_speed`` is the contact point's mean speed over the
      tail against ``slide_speed_command``, and ``converged`` asks the normal force to settle and the
      speed to be within :data:`SPEED_BAND` of the command.
    """
    has_sp = bool(np.any(np.isfinite(r.f_n_des)))
    f_d = float(np.nanmax(r.f_n_des)) if has_sp else float("nan")
    pressed = bool(np.any(r.contact & (r.p > TOUCH)))
    touched = pressed or bool(len(r) and np.nanmax(np.where(np.isfinite(r.p), r.p, -np.inf)) >= -TOUCH)
    out: dict = {"duration": r.duration, "success": bool(r.success), "message": r.message, "f_d": f_d,
                 "setpoints": has_sp, "touched": touched, "pressed": pressed,
                 "real_time_factor": float(r.meta.get("real_time_factor", float("nan")))}
    if len(r) < 2:
        out.update(converged=False, settling_n=math.inf, settling_t=math.inf, settling=math.inf)
        return out
    tail = _tail(r)
    contact = r.contact & ~r.slip
    out.update(
        final_f_n=float(np.nanmean(np.where(r.contact, r.f_n, 0.0)[tail])),
        final_f_t=float(np.nanmean(np.where(r.contact, r.f_t, 0.0)[tail])),
        contact_fraction=float(np.mean(r.contact)), slip_fraction=float(np.mean(r.slip)) if touched else None,
        # the cone is tested only where it carries a force: a touch of 4e-17 m (rounding) has none
        cone_held=bool(np.all(r.cone_ratio[r.contact] <= 1.0 + 1e-9)) if pressed else None,
        max_cone_ratio_rolling=float(np.nanmax(r.cone_ratio[contact])) if contact.any() else float("nan"),
    )
    if not has_sp:
        out.update(converged=False, settling_n=None, settling_t=None, settling=None, overshoot_n_pct=None,
                   overshoot_t_pct=None, final_e_n=None, final_e_t=None)
        return out
    if not touched:
        # nothing to measure: the force metrics are not applicable (None), not "never" or 0 %
        out.update(converged=False, settling_n=None, settling_t=None, settling=None, overshoot_n_pct=None,
                   overshoot_t_pct=None, final_e_n=None, final_e_t=None, slip_fraction=None, cone_held=None)
        return out
    e_n = r.f_n_des - r.f_n
    # no tangent target while exploring (the tangent loop regulates a speed): no tangent error there
    exploring = np.isnan(r.f_t_des) & np.isfinite(r.f_n_des)
    e_t = np.where(exploring, 0.0, r.f_t_des - r.f_t)
    b = band * f_d
    ts_n = settling_time(r.t, e_n, b)
    if exploring.any():  # the force phase before the slide
        force = ~exploring
        ts_t = settling_time(r.t[force], e_t[force], b) if force.sum() > 1 else None
    else:
        ts_t = settling_time(r.t, e_t, b)
    ramp = float(r.meta.get("scenario", {}).get("setpoints", {}).get("ramp", 0.0)) if isinstance(r.meta, dict) else 0.0
    after = r.t >= ramp
    over_n = float(np.nanmax(r.f_n[after] - r.f_n_des[after])) / f_d * 100 if after.any() else float("nan")
    ft_des = r.f_t_des[after]
    sign = np.sign(np.nanmean(ft_des)) if after.any() and np.nanmean(ft_des) != 0 else 1.0
    over_t = float(np.nanmax(sign * (r.f_t[after] - ft_des))) / f_d * 100 if after.any() else float("nan")
    tail_t = tail & ~exploring
    out.update(
        # exploring: only the normal loop regulates a force at the end, so only it must settle
        settling_n=ts_n, settling_t=ts_t, settling=ts_n if exploring.any() else max(ts_n, ts_t),
        overshoot_n_pct=max(over_n, 0.0), overshoot_t_pct=max(over_t, 0.0),
        final_e_n=float(np.nanmean(np.abs(e_n[tail]))),
        final_e_t=float(np.nanmean(np.abs(e_t[tail_t]))) if tail_t.any() else None,
        max_e_n_tail=float(np.nanmax(np.abs(e_n[tail]))),
        max_e_t_tail=float(np.nanmax(np.abs(e_t[tail_t]))) if tail_t.any() else None,
    )
    out["converged"] = bool(r.success and math.isfinite(out["settling"]))
    out.update(normal_identification(r))
    if exploring.any() and len(r) > 2:
        # tactile exploration: the contact point's speed along the surface over the tail, against the command
        v_o5 = np.gradient(r.o5, r.t, axis=0)
        speed = float(np.mean(np.linalg.norm(v_o5[tail], axis=1)))
        sp = r.meta.get("scenario", {}).get("setpoints", {}) if isinstance(r.meta, dict) else {}
        cmd = abs(float(sp.get("slide_speed", math.nan)))
        out["slide_speed"] = speed
        out["slide_speed_command"] = cmd if math.isfinite(cmd) else None
        held = bool(math.isfinite(cmd) and cmd > 0 and abs(speed - cmd) <= SPEED_BAND * cmd and exploring[tail].all())
        out["slide_speed_held"] = held
        out["converged"] = bool(out["converged"] and held)
    # set-point steps: time to re-enter the band after each step (inf if it never does before the next)
    steps = r.meta.get("scenario", {}).get("setpoints", {}).get("steps", ()) if isinstance(r.meta, dict) else ()
    if steps:
        bounds = [float(st[0]) for st in steps] + [float(r.t[-1]) + 1e-9]
        worst = np.maximum(np.abs(e_n), np.abs(e_t))
        after_steps = []
        for a, b in zip(bounds[:-1], bounds[1:], strict=False):
            m = (r.t >= a) & (r.t < b)
            ts = settling_time(r.t[m], worst[m], b_) if (b_ := band * f_d) and m.any() else math.inf
            after_steps.append(ts - a if math.isfinite(ts) else math.inf)
        out["settling_after_steps"] = after_steps
    return out
