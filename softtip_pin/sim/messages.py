"""What a failed rollout says, the same on both backends (:mod:`.simulate` and :mod:`.kernel`)."""

from __future__ import annotations

import math

import numpy as np

from ..physics.contact import SoftTip

__all__ = ["V_MAX", "divergence_message", "angle_message"]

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
