"""Small linear algebra shared by every layer (the robot's IK, the contact, the controllers).

**Why not numpy's ``@``.** For the small products of the closed loop (3-vectors, 3×nv Jacobians,
the rolling rows) ``@`` calls OpenBLAS, which picks its dot and gemv kernels by CPU at run time:
some sum with fused multiply-adds, some without, some in another order. Measured on one machine
(AMD EPYC, numpy 2.4, scipy-openblas 0.3.31): a 3-vector dot is a plain sum, ``J.T @ x`` too, and
``R @ x`` for a 3×3 ``R`` matches neither a plain sum nor an FMA chain on a third of the samples.
The reference's last bits, and with them the step at which a grazing tip touches down, would then
depend on the machine. So the reference writes these products out here: each product rounded, then
summed in index order, in Python floats (IEEE double, the same on every CPU). The compiled kernel
(``kernel/include/softtip``: ``madd``, ``dot3``, ``col_dot3``, ``dotn``) writes the same sums in the
same order, and is built with ``-ffp-contract=off``, so the two backends agree to the bit on the
same inputs.

Written out instead of ``np.cross`` too: the same products and differences, at a tenth of the cost.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["skew", "cross3", "dot", "mv", "tmv", "mm", "norm2"]


def skew(v) -> np.ndarray:
    r"""The cross-product matrix :math:`[v]_\times` (so that ``skew(v) @ w == np.cross(v, w)``)."""
    x, y, z = (float(c) for c in v)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def cross3(a, b) -> np.ndarray:
    """``np.cross`` of two 3-vectors, the same bits (the same products and differences), ~10x cheaper."""
    a0, a1, a2 = (float(c) for c in a)
    b0, b1, b2 = (float(c) for c in b)
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def _dot(a: list, b: list) -> float:
    if len(a) == 3:  # the common case, unrolled: Python evaluates it left to right
        return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    acc = a[0] * b[0]
    for i in range(1, len(a)):
        acc += a[i] * b[i]
    return acc


def _list(x) -> list:
    return x.tolist() if isinstance(x, np.ndarray) else list(x)


def dot(a, b) -> float:
    """``a · b`` summed in index order, ``(a0 b0 + a1 b1) + a2 b2 + …`` (the kernel's ``dot3``/``dotn``)."""
    return _dot(_list(a), _list(b))


def mv(M: np.ndarray, x) -> np.ndarray:
    """``M @ x``, each entry ``dot(M[i], x)``."""
    x = _list(x)
    if len(x) == 3:
        x0, x1, x2 = x
        return np.array([r0 * x0 + r1 * x1 + r2 * x2 for r0, r1, r2 in M.tolist()])
    return np.array([_dot(row, x) for row in M.tolist()])


def tmv(M: np.ndarray, x) -> np.ndarray:
    """``M.T @ x``, each entry ``dot(M[:, j], x)``."""
    x = _list(x)
    rows = M.tolist()
    if len(x) == 3:
        x0, x1, x2 = x
        return np.array([a * x0 + b * x1 + c * x2 for a, b, c in zip(*rows, strict=True)])
    return np.array([_dot(col, x) for col in zip(*rows, strict=True)])


def mm(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``A @ B``, each entry ``dot(A[i], B[:, j])``."""
    rows = B.tolist()
    if len(rows) == 3:
        cols = list(zip(*rows, strict=True))
        return np.array([[t0 * a + t1 * b + t2 * c for a, b, c in cols] for t0, t1, t2 in A.tolist()])
    cols = list(zip(*rows, strict=True))
    return np.array([[_dot(row, col) for col in cols] for row in A.tolist()])


def norm2(x: float, y: float) -> float:
    """``|(x, y)|`` as ``sqrt(x² + y²)`` (the kernel's ``norm2``).

    Not ``math.hypot``: CPython's algorithm is its own, not the C library's ``hypot``.
    """
    return math.sqrt(x * x + y * y)
