"""Cost per step against the number of joints: the planar arm (3), UR5 (6), Panda (7, fingers fixed).

    python benchmarks/kernel_joints.py

Each robot presses its soft tip on a plane under the ``nominal`` controller (1 N normal, 0.2 N
tangent), kernel and Python backends, best of 3, and the Pinocchio floor of one heun step.
"""

import re
import tempfile
import time
from pathlib import Path

import numpy as np

import softtip_pin as st
from softtip_pin.control.controllers import ForceGains, NominalContact, Setpoints
from softtip_pin.control.factory import make_controller
from softtip_pin.sim import kernel
from softtip_pin.sim.scenario import PAPER

cases = []
arm3 = st.load_arm()
q3, _ = PAPER.initial_state(arm3)
cases.append(("planar arm (3)", arm3, "tip", (1, 0, 0), q3, PAPER.surface(), PAPER.tip))
ur5 = st.load_arm(st.example_robot_urdf("ur_description", "ur5_robot.urdf"), tip_frame="tool0")
qu = np.array([0.3, -1.7, 1.9, -1.77, -1.5708, 0.0])
src = Path(st.example_robot_urdf("panda_description", "panda.urdf")).read_text()
arm7 = Path(tempfile.mkdtemp()) / "panda_arm7.urdf"  # the 7 arm joints: the two finger joints fixed
arm7.write_text(re.sub(r'(<joint name="panda_finger_joint\d" type=)"prismatic"', r'\1"fixed"', src))
panda = st.load_arm(arm7, tip_frame="panda_hand")
qp = np.array([0, -0.785, 0, -2.356, 0, 1.571, 0.785] + [0.0] * (panda.nq - 7))
for name, arm, frame, q0 in (("UR5 (6)", ur5, "tool0", qu), (f"Panda ({panda.nv})", panda, "panda_hand", qp)):
    tip = st.SoftTip(radius=0.015, young_modulus=1e5, axis=(0, 0, 1))
    o4 = arm.tip_position(q0)
    cases.append((name, arm, frame, (0, 0, 1), q0, st.Surface(point=(0, 0, o4[2] - 0.015), normal=(0, 0, 1)), tip))
print(f"{'robot':16s} {'nv':>3s} {'nominal us/step':>16s} {'python us/step':>15s} {'floor us/step':>14s} contact")
for name, arm, _frame, axis, q0, surface, tip in cases:
    plant = st.Plant(arm, tip, surface)
    best = {"k": 1e9, "p": 1e9, "floor": 1e9}
    kp = kernel.kernel_plant(plant)
    for _ in range(3):
        for bk, dur in (("kernel", 2.0), ("python", 0.3)):
            ctrl = make_controller("nominal", arm, plant, nominal=NominalContact(axis=axis),
                                   setpoints=Setpoints(1.0, 0.2), gains=ForceGains(kv=6.0 if arm.nv > 3 else 1.0))
            t0 = time.perf_counter()
            r = st.simulate(arm, tip, surface, ctrl, q0, duration=dur, plant=plant, backend=bk, raise_on_error=False)
            w = (time.perf_counter() - t0) / (len(r.t) - 1) * 1e6
            best[bk[0]] = min(best[bk[0]], w)
        # sampled as softtip bench does: one block of the kernel rollout's 2000 steps a repetition
        best["floor"] = min(best["floor"], kp.floor_us_per_step(q0, np.zeros(arm.nv) + 0.01, 2, 2000, True, 1))
    fl = best["floor"]
    print(f"{name:16s} {arm.nv:3d} {best['k']:16.2f} {best['p']:15.1f} {fl:14.2f} {r.contact.mean():.2f} {r.success}")
