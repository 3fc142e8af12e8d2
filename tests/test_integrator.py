"""The default integrator through impacts: the 1 % criterion on a passive bounce (docs/integrator.md)."""

import math

import numpy as np
import pytest

import softtip_pin as st
from softtip_pin.sim.simulate import zero_torque


def _bounce(arm, **kw):
    # the passive arm swings onto a frictionless plane 4 mm above its lowest reach: hard impacts (~50 N) on a
    # 200 kPa tip (docs/integrator.md; the class default is the paper's softer 100 kPa)
    q0 = np.array([-math.pi / 2 + 0.35, -0.1, -0.1])
    h = arm.tip_position(q0)[2] - 0.015 + 0.004
    tip = st.SoftTip(law="energy", friction=0.0, young_modulus=2e5)  # [Pa] the hard case docs/integrator.md measured
    return st.simulate(arm, tip, st.Surface.planar(height=h), zero_torque, q0,
                       duration=2.0, control_period=1e-3, **kw)


@pytest.mark.slow
def test_default_step_is_accurate_through_impacts(arm):
    ref = _bounce(arm, dt=1e-4, integrator="rk4")
    touchdowns = int(np.sum(np.diff(ref.contact.astype(int)) == 1))
    assert touchdowns >= 7
    peak = ref.f_n.max()
    default = _bounce(arm)  # heun at 1 ms with the error-estimate pieces
    fixed = _bounce(arm, substep_tol=math.inf)  # the same scheme without them
    err = np.abs(default.f_n - ref.f_n[::10]).max() / peak
    err_fixed = np.abs(fixed.f_n - ref.f_n[::10]).max() / peak
    print(f"\nbounce: {touchdowns} touchdowns, peak {peak:.1f} N; heun 1 ms error {err:.2e} of peak "
          f"({err_fixed:.2e} without pieces)")
    assert err < 0.01
    assert err_fixed > 0.05  # the pieces are what makes it accurate: without them it is off by > 5 %
    assert default.meta["extra_pieces"] > 0 and fixed.meta["extra_pieces"] < default.meta["extra_pieces"]
