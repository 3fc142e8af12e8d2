"""Headless Chromium draws the exported animation and the live server page (marker: browser)."""

import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

import softtip_pin as st
from softtip_pin.sim.scenario import PAPER, SCENARIOS, run_scenario

pytestmark = pytest.mark.browser


def _chromium():
    exe = shutil.which("chromium")
    if exe is None and shutil.which("apt-get") and os.geteuid() == 0:
        subprocess.run(["apt-get", "update", "-qq"], capture_output=True, timeout=300)
        subprocess.run(["apt-get", "install", "-y", "-qq", "chromium"], capture_output=True, timeout=600,
                       env={**os.environ, "DEBIAN_FRONTEND": "noninteractive"})
        exe = shutil.which("chromium")
    if exe is None:
        pytest.skip("needs Debian's chromium: apt-get install chromium (.ci/run installs it)")
    return exe


def _shot(url: str, out: Path, budget: int) -> np.ndarray:
    from PIL import Image

    with tempfile.TemporaryDirectory() as profile:
        subprocess.run([_chromium(), "--headless", "--no-sandbox", "--use-angle=swiftshader",
                        "--enable-unsafe-swiftshader", "--hide-scrollbars", "--window-size=800,600",
                        f"--virtual-time-budget={budget}", "--disable-background-networking",
                        "--disable-component-update", "--no-first-run", "--disable-sync",
                        f"--user-data-dir={profile}", f"--screenshot={out}", url],
                       capture_output=True, timeout=120)
    assert out.is_file(), "chromium wrote no screenshot"
    return np.asarray(Image.open(out).convert("RGB"), dtype=int)


@pytest.fixture(scope="module")
def pages(tmp_path_factory):
    import softtip_viz as sv

    d = tmp_path_factory.mktemp("browser")
    r = run_scenario(PAPER.with_(duration=2.0), "mifrenn", integrator="heun")
    sv.export_html(r, d / "rollout.html")
    # a rollout that moves a lot: the passive arm swinging down under gravity, far above the plane
    swing = st.simulate(st.load_arm(), st.SoftTip(), st.Surface.planar(height=-2.0), st.zero_torque,
                        [0.6, -0.3, -0.2], duration=2.0)
    sv.export_html(swing, d / "swing.html")
    from softtip_viz.server import offline_visualizer

    (d / "empty.html").write_text(offline_visualizer().static_html())  # the empty page, no server, no port
    return d, r


def test_exported_scene_draws_the_arm(pages):
    d, _ = pages
    empty = _shot((d / "empty.html").as_uri(), d / "empty.png", 3000)
    scene = _shot((d / "rollout.html").as_uri(), d / "scene.png", 3000)
    changed = np.abs(scene - empty).sum(axis=2) > 60
    assert changed.mean() > 0.01, f"only {changed.mean():.4f} of the pixels differ from an empty scene"
    # the arm's blue links are there
    blue = (scene[..., 2] > 150) & (scene[..., 0] < 90) & (scene[..., 1] < 140)
    assert blue.sum() > 500


def test_animation_moves(pages):
    d, _ = pages
    early = _shot((d / "swing.html").as_uri(), d / "t_early.png", 500)
    late = _shot((d / "swing.html").as_uri(), d / "t_late.png", 3000)
    moved = (np.abs(early - late).sum(axis=2) > 30).sum()
    assert moved > 2000, f"two virtual times gave nearly the same frame ({moved} pixels differ)"
    # and the force rollout changes too (its arrows grow during the set-point ramp)
    a = _shot((d / "rollout.html").as_uri(), d / "r_early.png", 300)
    b = _shot((d / "rollout.html").as_uri(), d / "r_late.png", 3000)
    assert (np.abs(a - b).sum(axis=2) > 30).sum() > 0


def test_live_server_page_draws(pages, tmp_path):
    from softtip_viz.scene import Viewer

    d, r = pages
    with Viewer(r) as v:
        v.show(-1)
        url = v.url
        assert url.startswith("http://127.0.0.1:")
        img = _shot(url, tmp_path / "live.png", 4000)
        proc = v.vis.window.server_proc
    empty = _shot((d / "empty.html").as_uri(), tmp_path / "empty.png", 3000)
    assert (np.abs(img - empty).sum(axis=2) > 60).mean() > 0.01
    assert proc.poll() is not None, "the meshcat server outlived the viewer"


def test_view_command_serves_and_exits_cleanly(pages):
    d, r = pages
    r.save(d / "rollout.npz")
    res = subprocess.run([sys.executable, "-m", "softtip_pin", "view", str(d), "--seconds", "2"],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert "http://127.0.0.1:" in res.stdout
    time.sleep(0.5)
    ps = subprocess.run(["ps", "-eo", "pid,ppid,args"], capture_output=True, text=True).stdout
    assert "meshcat-server" not in ps and "meshcat.servers" not in ps, ps


def test_view_stops_its_server_on_sigterm(pages):
    import signal

    d, r = pages
    r.save(d / "rollout.npz")
    proc = subprocess.Popen([sys.executable, "-m", "softtip_pin", "view", str(d)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert "http://127.0.0.1:" in line
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    time.sleep(0.5)
    ps = subprocess.run(["ps", "-eo", "args"], capture_output=True, text=True).stdout
    assert "meshcat-server" not in ps and "meshcat.servers" not in ps


def _page(r, path, drop=()):
    """Export ``r`` like softtip run does, optionally without some scene nodes (to isolate them)."""
    from softtip_viz.scene import Viewer

    with Viewer(r) as v:
        v.animate()
        for name in drop:
            v.vis[name].delete()
        path.write_text(v.static_html())
    return path


@pytest.fixture(scope="module")
def ur5_touchdown(tmp_path_factory):
    d = tmp_path_factory.mktemp("ur5")
    # the library's touchdown on UR5: the tip starts 2 cm above the plane and the controller brings it down
    r = run_scenario(SCENARIOS["touchdown"].with_(robot="ur5"), "mifrenn")
    assert not r.contact[0] and r.contact.any()
    full = _page(r, d / "full.html")
    return d, r, full


def test_ur5_touchdown_replay_shows_arm_surface_arrows_and_moves(pages, ur5_touchdown):
    d0, _ = pages
    d, r, full = ur5_touchdown
    assert full.stat().st_size <= 5e6, f"{full.stat().st_size / 1e6:.1f} MB"
    empty = _shot((d0 / "empty.html").as_uri(), d / "empty.png", 3000)
    late = _shot(full.as_uri(), d / "late.png", 2500)
    early = _shot(full.as_uri(), d / "early.png", 200)
    # the arm: most of the frame differs from an empty scene
    assert (np.abs(late - empty).sum(axis=2) > 60).mean() > 0.02
    # the arrows and the surface: what disappears when each is removed from the scene
    no_arrows = _shot(_page(r, d / "no_arrows.html", drop=("arrows",)).as_uri(), d / "no_arrows.png", 2500)
    no_surface = _shot(_page(r, d / "no_surface.html", drop=("surface",)).as_uri(), d / "no_surface.png", 2500)
    arrows = np.abs(late - no_arrows).sum(axis=2) > 60
    surface = np.abs(late - no_surface).sum(axis=2) > 20
    assert arrows.sum() > 150, f"only {arrows.sum()} arrow pixels"
    assert surface.mean() > 0.02, f"the surface covers {surface.mean():.3f} of the frame"
    # the arrows start at the contact, on the surface under the tip: their lowest pixels lie in the surface's box
    ys, xs = np.nonzero(arrows)
    sy, sx = np.nonzero(surface)
    foot = (int(ys.max()), int(xs[ys.argmax()]))
    assert sy.min() <= foot[0] <= sy.max() and sx.min() <= foot[1] <= sx.max(), (foot, sy.min(), sy.max())
    # and it moves: the tip comes down, bounces and settles, the arrows follow the forces
    assert (np.abs(early - late).sum(axis=2) > 30).sum() > 500


@pytest.fixture(scope="module", params=["ur5", "panda"])
def robot_page(request, tmp_path_factory):
    d = tmp_path_factory.mktemp(request.param)
    r = run_scenario(PAPER.with_(robot=request.param, duration=1.0), "mifrenn")
    return d, r, _page(r, d / "full.html")


def test_real_robot_replay_shows_the_tip_and_the_whole_robot(robot_page):
    d, r, full = robot_page
    img = _shot(full.as_uri(), d / "full.png", 2500)
    no_tip = _shot(_page(r, d / "no_tip.html", drop=("tip",)).as_uri(), d / "no_tip.png", 2500)
    no_robot = _shot(_page(r, d / "no_robot.html", drop=("softtip",)).as_uri(), d / "no_robot.png", 2500)
    no_arrows = _shot(_page(r, d / "no_arrows.html", drop=("arrows",)).as_uri(), d / "no_arrows.png", 2500)
    # the soft tip (drawn with the depth test, like the robot) is seen: not hidden in the wrist or gripper
    tip = np.abs(img - no_tip).sum(axis=2) > 60
    assert tip.sum() >= 12, f"only {tip.sum()} pixels of the tip are visible"
    # the normal arrow is seen whole (drawn over the robot), and it stands on the tip
    arrows = np.abs(img - no_arrows).sum(axis=2) > 60
    assert arrows.sum() > 100, f"only {arrows.sum()} arrow pixels"
    ty, tx = np.nonzero(tip)
    ay, ax = np.nonzero(arrows)
    assert np.hypot(ay.max() - ty.mean(), ax[ay.argmax()] - tx.mean()) < 40
    # the robot is in the picture whole: none of it on the left, right or top edge (the caption at the bottom
    # and meshcat's controls bar at the top right aside)
    robot = np.abs(img - no_robot).sum(axis=2) > 60
    h, w = robot.shape
    edges = np.concatenate([robot[: int(0.8 * h), 0], robot[: int(0.8 * h), -1], robot[0, : int(0.6 * w)]])
    assert not edges.any(), "the robot is cut off by the frame"
    assert robot.mean() > 0.03, f"the robot covers only {robot.mean():.3f} of the frame"
