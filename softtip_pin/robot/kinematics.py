"""Closed-form inverse kinematics of the planar 3-link arm, for placing the tip in a scenario."""

from __future__ import annotations

import math

import numpy as np

from ..exceptions import ParameterError

__all__ = ["planar_ik"]


def planar_ik(x: float, z: float, phi: float, lengths=(0.4, 0.3, 0.2), elbow_up: bool = True) -> np.ndarray:
    r"""Joint angles that put the tip centre O4 at (x, z) [m] with link 3 at angle ``phi`` [rad].

    ``phi`` = q1 + q2 + q3 is measured from +x towards +z (−π/2: pointing straight down,
    θp = −π/2 − phi = 0). ``elbow_up`` picks q2 < 0.
    """
    l1, l2, l3 = (float(v) for v in lengths)
    wx, wz = x - l3 * math.cos(phi), z - l3 * math.sin(phi)
    c2 = (wx * wx + wz * wz - l1 * l1 - l2 * l2) / (2 * l1 * l2)
    if not -1.0 <= c2 <= 1.0:
        raise ParameterError("tip target", (x, z, phi), f"a point within reach of links {l1:g} m and {l2:g} m")
    q2 = -math.acos(c2) if elbow_up else math.acos(c2)
    q1 = math.atan2(wz, wx) - math.atan2(l2 * math.sin(q2), l1 + l2 * math.cos(q2))
    return np.array([q1, q2, phi - q1 - q2])
