r"""The fixed-step explicit integrators of :func:`~softtip_pin.simulate` (``kernel/include/softtip/integrators.hpp``).

Semi-implicit (symplectic) Euler, Heun's RK2 and classical RK4, with the tangential contact mode
frozen over the step; each stage is one :meth:`~softtip_pin.physics.plant.Plant.evaluate`. After a step,
``plant.state`` holds the last stage's evaluation (the events read it).
"""

from __future__ import annotations

import numpy as np

__all__ = ["INTEGRATORS", "advance", "step"]

INTEGRATORS = {"euler": 1, "heun": 2, "rk4": 4}
"""Available integrators and their order (semi-implicit Euler, Heun's RK2, classical RK4)."""


def advance(plant, q: np.ndarray, dq: np.ndarray, h: float) -> np.ndarray:
    """``q + h dq`` on a vector space, Pinocchio's ``integrate`` otherwise (e.g. continuous joints)."""
    if plant.vector_space:
        return q + h * dq
    import pinocchio as pin

    return pin.integrate(plant.model, q, h * dq)


def step(plant, integrator: str, q: np.ndarray, v: np.ndarray, tau: np.ndarray, mode: int, slip_dir: np.ndarray,
         a1: np.ndarray | None, h: float) -> tuple[np.ndarray, np.ndarray]:
    """One step of size ``h`` from (q, v) in ``mode``; ``a1`` the first stage when already evaluated."""

    def stage(qs, vs):
        return plant.evaluate(qs, vs, tau, mode, slip_dir).qdd.copy()

    if a1 is None:
        a1 = stage(q, v)
    if integrator == "rk4":
        h2 = 0.5 * h
        q2, v2 = advance(plant, q, v, h2), v + h2 * a1
        a2 = stage(q2, v2)
        q3, v3 = advance(plant, q, v2, h2), v + h2 * a2
        a3 = stage(q3, v3)
        q4, v4 = advance(plant, q, v3, h), v + h * a3
        a4 = stage(q4, v4)
        return (advance(plant, q, (v + 2 * v2 + 2 * v3 + v4) / 6.0, h),
                v + (h / 6.0) * (a1 + 2 * a2 + 2 * a3 + a4))
    if integrator == "heun":
        q2, v2 = advance(plant, q, v, h), v + h * a1
        a2 = stage(q2, v2)
        return advance(plant, q, 0.5 * (v + v2), h), v + 0.5 * h * (a1 + a2)
    v_new = v + h * a1  # semi-implicit (symplectic) Euler
    return advance(plant, q, v_new, h), v_new
