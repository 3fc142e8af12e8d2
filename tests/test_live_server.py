"""softtip live's server: loopback only, the token on every request and the websocket, Host and Origin
checked, POST /control all or nothing, a slow client never stalls the session; the command itself: the URL
it prints, real time, the set-point followed, Ctrl-C and SIGTERM leave nothing behind."""

import asyncio
import base64
import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request

import pytest

from softtip_pin.sim import kernel
from softtip_pin.sim.live import LiveSession
from softtip_pin.sim.realtime import RealTimeRunner
from softtip_pin.sim.scenario import PAPER

pytestmark = pytest.mark.viz
BACKEND = "kernel" if kernel.available() else "python"


@pytest.fixture(scope="module")
def live():
    from softtip_viz.live import LiveServer

    session = LiveSession(PAPER, "mifrenn", backend=BACKEND)
    runner = RealTimeRunner(session).start()
    server = LiveServer(session, runner, port=0, fps=40).start()
    yield server
    runner.stop()
    server.stop()


def _get(url, headers=None, method="GET", data=None):
    req = urllib.request.Request(url, headers=headers or {}, method=method, data=data)
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status, r.read(), dict(r.headers)
    except urllib.error.HTTPError as e:
        return e.code, e.read(), dict(e.headers)


def _base(server):
    return f"http://127.0.0.1:{server.port}"


def _post(server, body, token=True, kind="application/json"):
    data = body if isinstance(body, bytes) else json.dumps(body).encode()
    q = f"?token={server.token}" if token else ""
    return _get(f"{_base(server)}/control{q}", {"Content-Type": kind}, "POST", data)


def test_it_listens_on_loopback_only(live):
    assert [s.getsockname()[0] for s in live.sockets] == ["127.0.0.1"]
    assert re.fullmatch(r"http://127\.0\.0\.1:\d+/\?token=[A-Za-z0-9_-]{40,}", live.url)


@pytest.mark.parametrize("path", ["/", "/state", "/static/live.js", "/static/meshcat.js", "/nothing"])
def test_every_request_needs_the_token(live, path):
    status, body, _ = _get(_base(live) + path)
    assert status == 401 and "token" in json.loads(body)["error"]
    status, _, _ = _get(f"{_base(live)}{path}?token=not-it")
    assert status == 403
    status, _, _ = _get(_base(live) + path, {"Authorization": "token " + live.token[:-1] + "x"})
    assert status == 403
    status, _, _ = _get(f"{_base(live)}{path}?token={live.token}")
    assert status == (404 if path == "/nothing" else 200)


def test_post_control_needs_the_token(live):
    assert _post(live, {"f_n_des": 1.2}, token=False)[0] == 401
    assert live.session.params["f_n_des"] == 1.0


def test_another_host_name_is_refused(live):
    """A DNS-rebinding page reaches 127.0.0.1 under its own name: the Host header gives it away."""
    status, body, _ = _get(f"{_base(live)}/state?token={live.token}", {"Host": f"evil.example:{live.port}"})
    assert status == 403 and "127.0.0.1" in json.loads(body)["error"]


def test_the_page_is_served_with_a_strict_policy(live):
    status, body, headers = _get(f"{_base(live)}/?token={live.token}")
    assert status == 200
    page = body.decode()
    assert "http://" not in page.replace(f"http://127.0.0.1:{live.port}", "") and "https://" not in page
    assert "script-src 'self'" in headers["Content-Security-Policy"]
    assert headers["X-Frame-Options"] == "DENY" and headers["Cache-Control"] == "no-store"
    cfg = json.loads(re.search(r'id="softtip-config">(.*?)</script>', page).group(1))
    assert {f["name"] for f in cfg["schema"]} >= {"f_n_des", "f_t_des", "surface_tilt", "surface_height",
                                                  "young_modulus", "kv", "ki", "controller", "speed"}
    for name in ("live.js", "meshcat.js"):  # everything the page loads comes from this server
        assert f'src="/static/{name}?token={live.token}"' in page


def test_state_has_the_documented_fields(live):
    status, body, _ = _get(f"{_base(live)}/state?token={live.token}")
    state = json.loads(body)
    for key in ("t", "f_n", "f_t", "f_n_des", "f_t_des", "controller", "realtime_factor", "paused", "in_contact",
                "contact_state", "timing", "error"):
        assert key in state
    assert state["controller"] == "mifrenn" and state["t"] > 0


@pytest.mark.parametrize("body, field", [({"f_n_des": 1.5, "surface_tilt": 9}, "surface_tilt"),
                                         ({"controller": "pid"}, "controller"), ({"kv": "high"}, "kv"),
                                         ({"nonsense": 1}, "nonsense"), ([], "body")])
def test_a_bad_request_is_400_naming_the_field_and_changes_nothing(live, body, field):
    before = dict(live.session.params)
    status, reply, _ = _post(live, body)
    assert status == 400
    err = json.loads(reply)
    assert err["field"] == field and field in err["error"]
    time.sleep(0.05)
    assert live.session.params == before


def test_not_json_is_refused(live):
    assert _post(live, b"f_n_des=1.5", kind="application/x-www-form-urlencoded")[0] == 415
    status, reply, _ = _post(live, b"{not json")
    assert status == 400 and json.loads(reply)["field"] is None
    assert _post(live, b"{" + b" " * 10000 + b"}")[0] in (400, 413)  # larger than MAX_BODY


@pytest.mark.parametrize("field", ["f_n_des", "young_modulus", "kv", "push"])
def test_a_400_digit_integer_is_400_naming_the_field(live, field):
    big = "9" * 400
    raw = f'{{"{field}": [0, 0, {big}]}}' if field == "push" else f'{{"{field}": {big}}}'
    status, reply, _ = _post(live, raw.encode())
    err = json.loads(reply)
    assert status == 400 and err["field"] == field, (status, err)
    assert "out of range" in err["error"] and len(err["error"]) < 300


@pytest.mark.parametrize("raw, words", [
    (b'{"f_n_des": ' + b"[" * 1500 + b"]" * 1500 + b"}", "nests 1501 deep; at most 4"),
    (b"[" * 1500 + b"]" * 1500, "nests 1500 deep"),
    (b'{"f_n_des": NaN}', "NaN is not a JSON number"),
    (b'{"f_n_des": -Infinity}', "-Infinity is not a JSON number"),
    (b'{"f_n_des": 1e400}', "beyond the range of a double"),
    (b'{"f_n_des": "\xff"}', "not UTF-8"),
])
def test_a_body_beyond_its_bounds_is_400_in_one_sentence(live, raw, words):
    """Depth is checked by a scan before the parse (a 1500-deep value was a RecursionError and HTTP 500);
    JSON's own numbers only (Python's json takes NaN and Infinity)."""
    status, reply, _ = _post(live, raw)
    err = json.loads(reply)
    assert status == 400 and err["field"] is None and words in err["error"], (status, err)


def test_unknown_fields_and_strings_are_refused_in_words(live):
    status, reply, _ = _post(live, {"bogus": 1})
    err = json.loads(reply)
    assert status == 400 and err["error"].startswith("unknown field 'bogus'; known: f_n_des, ")
    status, reply, _ = _post(live, {"f_n_des": "abc"})
    err = json.loads(reply)
    assert status == 400 and err["error"].startswith("f_n_des must be a number"), err


def test_a_good_request_is_applied(live):
    status, reply, _ = _post(live, {"f_t_des": 0.25})
    assert status == 200 and json.loads(reply)["queued"] == {"f_t_des": 0.25}
    deadline = time.monotonic() + 5
    while live.session.params["f_t_des"] != 0.25 and time.monotonic() < deadline:
        time.sleep(0.02)
    assert live.session.controller.setpoints.f_t == 0.25


# --- the websocket ---------------------------------------------------------------------------------
def _ws(server, token=True, origin=None, n_messages=0, timeout=20.0):
    """Connect, read n messages; returns them (or raises the handshake's HTTP error)."""
    from tornado.httpclient import HTTPRequest
    from tornado.websocket import websocket_connect

    url = f"ws://127.0.0.1:{server.port}/ws" + (f"?token={server.token}" if token else "")
    headers = {"Origin": origin} if origin else {}

    async def run():
        conn = await websocket_connect(HTTPRequest(url, headers=headers), max_message_size=1 << 26)
        out = []
        for _ in range(n_messages):
            out.append(await asyncio.wait_for(conn.read_message(), timeout))
        conn.close()
        return out

    loop = asyncio.new_event_loop()
    try:
        return loop.run_until_complete(run())
    finally:
        loop.close()


def test_the_websocket_needs_the_token(live):
    from tornado.httpclient import HTTPClientError

    with pytest.raises(HTTPClientError) as e:
        _ws(live, token=False)
    assert e.value.code == 401


@pytest.mark.parametrize("origin", ["http://evil.example", "http://127.0.0.1:1", "null"])
def test_the_websocket_s_origin_is_checked(live, origin):
    from tornado.httpclient import HTTPClientError

    with pytest.raises(HTTPClientError) as e:
        _ws(live, origin=origin)
    assert e.value.code == 403


def test_the_websocket_sends_the_scene_then_frames(live):
    msgs = _ws(live, origin=f"http://127.0.0.1:{live.port}", n_messages=8)
    assert json.loads(msgs[0])["type"] == "hello"
    assert isinstance(msgs[1], bytes) and len(msgs[1]) > 10_000  # the whole scene
    frames = [json.loads(m) for m in msgs[2:] if isinstance(m, str)]
    assert frames and all(f["type"] == "frame" for f in frames)
    assert frames[0]["chart"] and len(frames[0]["chart"][0]) == 7
    assert any(isinstance(m, bytes) for m in msgs[2:])  # the moves


def _handshake(port: int, token: str, rcvbuf: int = 4096) -> socket.socket:
    """A raw websocket client that will never read (a stalled browser tab)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
    s.connect(("127.0.0.1", port))
    key = base64.b64encode(os.urandom(16)).decode()
    s.sendall((f"GET /ws?token={token} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
               f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n").encode())
    reply = s.recv(1024)
    assert b"101" in reply.split(b"\r\n")[0]
    return s


def test_a_stalled_client_gets_its_frames_dropped_and_stalls_nothing(live):
    stalled = _handshake(live.port, live.token)
    try:
        time.sleep(3.0)  # its buffers fill (64 kB each side: a few seconds of frames)
        dropped0, t0, w0 = live.frames_dropped, live.session.t, time.perf_counter()
        time.sleep(2.0)
        rate = (live.session.t - t0) / (time.perf_counter() - w0)
        assert live.frames_dropped > dropped0  # its frames are dropped, not queued
        assert live.session.t > t0 and rate < 1.25  # load-proof: the simulation went on, paced (not stalled)
        # another client still gets frames
        msgs = _ws(live, n_messages=6)
        assert sum(isinstance(m, str) for m in msgs) >= 2
    finally:
        stalled.close()


# --- the command --------------------------------------------------------------------------------------
def _start(*args):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "softtip_pin", "live", "--no-browser", "--port", "0", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    line = proc.stdout.readline().strip()
    if not line.startswith("http"):
        proc.kill()
        raise AssertionError(f"no URL: {line!r} {proc.stderr.read()}")
    return proc, line


def _children(pid: int) -> list[int]:
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    if int(f.read().rsplit(")", 1)[1].split()[1]) == pid:
                        out.append(int(d))
            except (OSError, IndexError, ValueError):
                pass
    return out


def _state(base, token):
    with urllib.request.urlopen(f"{base}/state?token={token}", timeout=10) as r:
        return json.load(r)


@pytest.mark.slow
def test_softtip_live_runs_in_real_time_follows_the_set_point_and_dies_on_sigterm():
    proc, url = _start()
    try:
        m = re.fullmatch(r"http://127\.0\.0\.1:(\d+)/\?token=([A-Za-z0-9_-]+)", url)
        assert m, url
        port, token = int(m.group(1)), m.group(2)
        base = f"http://127.0.0.1:{port}"
        s0, w0 = _state(base, token)["t"], time.perf_counter()
        time.sleep(3.0)
        s1, w1 = _state(base, token)["t"], time.perf_counter()
        assert s0 < s1 <= 1.25 * (w1 - w0) + s0, (s1 - s0, w1 - w0)  # load-proof: runs, never ahead of real time
        assert _get(f"{base}/state")[0] == 401 and _get(f"{base}/state?token=x")[0] == 403
        req = urllib.request.Request(f"{base}/control?token={token}", data=b'{"f_n_des": 1.5}', method="POST",
                                     headers={"Content-Type": "application/json"})
        urllib.request.urlopen(req, timeout=10).read()
        deadline, f_n = time.monotonic() + 6.0, None
        while time.monotonic() < deadline:
            st = _state(base, token)
            f_n = st["f_n"]
            if st["f_n_des"] == 1.5 and abs(f_n - 1.5) < 0.03:
                break
            time.sleep(0.1)
        assert abs(f_n - 1.5) < 0.03, f_n
        assert _children(proc.pid) == []  # the server and the simulation are threads of this process
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(20) == 143
        err = proc.stderr.read()
        assert "terminated" in err and "leaked" not in err  # nanobind reports objects never freed at exit
        with socket.socket() as s:  # nothing listens on the port any more
            assert s.connect_ex(("127.0.0.1", port)) != 0
        with socket.socket() as s:  # and it can be taken again (closed connections may linger in TIME_WAIT)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            s.bind(("127.0.0.1", port))
            s.listen()
        assert not os.path.exists(f"/proc/{proc.pid}")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.mark.slow
def test_ctrl_c_ends_softtip_live_with_130():
    proc, url = _start("--robot", "ur5", "--controller", "oracle")
    try:
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(20) == 130
        assert "interrupted" in proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.mark.slow
def test_duration_stops_it_cleanly():
    r = subprocess.run([sys.executable, "-m", "softtip_pin", "live", "--no-browser", "--port", "0", "--duration", "0.5",
                        "--speed", "2"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert re.fullmatch(r"http://127\.0\.0\.1:\d+/\?token=[A-Za-z0-9_-]+\n", r.stdout)
    t_stop = float(re.search(r"stopped at t = ([0-9.]+) s", r.stderr).group(1))
    assert t_stop == 0.5  # the loop never steps past --duration, however loaded the machine (printed to 0.01 s)
    assert "leaked" not in r.stderr and "Traceback" not in r.stderr


def test_a_bad_flag_is_one_line():
    r = subprocess.run([sys.executable, "-m", "softtip_pin", "live", "--no-browser", "--speed", "50"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "--speed" in r.stderr


def test_a_taken_port_is_one_line():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        r = subprocess.run([sys.executable, "-m", "softtip_pin", "live", "--no-browser", "--port", str(port)],
                           capture_output=True, text=True, timeout=180)
    assert r.returncode == 2 and "--port" in r.stderr and "Traceback" not in r.stderr


# --- signals in every phase of the start-up (issue 27, item 2) ---------------------------------------
_SWALLOWING = r"""
import sys, time
import softtip_viz.live as vl

_init = vl.LiveScene.__init__


def init(self, *a, **k):  # a phase of the start-up inside a library that catches BaseException (trimesh's imports)
    print("swallowing", file=sys.stderr, flush=True)
    end = time.monotonic() + 30
    while time.monotonic() < end:
        try:
            time.sleep(0.01)
        except BaseException:
            pass
    _init(self, *a, **k)


vl.LiveScene.__init__ = init
from softtip_pin.cli.main import main
raise SystemExit(main(sys.argv[1:]))
"""


def _ended(proc, timeout=10.0):
    try:
        return proc.wait(timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        return None


@pytest.mark.parametrize("sig, status, word", [(signal.SIGTERM, 143, "terminated"),
                                              (signal.SIGINT, 130, "interrupted")])
def test_a_signal_in_a_start_up_phase_that_swallows_it_still_ends_softtip_live(sig, status, word):
    """trimesh's optional imports catch BaseException: a Terminated raised there was lost, and the process
    went on to serve. The start-up's handler ends the process itself."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-c", _SWALLOWING, "live", "--no-browser", "--port", "0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        for line in proc.stderr:
            if "swallowing" in line:
                break
        else:
            raise AssertionError(f"never reached the phase: {proc.wait()}")
        time.sleep(0.2)
        proc.send_signal(sig)
        rc = _ended(proc)
        out = proc.stdout.read()
        assert rc == status, (rc, out)
        assert "http" not in out
        assert word in proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.mark.slow
@pytest.mark.parametrize("after, delay", [("start", 0.3), ("start", 1.5), ("preparing", 1.0), ("preparing", 2.5),
                                          ("preparing", 3.5)])
def test_sigterm_at_any_moment_of_the_start_up_ends_softtip_live_with_143(after, delay):
    """Imports, kernel load, preview, server start, serving: every phase honours SIGTERM, within the
    generous 10 s here (benchmarks/live_sigterm.py measures the time: tens of milliseconds). The delays
    count from the start, or from the "preparing" line, after which trimesh is imported (the phase that
    lost the signal). Before Python reaches softtip's code the default handler ends it (killed by
    SIGTERM: the shell's 143 too)."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "softtip_pin", "live", "--no-browser", "--port", "0"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env)
    try:
        if after == "preparing":
            for line in proc.stderr:
                if "preparing" in line:
                    break
        time.sleep(delay)
        proc.send_signal(signal.SIGTERM)
        rc = _ended(proc)
        assert rc in (143, -signal.SIGTERM), rc
        err = proc.stderr.read()
        assert "Traceback" not in err and "leaked" not in err
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


# --- the page's icon, and no token in a log line (issue 25, item 7) ------------------------------------
@pytest.mark.parametrize("path", ["/favicon.ico", "/favicon.svg"])
def test_the_favicon_is_served_without_the_token(live, path):
    """A browser asks for it without the token on every page load (it was a 401 in the log each time)."""
    status, body, headers = _get(_base(live) + path)
    assert status == 200 and headers["Content-Type"] == "image/svg+xml"
    assert body.startswith(b"<svg") and b"<script" not in body and len(body) < 2000
    status, _, _ = _get(_base(live) + path, {"Host": f"evil.example:{live.port}"})
    assert status == 403  # the Host is still checked
    status, page, _ = _get(f"{_base(live)}/?token={live.token}")
    assert b'rel="icon" type="image/svg+xml" href="/favicon.svg"' in page


def test_the_token_never_reaches_a_log_line(live, caplog):
    """tornado's access log wrote the whole URI: `400 POST /control?token=eBCG...` on every refused request."""
    import logging

    caplog.set_level(logging.INFO)
    assert _post(live, {"f_n_des": 99})[0] == 400
    assert _get(f"{_base(live)}/state?token={live.token}")[0] == 200
    assert _get(f"{_base(live)}/state?window=x&token={live.token}")[0] == 400
    assert _get(f"{_base(live)}/nothing?token={live.token}")[0] == 404
    wanted = ("400 POST /control", "200 GET /state", "400 GET /state", "404 GET /nothing")
    deadline = time.monotonic() + 5  # the line is written as the reply leaves: a moment after we read it
    while time.monotonic() < deadline:
        lines = [r.getMessage() for r in caplog.records]
        access = [m for m in lines if m.startswith(wanted)]
        if all(any(m.startswith(w) for m in access) for w in wanted):
            break
        time.sleep(0.02)
    assert all(any(m.startswith(w) for m in access) for w in wanted), lines
    assert all("token=…" in m for m in access), access
    assert not any(live.token in m or live.token[:12] in m for m in lines), lines


# --- descriptors: a cap on open connections (issue 27, item 3) ---------------------------------------
def test_connection_cap_stays_below_the_descriptor_limit():
    from softtip_viz.live import MAX_CONNECTIONS, RESERVED_FDS, connection_cap

    assert connection_cap(1024) == min(MAX_CONNECTIONS, 1024 - RESERVED_FDS) <= 1024 - RESERVED_FDS
    assert connection_cap(256) == 256 - RESERVED_FDS
    assert connection_cap(1 << 20) == MAX_CONNECTIONS
    assert connection_cap(10) == 8
    assert connection_cap() <= MAX_CONNECTIONS


def _idle(port: int, n: int) -> list[socket.socket]:
    out = []
    for _ in range(n):
        s = socket.create_connection(("127.0.0.1", port), timeout=5)
        out.append(s)
    return out


def _closed_by_peer(s: socket.socket, timeout: float = 5.0) -> bool:
    s.settimeout(timeout)
    try:
        return s.recv(1) == b""
    except TimeoutError:
        return False
    except OSError:
        return True


def test_past_the_cap_idle_connections_without_the_token_are_closed_oldest_first(live, caplog):
    """60 idle connections against a cap of 16: the oldest are closed, the token holder's keep-alive
    connection (it has shown the token) is kept and answers, a new request with the token answers, and
    the log gets one line, no traceback."""
    import http.client
    import logging

    caplog.set_level(logging.INFO)
    conns = live.connections
    cap0 = conns.cap
    held: list[socket.socket] = []
    keep = http.client.HTTPConnection("127.0.0.1", live.port, timeout=10)
    try:
        keep.request("GET", f"/state?token={live.token}")
        assert keep.getresponse().read() and True
        conns.cap = 16
        held = _idle(live.port, 60)
        assert _get(f"{_base(live)}/state?token={live.token}")[0] == 200  # a new connection: room is made
        keep.request("GET", f"/state?token={live.token}")  # the trusted one was never shed
        r = keep.getresponse()
        state = json.loads(r.read())
        assert r.status == 200 and state["server"]["connections"] <= 16
        assert state["server"]["connection_cap"] == 16 and state["server"]["connections_shed"] >= 60 - 15
        closed = [_closed_by_peer(s, 5.0 if i == 0 else 0.2) for i, s in enumerate(held)]
        assert all(closed[:40]), closed  # the oldest first
        assert not any(closed[-10:]), closed  # the newest still open
    finally:
        conns.cap = cap0
        keep.close()
        for s in held:
            s.close()
    deadline = time.monotonic() + 5  # the line comes a second after the burst (it is said in one)
    while not any("connections at once" in r.getMessage() for r in caplog.records) and time.monotonic() < deadline:
        time.sleep(0.05)
    said = [r.getMessage() for r in caplog.records if "connections at once" in r.getMessage()]
    assert len(said) == 1 and re.search(r"at most 16 connections at once: closed (4[5-9]|5\d|60) connection\(s\) "
                                        r"that had not shown the token", said[0]), said
    assert not any(r.exc_info or r.levelno >= logging.ERROR for r in caplog.records), caplog.records


@pytest.mark.slow
def test_1100_idle_connections_under_a_1024_descriptor_limit_leave_the_token_holder_answered():
    """The attack: 1100 idle TCP connections to a `softtip live` whose RLIMIT_NOFILE is 1024. Before, GET
    /state with the token timed out and stderr got thousands of "Too many open files" tracebacks a second.
    (The 1 s latency is measured in benchmarks/live_connections.py, not asserted here.)"""
    import resource
    import threading

    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if hard != resource.RLIM_INFINITY and hard < 1400:
        pytest.skip(f"this process may open at most {hard} descriptors")
    resource.setrlimit(resource.RLIMIT_NOFILE, (max(soft, 1400), hard))

    def limit():
        resource.setrlimit(resource.RLIMIT_NOFILE, (1024, 1024))

    proc = subprocess.Popen([sys.executable, "-m", "softtip_pin", "live", "--no-browser", "--port", "0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=limit,
                            env=dict(os.environ, PYTHONUNBUFFERED="1"))
    lines: list[str] = []
    held: list[socket.socket] = []
    try:
        url = proc.stdout.readline().strip()
        m = re.fullmatch(r"http://127\.0\.0\.1:(\d+)/\?token=([A-Za-z0-9_-]+)", url)
        assert m, url
        port, token = int(m.group(1)), m.group(2)
        threading.Thread(target=lambda: lines.extend(proc.stderr), daemon=True).start()
        held = _idle(port, 1100)
        for _ in range(3):
            state = _state(f"http://127.0.0.1:{port}", token)  # a 10 s timeout: it answers at all
            assert state["server"]["connections"] <= state["server"]["connection_cap"] <= 1024 - 128
        status, reply, _ = _get(f"http://127.0.0.1:{port}/control?token={token}",
                                {"Content-Type": "application/json"}, "POST", b'{"bogus": 1}')
        assert status == 400 and "unknown field 'bogus'" in json.loads(reply)["error"]
        time.sleep(1.0)
        err = "".join(lines)
        assert "Too many open files" not in err and "Traceback" not in err, err[-2000:]
        assert err.count("connections at once") <= 2
        assert "400 POST /control?token=… (127.0.0.1)" in err and token not in err  # on stderr, redacted
    finally:
        for s in held:
            s.close()
        proc.send_signal(signal.SIGTERM)
        if _ended(proc, 20) is None:
            raise AssertionError("softtip live did not end on SIGTERM")
        resource.setrlimit(resource.RLIMIT_NOFILE, (soft, hard))
