"""The stability measures: the one-period map against a closed form, its symmetry, and both ends of Kv."""

import numpy as np
import pytest

import softtip_pin as st
from softtip_pin.control.controllers import ForceGains
from softtip_pin.control.factory import make_controller
from softtip_pin.sim.scenario import PAPER
from softtip_pin.studies.stability import _Map, _neutral_basis, basin_radius, fd_jacobian, period_map, spectral_radius


def test_free_space_map_matches_heun_on_damped_dynamics(arm):
    # off the surface with gravity compensated and the torque held over the period (zero-order hold):
    # tau = g(q) - Kv qdot, a(q, v) = M(q)^-1 (tau - g(q) - C v), so Heun's step at qdot = 0 has
    # d q+/d v = T I - T^2/2 K and d v+/d v = I - T K - T^2/2 M^-1 G (K = Kv M^-1, G = dg/dq), d/dq = (I, 0)
    kv, T = 2.0, 1e-3
    plant = st.Plant(arm, st.SoftTip(), st.Surface.planar(height=-2.0))
    ctrl = make_controller("damping", arm, gains=ForceGains(kv=kv))
    phi = _Map(plant, ctrl, 1.0, T)
    q = np.array([0.3, -0.4, -1.0])
    x = np.concatenate([q, np.zeros(3), np.zeros(6), [0.0, 0.0]])
    Jm = fd_jacobian(phi, x, 1e-6)
    Minv = np.linalg.inv(arm.mass_matrix(q))
    K = kv * Minv
    G = np.column_stack([(arm.gravity(q + h) - arm.gravity(q - h)) / 2e-6 for h in 1e-6 * np.eye(3)])
    I3 = np.eye(3)
    np.testing.assert_allclose(Jm[:3, :3], I3, atol=1e-7)
    np.testing.assert_allclose(Jm[3:6, :3], 0.0, atol=1e-7)
    np.testing.assert_allclose(Jm[:3, 3:6], T * I3 - 0.5 * T * T * K, atol=1e-8)
    np.testing.assert_allclose(Jm[3:6, 3:6], I3 - T * K - 0.5 * T * T * Minv @ G, atol=1e-6)
    # so the sampled damping alone is unstable in free space once Kv T eig(M^-1) > 2
    kv_max = 2.0 / (T * np.linalg.eigvalsh(Minv).max())
    assert 1.0 < kv_max < 20.0


def test_sliding_along_the_plane_is_a_fixed_direction(arm):
    # the tip can rest anywhere on the plane: the slide is an eigenvector of the map with eigenvalue 1
    phi, x, r = period_map(PAPER.with_(**{"gains.ki_n": 0.0, "gains.ki_t": 0.0}), "oracle", arm, settle=2.0)
    assert np.linalg.norm(phi(x) - x) < 1e-6  # x* is a fixed point
    Jm = fd_jacobian(phi, x, 1e-7)
    slide = _neutral_basis(phi, x, ki_zero=False)[:, 0]
    np.testing.assert_allclose(Jm @ slide, slide, atol=1e-5)


def test_spectral_radius_is_below_one_at_moderate_damping_and_above_at_large(arm):
    ok = spectral_radius(PAPER, "mifrenn", arm, settle=2.0)
    bad = spectral_radius(PAPER.with_(**{"gains.kv": 20.0}), "mifrenn", arm, settle=2.0)
    assert ok["equilibrium"] and ok["rho"] < 1.0
    assert bad["equilibrium"] and bad["rho"] > 1.0


@pytest.mark.slow
def test_basin_is_a_fraction_and_shrinks_at_low_damping(arm):
    good = basin_radius(PAPER, "mifrenn", arm, settle=3.0)
    low = basin_radius(PAPER.with_(**{"gains.kv": 0.1}), "mifrenn", arm, settle=3.0)
    assert 0.0 <= low["basin"] < good["basin"] <= 1.0


def test_stability_command_writes_the_map(tmp_path):
    import csv

    from softtip_pin.cli import main

    assert main(["stability", "--measure", "spectral", "--knowledge", "1", "--kv", "1,20", "--settle", "1.5",
                 "--processes", "1", "--out", str(tmp_path)]) == 0
    rows = list(csv.DictReader(open(tmp_path / "spectral.csv")))
    rho = {float(r["kv"]): float(r["rho"]) for r in rows}
    assert rho[1.0] < 1.0 < rho[20.0]
    assert (tmp_path / "spectral.png").stat().st_size > 0


def test_spectral_grid_on_threads_equals_the_process_pool():
    """Issue 22: the spectral map's equilibrium rollouts run on the kernel's threads; the map is unchanged."""
    from softtip_pin.sim import kernel
    from softtip_pin.studies.stability import run_grid

    if not kernel.available():
        pytest.skip("compiled kernel unavailable")
    args = (PAPER, "mifrenn", "spectral", [0.0, 1.0], [1.0, 20.0])
    threads = run_grid(*args, settle=1.0, processes=2, backend="auto")
    pool = run_grid(*args, settle=1.0, processes=2, backend="processes")
    assert threads == pool  # every value, rho included, to the bit


def test_basin_grid_on_threads_equals_the_process_pool():
    """Issue 22: the basin map's bisections run in lockstep on the kernel's threads; the map is unchanged."""
    from softtip_pin.sim import kernel
    from softtip_pin.studies.stability import run_grid

    if not kernel.available():
        pytest.skip("compiled kernel unavailable")
    args = (PAPER, "mifrenn", "basin", [1.0], [1.0, 0.1, 20.0])
    threads = run_grid(*args, settle=2.0, processes=2, backend="auto")
    pool = run_grid(*args, settle=2.0, processes=2, backend="processes")
    assert threads == pool
    assert len({r["basin"] for r in pool}) > 1  # the cells differ: the comparison has something to compare
