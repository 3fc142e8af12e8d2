"""What a failed rollout says, the same on both backends (:mod:`.simulate` and :mod:`.kernel`)."""

from __future__ import annotations

import math
import numbers

import numpy as np

from ..physics.contact import SoftTip

__all__ = ["V_MAX", "divergence_message", "angle_message", "setpoint_pair", "setpoints_message", "final_progress"]

V_MAX = 1e3  # [rad/s] a joint faster than this means the integration diverged


def divergence_message(t: float, q, v, dt: float, tip: SoftTip) -> str:
    """The state diverged at ``t`` [s]: where from, and the step to try."""
    return (f"t = {t:.4f} s: the state diverged (non-finite, |v| > {V_MAX:g} rad/s, or the contact angle jumped "
            f"past the model in one step) from q = {np.round(q, 4)}, v = {np.round(v, 3)}; likely cause: the step "
            f"dt = {dt:g} s is too large for the contact stiffness (E = {tip.young_modulus:g} Pa); try dt = {dt / 4:g}")


def angle_message(t: float, cos_theta: float) -> str:
    """The tip met the surface past the hemispherical model's 75 degrees at ``t`` [s]."""
    ang = math.degrees(math.acos(max(-1.0, min(1.0, cos_theta))))
    return (f"t = {t:.4f} s: the tip met the surface at |theta_p| = {ang:.0f} deg, beyond the hemispherical "
            "tip model's 75 deg (the side or back of the tip, or link 3, touched); the rollout stops here. "
            "Keep the tip axis within 75 deg of the surface normal (e.g. hold the arm with a controller).")


def setpoint_pair(value) -> tuple[float, float] | None:
    """A controller's ``targets`` (or ``setpoints(t)``) as two floats, or None when it is not a pair of real numbers.

    Any sequence of exactly two real numbers counts (a tuple, a list, a numpy array of 2); NaN means
    "no set-point". Booleans, strings and anything else do not: both backends then stop the rollout
    with :func:`setpoints_message`.
    """
    if isinstance(value, (str, bytes)):
        return None
    try:
        if len(value) != 2:
            return None
        a, b = value[0], value[1]
    except (TypeError, KeyError, IndexError):
        return None
    out = []
    for x in (a, b):
        if isinstance(x, np.ndarray) and x.shape == () and x.dtype.kind in "iuf":
            x = x[()]
        if isinstance(x, (bool, np.bool_)) or not isinstance(x, numbers.Real):
            return None
        out.append(float(x))
    return out[0], out[1]


def setpoints_message(t: float, value) -> str:
    """The controller's set-points at ``t`` [s] were not two real numbers."""
    try:
        shown = repr(value)
    except Exception:  # noqa: BLE001 - a user's object whose repr fails
        shown = f"<{type(value).__name__}>"
    if len(shown) > 80:
        shown = shown[:77] + "..."
    return (f"t = {t:.4f} s: the controller's set-points are {shown}, not two real numbers (f_n_des, f_t_des) [N]; "
            "its targets attribute (or setpoints(t)) must give a pair such as (1.0, 0.3), or (nan, nan) for none")


def final_progress(progress, rollout, duration: float) -> None:
    """Report 100 %; a Ctrl-C raised in that last report keeps the whole rollout (as SimulationInterrupted)."""
    if progress is None:
        return
    from ..exceptions import SimulationInterrupted

    try:
        progress(1.0)
    except KeyboardInterrupt:
        raise SimulationInterrupted(f"interrupted by the user at t = {duration:.3f} s", duration, rollout) from None
