"""Surfaces from data (softtip_pin/physics/mesh_surface.py) against closed forms, finite differences and the laws.

The checks never read the module's own earlier output: the sphere's, the cylinder's and the plane's
formulas written here, the tessellation's sag bound R(1 − cos(θ/2)), central differences of φ and of n,
the energy law's conservation, and the primitive surfaces' rollouts.
"""

import math
import subprocess
import sys

import numpy as np
import pytest
import trimesh

import softtip_pin as st
from softtip_pin.exceptions import ParameterError, SofttipError
from softtip_pin.physics.mesh_surface import FACE, MAX_TRIANGLES, SurfaceFileError, heightmap_mesh
from softtip_pin.sim import kernel

BACKENDS = ["python", pytest.param("kernel", marks=pytest.mark.skipif(
    not kernel.available(), reason="compiled kernel unavailable"))]
R_TIP = 0.015


def _sag_and_angle(V: np.ndarray, F: np.ndarray, R: float) -> tuple[float, float]:
    """The largest sag R(1 − cos α) of the faces of a mesh inscribed in a sphere of R, and α.

    α is the angle a face's circumradius subtends from the centre (a triangle's version of the chord's
    θ/2): the face's plane is R cos α from the centre, so R ≤ distance of the mesh ≤ R along every ray
    is off by at most the sag, and a face's normal is within α of every direction through the face.
    """
    a, b, c = (np.linalg.norm(V[F[:, i]] - V[F[:, (i + 1) % 3]], axis=1) for i in range(3))
    area = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    rc = float((a * b * c / (4.0 * area)).max())
    alpha = math.asin(min(1.0, rc / R))
    return R * (1.0 - math.cos(alpha)), alpha


def _ico(sub=4, R=0.06):
    return trimesh.creation.icosphere(subdivisions=sub, radius=R)


# --- φ, n, H against the closed forms ----------------------------------------------------------------

def test_sphere_mesh_against_the_sphere(rng):
    R, c = 0.06, np.array([0.2, -0.1, 0.05])
    m = _ico(4, R)
    s = st.Surface.mesh(m, position=c)
    sag, theta = _sag_and_angle(np.asarray(m.vertices), np.asarray(m.faces), R)
    # the faces of an inscribed mesh are at most the sag inside the sphere: φ_sphere ≤ φ_mesh ≤ φ_sphere + sag
    for _ in range(200):
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        x = c + d * (R + rng.uniform(0.001, 0.03))
        phi, n, H = s.local(x)
        phi_true = np.linalg.norm(x - c) - R
        assert phi_true - 1e-12 <= phi <= phi_true + sag + 1e-12
        assert math.acos(min(1.0, float(n @ d))) <= theta
        assert abs(np.linalg.norm(n) - 1.0) < 1e-12 and np.abs(H @ n).max() < 1e-9
    # inside: negative, as the sphere
    assert s.phi(c + np.array([0.0, 0.0, R - 0.01])) < 0.0


def test_cylinder_mesh_against_the_cylinder(rng):
    R, c = 0.05, np.array([0.0, 0.0, 0.0])
    m = trimesh.creation.cylinder(radius=R, height=0.4, sections=256)  # axis z, closed by caps at ±0.2
    s = st.Surface.mesh(m, position=c, rpy=(math.pi / 2, 0.0, 0.0))  # roll 90°: the axis along y
    V = np.asarray(m.vertices)
    side = np.abs(np.hypot(V[:, 0], V[:, 1]) - R) < 1e-12
    assert side.sum() > 0
    theta = 2 * math.pi / 256
    sag = R * (1 - math.cos(theta / 2))
    for _ in range(100):
        a = rng.uniform(0, 2 * math.pi)
        y = rng.uniform(-0.1, 0.1)
        rho = R + rng.uniform(0.001, 0.02)
        x = np.array([rho * math.cos(a), y, rho * math.sin(a)])
        phi, n, H = s.local(x)
        assert rho - R - 1e-12 <= phi <= rho - R + sag + 1e-12
        radial = np.array([math.cos(a), 0.0, math.sin(a)])
        assert math.acos(min(1.0, float(n @ radial))) <= theta
        assert abs(n[1]) < 1e-12  # no component along the axis on the side


def test_tilted_plane_heightmap_is_exact(rng):
    """A plane is exact on any grid: φ, n to rounding, H zero, even straight above the grid lines."""
    a, b, z0 = 0.2, -0.1, 0.01
    x0, y0, dx, dy = -0.05, -0.04, 1e-3, 1e-3
    i, j = np.meshgrid(np.arange(101), np.arange(81), indexing="ij")
    Z = a * (x0 + i * dx) + b * (y0 + j * dy)
    s = st.Surface.heightmap(Z, (dx, dy), (x0, y0, z0))
    nz = np.array([-a, -b, 1.0]) / math.sqrt(a * a + b * b + 1.0)
    pts = [np.array([rng.uniform(-0.04, 0.04), rng.uniform(-0.03, 0.03), 0.0]) for _ in range(100)]
    pts += [np.array([x0 + 37 * dx, y0 + 40 * dy, 0.0]), np.array([0.003, y0 + 40 * dy, 0.0])]  # a vertex, a line
    for p in pts:
        h = rng.uniform(0.001, 0.02)
        surf = np.array([p[0], p[1], z0 + a * p[0] + b * p[1]])
        x = surf + h * nz
        phi, n, H = s.local(x)
        assert abs(phi - h) < 1e-12 and np.abs(n - nz).max() < 1e-12
        assert np.all(H == 0.0)
    assert s.phi(np.array([0.0, 0.0, z0 - 0.005])) < 0.0  # below the sheet


def test_sphere_cap_heightmap_within_the_sag(rng):
    """A spherical cap z = √(R² − x² − y²) sampled on a 1 mm grid: the grid's facets within their sag."""
    R, h = 0.1, 1e-3
    xs = np.arange(-30, 31) * h
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    Z = np.sqrt(R * R - X * X - Y * Y)
    s = st.Surface.heightmap(Z, (h, h), (xs[0], xs[0], 0.0))
    V, F = heightmap_mesh(Z, (h, h), (xs[0], xs[0], 0.0))
    sag, theta = _sag_and_angle(V, F, R)
    # a convex cap split along one diagonal everywhere has slightly concave diagonals in two quadrants:
    # recorded, and less than the angle a cell subtends (h/R), far below the 2° limit
    assert 0.0 < s.describe()["max_concave_turn_deg"] < math.degrees(h / R)
    for _ in range(100):
        d = np.array([rng.uniform(-0.15, 0.15), rng.uniform(-0.15, 0.15), 1.0])
        d /= np.linalg.norm(d)
        x = d * (R + rng.uniform(0.002, 0.02))
        phi, n, _ = s.local(x)
        phi_true = np.linalg.norm(x) - R
        assert phi_true - 1e-12 <= phi <= phi_true + sag + 1e-12
        assert math.acos(min(1.0, float(n @ d))) <= theta


# --- n = ∇φ and H = ∇n by finite differences, away from the regions' boundaries -----------------------

@pytest.mark.parametrize("which", ["icosphere", "bumps"])
def test_normal_and_hessian_against_finite_differences(which, rng):
    if which == "icosphere":
        s = st.Surface.mesh(_ico(3, 0.05))
        def sample():
            d = rng.normal(size=3)
            return d / np.linalg.norm(d) * (0.05 + rng.uniform(0.003, 0.02))
    else:
        xs = np.arange(-20, 21) * 2e-3
        X, Y = np.meshgrid(xs, xs, indexing="ij")
        s = st.Surface.heightmap(0.004 * np.exp(-(X ** 2 + Y ** 2) / (2 * 0.02 ** 2)), (2e-3, 2e-3),
                                 (xs[0], xs[0], 0.0), max_concave_turn=math.radians(10))
        def sample():
            return np.array([rng.uniform(-0.02, 0.02), rng.uniform(-0.02, 0.02), 0.004 + rng.uniform(0.005, 0.015)])
    h = 1e-7
    kinds = set()
    checked = 0
    for _ in range(150):
        x = sample()
        phi, n, H = s.local(x)
        _, _, tri, region = s.feature(x)
        same = all(s.feature(x + h * e)[2:] == (tri, region) and s.feature(x - h * e)[2:] == (tri, region)
                   for e in np.eye(3))
        if not same:
            continue  # a region's boundary within h: φ is C¹ there, H jumps
        checked += 1
        kinds.add("face" if region == FACE else ("edge" if region <= 3 else "vertex"))
        g = np.array([(s.phi(x + h * e) - s.phi(x - h * e)) / (2 * h) for e in np.eye(3)])
        assert np.abs(g - n).max() < 1e-6
        Hfd = np.column_stack([(s.local(x + h * e)[1] - s.local(x - h * e)[1]) / (2 * h) for e in np.eye(3)])
        assert np.abs(Hfd - H).max() < 1e-5 * max(1.0, np.abs(H).max())
        assert np.abs(H - H.T).max() < 1e-12
    assert checked > 100 and ({"face", "edge", "vertex"} if which == "icosphere" else {"face", "edge"}) <= kinds


# --- concave edges, bad input, bounds ----------------------------------------------------------------

def test_concave_edges_refused_above_the_limit_and_recorded_below():
    xs = np.arange(0, 21) * 1e-3
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    groove = np.abs(X - 0.01) * math.tan(math.radians(10))  # a V groove: the normal turns by 20° at its bottom
    with pytest.raises(ParameterError, match=r"concave edge at \[0\.01"):
        st.Surface.heightmap(groove, (1e-3, 1e-3), (0.0, 0.0, 0.0))
    bowl = ((X - 0.01) ** 2 + (Y - 0.01) ** 2) / (2 * 0.2)  # a bowl of radius 0.2 m: 0.3° between cells
    d = st.Surface.heightmap(bowl, (1e-3, 1e-3), (0.0, 0.0, 0.0)).describe()
    assert d["concave_edges"] > 0 and 0.0 < d["max_concave_turn_deg"] < 2.0 and d["worst_concave_at"] is not None


def test_bad_meshes_refused(tmp_path):
    with pytest.raises(SurfaceFileError, match="no such file"):
        st.Surface.mesh(tmp_path / "none.stl")
    obj = tmp_path / "evil.obj"
    obj.write_text("mtllib /etc/passwd\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    with pytest.raises(SurfaceFileError, match="outside"):
        st.Surface.mesh(obj)
    stl = tmp_path / "nan.stl"
    stl.write_text("solid s\nfacet normal 0 0 1\nouter loop\nvertex 0 0 nan\nvertex 1 0 0\nvertex 0 1 0\n"
                   "endloop\nendfacet\nendsolid s\n")
    with pytest.raises(SofttipError):
        st.Surface.mesh(stl)
    openm = tmp_path / "open.stl"
    trimesh.Trimesh(vertices=[[0, 0, 0], [1, 0, 0], [0, 1, 0]], faces=[[0, 1, 2]]).export(openm)
    with pytest.raises(ParameterError, match="not closed"):
        st.Surface.mesh(openm)
    (tmp_path / "junk.stl").write_bytes(b"\x00" * 100)
    with pytest.raises(SofttipError):
        st.Surface.mesh(tmp_path / "junk.stl")


def test_bounds_stated_before_building():
    """Refused from the shape alone (the arrays are never allocated: broadcast views), with the estimate."""
    n = int(math.isqrt(MAX_TRIANGLES // 2)) + 10
    with pytest.raises(ParameterError, match="GB"):
        st.Surface.heightmap(np.broadcast_to(np.zeros(1), (n, n)), (1e-3, 1e-3))
    with pytest.raises(ParameterError, match="GB"):
        st.Surface.heightmap(np.broadcast_to(np.zeros(1), (10_000, 10_000)), (1e-3, 1e-3))


def test_describe_and_rebuild(tmp_path):
    p = tmp_path / "ball.stl"
    _ico(3, 0.05).export(p)
    s = st.Surface.mesh(p, position=(0.1, 0.0, -0.05), scale=1.0)
    d = s.describe()
    assert d["kind"] == "mesh" and d["triangles"] == 1280 and d["file"] == str(p.resolve())
    assert abs(d["bounds"][1][2] - 0.0) < 1e-9 and len(d["content_hash"]) == 16
    again = st.Surface.from_description(d)
    assert again.content_hash == s.content_hash
    x = np.array([0.11, 0.01, 0.02])
    assert again.local(x)[0] == s.local(x)[0]
    assert s.coal_geometry().num_tris == 1280 and len(s.trimesh().faces) == 1280


# --- the kernel against the reference -----------------------------------------------------------------

@pytest.mark.skipif(not kernel.available(), reason="compiled kernel unavailable")
@pytest.mark.parametrize("which", ["icosphere", "heightmap"])
def test_kernel_mesh_local_equals_python(which, arm, rng):
    if which == "icosphere":
        s = st.Surface.mesh(_ico(4, 0.06), position=(0.55, 0.0, -0.06))
    else:
        xs = np.arange(-20, 21) * 2e-3
        X, Y = np.meshgrid(xs, xs, indexing="ij")
        s = st.Surface.heightmap(0.004 * np.exp(-(X ** 2 + Y ** 2) / 8e-4), (2e-3, 2e-3), (0.55 + xs[0], xs[0], 0.0))
    from softtip_pin.physics.plant import Plant
    kp = kernel.kernel_plant(Plant(arm, st.SoftTip(), s))
    k = kernel._load()
    worst = 0.0
    for _ in range(300):
        x = np.array([0.55, 0.0, 0.0]) + rng.normal(size=3) * np.array([0.03, 0.03, 0.02]) + [0, 0, 0.01]
        phi, n, H = s.local(x)
        kphi, kn, kH = k.mesh_local(kp, x)
        worst = max(worst, abs(kphi - phi), np.abs(kn - n).max(), np.abs(kH - H).max() * 1e-3)
    assert worst <= 1e-12, worst


# --- rollouts: against the sphere, the plane, the energy law --------------------------------------------

def _push_case(arm):
    from softtip_pin.studies.bench import CheapController, contact_push

    q0 = st.planar_ik(0.55, R_TIP - 0.0005, -math.pi / 2 + 0.3)
    return q0, CheapController(arm, kv=1.0, push=contact_push(arm, q0, 2.0))


@pytest.mark.slow
@pytest.mark.parametrize("backend", BACKENDS)
def test_icosphere_presses_as_the_sphere(arm, backend, tmp_path):
    """81 920 faces, R = 6 cm: a constant push at μ = 1 gives the sphere's normal force and tip path."""
    q0, ctrl = _push_case(arm)
    c = arm.tip_position(q0) - np.array([0.0, 0.0, R_TIP - 0.0005 + 0.06])
    tip = st.SoftTip(friction=1.0)
    ref = st.simulate(arm, tip, st.Surface.sphere(c, 0.06), ctrl, q0, duration=2.0, backend=backend)
    mesh = st.Surface.mesh(_ico(6, 0.06), position=c)
    assert len(mesh.faces) == 81920
    _, ctrl = _push_case(arm)
    r = st.simulate(arm, tip, mesh, ctrl, q0, duration=2.0, backend=backend)
    assert ref.success and r.success and ref.contact.all()
    peak = float(np.nanmax(np.abs(ref.f_n)))
    df = float(np.nanmax(np.abs(r.f_n - ref.f_n)))
    dpath = float(np.abs(r.o4 - ref.o4).max())
    print(f"\nicosphere vs sphere ({backend}): max |ΔN| {df:.3e} N = {100 * df / peak:.3f} % of the peak "
          f"{peak:.3f} N; max |Δ tip path| {dpath * 1e3:.4f} mm")
    assert df <= 0.02 * peak and dpath <= 1e-4


@pytest.mark.parametrize("backend", BACKENDS)
def test_tilted_plane_heightmap_gives_the_planes_forces(arm, backend):
    q0, ctrl = _push_case(arm)
    tilt = 0.1
    o4 = arm.tip_position(q0)
    plane = st.Surface.planar(height=o4[2] - (R_TIP - 0.0005) / math.cos(tilt), tilt=tilt, pivot_x=o4[0])
    n, s0 = plane.n, plane.s0
    x0, y0, h = o4[0] - 0.05, -0.02, 1e-3
    i, j = np.meshgrid(np.arange(101), np.arange(41), indexing="ij")
    X, Y = x0 + i * h, y0 + j * h
    Z = s0[2] - (n[0] * (X - s0[0]) + n[1] * (Y - s0[1])) / n[2]
    hm = st.Surface.heightmap(Z, (h, h), (x0, y0, 0.0))
    tip = st.SoftTip(friction=1.0)
    ref = st.simulate(arm, tip, plane, ctrl, q0, duration=0.5, backend=backend)
    _, ctrl = _push_case(arm)
    r = st.simulate(arm, tip, hm, ctrl, q0, duration=0.5, backend=backend)
    assert ref.success and r.success and ref.contact.any()
    assert float(np.nanmax(np.abs(r.f_n - ref.f_n))) < 1e-6
    assert float(np.nanmax(np.abs(r.f_t - ref.f_t))) < 1e-6


def _swing_drift(arm, backend, sub, dt):
    """The passive frictionless swing of test_curved's "sphere" case onto an icosphere: drift / peak elastic."""
    low = arm.tip_position(np.array([-math.pi / 2, 0.0, 0.0]))
    z = np.array([0.0, 0.0, 1.0])
    bump = low + (0.012 - R_TIP) * z
    q0 = np.array([-math.pi / 2 + 0.2, -0.1, 0.2])
    surface = st.Surface.mesh(_ico(sub, 0.05), position=bump - 0.05 * z)
    r = st.simulate(arm, st.SoftTip(law="energy", friction=0.0), surface, st.zero_torque, q0, duration=0.6,
                    dt=dt, integrator="rk4", backend=backend)
    c = r.contact.astype(int)
    assert r.success and (np.diff(c) == 1).any(), "it must touch"
    peak = float(np.nanmax(r.elastic))
    assert peak > 1e-3
    return float(np.ptp(r.energy)) / peak


@pytest.mark.xfail(strict=True, reason="measured 7.6e-4 (both backends): H jumps where the closest feature changes "
                   "(0 on a face, ~1/φ on an edge's wedge), so the energy law's curvature force jumps there and a "
                   "fixed-step rk4 loses O(dt) at each crossing (docs/model.md, surfaces from data)")
@pytest.mark.parametrize("backend", BACKENDS)
def test_energy_conserved_passive_frictionless_on_a_mesh(arm, backend):
    """rk4 at 0.1 ms, energy law, μ = 0, a swing onto a convex mesh: the energy within 1e-5 of the peak elastic."""
    drift = _swing_drift(arm, backend, 5, 1e-4)
    print(f"\nmesh ({backend}): energy drift {drift:.2e} of the peak elastic energy")
    assert drift < 1e-5


@pytest.mark.parametrize("backend", BACKENDS)
def test_mesh_energy_error_is_the_integrators_first_order_at_crossings(arm, backend):
    """The field is conservative: the drift halves with the step (O(dt), the crossings), it is not a wrong H.

    A force that is not a gradient (a wrong H, a sign) would leave a drift that does not vanish with dt.
    """
    d1, d2 = _swing_drift(arm, backend, 3, 1e-4), _swing_drift(arm, backend, 3, 5e-5)
    print(f"\nmesh ({backend}): energy drift {d1:.2e} at 0.1 ms, {d2:.2e} at 0.05 ms")
    assert 1.5 < d1 / d2 < 2.7


# --- the command line ---------------------------------------------------------------------------------

def _cli(*argv, cwd):
    return subprocess.run([sys.executable, "-m", "softtip_pin", *argv], capture_output=True, text=True, cwd=cwd,
                          timeout=600)


def test_cli_runs_on_a_mesh(tmp_path):
    _ico(5, 0.06).export(tmp_path / "ball.stl")
    res = _cli("run", "--surface", "mesh", "--surface-file", "ball.stl", "--surface-position", "0.55", "0", "-0.06",
               "--duration", "0.5", "--no-html", "--out", "o", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "a mesh of 20480 triangles" in res.stdout
    import json

    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["touched"] and s["surface"]["kind"] == "mesh" and s["surface"]["triangles"] == 20480
    assert s["surface"]["content_hash"] and s["surface"]["bounds"]


@pytest.mark.parametrize("content", [None, "mtllib ../../etc/passwd\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"])
def test_cli_bad_mesh_is_one_line_and_exit_2(tmp_path, content):
    name = "missing.stl" if content is None else "evil.obj"
    if content is not None:
        (tmp_path / name).write_text(content)
    res = _cli("run", "--surface", "mesh", "--surface-file", name, "--duration", "0.1", "--no-html", "--out", "o",
               cwd=tmp_path)
    assert res.returncode == 2 and res.stderr.startswith("softtip: error:") and res.stderr.count("\n") == 1
    assert not (tmp_path / "o").exists()


@pytest.mark.skipif(not kernel.available(), reason="compiled kernel unavailable")
@pytest.mark.parametrize("controller,law,mu,integrator", [("mifrenn", "seed", 1.0, "heun"),
                                                          ("oracle", "energy", 0.3, "rk4"),
                                                          ("adaptive", "energy", math.inf, "euler"),
                                                          ("nominal", "seed", 0.0, "heun")])
def test_kernel_rollout_on_a_mesh_equals_python(tmp_path, controller, law, mu, integrator):
    """The paper scenario on a 5 120-face ball: every logged field of the two backends within 1e-12 (relative)."""
    from softtip_pin.sim.rollout import ARRAY_FIELDS
    from softtip_pin.sim.scenario import PAPER, run_scenario

    _ico(4, 0.06).export(tmp_path / "ball.stl")
    sc = PAPER.with_(surface_shape="mesh", surface_file=str(tmp_path / "ball.stl"), surface_position=(0.55, 0.0, -0.06),
                     tip=st.SoftTip(law=law, friction=mu))
    a, b = (run_scenario(sc, controller, backend=bk, duration=0.4, integrator=integrator)
            for bk in ("kernel", "python"))
    assert a.meta["backend"] == "kernel" and b.meta["backend"] == "python"
    assert (a.success, a.message) == (b.success, b.message) and a.contact.any()
    for f in ARRAY_FIELDS:
        x, y = np.asarray(getattr(a, f), float), np.asarray(getattr(b, f), float)
        both = np.isfinite(x) & np.isfinite(y)
        assert (np.isnan(x) == np.isnan(y)).all(), f
        assert np.all(np.abs(x[both] - y[both]) <= 1e-12 * np.maximum(1.0, np.abs(y[both]))), f


def test_the_scene_draws_the_triangles(tmp_path):
    """rollout.html's and softtip live's scene: the mesh's own vertices and faces as one buffer geometry."""
    from softtip_viz.live import _recording_window
    from softtip_viz.scene import Viewer

    from softtip_pin.sim.scenario import PAPER, run_scenario

    _ico(3, 0.06).export(tmp_path / "ball.stl")
    sc = PAPER.with_(surface_shape="mesh", surface_file=str(tmp_path / "ball.stl"), surface_position=(0.55, 0.0, -0.06))
    r = run_scenario(sc, "oracle", duration=0.05, backend="python")
    w = _recording_window()
    Viewer(r, live=False, window=w)
    nv, nf = 642, 1280  # an icosphere of 3 subdivisions
    sizes = [len(c) for c in w.scene() if b"BufferGeometry" in c and b"surface" in c]
    assert sizes and max(sizes) >= 12 * (nv + nf)  # float32 vertices and uint32 faces


def test_pickled_as_its_triangles(rng):
    """Worker processes: a mesh pickles as its triangles, the tree rebuilt, the same field."""
    import pickle

    s = st.Surface.mesh(_ico(2, 0.05), position=(0.1, 0.0, 0.0))
    t = pickle.loads(pickle.dumps(s))
    for _ in range(20):
        x = np.array([0.1, 0.0, 0.0]) + rng.normal(size=3) * 0.05
        a, b = s.local(x), t.local(x)
        assert a[0] == b[0] and np.array_equal(a[1], b[1]) and np.array_equal(a[2], b[2])
