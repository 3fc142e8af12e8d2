"""The simulation: the closed loop that joins a plant and a controller, and what a run leaves.

Owns the loop and its one callback ``tau = controller(t, q, v, sensors)`` (:mod:`.simulate`, the
readable reference), the compiled kernel's Python side (:mod:`.kernel`; the binary is
``softtip_pin.sim._kernel``, its sources in ``kernel/``), the rollout and its log (:mod:`.rollout`,
:mod:`.rollout_log`), and the named scenarios fitted to a robot (:mod:`.scenario`, :mod:`.prepare`).
It imports control, physics and robot; the studies and the CLI sit above it.
"""
