"""The replay's scene: what it draws, and the camera framed from the robot's geometry (no browser needed;
tests/test_browser.py checks the pictures)."""

import numpy as np
import pytest

from softtip_pin.sim.scenario import PAPER, run_scenario


def _commands(r, monkeypatch):
    """The meshcat commands a replay export sends: (type, path, property or None)."""
    import softtip_viz.server as server
    from softtip_viz.scene import Viewer

    sent = []
    real = server.OfflineWindow.send

    def spy(self, command):
        c = command.lower()
        sent.append((c["type"], c["path"], c.get("property")))
        return real(self, command)

    monkeypatch.setattr(server.OfflineWindow, "send", spy)
    with Viewer(r, live=False) as v:
        v.animate()
        page = v.static_html()
    return sent, v, page


@pytest.fixture(scope="module")
def planar():
    return run_scenario(PAPER.with_(duration=0.3), "mifrenn")


def test_planar_replay_has_no_t2_arrow_grid_or_axes(planar, monkeypatch):
    sent, v, page = _commands(planar, monkeypatch)
    objects = {p for t, p, _ in sent if t == "set_object"}
    assert any("arrows/normal" in p for p in objects) and any("arrows/tangent" in p for p in objects)
    assert not any("tangent2" in p for t, p, _ in sent), "a t2 arrow whose keyframes are all 0 on a planar arm"
    hidden = {p for t, p, prop in sent if t == "set_property" and prop == "visible"}
    assert {"/Grid", "/Axes"} <= hidden  # the grey streak across the sky and the long axis lines from the base
    assert not any(t == "set_transform" and p in ("/Grid", "/Axes") for t, p, _ in sent)
    assert "orange tangent t2" not in page and "ringed: the soft tip" in page


def test_3d_replay_keeps_the_t2_arrow(monkeypatch):
    r = run_scenario(PAPER.with_(robot="ur5", duration=0.3), "mifrenn")
    assert np.nanmax(np.abs(r.f_t2)) > 0
    sent, _, page = _commands(r, monkeypatch)
    assert any("arrows/tangent2" in p for t, p, _ in sent if t == "set_object") and "orange tangent t2" in page


def test_camera_sees_the_whole_robot_in_a_4_3_frame(planar, monkeypatch):
    from softtip_viz.scene import CAMERA_FOV, box_corners, robot_boxes

    _, v, _ = _commands(planar, monkeypatch)
    target, offset = v.camera_target, v.camera_offset
    cam = target + offset
    d = -offset / np.linalg.norm(offset)  # the viewing direction
    right = np.cross(d, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, d)
    pts = box_corners(robot_boxes(v.arm.model, v.geom, [planar.q[0], planar.q[-1]]))
    rel = pts - cam
    depth = rel @ d
    assert (depth > 0).all()  # everything in front of the camera
    tan_v = np.tan(np.radians(CAMERA_FOV) / 2)
    assert np.max(np.abs(rel @ up) / depth) <= tan_v and np.max(np.abs(rel @ right) / depth) <= tan_v * 4 / 3
    # the shipped arm moves in its x-z plane: it is seen from the front (-y), low over the plane
    assert d[1] > 0.9 and 0.0 < -d[2] < 0.5


CLOCK_HARNESS = r"""
// a page's clock script, run with a fake meshcat animator: the animator's time is what its time slider shows
var el = {textContent: ""};
var document = {getElementById: function () { return el; }};
var frames = [];
function requestAnimationFrame(f) { frames.push(f); }
function step() { var f = frames.shift(); if (f) f(); }
var viewer = {animator: {time: 0, playing: true, duration: 2, actions: [{time: 0}]}};
var script = require("fs").readFileSync(process.argv[2], "utf8");
eval(script);
var out = [];
// playing: the clip's time advances (action and animator alike)
viewer.animator.time = 1.25; viewer.animator.actions[0].time = 1.25; step(); out.push(el.textContent);
// the end: meshcat pauses and resets the clips to 0, the slider (animator.time) keeps the last time
viewer.animator.playing = false; viewer.animator.time = 2.0; viewer.animator.actions[0].time = 0; step();
out.push(el.textContent);
// the user drags the slider back to 0: animator.time = 0, the clips sought to 0
viewer.animator.time = 0; viewer.animator.actions[0].time = 0; step(); out.push(el.textContent);
console.log(JSON.stringify(out));
"""


def test_clock_follows_the_time_slider(planar, monkeypatch, tmp_path):
    import json
    import re
    import shutil
    import subprocess

    node = shutil.which("node") or shutil.which("nodejs")
    if node is None:
        pytest.skip("needs node (apt-get install nodejs) to run the page's clock script")
    _, _, page = _commands(planar, monkeypatch)
    scripts = [s for s in re.findall(r"<script>(.*?)</script>", page, flags=re.S) if "softtip-clock" in s]
    assert len(scripts) == 1
    (tmp_path / "clock.js").write_text(scripts[0])
    (tmp_path / "harness.js").write_text(CLOCK_HARNESS)
    res = subprocess.run([node, str(tmp_path / "harness.js"), str(tmp_path / "clock.js")], capture_output=True,
                         text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    playing, ended, scrubbed = json.loads(res.stdout)
    assert playing.endswith("t = 1.25 s") and ended.endswith("t = 2.00 s")
    assert scrubbed.endswith("t = 0.00 s"), f"scrubbed back to 0, the clock says {scrubbed!r}"
