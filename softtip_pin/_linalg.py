"""Small 3-vector algebra shared by every layer (the robot's IK, the contact, the controllers).

Written out instead of ``np.cross``: the same products and differences, so the same bits, at a
tenth of the cost (``kernel/include/softtip`` writes them the same way).
"""

from __future__ import annotations

import numpy as np

__all__ = ["skew", "cross3"]


def skew(v) -> np.ndarray:
    r"""The cross-product matrix :math:`[v]_\times` (so that ``skew(v) @ w == np.cross(v, w)``)."""
    x, y, z = (float(c) for c in v)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def cross3(a, b) -> np.ndarray:
    """``np.cross`` of two 3-vectors, the same bits (the same products and differences), ~10x cheaper."""
    a0, a1, a2 = (float(c) for c in a)
    b0, b1, b2 = (float(c) for c in b)
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])
