"""Every link against the surface (docs/scene.md): depths against closed forms of the shipped arm's geometry,
the tip and the mount excluded, the record and the stop the same on both backends, the CLI's block and line."""

import json
import math

import numpy as np
import pytest

from softtip_pin import load_arm
from softtip_pin.physics.contact import SoftTip
from softtip_pin.physics.link_contacts import LinkCheck
from softtip_pin.physics.surface import Surface
from softtip_pin.robot.arm_params import DEFAULT_ARM
from softtip_pin.robot.geometry import collision_geometry
from softtip_pin.sim import kernel
from softtip_pin.sim.link_watch import rollout_link_contacts, simulate_watched
from softtip_pin.sim.simulate import simulate, zero_torque

L1, L2, L3, RHO = DEFAULT_ARM.l1, DEFAULT_ARM.l2, DEFAULT_ARM.l3, DEFAULT_ARM.link_radius
HUB = 1.3 * RHO


@pytest.fixture(scope="module")
def arm():
    return load_arm()


@pytest.fixture(scope="module")
def geometry(arm):
    return collision_geometry(arm)


def _joints(q):
    """The shipped arm's joint positions (x, z) and link angles from its kinematics (angles from +x to +z)."""
    a1, a2, a3 = q[0], q[0] + q[1], q[0] + q[1] + q[2]
    j2 = np.array([L1 * math.cos(a1), L1 * math.sin(a1)])
    j3 = j2 + L2 * np.array([math.cos(a2), math.sin(a2)])
    return j2, j3, (a1, a2, a3)


def test_the_tip_and_the_mount_are_not_checked(geometry):
    assert geometry.tip_links == ["tip"]
    assert geometry.mount_links == ["base"]
    assert geometry.checked_links == ["link1", "link2", "link3"]
    assert "tip" in geometry.links  # the tip's sphere is in the model, only not checked


def test_elbow_below_the_table_closed_form(arm, geometry):
    q = np.array([-0.3, 1.3, -1.0])  # link 1 down into the table, link 2 up at 1 rad, link 3 level
    j2, j3, (a1, a2, a3) = _joints(q)
    check = LinkCheck(arm, Surface.planar(height=0.0), geometry)
    d = dict(zip(check.link_names, check.depths(q), strict=True))
    # link 1: its cylinder's far rim, ρ cos a1 under its end; link 2: its hub at the elbow (deeper than its rim)
    assert d["link1"] == pytest.approx(-(L1 * math.sin(a1)) + RHO * math.cos(a1), abs=1e-12)
    assert d["link2"] == pytest.approx(HUB - j2[1], abs=1e-12)
    assert HUB - j2[1] > -j2[1] + RHO * abs(math.cos(a2))
    # link 3 level above, clear of the table by its hub's bottom (j3 − HUB): the broad phase's bound is no more
    assert -(j3[1] - HUB) - 1e-12 <= d["link3"] < 0 < d["link2"]
    exact = LinkCheck(arm, Surface.planar(height=j3[1] - HUB), geometry)  # the table raised to touch the hub
    assert dict(zip(exact.link_names, exact.depths(q), strict=True))["link3"] == pytest.approx(0.0, abs=1e-12)


def test_support_points_agree_with_coal_halfspace_on_meshes():
    import coal
    import pinocchio as pin

    from softtip_pin.robot.robots import load_robot

    ur5 = load_robot("ur5")
    ur5 = ur5[0] if isinstance(ur5, tuple) else ur5
    g = collision_geometry(ur5)
    plane = Surface.plane(point=(0.0, 0.0, 0.25), normal=(0.3, 0.1, 1.0))
    check = LinkCheck(ur5, plane, g)
    hs, T = plane.collision_object()
    req = coal.DistanceRequest()
    req.enable_signed_distance = True
    rng = np.random.default_rng(3)
    gd, data = g.model.createData(), ur5.model.createData()
    for _ in range(4):
        q = ur5.neutral() + rng.uniform(-1.5, 1.5, ur5.nq)
        pin.framesForwardKinematics(ur5.model, data, q)
        pin.updateGeometryPlacements(ur5.model, data, g.model, gd)
        mine = check.object_depths(q)
        for k, i in enumerate(check.objects):
            ref = -coal.distance(g.model.geometryObjects[i].geometry, gd.oMg[i], hs, T, req, coal.DistanceResult())
            o = g.model.geometryObjects[i]
            if not hasattr(o.geometry, "vertices"):  # ee_link's box: coal's own primitive, exact
                assert mine[k] == pytest.approx(ref, abs=1e-9) if mine[k] > -0.02 else mine[k] >= ref - 1e-12
                continue
            M = gd.oMg[i]
            V = np.asarray(o.geometry.vertices()) @ np.asarray(M.rotation).T + np.asarray(M.translation)
            deepest = float(np.max(-(V - plane.s0) @ plane.n))  # the deepest vertex, placed by Pinocchio
            if ref >= 0.0:  # coal's penetrating mesh query stops at its first overlapping triangle: a bound
                assert mine[k] == pytest.approx(deepest, abs=1e-12) and mine[k] >= ref - 1e-9
            else:  # clear: coal's distance is the deepest vertex's; the check gives it or the broad phase's bound
                assert deepest == pytest.approx(ref, abs=1e-9)
                assert deepest - 1e-12 <= mine[k] < 0


@pytest.mark.parametrize("shape", ["sphere", "cylinder"])
def test_a_ball_and_a_cylinder_under_the_elbow(arm, geometry, shape):
    q = np.array([0.5, 0.0, -1.2])
    j2, _, (a1, _, _) = _joints(q)
    R, pen = 0.01, 0.005
    down = np.array([math.sin(a1), -math.cos(a1)])  # perpendicular to links 1 and 2, below them
    c2 = j2 + (HUB + R - pen) * down
    c = (c2[0], 0.0, c2[1])
    s = Surface.sphere(c, R) if shape == "sphere" else Surface.cylinder(c, (0.0, 1.0, 0.0), R)
    check = LinkCheck(arm, s, geometry)
    d = dict(zip(check.link_names, check.depths(q), strict=True))
    assert d["link2"] == pytest.approx(pen, abs=1e-7)  # the elbow's hub, 5 mm into it
    # link 1's cylinder: its axis passes HUB + R - pen from the centre, its surface ρ from the axis
    assert d["link1"] == pytest.approx(R - (HUB + R - pen - RHO), abs=1e-7)
    assert d["link1"] < 0


@pytest.mark.parametrize("shape", ["sphere", "cylinder"])
def test_inside_a_bowl_and_a_pipe(arm, geometry, shape):
    q = np.zeros(3)  # straight along +x: link 3's end rim is the farthest from the origin
    Rb = 0.5
    s = Surface.sphere((0, 0, 0), Rb, inside=True) if shape == "sphere" else \
        Surface.cylinder((0, 0, 0), (0, 1, 0), Rb, inside=True)
    d = dict(zip(LinkCheck(arm, s, geometry).link_names, LinkCheck(arm, s, geometry).depths(q), strict=True))
    far = L1 + L2 + L3
    assert d["link3"] == pytest.approx(math.hypot(far, RHO) - Rb, abs=1e-12)
    assert d["link2"] == pytest.approx(math.hypot(L1 + L2, RHO) - Rb, abs=1e-12)
    assert d["link1"] < 0


def test_only_the_tip_touching_is_no_event(arm, geometry):
    from softtip_pin.sim.scenario import SCENARIOS

    sc, arm_, _ = SCENARIOS["paper"].prepared()
    q0, _ = sc.initial_state(arm_)
    surface = sc.surface()
    assert surface.phi(arm_.tip_position(q0)) <= sc.tip.radius + 1e-9  # the tip touches
    d = LinkCheck(arm_, surface, geometry).depths(q0)
    assert np.all(d < 0)


def _falling(backend, stop=None):
    """The shipped arm let fall from level onto a plane 0.2 m down: the tip lands, then link 3's rim."""
    arm = load_arm()
    surface = Surface.planar(height=-0.2)
    tip = SoftTip(radius=DEFAULT_ARM.tip_radius)
    q0 = np.zeros(3)
    kw = dict(duration=0.6, dt=1e-3, backend=backend, control_period=2e-3, raise_on_error=False)
    if stop is None:
        return arm, surface, simulate(arm, tip, surface, zero_torque, q0, **kw)
    from softtip_pin.physics.plant import Plant

    kw.pop("raise_on_error")
    return arm, surface, simulate_watched(arm, Plant(arm, tip, surface), zero_torque, q0, stop=stop,
                                          chunk_periods=7, raise_on_error=False, **kw)


BACKENDS = ["python"] + (["kernel"] if kernel.available() else [])


def test_both_backends_give_the_same_events():
    events = {}
    for backend in BACKENDS:
        arm, surface, r = _falling(backend)
        events[backend] = rollout_link_contacts(r, arm, surface)
    ev = events["python"]
    assert ev, "the falling arm touches the plane with a link"
    assert all(e["link"] != "tip" for e in ev)
    for backend in BACKENDS[1:]:
        other = events[backend]
        assert [e["link"] for e in other] == [e["link"] for e in ev]
        assert [e["t_first"] for e in other] == [e["t_first"] for e in ev]
        for a, b in zip(other, ev, strict=True):
            assert a["max_depth"] == pytest.approx(b["max_depth"], abs=1e-9)
    # every event time is a control instant (2 ms)
    assert all(abs(e["t_first"] / 2e-3 - round(e["t_first"] / 2e-3)) < 1e-9 for e in ev)


@pytest.mark.parametrize("backend", BACKENDS)
def test_stop_on_link_contact_ends_at_the_first_events_control_period(backend):
    arm, surface, full = _falling(backend)
    first = rollout_link_contacts(full, arm, surface)[0]
    _, _, stopped = _falling(backend, stop=True)
    assert not stopped.success and stopped.message.startswith("stopped at t = ")
    assert first["link"] in stopped.message
    assert stopped.t[-1] == pytest.approx(first["t_first"], abs=1e-12)
    n = len(stopped)
    assert np.array_equal(stopped.q, full.q[:n])  # the rollout a loop stopped there logs
    assert stopped.meta["link_contacts"][0]["link"] == first["link"]
    _, _, watched = _falling(backend, stop=False)  # watched to the end: the same bits as one call
    assert np.array_equal(watched.q, full.q)
    assert watched.meta["link_contacts"] == rollout_link_contacts(full, arm, surface)


@pytest.mark.slow
def test_cli_summary_block_line_and_stop(tmp_path, capsys):
    from softtip_pin.cli import main

    out = tmp_path / "run"
    code = main(["run", "--theta0", "1.0", "--duration", "0.3", "--no-html", "--out", str(out)])
    text = capsys.readouterr().out
    assert code == 0
    s = json.loads((out / "summary.json").read_text())
    links = [e["link"] for e in s["link_contacts"]]
    assert "link3" in links and "tip" not in links  # link 3's end rim at a 1 rad contact angle
    assert all(set(e) == {"link", "t_first", "max_depth"} for e in s["link_contacts"])
    assert sum(line.startswith("link contact: ") for line in text.splitlines()) == len(links)
    out2 = tmp_path / "stop"
    code = main(["run", "--theta0", "1.0", "--duration", "0.3", "--no-html", "--out", str(out2),
                 "--stop-on-link-contact"])
    text = capsys.readouterr().out
    assert code == 0
    s2 = json.loads((out2 / "summary.json").read_text())
    t_first = min(e["t_first"] for e in s2["link_contacts"])
    assert s2["message"].startswith("stopped at t = ") and s2["success"] is False
    assert s2["duration"] == pytest.approx(t_first, abs=1e-12)
    assert "the run stopped there" in text


def test_a_collision_mesh_outside_the_robots_folder_is_one_line(tmp_path, capsys):
    from softtip_pin.cli import main
    from softtip_pin.exceptions import URDFError
    from softtip_pin.robot.resources import shipped_urdf_path

    outside = tmp_path / "outside.stl"
    outside.write_text("solid x\nendsolid x\n")
    robot = tmp_path / "robot"
    robot.mkdir()
    (robot / "m.stl").symlink_to(outside)  # inside by name, outside once resolved
    text = shipped_urdf_path().read_text().replace(
        '<collision name="link2_collision">',
        '<collision name="evil"><geometry><mesh filename="m.stl"/></geometry></collision>\n'
        '    <collision name="link2_collision">')
    (robot / "a.urdf").write_text(text)
    arm = load_arm(robot / "a.urdf")
    with pytest.raises(URDFError):
        collision_geometry(arm)
    code = main(["run", "--urdf", str(robot / "a.urdf"), "--tip-frame", "tip", "--no-html", "--duration", "0.01",
                 "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2 and "--no-link-check" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out" / "summary.json").exists()


def _point_mesh_distance(p, V, F):
    """The distance from p to a triangle mesh (V vertices, F faces), brute force over every triangle."""
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]

    def segment(a, b):
        ab = b - a
        t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300), 0, 1)
        return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)

    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n, axis=1)[:, None]
    h = np.einsum("ij,ij->i", p - a, n)
    x = p - h[:, None] * n  # the projection on each triangle's plane
    inside = np.ones(len(F), bool)
    for u, v in ((a, b), (b, c), (c, a)):
        inside &= np.einsum("ij,ij->i", np.cross(v - u, x - u), n) >= 0.0
    edges = np.minimum(np.minimum(segment(a, b), segment(b, c)), segment(c, a))
    return float(np.min(np.where(inside, np.abs(h), edges)))


def test_a_mesh_link_against_a_ball_agrees_with_the_brute_force_distance():
    import pinocchio as pin

    from softtip_pin.physics.link_contacts import _longest_edge
    from softtip_pin.robot.robots import load_robot

    ur5 = load_robot("ur5")
    ur5 = ur5[0] if isinstance(ur5, tuple) else ur5
    g = collision_geometry(ur5)
    i = g.links.index("wrist_3_link")
    geom = g.model.geometryObjects[i].geometry
    F = np.array([[geom.tri_indices(k)[j] for j in range(3)] for k in range(geom.num_tris)])
    V0 = np.asarray(geom.vertices(), float)
    e = _longest_edge(geom, V0)
    q = ur5.neutral() + 0.3
    data, gd = ur5.model.createData(), g.model.createData()
    pin.framesForwardKinematics(ur5.model, data, q)
    pin.updateGeometryPlacements(ur5.model, data, g.model, gd)
    M = gd.oMg[i]
    V = V0 @ np.asarray(M.rotation).T + np.asarray(M.translation)
    rng = np.random.default_rng(7)
    R = 0.03
    touched = clear = 0
    for _ in range(40):
        u = rng.standard_normal(3)
        c = V[rng.integers(len(V))] + rng.uniform(0.0, 0.08) * u / np.linalg.norm(u)
        check = LinkCheck(ur5, Surface.sphere(c, R), g)
        mine = dict(zip(check.link_names, check.depths(q), strict=True))["wrist_3_link"]
        truth = R - _point_mesh_distance(c, V, F)  # the ball's depth into the mesh's surface
        if truth > 1e-6:
            touched += 1
            assert mine >= 0.0 and truth - e - 1e-9 <= mine <= truth + 1e-6
        elif truth < -1e-6:
            clear += 1
            assert mine < 0.0 and mine >= truth - 1e-6  # clear, never nearer than it is (GJK to its 1e-6)
    assert touched >= 5 and clear >= 5
