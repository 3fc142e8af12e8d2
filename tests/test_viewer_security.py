"""The viewer: loopback only, no port for the export, no orphan server, no local file in the page.

Sockets and processes are the real ones (psutil). Every server these tests start listens on
127.0.0.1 only and is stopped (or its parent killed and its death checked) before the test ends.
"""

import base64
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from bounds import finishes

import softtip_pin as st
from softtip_pin.sim.scenario import PAPER, run_scenario

psutil = pytest.importorskip("psutil")
pytestmark = pytest.mark.viz

ERD = st.example_robot_data_share() / "example-robot-data" / "robots"
HATCH = ERD / "anymal_c_simple_description" / "meshes" / "hatch.dae"
LOOPBACK = {"127.0.0.1", "::1"}
SECRET = b"softtip-test-secret: this file must never reach a page\n"


@pytest.fixture(scope="module")
def rollout(arm):
    return run_scenario(PAPER.with_(duration=0.1), "damping", arm=arm)


@pytest.fixture(scope="module")
def run_dir(rollout, tmp_path_factory):
    d = tmp_path_factory.mktemp("run")
    rollout.save(d / "rollout.npz")
    return d


def _listening(proc: "psutil.Process") -> list:
    return [c.laddr for c in proc.net_connections(kind="inet") if c.status == psutil.CONN_LISTEN]


def _tree_listening(pid: int) -> list:
    p = psutil.Process(pid)
    out = _listening(p)
    for c in p.children(recursive=True):
        try:
            out += _listening(c)
        except psutil.NoSuchProcess:
            pass
    return out


def _gone(pid: int, timeout: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            if psutil.Process(pid).status() == psutil.STATUS_ZOMBIE:
                return True
        except psutil.NoSuchProcess:
            return True
        time.sleep(0.05)
    return False


# --- hole 1: where the servers listen, and who outlives whom --------------------------------
def test_export_starts_no_server_and_opens_no_port(rollout, tmp_path, monkeypatch):
    import softtip_viz as sv

    def no_process(*a, **k):
        raise AssertionError(f"the export started a process: {a[0] if a else k}")

    monkeypatch.setattr(subprocess, "Popen", no_process)
    me = psutil.Process()

    def live_children():  # earlier tests' reaped-late zombies are not this export's
        return {c.pid for c in me.children(recursive=True) if c.status() != psutil.STATUS_ZOMBIE}

    before, children = set(_listening(me)), live_children()
    path = sv.export_html(rollout, tmp_path / "rollout.html")
    assert set(_listening(me)) == before and live_children() <= children
    page = path.read_text()
    assert "MeshCat.Viewer" in page and "handle_command_bytearray" in page and "softtip-caption" in page


def test_live_server_listens_on_loopback_only_and_stops(rollout):
    from softtip_viz.scene import Viewer

    with Viewer(rollout) as v:  # live by default
        proc = v.vis.window.server_proc
        addrs = _tree_listening(proc.pid)
        assert len(addrs) >= 2, addrs  # the web server and ZeroMQ
        assert {a.ip for a in addrs} <= LOOPBACK, addrs
        port = int(v.url.split(":")[2].split("/")[0])
        assert port in {a.port for a in addrs}
        # the page is served, on loopback
        with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
            s.sendall(b"GET /static/ HTTP/1.0\r\nHost: 127.0.0.1\r\n\r\n")
            assert s.recv(12).startswith(b"HTTP/1.")
        v.show(0)  # the ZeroMQ side answers
    assert proc.poll() is not None, "the server outlived the viewer"


@pytest.mark.slow
def test_server_survives_websocket_churn(rollout):
    """Every websocket open/close printed a line into an unread pipe: ~500 froze the server."""
    from softtip_viz.scene import Viewer

    handshake = (b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                 b"Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n")
    with Viewer(rollout) as v:
        port = int(v.url.split(":")[2].split("/")[0])
        for _ in range(1500):
            with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
                s.sendall(handshake)
                assert s.recv(12).startswith(b"HTTP/1.1 101")
        finishes(v.show, 0)  # would block forever on a frozen server


def _view_process(run_dir, tmp_path):
    """``softtip view`` in a subprocess; returns it and its server's pid once the URL is printed."""
    proc = subprocess.Popen([sys.executable, "-m", "softtip_pin", "view", str(run_dir)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    assert "127.0.0.1" in line, (line, proc.stderr.read() if proc.poll() is not None else "")
    deadline = time.monotonic() + 30
    servers = []
    while not servers and time.monotonic() < deadline:
        servers = [c for c in psutil.Process(proc.pid).children() if _listening(c)]
        time.sleep(0.05)
    assert servers, "no server child"
    return proc, servers[0].pid


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGHUP, signal.SIGTERM])
def test_server_dies_with_softtip_view(run_dir, tmp_path, sig):
    proc, server = _view_process(run_dir, tmp_path)
    try:
        assert {a.ip for a in _listening(psutil.Process(server))} <= LOOPBACK
        proc.send_signal(sig)
        proc.wait(timeout=30)
        assert _gone(server), f"the Meshcat server outlived `softtip view` killed by {sig.name}"
    finally:
        for pid in (proc.pid, server):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        proc.communicate(timeout=30)


# --- hole 2: what the viewer reads ----------------------------------------------------------
def _robot_dir(tmp_path, mesh_xml: str, name: str = "robot") -> Path:
    d = tmp_path / name
    d.mkdir()
    text = st.arm_urdf_string().replace('<sphere radius="0.015"/>', mesh_xml, 1)
    (d / "robot.urdf").write_text(text)
    return d


def _export(rollout, urdf: Path, out: Path, package_dirs=None):
    import softtip_viz as sv

    r = rollout.truncated(len(rollout))
    r.meta["urdf"] = str(urdf)
    return sv.export_html(r, out)


def _payload(page: str) -> bytes:
    """Every recorded command of a page, decoded (each is msgpack in base64)."""
    import re

    return b"".join(base64.b64decode(m) for m in re.findall(r"base64,([A-Za-z0-9+/=]+)", page))


def _plain_meshes(rollout, tmp_path) -> int:
    """Triangle meshes in the page of the shipped arm (the soft tip's hemisphere is one)."""
    import softtip_viz as sv

    return _payload(sv.export_html(rollout, tmp_path / "plain.html").read_text()).count(b"BufferGeometry")


def _stl(path: Path) -> bytes:
    data = (b"solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 0.01 0 0\nvertex 0 0.01 0\n"
            b"endloop\nendfacet\nendsolid t\n")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
    return data


@pytest.mark.parametrize("form", ["meshes/tip.stl", "file://meshes/tip.stl", "./meshes/tip.stl"])
def test_relative_mesh_is_viewable_from_any_folder(rollout, tmp_path, monkeypatch, form):
    d = _robot_dir(tmp_path, f'<mesh filename="{form}"/>')
    data = _stl(d / "meshes" / "tip.stl")
    monkeypatch.chdir(tmp_path)  # not the robot's folder
    payload = _payload(_export(rollout, d / "robot.urdf", tmp_path / "p.html").read_text())
    assert payload.count(b"BufferGeometry") == _plain_meshes(rollout, tmp_path) + 1  # the tip's mesh is drawn
    assert np.float32(0.01).tobytes() in payload and data.startswith(b"solid")  # with its vertices


def _textured(tmp_path, d: Path, init_from: str) -> Path:
    """hatch.dae from example-robot-data, its texture replaced by ``init_from``."""
    text = HATCH.read_text().replace("<init_from>hatch.jpg</init_from>", f"<init_from>{init_from}</init_from>")
    (d / "meshes").mkdir(parents=True, exist_ok=True)
    (d / "meshes" / "hatch.dae").write_text(text)
    return d / "meshes" / "hatch.dae"


def _secret(tmp_path) -> Path:
    p = tmp_path / "outside" / "secret.png"
    p.parent.mkdir(exist_ok=True)
    p.write_bytes(SECRET)
    return p


@pytest.mark.parametrize("how", ["absolute", "file_url", "relative_up", "symlink"])
def test_collada_texture_outside_the_robot_is_refused(rollout, tmp_path, how):
    if not HATCH.is_file():
        pytest.skip("example-robot-data without anymal_c_simple_description")
    secret = _secret(tmp_path)
    d = _robot_dir(tmp_path, '<mesh filename="meshes/hatch.dae"/>')
    init = {"absolute": str(secret), "file_url": f"file://{secret}", "relative_up": "../../outside/secret.png",
            "symlink": "link.png"}[how]
    if how == "symlink":
        (d / "meshes").mkdir()
        (d / "meshes" / "link.png").symlink_to(secret)
    _textured(tmp_path, d, init)
    out = tmp_path / "page.html"
    with pytest.raises(st.URDFError, match="outside the robot's folder"):
        _export(rollout, d / "robot.urdf", out)
    assert not out.exists()


def test_collada_texture_inside_is_accepted(rollout, tmp_path):
    if not HATCH.is_file():
        pytest.skip("example-robot-data without anymal_c_simple_description")
    d = _robot_dir(tmp_path, '<mesh filename="meshes/hatch.dae"/>')
    _textured(tmp_path, d, "hatch.jpg")
    shutil.copy(HATCH.with_suffix(".jpg"), d / "meshes" / "hatch.jpg")
    payload = _payload(_export(rollout, d / "robot.urdf", tmp_path / "p.html").read_text())
    assert payload.count(b"BufferGeometry") == _plain_meshes(rollout, tmp_path) + 1  # drawn (geometry only)


def test_package_found_through_ros_package_path_is_refused(rollout, tmp_path, monkeypatch):
    if not HATCH.is_file():
        pytest.skip("example-robot-data without anymal_c_simple_description")
    secret = _secret(tmp_path)
    pkg = tmp_path / "elsewhere" / "evilpkg"
    d = _robot_dir(tmp_path, '<mesh filename="package://evilpkg/meshes/hatch.dae"/>')
    _textured(tmp_path, pkg, str(secret))
    monkeypatch.setenv("ROS_PACKAGE_PATH", str(tmp_path / "elsewhere"))
    out = tmp_path / "page.html"
    with pytest.raises(st.URDFError, match="not found in the package folders|outside"):
        _export(rollout, d / "robot.urdf", out)
    assert not out.exists()


def test_mesh_symlink_out_of_the_robot_is_refused(rollout, tmp_path):
    secret_mesh = tmp_path / "outside" / "m.stl"
    _stl(secret_mesh)
    d = _robot_dir(tmp_path, '<mesh filename="meshes/m.stl"/>')
    (d / "meshes").mkdir()
    (d / "meshes" / "m.stl").symlink_to(secret_mesh)
    with pytest.raises(st.URDFError, match="outside the robot's folder"):
        _export(rollout, d / "robot.urdf", tmp_path / "p.html")


def test_mesh_that_is_a_fifo_is_refused_without_blocking(rollout, tmp_path):
    d = _robot_dir(tmp_path, '<mesh filename="meshes/m.stl"/>')
    (d / "meshes").mkdir()
    os.mkfifo(d / "meshes" / "m.stl")
    _, err = finishes(_export, rollout, d / "robot.urdf", tmp_path / "p.html")  # opening a FIFO would block
    assert isinstance(err, st.URDFError) and "not a regular file" in str(err), err
