"""Curved surfaces in the scenarios, the CLI and the scene: press-sphere, contour following, the shape recovered."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

import softtip_pin as st
from softtip_pin.control.controllers import Setpoints
from softtip_pin.sim import kernel
from softtip_pin.sim.scenario import CONTOUR, CONTOUR_REPEAT, PRESS_SPHERE, run_scenario
from softtip_pin.studies.contour import contour_summary, fit_circle_or_sphere, recover_contact_points, traverse_mask

needs_kernel = pytest.mark.skipif(not kernel.available(), reason="compiled kernel unavailable")


@pytest.fixture(scope="module")
def contour_runs():
    """The contour scenario under the four controllers (kernel)."""
    if not kernel.available():
        pytest.skip("compiled kernel unavailable")
    return {c: run_scenario(CONTOUR, c) for c in ("mifrenn", "adaptive", "oracle")}


@needs_kernel
def test_contour_done_when_for_mifrenn(contour_runs, arm):
    """The issue's bar: ≥ 5 cm of arc, RMS normal error ≤ 5 % of f_d, no lift-off, shape error ≤ 0.5 mm."""
    r = contour_runs["mifrenn"]
    assert r.success and r.meta["surface"]["kind"] == "cylinder"
    s = contour_summary(r, arm, CONTOUR.nominal.radius, CONTOUR.nominal.young_modulus)
    print("\ncontour, mifrenn:", {k: s[k] for k in ("arc_length", "rms_normal_error", "lift_off_fraction",
                                                    "shape_error_rms", "recovered_radius")})
    assert s["arc_length"] >= 0.05
    assert s["rms_normal_error"] <= 0.05 * CONTOUR.setpoints.f_n
    assert s["lift_off_fraction"] == 0.0
    assert s["shape_error_rms"] <= 5e-4
    assert s["recovered_radius"] == pytest.approx(0.05, abs=2e-3)
    # the normal really turned along the traverse: over 1 rad
    n = r.o4 - r.o5
    ang = np.arctan2(n[:, 0], n[:, 2])
    assert np.ptp(ang[traverse_mask(r) & r.contact]) > 1.0


@needs_kernel
def test_the_recovery_reads_no_truth(contour_runs, arm):
    """The recovered points do not change when the rollout's true surface and true forces are wiped."""
    r = contour_runs["adaptive"]
    mask = traverse_mask(r) & r.contact
    pts, idx = recover_contact_points(r, arm, 0.015, 1e5, mask)
    blind = r.truncated(len(r))
    blind.meta["surface"] = {"kind": "plane", "point": [0, 0, 0], "normal": [0, 0, 1], "bend_axis": [0, 1, 0]}
    for f in ("o4", "o5", "op", "f_n", "f_t", "f_c", "lam", "p"):
        getattr(blind, f)[:] = np.nan
    pts2, idx2 = recover_contact_points(blind, arm, 0.015, 1e5, mask)
    assert np.array_equal(pts, pts2) and np.array_equal(idx, idx2) and len(pts) > 1000
    # and they are near the true contact points (the oracle's run: the recovery is the controllers' equal)
    ro = contour_runs["oracle"]
    po, io = recover_contact_points(ro, arm, 0.015, 1e5, traverse_mask(ro) & ro.contact)
    dist = np.linalg.norm(po - ro.o5[io], axis=1)
    # measured: median 10 µm, RMS 0.12 mm (along the surface, where the slide starts and the motion's
    # direction is not yet the friction's); off the surface (the shape error) far less
    assert np.median(dist) < 2e-5 and np.sqrt(np.mean(dist ** 2)) < 2e-4


def test_circle_and_sphere_fits(rng):
    th = rng.uniform(0, 1.2, 200)
    pts = np.column_stack([0.3 + 0.05 * np.cos(th), np.zeros(200), -0.1 + 0.05 * np.sin(th)])
    fit = fit_circle_or_sphere(pts + rng.normal(0, 1e-5, pts.shape) * [1, 0, 1])
    assert fit["radius"] == pytest.approx(0.05, abs=2e-4)
    np.testing.assert_allclose(fit["center"], [0.3, 0.0, -0.1], atol=3e-4)
    d = rng.normal(size=(300, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    fit = fit_circle_or_sphere(np.array([1.0, 2.0, 3.0]) + 0.2 * d)
    assert fit["radius"] == pytest.approx(0.2, rel=1e-9)
    assert fit_circle_or_sphere(pts[:3])["radius"] is None


@needs_kernel
def test_contour_mifrenn_learns_a_map_of_the_path(contour_runs):
    """The network's ψ̂ is a function of where the contact is: the learnt map follows the true normal's angle."""
    r = contour_runs["mifrenn"]
    mask = traverse_mask(r) & r.contact
    n = r.o4 - r.o5
    ang = np.arctan2(n[:, 0], n[:, 2])
    psi = r.internals["psi_hat"]
    late = mask & (r.t > 4.0)
    assert np.abs(psi[late] - ang[late]).max() < 0.15  # it tracks the turning normal (lags by its time constant)
    beta = r.internals["beta"][-1].reshape(2, -1)[0]  # ψ consequents over the path's 11 sets
    assert np.ptp(beta) > 0.8  # the rules the traverse visited hold different angles: a map, not a constant


@pytest.mark.skipif(not kernel.available(), reason="compiled kernel unavailable")
@pytest.mark.parametrize("controller", ["mifrenn", "adaptive", "oracle"])
def test_contour_repeat_reverses_and_both_backends_agree(controller):
    """There and back with legs of 2 s: the reversals and the sliding learning, kernel = Python."""
    sc = CONTOUR_REPEAT.with_(duration=6.5, **{"setpoints.slide_period": 2.0})
    a = run_scenario(sc, controller, backend="kernel")
    b = run_scenario(sc, controller, backend="python")
    assert a.meta["controller_compiled"]
    v = np.gradient(b.o4[:, 0], b.t)
    t = b.t
    assert (v[(t > 2.5) & (t < 3.5)].mean() < 0) and (v[(t > 4.6) & (t < 5.5)].mean() > 0)  # it came back
    import sys as _s
    from pathlib import Path

    _s.path.insert(0, str(Path(__file__).parent))
    from test_kernel import assert_agree

    # sliding while learning amplifies the backends' last-bit differences (1e-14 at 1.8 s, 1e-6 at 3.5 s: no
    # mode or gate decision differs): the rollouts agree to 1e-7 for the first second of sliding, and what
    # they show to a thousandth over the whole run
    n = int(np.searchsorted(b.t, 2.5))
    assert_agree(a.truncated(n), b.truncated(n), 1e-7)
    sa, sb = (contour_summary(x, st.load_arm(), 0.015, 1e5) for x in (a, b))
    for key in ("arc_length", "rms_normal_error", "lift_off_fraction"):
        assert sa[key] == pytest.approx(sb[key], rel=1e-3, abs=1e-9), key
    if controller != "oracle":
        assert np.nanmax(b.internals["rate_used"][b.t > 1.6]) > 0  # it learned while sliding


def test_slide_velocity_reverses_every_period():
    sp = Setpoints(slide_speed=0.01, slide_start=1.0, slide_period=2.0)
    assert [sp.slide_velocity(t) for t in (1.0, 2.9, 3.0, 4.9, 5.0)] == [0.01, 0.01, -0.01, -0.01, 0.01]
    assert Setpoints(slide_speed=0.01, slide_start=1.0).slide_velocity(1e4) == 0.01
    with pytest.raises(st.ParameterError, match="slide_period"):
        Setpoints(slide_period=0.0)


@needs_kernel
def test_press_sphere_every_controller_regulates():
    """Pressing on an unknown ball: the true N and T settle near the set-points for all but nominal."""
    for c in ("oracle", "adaptive", "mifrenn"):
        r = run_scenario(PRESS_SPHERE, c)
        tail = r.t > r.t[-1] - 0.5
        assert r.success and r.contact[tail].all()
        assert abs(r.f_n[tail].mean() - 1.0) < 0.02 and abs(r.f_t[tail].mean() - 0.3) < 0.02, c


def _run_cli(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "softtip_pin", "run", *args], capture_output=True, text=True,
                          timeout=timeout)


@needs_kernel
def test_cli_contour_writes_the_block_and_the_figure(tmp_path):
    out = tmp_path / "c"
    res = _run_cli("--scenario", "contour", "--controller", "mifrenn", "--no-html", "--out", str(out))
    assert res.returncode == 0, res.stderr
    s = json.loads((out / "summary.json").read_text())
    c = s["contour"]
    for key in ("arc_length", "rms_normal_error", "lift_off_fraction", "shape_error_rms"):
        assert isinstance(c[key], float), key
    assert c["arc_length"] >= 0.05 and c["shape_error_rms"] <= 5e-4
    assert s["surface"]["kind"] == "cylinder" and s["surface"]["radius"] == 0.05
    assert (out / "contour.png").stat().st_size > 10_000
    assert "contour: arc" in res.stdout and "the surface: a cylinder of radius 0.05 m" in res.stdout
    # a traverse is judged by its own criterion, not by a step response's settling (issue 25)
    assert c["held"] is True and s["judged_by"] == "contour.held" and s["converged"] is None
    assert "NO" not in res.stdout and "never" not in res.stdout


@needs_kernel
def test_cli_surface_flags_record_the_shape(tmp_path):
    out = tmp_path / "s"
    res = _run_cli("--surface", "sphere", "--surface-radius", "0.08", "--surface-inside", "--duration", "0.3",
                   "--no-html", "--out", str(out))
    assert res.returncode == 0, res.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["surface"]["kind"] == "sphere" and s["surface"]["inside"] is True and s["surface"]["radius"] == 0.08
    assert s["parameters"]["surface_shape"] == "sphere"
    assert "contour" not in s  # no exploration, no contour block


@pytest.mark.parametrize("args,word", [
    (("--surface", "sphere", "--surface-radius", "0"), "--surface-radius"),
    (("--surface", "cylinder", "--surface-radius", "-1"), "--surface-radius"),
    (("--surface", "sphere", "--surface-radius", "0.01"), "tip radius"),
    (("--surface-radius", "0.05"), "--surface sphere"),
    (("--surface-inside",), "--surface sphere"),
    (("--surface", "sphere", "--surface-inside", "--z0", "0.06"), "past its centre"),
    (("--surface", "sphere", "--z0", "-0.01"), "inside the surface"),
    (("--surface", "cone"), "invalid choice"),
])
def test_cli_bad_surface_values_are_one_line(tmp_path, args, word):
    res = _run_cli(*args, "--out", str(tmp_path / "bad"), timeout=120)
    assert res.returncode != 0
    assert word in res.stderr and "Traceback" not in res.stderr
    lines = [ln for ln in res.stderr.splitlines() if ln.strip() and not ln.startswith("usage")]
    assert len(lines) <= 2, res.stderr  # argparse prints its usage line, then one line
    assert not (tmp_path / "bad").exists()  # refused before any folder was made


@pytest.mark.parametrize("shape,inside", [("sphere", False), ("sphere", True), ("cylinder", False),
                                          ("cylinder", True), ("plane", False)])
def test_the_scene_draws_each_shape(tmp_path, shape, inside):
    """rollout.html for each kind; the per-frame normal is the true one at the sample's O4."""
    pytest.importorskip("meshcat")
    import softtip_viz as sv
    from softtip_viz.scene import Viewer

    sc = PRESS_SPHERE.with_(surface_shape=shape, surface_inside=inside)
    r = run_scenario(sc, "nominal", duration=0.2)
    path = sv.export_html(r, tmp_path / "r.html")
    assert path.stat().st_size > 10_000
    with Viewer(r, live=False) as v:
        k = len(r) - 1
        n, t1, t2 = v._local(r.o4[k])
        surf = st.Surface.from_description(r.meta["surface"])
        np.testing.assert_allclose(n, surf.normal_at(r.o4[k]) if surf.curved else surf.n, atol=1e-15)
        assert abs(float(n @ t1)) < 1e-12 and math.isclose(float(np.linalg.norm(t2)), 1.0)
