"""The live page of ``softtip live``: one loopback server, a token on every request, frames that never queue.

:class:`LiveServer` serves, on 127.0.0.1 only, the page (``viz/live/``), meshcat's viewer script (the
copy in the meshcat wheel: nothing is loaded from the internet), ``GET /state``, ``POST /control`` and
one websocket, ``/ws``, on which it pushes the scene and then :data:`DEFAULT_FPS` frames a second: the
robot's and the markers' transforms as meshcat commands, the readout and the new chart points.
It runs tornado's event loop in a daemon thread of the calling process: no child process, nothing
outlives the parent.

Safe by default, as Jupyter is (docs/live.md):

* it binds 127.0.0.1 only, and answers only requests whose ``Host`` is the loopback address of its
  port (a DNS-rebinding page cannot reach it under another name);
* every request, the static files and the websocket included, carries the session's random token
  (``?token=`` or ``Authorization: token …``): none gives 401, a wrong one 403;
* the websocket's ``Origin``, when there is one, must be this server's own;
* ``POST /control`` takes ``application/json`` only (a cross-site form cannot send it), at most
  :data:`MAX_BODY` bytes;
* a slow or dead client never stalls anything: a frame is written to a client only when its last one
  has left the socket, else it is dropped (counted); chart points are kept for the next frame it gets.
  Pings close dead connections; at most :data:`MAX_CLIENTS` websockets at once.
"""

from __future__ import annotations

import asyncio
import hmac
import json
import math
import secrets
import socket
import struct
import threading
import time
from pathlib import Path

import msgpack
import numpy as np

__all__ = ["LiveServer", "LiveScene", "DEFAULT_FPS", "MAX_CLIENTS", "MAX_BODY"]

DEFAULT_FPS = 40
"""Frames a second pushed to each client (at most; a slow client gets fewer)."""

MAX_CLIENTS = 8
"""Websockets at once; more are refused with 503."""

MAX_BODY = 4096
"""[bytes] the largest ``POST /control`` body."""

SEND_BUFFER = 64 * 1024
"""[bytes] the kernel's send buffer of a websocket (Linux doubles it): about a second of frames."""

STATIC = Path(__file__).with_name("live")
LOOPBACK = "127.0.0.1"


def _clean(x):
    """JSON-safe: NaN and inf become null, numpy values plain numbers."""
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def dumps(obj) -> str:
    """The JSON text of ``obj`` (non-finite numbers as null)."""
    return json.dumps(_clean(obj), allow_nan=False, separators=(",", ":"))


# --- the scene: meshcat commands recorded in this process ---------------------------------------
def _recording_window():
    from .server import OfflineWindow

    class RecordingWindow(OfflineWindow):
        """meshcat's window without a server: the scene tree kept here, each command's bytes recorded."""

        def __init__(self) -> None:
            super().__init__()
            self.recorded: list[bytes] = []

        def send(self, command) -> None:  # noqa: D102 - ViewerWindow.send
            cmd = command.lower()
            try:  # the same bytes as meshcat's umsgpack, 20 times faster (a frame's transforms and scales)
                data = msgpack.packb(cmd)
            except (TypeError, ValueError):  # meshes: numpy arrays as msgpack extensions, which umsgpack packs
                import umsgpack

                data = umsgpack.packb(cmd)
            self._bridge.handle_zmq([cmd["type"].encode("utf-8"), cmd["path"].encode("utf-8"), data])
            self.recorded.append(data)

        def scene(self) -> list[bytes]:
            """The whole scene as commands, in the order meshcat's server sends it to a new client."""
            from meshcat.servers.tree import walk

            out = []
            for node in walk(self._bridge.tree):
                if node.object is not None:
                    out.append(node.object)
                out.extend(node.properties)
                if node.transform is not None:
                    out.append(node.transform)
            return out

    return RecordingWindow()


def _plane(surface: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(s0, n, t1, t2) of a snapshot's surface (the tangent basis of softtip_pin's Surface)."""
    n = np.asarray(surface["normal"], float)
    n = n / np.linalg.norm(n)
    t1 = np.cross(np.asarray(surface["bend_axis"], float), n)
    t1 /= np.linalg.norm(t1)
    return np.asarray(surface["point"], float), n, t1, np.cross(n, t1)


class LiveScene:
    """The session's robot, surface, tip, arrows and contact markers as meshcat commands.

    The scene is framed and the arrows sized from a preview: the scenario run once, before the session
    starts (:func:`softtip_pin.run_scenario`, a few tens of milliseconds on the kernel). :meth:`frame`
    turns a snapshot into the commands that move it (one binary message).
    """

    def __init__(self, session, preview=None) -> None:
        from softtip_pin.sim.scenario import run_scenario

        from .scene import Viewer

        if preview is None:
            sc = session.scenario
            preview = run_scenario(sc, session.params["controller"], arm=session.arm,
                                   duration=min(sc.duration, 3.0), backend=session.backend)
        self.window = _recording_window()
        self.viewer = Viewer(preview, live=False, window=self.window)
        self._surface_key = None
        self.centre = self.viewer._contact_centre()

    def setup(self) -> list[bytes]:
        """The commands that build the whole scene (for a client that has just connected)."""
        return self.window.scene()

    def frame(self, snap: dict) -> bytes | None:
        """The commands that move the scene to ``snap`` (length-prefixed, one message), or None."""
        if snap.get("q") is None:
            return None
        v, w = self.viewer, self.window
        w.recorded = []
        s0, n, t1, t2 = _plane(snap["surface"])
        key = tuple(s0) + tuple(n)
        if key != self._surface_key and v._surface().kind not in ("mesh", "heightmap"):  # a mesh stays put
            v.place_surface(v.vis, s0, n, t1, t2, self.centre)
            self._surface_key = key
        v.pviz.display(np.asarray(snap["q"], float))
        f_t2 = snap.get("f_t2")
        v.draw_sample(v.vis, snap["q"], snap["o4"], snap["o5"], snap["op"], bool(snap["in_contact"]),
                      _num(snap.get("f_n")), _num(snap.get("f_t")), _num(f_t2), (n, t1, t2))
        return b"".join(struct.pack("<I", len(d)) + d for d in w.recorded)


def _num(x) -> float:
    return float(x) if isinstance(x, (int, float)) and math.isfinite(x) else 0.0


# --- the server -----------------------------------------------------------------------------------
class LiveServer:
    """The page, its API and its websocket on 127.0.0.1, in a daemon thread (module docstring).

    Args:
        session: The :class:`~softtip_pin.sim.live.LiveSession`.
        runner: Its :class:`~softtip_pin.sim.realtime.RealTimeRunner` (timing, real-time factor).
        port: The port (0: any free one).
        fps: Frames a second to each client.
        scene: A :class:`LiveScene` (built from the session when None).
        token: The secret (a fresh random one when None).

    """

    def __init__(self, session, runner, *, port: int = 0, fps: float = DEFAULT_FPS, scene=None,
                 token: str | None = None) -> None:
        from tornado.netutil import bind_sockets

        self.session, self.runner = session, runner
        self.fps = float(fps)
        self.token = token or secrets.token_urlsafe(32)
        self.scene = scene if scene is not None else LiveScene(session)
        self.sockets = bind_sockets(port, address=LOOPBACK)  # loopback only; OSError if the port is taken
        self.port = self.sockets[0].getsockname()[1]
        self.hosts = {f"{LOOPBACK}:{self.port}", f"localhost:{self.port}"}
        self.origins = {f"http://{h}" for h in self.hosts}
        self.clients: set = set()
        self.frames_sent = 0
        self.frames_dropped = 0
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._loop = None
        self._failure: BaseException | None = None

    @property
    def url(self) -> str:
        """The page's address with its token: what ``softtip live`` prints."""
        return f"http://{LOOPBACK}:{self.port}/?token={self.token}"

    # --- lifetime -----------------------------------------------------------------------------------
    def start(self) -> LiveServer:
        """Serve in a daemon thread (it dies with this process); returns when it listens."""
        self._thread = threading.Thread(target=self._serve, name="softtip-live-server", daemon=True)
        self._thread.start()
        self._ready.wait(30)
        if self._failure is not None:
            raise self._failure
        return self

    def stop(self, timeout: float = 5.0) -> None:
        """Close every connection and the listening socket, end the thread."""
        loop = self._loop
        if loop is not None and self._thread is not None and self._thread.is_alive():
            loop.add_callback(self._shutdown)
            self._thread.join(timeout)
        for s in self.sockets:
            s.close()

    def _shutdown(self) -> None:
        self._broadcaster.stop()
        self._http.stop()
        for c in list(self.clients):
            c.close(1001, "server stopping")
        self._loop.stop()

    def _serve(self) -> None:
        import tornado.httpserver
        import tornado.ioloop
        import tornado.web

        try:
            asyncio.set_event_loop(asyncio.new_event_loop())
            self._loop = tornado.ioloop.IOLoop.current()
            # a ping every 5 s; no pong within 5 s closes the connection (tornado >= 6.5 caps the timeout at
            # the interval, and said so on stderr at every start when it was 15 s)
            app = tornado.web.Application(_routes(self), websocket_ping_interval=5.0, websocket_ping_timeout=5.0,
                                          websocket_max_message_size=MAX_BODY, compress_response=False)
            self._http = tornado.httpserver.HTTPServer(app, max_body_size=MAX_BODY, max_buffer_size=1 << 20,
                                                       idle_connection_timeout=60)
            self._http.add_sockets(self.sockets)
            self._broadcaster = tornado.ioloop.PeriodicCallback(self._broadcast, 1000.0 / self.fps)
            self._broadcaster.start()
        except BaseException as e:  # noqa: BLE001 - reported to start()
            self._failure = e
            self._ready.set()
            return
        self._ready.set()
        self._loop.start()
        self._loop.close(all_fds=False)

    # --- frames -------------------------------------------------------------------------------------
    def state(self, window: float = 10.0) -> dict:
        """``GET /state``: the session's snapshot, the real-time factor, the step timing, the server's counts."""
        snap = self.session.snapshot()
        for key in ("q", "o4", "o5", "op"):
            snap.pop(key, None)
        snap["realtime_factor"] = self.runner.realtime_factor()
        snap["timing"] = self.runner.timing(window)
        snap["server"] = {"clients": len(self.clients), "fps": self.fps, "frames_sent": self.frames_sent,
                          "frames_dropped": self.frames_dropped}
        return snap

    def _broadcast(self) -> None:
        if not self.clients:
            return
        snap = self.session.snapshot()
        try:
            scene = self.scene.frame(snap)
        except Exception:  # noqa: BLE001 - a frame that cannot be drawn is skipped, the session goes on
            scene = None
        readout = {k: snap.get(k) for k in ("t", "controller", "paused", "in_contact", "contact_state", "error",
                                            "epoch", "f_n", "f_t", "f_n_meas", "f_t_meas", "f_n_des", "f_t_des",
                                            "f_n_des_set", "f_t_des_set", "surface_tilt", "surface_height",
                                            "young_modulus", "kv", "ki", "speed", "pushing", "p", "theta_p")}
        readout["realtime_factor"] = self.runner.realtime_factor()
        now = time.monotonic()
        for c in list(self.clients):
            if c.pending is not None and not c.pending.done():
                self.frames_dropped += 1  # the client has not taken the last frame: drop this one
                c.dropped += 1
                if now - c.pending_since > 20.0:  # nothing taken for 20 s: a dead client
                    c.close(1011, "client too slow")
                continue
            seq, points = self.session.chart_since(c.chart_seq)
            c.chart_seq = seq
            msg = dict(readout, type="frame", chart=points, dropped=c.dropped)
            try:
                c.write_message(dumps(msg))
                if scene is not None:
                    c.pending = c.write_message(scene, binary=True)
                    c.pending_since = now
                self.frames_sent += 1
            except Exception:  # noqa: BLE001 - a closed socket: forget the client
                self.clients.discard(c)

    def check_token(self, given: str | None) -> int:
        """200 when ``given`` is the token, 401 when there is none, 403 when it is another."""
        if not given:
            return 401
        return 200 if hmac.compare_digest(given.encode("utf-8", "replace"), self.token.encode()) else 403


def _routes(server: LiveServer):
    import tornado.web
    import tornado.websocket

    csp = ("default-src 'none'; script-src 'self'; style-src 'self' 'unsafe-inline'; img-src 'self' data: blob:; "
           f"connect-src 'self' ws://{LOOPBACK}:{server.port} ws://localhost:{server.port}; frame-ancestors 'none'; "
           "base-uri 'none'; form-action 'none'")

    def guard(handler) -> None:
        """The Host, then the token: 403 / 401 / 403, with a JSON error."""
        req = handler.request
        if req.host not in server.hosts:
            raise _Refused(403, f"this server answers only to {LOOPBACK}:{server.port} (Host was {req.host[:80]!r})")
        given = handler.get_query_argument("token", None)
        auth = req.headers.get("Authorization", "")
        if given is None and auth.lower().startswith("token "):
            given = auth[6:].strip()
        status = server.check_token(given)
        if status == 401:
            raise _Refused(401, "a token is required: open the URL softtip live printed (it ends in ?token=...)")
        if status == 403:
            raise _Refused(403, "wrong token: open the URL softtip live printed")

    class Base(tornado.web.RequestHandler):
        def set_default_headers(self) -> None:
            self.set_header("Cache-Control", "no-store")
            self.set_header("X-Content-Type-Options", "nosniff")
            self.set_header("Referrer-Policy", "no-referrer")
            self.set_header("X-Frame-Options", "DENY")
            self.set_header("Content-Security-Policy", csp)

        def prepare(self) -> None:
            try:
                guard(self)
            except _Refused as e:
                self.send_json(e.status, {"error": e.message})

        def send_json(self, status: int, obj) -> None:
            self.set_status(status)
            self.set_header("Content-Type", "application/json; charset=utf-8")
            self.finish(dumps(obj))

        def write_error(self, status_code: int, **kwargs) -> None:
            self.set_header("Content-Type", "application/json; charset=utf-8")
            self.finish(dumps({"error": self._reason}))

    class Page(Base):
        def get(self) -> None:
            page = (STATIC / "live.html").read_text(encoding="utf-8")
            s = server.session
            config = {"token": server.token, "schema": s.schema(), "robot": s.scenario.robot
                      if s.scenario.urdf is None else Path(s.scenario.urdf).stem, "scenario": s.scenario.name,
                      "fps": server.fps, "chart_span": 10.0, "dt": s.dt}
            # a data block (never run): the page's script reads it; "</" cannot end it early
            blob = dumps(config).replace("</", "<\\/")
            tok = server.token
            self.set_header("Content-Type", "text/html; charset=utf-8")
            self.finish(page.replace("{{CONFIG}}", blob).replace("{{TOKEN}}", tok))

    files = {"live.js": ("application/javascript", STATIC / "live.js"),
             "live.css": ("text/css", STATIC / "live.css"),
             "meshcat.js": ("application/javascript", None)}

    class Static(Base):
        def get(self, name: str) -> None:
            if name not in files:
                raise tornado.web.HTTPError(404)
            kind, path = files[name]
            if path is None:
                import meshcat

                path = Path(meshcat.__file__).parent / "viewer" / "dist" / "main.min.js"
            self.set_header("Content-Type", f"{kind}; charset=utf-8")
            self.finish(path.read_bytes())

    class State(Base):
        def get(self) -> None:
            try:
                window = float(self.get_query_argument("window", "10"))
            except ValueError:
                window = math.nan
            if not 0.1 <= window <= 120.0:
                self.send_json(400, {"error": "window = seconds of timing in [0.1, 120]", "field": "window"})
                return
            self.send_json(200, server.state(window))

    class Control(Base):
        def post(self) -> None:
            from softtip_pin.exceptions import ParameterError

            kind = self.request.headers.get("Content-Type", "").split(";")[0].strip().lower()
            if kind != "application/json":
                self.send_json(415, {"error": "POST /control takes a JSON object (Content-Type: application/json)",
                                     "field": None})
                return
            try:
                body = json.loads(self.request.body.decode("utf-8"))
            except (ValueError, UnicodeDecodeError) as e:
                self.send_json(400, {"error": f"the body is not JSON ({e})", "field": None})
                return
            try:
                changes = server.session.request(body)
            except ParameterError as e:
                self.send_json(400, {"error": str(e), "field": e.name})
                return
            self.send_json(200, {"ok": True, "queued": changes})

    class Socket(tornado.websocket.WebSocketHandler):
        def prepare(self):
            try:
                guard(self)
            except _Refused as e:
                self.set_status(e.status)
                self.set_header("Content-Type", "application/json; charset=utf-8")
                self.finish(dumps({"error": e.message}))
                return None
            if len(server.clients) >= MAX_CLIENTS:
                self.set_status(503)
                self.finish(dumps({"error": f"at most {MAX_CLIENTS} viewers at once"}))
            return None

        def check_origin(self, origin: str) -> bool:
            return origin in server.origins  # a page of another site (or port) may not connect

        def open(self) -> None:
            self.pending = None
            self.pending_since = 0.0
            self.dropped = 0
            self.chart_seq = 0
            self.set_nodelay(True)
            # a small kernel buffer: a client that stops reading is seen within a second, not after megabytes
            stream = getattr(self.ws_connection, "stream", None)
            if stream is not None and stream.socket is not None:
                stream.socket.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SEND_BUFFER)
            self.write_message(dumps({"type": "hello", "epoch": server.session.epoch}))
            setup = b"".join(struct.pack("<I", len(d)) + d for d in server.scene.setup())  # the scene as it is now
            self.pending = self.write_message(setup, binary=True)  # in one message, then the frames
            self.pending_since = time.monotonic()
            server.clients.add(self)

        def on_message(self, message) -> None:
            pass  # the page controls through POST /control

        def on_close(self) -> None:
            server.clients.discard(self)

    class NotFound(Base):
        def get(self, *_) -> None:
            self.send_json(404, {"error": "not found"})

    return [(r"/", Page), (r"/static/([A-Za-z0-9_.]+)", Static), (r"/state", State), (r"/control", Control),
            (r"/ws", Socket), (r"/(.*)", NotFound)]


class _Refused(Exception):
    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status, self.message = status, message
