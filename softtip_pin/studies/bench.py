"""``softtip bench``: the speed of the compiled kernel, measured in one run, interleaved, best of N.

(a) the paper scenario, built-in MiFRENN, the default integrator and step, on the kernel:
    ``us_per_step``, ``realtime_factor``;
(b) the same on the Python backend: ``python_us_per_step``;
(c) a cheap Python controller (gravity compensation, damping, a constant push) called back from our
    kernel, against MuJoCo stepping the same arm (masses, inertias, lengths) with the same
    controller object from a Python loop: ``ratio_to_mujoco`` = ours / MuJoCo (``None`` when MuJoCo
    is not installed: ``pip install 'softtip-pin[bench]'``);
(d) the Pinocchio calls one step of (a) makes (the plant's evaluations, the controller's, and the
    energies of the logged sample), timed inside the kernel: ``floor_us_per_step``; ``ratio_to_floor`` = (a) / (d).

Each repetition runs (a), (b), (c), MuJoCo and (d) in turn (a shared machine drifts; interleaving
spreads the drift over all of them), and the best of the repetitions is kept. (a) and (d) are
sampled alike: one block of the rollout's number of steps each repetition (a best of many short
blocks would favour the floor).
"""

from __future__ import annotations

import inspect
import math
import time

import numpy as np

__all__ = ["run_bench", "KEYS", "CheapController", "mjcf"]

KEYS = ("us_per_step", "realtime_factor", "python_us_per_step", "ratio_to_mujoco", "floor_us_per_step",
        "ratio_to_floor")


class CheapController:
    """Gravity compensation, damping and a constant push: what a Python controller costs at least."""

    name = "cheap"

    def __init__(self, arm, kv: float = 1.0, push=(0.0, 0.0, -0.05)) -> None:
        import pinocchio as pin

        self._g = pin.computeGeneralizedGravity
        self.model, self.data = arm.model, arm.model.createData()
        self.kv = kv
        self.push = np.zeros(arm.nv)
        self.push[: len(push)] = push[: arm.nv]

    def __call__(self, t, q, v, sensors):  # noqa: D102 - the controller signature
        return self._g(self.model, self.data, q) - self.kv * v + self.push


def mjcf(params=None, r: float = 0.015, integrator: str = "Euler") -> str:
    """The shipped 3-DoF arm as MJCF (same masses, inertias, lengths), a sphere tip, a floor plane."""
    from ..robot.arm_params import DEFAULT_ARM

    p = params or DEFAULT_ARM

    def body(i, inner):
        L, m = p.lengths[i], p.masses[i]
        inertia = p.link_inertia(i)
        pos = "0 0 0" if i == 0 else f"{p.lengths[i - 1]} 0 0"
        return (f'<body name="link{i + 1}" pos="{pos}"><joint name="j{i + 1}" type="hinge" axis="0 -1 0"/>'
                f'<inertial pos="{L / 2} 0 0" mass="{m}" diaginertia="{inertia[0, 0]} {inertia[1, 1]} '
                f'{inertia[2, 2]}"/><geom type="capsule" fromto="0 0 0 {L} 0 0" size="{p.link_radius}" '
                f'contype="0" conaffinity="0"/>{inner}</body>')

    tip = (f'<geom name="tipgeom" type="sphere" pos="{p.l3} 0 0" size="{r}" friction="1 0.005 0.0001" '
           'solref="0.03 1" solimp="0.5 0.9 0.005"/>')
    return (f'<mujoco><option timestep="0.001" gravity="0 0 -9.81" integrator="{integrator}"/><worldbody>'
            f'<geom name="floor" type="plane" size="2 2 0.1"/>{body(0, body(1, body(2, tip)))}</worldbody>'
            '<actuator><motor joint="j1"/><motor joint="j2"/><motor joint="j3"/></actuator></mujoco>')


def _mujoco_run(arm, duration: float, q0: np.ndarray) -> float:
    import mujoco

    from ..physics.sensors import Sensors

    model = mujoco.MjModel.from_xml_string(mjcf())
    data = mujoco.MjData(model)
    data.qpos[:] = q0
    ctrl = CheapController(arm)
    sensors = Sensors()
    n = int(round(duration / model.opt.timestep))
    step = mujoco.mj_step
    t0 = time.perf_counter()
    for _ in range(n):
        data.ctrl[:] = ctrl(data.time, data.qpos.copy(), data.qvel.copy(), sensors)
        step(model, data)
    return (time.perf_counter() - t0) / n * 1e6


def run_bench(duration: float = 5.0, repeat: int = 5, python_duration: float | None = None,
              progress=None) -> tuple[dict, dict]:
    """Measure (a)–(d); returns ``(result, notes)``: the six keys, and what was run (for the table)."""
    from .._validate import check_range
    from ..control.factory import make_controller
    from ..exceptions import ParameterError

    duration = check_range("--duration", duration, 0.0, 3600.0, low_open=True, unit="s")
    if isinstance(repeat, bool) or not isinstance(repeat, int) or not 1 <= repeat <= 1000:
        raise ParameterError("--repeat", repeat, "an integer in [1, 1000]")
    if python_duration is not None:
        python_duration = check_range("python_duration", python_duration, 0.0, 3600.0, low_open=True, unit="s")
    from ..physics.plant import Plant
    from ..robot.model import load_arm
    from ..sim import kernel
    from ..sim.scenario import PAPER
    from ..sim.simulate import DEFAULT_DT, simulate

    if not kernel.available():
        from ..exceptions import SofttipError

        raise SofttipError(f"softtip bench needs the compiled kernel: {kernel.unavailable_reason()}")
    integrator = inspect.signature(simulate).parameters["integrator"].default
    dt = DEFAULT_DT
    sc, arm, _ = PAPER.prepared(load_arm())  # gains from the model, the start pose by IK (run_scenario's)
    surface = sc.surface()
    plant = Plant(arm, sc.tip, surface)
    q0, v0 = sc.initial_state(arm)
    n_steps = int(round(duration / dt))
    py_duration = python_duration or min(duration, 2.0)
    py_steps = int(round(py_duration / dt))
    try:
        import mujoco  # noqa: F401

        mj_reason = ""
    except ImportError:
        mj_reason = "MuJoCo is not installed (pip install 'softtip-pin[bench]')"

    def paper(backend: str, dur: float) -> float:
        ctrl = make_controller("mifrenn", arm, plant, gains=sc.gains, setpoints=sc.setpoints, nominal=sc.nominal,
                               settings=sc.mifrenn)
        t0 = time.perf_counter()
        r = simulate(arm, sc.tip, surface, ctrl, q0, v0, dur, dt, integrator=integrator, plant=plant,
                     control_period=sc.control_period, sensor=sc.sensor, backend=backend)
        wall = time.perf_counter() - t0
        if not r.success:
            raise RuntimeError(r.message)
        if backend == "kernel":
            best["loop"] = min(best["loop"], r.meta["loop_time"])
        return wall

    def cheap_kernel() -> float:
        t0 = time.perf_counter()
        simulate(arm, sc.tip, surface, CheapController(arm), q0, v0, duration, dt, integrator=integrator,
                 plant=plant, backend="kernel")
        return (time.perf_counter() - t0) / n_steps * 1e6

    stages = {"euler": 1, "heun": 2, "rk4": 4}[integrator]
    kp = kernel.kernel_plant(plant)
    best = {k: math.inf for k in ("a", "b", "c", "mj", "d", "loop")}
    for i in range(repeat):
        best["a"] = min(best["a"], paper("kernel", duration) / n_steps * 1e6)
        best["b"] = min(best["b"], paper("python", py_duration) / py_steps * 1e6)
        best["c"] = min(best["c"], cheap_kernel())
        if not mj_reason:
            best["mj"] = min(best["mj"], _mujoco_run(arm, duration, q0))
        best["d"] = min(best["d"], kp.floor_us_per_step(q0, v0 + 0.01, stages, n_steps, True, 1))
        if progress:
            progress(i + 1, repeat)
    us = best["a"]
    result = {
        "us_per_step": us,
        "realtime_factor": dt * 1e6 / us,
        "python_us_per_step": best["b"],
        "ratio_to_mujoco": None if mj_reason else best["c"] / best["mj"],
        "floor_us_per_step": best["d"],
        "ratio_to_floor": us / best["d"],
    }
    notes = {"integrator": integrator, "dt": dt, "duration": duration, "python_duration": py_duration,
             "repeat": repeat, "cheap_us_per_step": best["c"], "mujoco_us_per_step": None if mj_reason else best["mj"],
             "mujoco_reason": mj_reason, "stages": stages,
             "loop_us_per_step": best["loop"] / n_steps * 1e6}  # (a) without the Python around the loop
    return result, notes
