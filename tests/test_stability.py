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
def test_basin_from_rest_is_a_fraction_and_shrinks_at_low_damping(arm):
    good = basin_radius(PAPER, "mifrenn", arm, settle=3.0, start="rest")
    low = basin_radius(PAPER.with_(**{"gains.kv": 0.1}), "mifrenn", arm, settle=3.0, start="rest")
    assert 0.0 <= low["basin"] < good["basin"] <= 1.0
    assert good["start"] == low["start"] == "rest"


def test_the_spectral_map_and_the_basin_agree_where_both_are_defined(arm):
    """Issue 28 item 6: rho < 1 exactly where small pushes at the equilibrium converge (basin > 0).

    The grid spans both sides of both edges: Kv = 0.01 (too little damping: rho > 1), 1 and 10 (stable;
    10 is past the sampled damping's limit in slip, 2 / (T max eig M^-1) = 5.7 on the shipped arm, so its
    basin is small: a large push makes the tip slip, and slipping it is unstable), 20 (rho > 1).
    """
    from softtip_pin.studies.stability import run_grid

    kvs = [0.01, 1.0, 10.0, 20.0]
    sp = run_grid(PAPER, "mifrenn", "spectral", [1.0], kvs, settle=5.0, processes=2)
    ba = run_grid(PAPER, "mifrenn", "basin", [1.0], kvs, settle=5.0, processes=2)
    both = [(a, b) for a, b in zip(sp, ba, strict=True) if a.get("rho") is not None and b.get("basin") is not None]
    assert len(both) == len(kvs)  # every cell of this grid has an equilibrium
    for a, b in both:
        assert (a["rho"] < 1.0) == (b["basin"] > 0.0), (a["kv"], a["rho"], b["basin"])
    by_kv = {b["kv"]: b["basin"] for b in ba}
    assert by_kv[1.0] == 1.0 and 0.0 < by_kv[10.0] < 0.5 and by_kv[0.01] == by_kv[20.0] == 0.0


def test_kv_10_is_stable_at_the_equilibrium_and_unstable_while_slipping(arm):
    """The Kv = 10 diagnosis (docs/results.md): the equilibrium holds a small push, and the sampled damping
    alone, off the rolling constraint, has a closed-form limit below 10 (the map of free motion)."""
    import math

    from softtip_pin.studies.stability import MIN_PUSH, _pushed, _returns

    sc = PAPER.with_(**{"gains.kv": 10.0}).prepared(arm)[0]
    ref = _pushed(sc, "mifrenn", arm, 5.0, 10.0, 0.0, 3.0)
    small = _pushed(sc, "mifrenn", arm, 5.0, 10.0, MIN_PUSH, 3.0)
    assert isinstance(ref, dict) and isinstance(small, dict) and _returns(small, ref)
    assert _pushed(sc, "mifrenn", arm, 5.0, 10.0, 1.0, 3.0) is False  # the big push slips: it goes through
    q0, _ = sc.initial_state(arm)
    lam = np.linalg.eigvalsh(np.linalg.inv(arm.mass_matrix(q0))).max()
    assert 2.0 / (sc.control_period * lam) < 10.0 and math.isfinite(lam)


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
    threads = run_grid(*args, settle=2.0, processes=2, backend="auto", basin_start="rest")
    pool = run_grid(*args, settle=2.0, processes=2, backend="processes", basin_start="rest")
    assert threads == pool
    assert len({r["basin"] for r in pool}) > 1  # the cells differ: the comparison has something to compare
def test_the_sensor_filter_and_bias_are_in_the_map(arm):
    # off the surface the true wrench is 0, so the filter's own step is w+ = w + alpha (b - w): its block of
    # the Jacobian is (1 - alpha) I whatever the rest does, and w = b is its fixed point
    alpha, b = 0.3, np.array([0.01, -0.02, 0.03, 1e-4, 0.0, -2e-4])
    plant = st.Plant(arm, st.SoftTip(), st.Surface.planar(height=-2.0))
    ctrl = make_controller("damping", arm, gains=ForceGains(kv=2.0))
    phi = _Map(plant, ctrl, 1.0, 1e-3, alpha, b)
    x = np.concatenate([[0.3, -0.4, -1.0], np.zeros(3), b, [0.0, 0.0]])
    np.testing.assert_allclose(phi(x)[6:12], b, rtol=0, atol=1e-15)
    Jm = fd_jacobian(phi, x, 1e-6)
    np.testing.assert_allclose(Jm[6:12, 6:12], (1 - alpha) * np.eye(6), atol=1e-9)
    # the scenario's filter: alpha = 1 - exp(-2 pi f_c T) (physics.sensors), the settle run's reading as x*
    sc = PAPER.with_(**{"sensor.cutoff": 100.0, "sensor.bias": 0.01, "sensor.seed": 1})
    phi, x, r = period_map(sc.prepared(arm)[0], "mifrenn", arm, settle=2.0)
    assert phi.alpha == pytest.approx(1 - np.exp(-2 * np.pi * 100.0 * 1e-3), rel=1e-14)
    assert np.linalg.norm(phi.bias[:3]) == pytest.approx(0.01, rel=1e-12)
    assert np.max(np.abs(phi(x) - x)) < 1e-4  # the settled reading, bias included, is (nearly) a fixed point


def test_only_stable_side_near_one_eigenvalues_are_dropped():
    from softtip_pin.studies.stability import neutral_eigenvalues

    eig = np.array([1 - 5e-6, 1 + 5e-6, 1 + 2e-6j, 0.5, 1 - 2e-5])
    np.testing.assert_array_equal(neutral_eigenvalues(eig, 1e-5), [True, False, False, False, False])


def test_no_equilibrium_is_a_cell_not_an_exception(arm):
    # the nominal controller (no learning) diverges at tilt +0.8 (past atan mu, issue 18): the cell says so
    # (mifrenn, since the slide learns the normal (issue 28), is still moving there after 2 s: not at rest)
    out = spectral_radius(PAPER.with_(surface_tilt=0.8), "nominal", arm, settle=2.0)
    assert out["equilibrium"] is False and np.isnan(out["rho"]) and out["why"].startswith("no equilibrium")
    assert "diverged" in out["why"]
    # a settle run cut short is not at rest: refused, its speed and residual recorded
    out = spectral_radius(PAPER, "mifrenn", arm, settle=0.3)
    assert out["equilibrium"] is False and "not at rest" in out["why"] and out["max_speed"] > 1e-3
    assert out["fixed_point_residual"] > 0
    # a sensor that does not sample once a control period: refused in one line
    out = spectral_radius(PAPER.with_(**{"sensor.rate": 500.0}), "mifrenn", arm, settle=0.3)
    assert out["equilibrium"] is False and "500 Hz" in out["why"]
    # at rest: the residual and the speed are recorded with rho
    ok = spectral_radius(PAPER, "mifrenn", arm, settle=2.0)
    assert ok["equilibrium"] and ok["max_speed"] <= 1e-3 and ok["fixed_point_residual"] < 1e-4


def test_the_normal_prior_either_way_round_is_the_same_error(arm):
    # the true normal is e from the assumed one whether the truth or the assumption is turned
    import math

    from softtip_pin.studies.stability import prior_scenario

    for e in (-0.6, 0.4):
        a = prior_scenario(PAPER, "normal", e)
        b = prior_scenario(PAPER, "normal-assumed", e)
        n_true_a, n_hat_a = a.surface().n, np.asarray(a.nominal.normal)
        n_true_b, n_hat_b = b.surface().n, np.asarray(b.nominal.normal)
        bend = np.array([0.0, 1.0, 0.0])
        for nt, nh in ((n_true_a, n_hat_a), (n_true_b, n_hat_b)):
            signed = math.atan2(float(np.cross(nh, nt) @ bend), float(nh @ nt))
            assert signed == pytest.approx(-e, abs=1e-12)  # the same turn from assumed to true (about +y)
    # and the learner's convergence agrees (the table in docs/results.md): both converge at |e| <= 0.7
    from softtip_pin.sim.scenario import run_scenario
    from softtip_pin.studies.metrics import summarize

    for e in (-0.7, 0.6):
        got = [summarize(run_scenario(prior_scenario(PAPER, ax, e).with_(duration=3.0), "mifrenn", arm=arm))
               for ax in ("normal", "normal-assumed")]
        assert all(g["converged"] for g in got), [g["final_e_t"] for g in got]


def test_prior_axes_in_the_grid_and_a_refused_name(arm):
    from softtip_pin import ParameterError
    from softtip_pin.studies.stability import prior_scenario, run_grid

    cyl = prior_scenario(PAPER, "curvature", -10.0)
    assert cyl.surface_shape == "cylinder" and cyl.surface_radius == pytest.approx(0.1) and cyl.surface_inside
    assert prior_scenario(PAPER, "curvature", 0.0).surface_shape == "plane"
    with pytest.raises(ParameterError, match="prior axis"):
        run_grid(PAPER, "mifrenn", "spectral", [0.0], [1.0], prior="tilt")
    rows = run_grid(PAPER, "mifrenn", "spectral", [0.8], [1.0], settle=1.5, processes=1, prior="normal")
    assert rows[0]["prior"] == "normal" and rows[0]["rho"] is None and rows[0]["why"].startswith("no equilibrium")


def test_stability_command_normal_prior_marks_no_equilibrium(tmp_path, capsys):
    import csv

    from softtip_pin.cli import main

    assert main(["stability", "--prior", "normal", "--knowledge", "0,0.8", "--kv", "1", "--settle", "1.5",
                 "--processes", "1", "--out", str(tmp_path)]) == 0
    rows = {float(r["knowledge"]): r for r in csv.DictReader(open(tmp_path / "spectral.csv"))}
    assert float(rows[0.0]["rho"]) < 1.0 and rows[0.8]["rho"] == ""
    # the cell's reason, in one line (since issue 28 mifrenn is still moving there: "not at rest"; the
    # diverging reason is test_no_equilibrium_is_a_cell_not_an_exception's, on the nominal controller)
    line = [x for x in capsys.readouterr().err.splitlines() if "normal=+0.8" in x]
    assert len(line) == 1 and "rho = no equilibrium: " in line[0]
    assert (tmp_path / "spectral.png").stat().st_size > 0
