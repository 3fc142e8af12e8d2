"""Speed of the paper scenario, side by side with MuJoCo running the same Python controller.

    python benchmarks/bench_speed.py [--duration 5] [--repeat 3]

Both simulators integrate the same arm (masses, inertias, lengths from ArmParams) at 1 ms with the
same `MiFRENNController` object called at 1 kHz; MuJoCo's contact is its own soft constraint
against a plane (its forces are read with mj_contactForce), so the physics differ; the comparison
is of cost. Timings are interleaved (A, B, A, B, ...) and the best of --repeat is kept, since this
machine is shared and noisy. Prints real-time factors, the ratio, and the memory of one rollout.
"""

import argparse
import time
import tracemalloc

import numpy as np

import softtip_pin as st
from softtip_pin.arm_params import DEFAULT_ARM
from softtip_pin.controllers import MiFRENNController
from softtip_pin.scenario import PAPER, run_scenario


def mjcf(p=DEFAULT_ARM, r=0.015):
    def body(i, inner):
        L, m = p.lengths[i], p.masses[i]
        I = p.link_inertia(i)
        pos = "0 0 0" if i == 0 else f"{p.lengths[i - 1]} 0 0"
        return (f'<body name="link{i + 1}" pos="{pos}"><joint name="j{i + 1}" type="hinge" axis="0 -1 0" damping="0"/>'
                f'<inertial pos="{L / 2} 0 0" mass="{m}" diaginertia="{I[0, 0]} {I[1, 1]} {I[2, 2]}"/>'
                f'<geom type="capsule" fromto="0 0 0 {L} 0 0" size="{p.link_radius}" contype="0" conaffinity="0"/>'
                f"{inner}</body>")

    tip = f'<site name="tip" pos="{p.l3} 0 0"/><geom name="tipgeom" type="sphere" pos="{p.l3} 0 0" size="{r}" ' \
          'friction="1 0.005 0.0001" solref="0.03 1" solimp="0.5 0.9 0.005"/>'
    chain = body(0, body(1, body(2, tip)))
    return (f'<mujoco><option timestep="0.001" gravity="0 0 -9.81" integrator="RK4"/><worldbody>'
            f'<geom name="floor" type="plane" size="2 2 0.1"/>{chain}</worldbody>'
            '<actuator><motor joint="j1"/><motor joint="j2"/><motor joint="j3"/></actuator></mujoco>')


def run_mujoco(duration, arm):
    import mujoco

    model = mujoco.MjModel.from_xml_string(mjcf())
    data = mujoco.MjData(model)
    q0, _ = PAPER.initial_state(arm)
    data.qpos[:] = q0
    ctrl = MiFRENNController(arm, settings=PAPER.mifrenn, gains=PAPER.gains, setpoints=PAPER.setpoints,
                             nominal=PAPER.nominal)
    ctrl.reset(arm, q0, np.zeros(3))
    sensors = st.Sensors()
    force = np.zeros(6)
    n = int(round(duration / model.opt.timestep))
    fn_log = np.zeros(n)
    t0 = time.perf_counter()
    for k in range(n):
        tau = ctrl(data.time, data.qpos.copy(), data.qvel.copy(), sensors)
        data.ctrl[:] = tau
        mujoco.mj_step(model, data)
        if data.ncon:
            mujoco.mj_contactForce(model, data, 0, force)
            world = data.contact[0].frame.reshape(3, 3).T @ force[:3]  # contact frame -> world
            if world[2] < 0:  # the force on the tip points up, out of the floor
                world = -world
            sensors.f_n, sensors.f_t, sensors.in_contact = float(np.linalg.norm(world)), float(world[0]), True
        else:
            sensors.f_n = sensors.f_t = 0.0
            sensors.in_contact = False
        fn_log[k] = sensors.f_n
    return time.perf_counter() - t0, fn_log


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    arm = st.load_arm()
    try:
        import mujoco  # noqa: F401
        have_mj = True
    except ImportError:
        have_mj = False
        print("mujoco is not installed (pip install 'softtip-pin[bench]'); timing softtip-pin alone")
    best = {}
    for _ in range(args.repeat):
        for integ in ("rk4", "heun", "euler"):
            t0 = time.perf_counter()
            run_scenario(PAPER, "mifrenn", arm=arm, duration=args.duration, integrator=integ)
            w = time.perf_counter() - t0
            best[integ] = min(best.get(integ, np.inf), w)
        if have_mj:
            w, fn = run_mujoco(args.duration, arm)
            best["mujoco"] = min(best.get("mujoco", np.inf), w)
    print(f"paper scenario, {args.duration:g} s simulated, dt = 1 ms, MiFRENN controller at 1 kHz "
          f"(best of {args.repeat}, interleaved)")
    print(f"{'simulator':28s} {'wall [s]':>9s} {'x real time':>12s} {'vs MuJoCo':>10s}")
    for key, label in (("rk4", "softtip-pin rk4"), ("heun", "softtip-pin heun (default)"),
                       ("euler", "softtip-pin semi-implicit Euler"), ("mujoco", "MuJoCo RK4 + same controller")):
        if key in best:
            ratio = best[key] / best["mujoco"] if "mujoco" in best else float("nan")
            print(f"{label:28s} {best[key]:9.3f} {args.duration / best[key]:12.1f} {ratio:10.2f}")
    if have_mj:
        print(f"MuJoCo final normal force {fn[-1]:.3f} N (its own soft contact; a cost comparison, not a physics one)")
    tracemalloc.start()
    run_scenario(PAPER, "mifrenn", arm=arm, duration=args.duration)
    cur, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    print(f"memory: peak {peak / 1e6:.1f} MB traced by Python for one {args.duration:g} s rollout "
          f"({(args.duration / 1e-3):.0f} samples, preallocated arrays)")
    print("targets: >= 50x real time at the default step; <= 1.5x MuJoCo's wall time")


if __name__ == "__main__":
    main()
