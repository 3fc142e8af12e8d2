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
* at most :func:`connection_cap` connections are open at once, below the process's descriptor limit:
  past it, the oldest connection that has not shown the token is closed (:class:`Connections`); one
  that has is never closed for another. Accepting never fails with "Too many open files": the server
  sheds a connection, or waits a moment, and says so in one line every 10 s at most.
* the token never reaches a log line (tornado's access log and its error log show ``token=…``).
"""

from __future__ import annotations

import asyncio
import collections
import errno
import hmac
import json
import logging
import math
import re
import secrets
import socket
import struct
import threading
import time
from pathlib import Path

import msgpack
import numpy as np

__all__ = ["LiveServer", "LiveScene", "Connections", "connection_cap", "redact", "DEFAULT_FPS", "MAX_CLIENTS",
           "MAX_BODY", "MAX_CONNECTIONS", "RESERVED_FDS"]

DEFAULT_FPS = 40
"""Frames a second pushed to each client (at most; a slow client gets fewer)."""

MAX_CLIENTS = 8
"""Websockets at once; more are refused with 503."""

MAX_BODY = 4096
"""[bytes] the largest ``POST /control`` body."""

MAX_DEPTH = 4
"""The deepest nesting of a ``POST /control`` body (``{"push": [0, 0, -2]}`` is 2), checked before it is parsed."""

MAX_CONNECTIONS = 512
"""The most connections open at once (a page needs a few: the page, its scripts, the websocket)."""

RESERVED_FDS = 128
"""Descriptors kept for the process's own files (the kernel's, the page's files, the event loop's) below
``RLIMIT_NOFILE``: the connection cap is at most the limit less these."""

LOG_EVERY = 10.0
"""[s] the least time between two lines about shed or refused connections."""

GATHER = 1.0
"""[s] from the first shed or refused connection to its line (a burst is said in one)."""

SEND_BUFFER = 64 * 1024
"""[bytes] the kernel's send buffer of a websocket (Linux doubles it): about a second of frames."""

STATIC = Path(__file__).with_name("live")
FAVICON = STATIC / "favicon.svg"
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


class BodyError(ValueError):
    """A ``POST /control`` body that is not JSON, or JSON beyond its bounds (the message says which)."""


def _depth(text: str) -> int:
    """The deepest nesting of ``[`` and ``{`` in a JSON text, strings skipped (a scan, no recursion)."""
    depth = deepest = 0
    in_string = escaped = False
    for ch in text:
        if in_string:
            if escaped:
                escaped = False
            elif ch == "\\":
                escaped = True
            elif ch == '"':
                in_string = False
        elif ch == '"':
            in_string = True
        elif ch in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif ch in "]}":
            depth -= 1
    return deepest


def _not_a_json_number(name: str):
    raise BodyError(f"{name} is not a JSON number")


def _finite(text: str) -> float:
    x = float(text)
    if not math.isfinite(x):
        raise BodyError(f"{text[:40]} is beyond the range of a double (about 1.8e308)")
    return x


def parse_body(raw: bytes):
    """``POST /control``'s body, parsed within bounds; :class:`BodyError` with one sentence otherwise.

    Bounded in size (:data:`MAX_BODY`, by the server too) and depth (:data:`MAX_DEPTH`, by a scan before
    the parse), then parsed as strict JSON (no NaN or Infinity, no number beyond a double).
    """
    if len(raw) > MAX_BODY:
        raise BodyError(f"the body has {len(raw)} bytes; at most {MAX_BODY}")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise BodyError("the body is not UTF-8 text") from None
    depth = _depth(text)
    if depth > MAX_DEPTH:
        raise BodyError(f"the body nests {depth} deep; at most {MAX_DEPTH} (a JSON object of fields: "
                        '{"f_n_des": 1.5}, {"push": [0, 0, -2]})')
    try:
        return json.loads(text, parse_constant=_not_a_json_number, parse_float=_finite)
    except BodyError:
        raise
    except ValueError as e:  # json.JSONDecodeError
        raise BodyError(f"the body is not JSON ({e})") from None


_TOKEN_IN_URI = re.compile(r"([?&;]token=)[^&;#\s]*", re.IGNORECASE)


def redact(uri: str) -> str:
    """``uri`` with its token's value replaced by ``…``: what a log line may show."""
    return _TOKEN_IN_URI.sub(r"\1…", uri)


log = logging.getLogger("softtip_viz.live")


def _log_request(handler) -> None:
    """The access log's line of a request (tornado's ``log_function``), the token redacted; 4xx warn, 5xx err."""
    status = handler.get_status()
    line = (f"{status} {handler.request.method} {redact(handler.request.uri)} ({handler.request.remote_ip}) "
            f"{1000.0 * handler.request.request_time():.2f}ms")
    access = logging.getLogger("tornado.access")
    (access.info if status < 400 else access.warning if status < 500 else access.error)(line)


def connection_cap(nofile: int | None = None) -> int:
    """The most connections to hold open at once.

    :data:`MAX_CONNECTIONS`, or ``RLIMIT_NOFILE`` less :data:`RESERVED_FDS` when that is fewer (at least 8).

    Args:
        nofile: The descriptor limit (default: this process's soft ``RLIMIT_NOFILE``).

    """
    if nofile is None:
        try:
            import resource

            nofile = resource.getrlimit(resource.RLIMIT_NOFILE)[0]
            if nofile == resource.RLIM_INFINITY:
                nofile = None
        except (ImportError, OSError, ValueError):  # not a Unix
            nofile = None
    if nofile is None or nofile <= 0:
        return MAX_CONNECTIONS
    return max(8, min(MAX_CONNECTIONS, int(nofile) - RESERVED_FDS))


class Connections:
    """The open connections, oldest first, each marked once it has shown the token.

    :meth:`make_room` keeps them under :attr:`cap`: it closes the oldest one that has not shown the
    token (an idle socket of anyone's) and says False when every open one has (then the new one is
    refused). What was shed or refused is counted, and said in one log line every :data:`LOG_EVERY`
    seconds at most (:meth:`note`).
    """

    def __init__(self, cap: int, *, clock=time.monotonic) -> None:
        self.cap = int(cap)
        self.clock = clock
        self._open: collections.OrderedDict = collections.OrderedDict()  # stream -> shown the token
        self.shed = 0  # closed to make room (none had shown the token)
        self.refused = 0  # closed at once: every open connection had shown the token
        self.out_of_descriptors = 0  # accept() failed with EMFILE / ENFILE
        self._unsaid: collections.Counter = collections.Counter()
        self._last_said = -math.inf
        self._say_later = None  # a callable that schedules flush() (the event loop's call_later)

    def __len__(self) -> int:
        return len(self._open)

    def add(self, stream) -> None:
        """A connection just accepted (the newest)."""
        self._open[stream] = False

    def trust(self, stream) -> None:
        """``stream`` has shown the token: never shed for another."""
        if stream in self._open:
            self._open[stream] = True

    @property
    def trusted(self) -> int:
        """Open connections that have shown the token."""
        return sum(self._open.values())

    def prune(self) -> None:
        """Forget the connections that are closed."""
        for stream in [s for s in self._open if s.closed()]:
            del self._open[stream]

    def shed_one(self) -> bool:
        """Close the oldest open connection that has not shown the token; False when there is none."""
        for stream, trusted in self._open.items():
            if not trusted and not stream.closed():
                del self._open[stream]
                stream.close()
                self.shed += 1
                self.note("shed")
                return True
        return False

    def make_room(self) -> bool:
        """Room for one more under the cap (shedding one if needed); False: refuse the new one."""
        if len(self._open) < self.cap:
            return True
        self.prune()
        return len(self._open) < self.cap or self.shed_one()

    def note(self, what: str) -> None:
        """Count an event for the next log line.

        On the event loop (``_say_later`` set) the line comes :data:`GATHER` s after the first event (a
        burst in one line) and :data:`LOG_EVERY` s after the last line at the earliest; without it, at
        once when the last line is that old.
        """
        first = not self._unsaid
        self._unsaid[what] += 1
        now = self.clock()
        if self._say_later is None:
            if now - self._last_said >= LOG_EVERY:
                self.flush()
        elif first:
            self._say_later(max(GATHER, self._last_said + LOG_EVERY - now), self.flush)

    def flush(self) -> None:
        """The one log line for what has not been said yet (nothing when nothing happened)."""
        unsaid, self._unsaid = self._unsaid, collections.Counter()
        if not unsaid:
            return
        self._last_said = self.clock()
        parts = []
        if unsaid["shed"]:
            parts.append(f"closed {unsaid['shed']} connection(s) that had not shown the token")
        if unsaid["refused"]:
            parts.append(f"refused {unsaid['refused']} (every open one had)")
        if unsaid["out_of_descriptors"]:
            parts.append(f"out of descriptors {unsaid['out_of_descriptors']} time(s)")
        if unsaid["accept_failed"]:
            parts.append(f"accept() failed {unsaid['accept_failed']} time(s)")
        log.warning("softtip live: at most %d connections at once: %s", self.cap, "; ".join(parts))


def _capped_http_server(conns: Connections, app, **settings):
    """An HTTP server (tornado's) with an accept loop of its own: at most ``conns.cap`` connections.

    And no traceback when descriptors run out (tornado's accept loop raised one per event: thousands a
    second, while the listening socket stayed readable).
    """
    import tornado.httpserver
    import tornado.ioloop
    import tornado.iostream

    READ = tornado.ioloop.IOLoop.READ
    FULL = {errno.EMFILE, errno.ENFILE, errno.ENOBUFS, errno.ENOMEM}

    class CappedHTTPServer(tornado.httpserver.HTTPServer):
        def add_sockets(self, sockets) -> None:  # noqa: D102 - TCPServer.add_sockets, with _accept
            self._listening = list(sockets)
            self._io = tornado.ioloop.IOLoop.current()
            conns._say_later = self._io.call_later
            for sock in self._listening:
                self._io.add_handler(sock, self._ready, READ)

        def _ready(self, sock, events) -> None:
            for _ in range(128):  # then let other work run (tornado's own bound)
                try:
                    connection, address = sock.accept()
                except (BlockingIOError, InterruptedError):
                    return
                except ConnectionAbortedError:
                    continue
                except OSError as e:
                    if e.errno in FULL:
                        conns.out_of_descriptors += 1
                        conns.note("out_of_descriptors")
                        if conns.shed_one():  # a descriptor is free again: accept the one waiting
                            continue
                    else:  # another failure of accept(): said, never raised (it would repeat at every wake-up)
                        conns.note("accept_failed")
                    # the connection waits in the backlog while we pause a moment (no busy loop)
                    self._io.remove_handler(sock)
                    self._io.call_later(0.1, self._resume, sock)
                    return
                if not conns.make_room():
                    connection.close()
                    conns.refused += 1
                    conns.note("refused")
                    continue
                stream = tornado.iostream.IOStream(connection, max_buffer_size=self.max_buffer_size,
                                                   read_chunk_size=self.read_chunk_size)
                conns.add(stream)
                self.handle_stream(stream, address)

        def _resume(self, sock) -> None:
            if sock in self._listening and sock.fileno() >= 0:
                self._io.add_handler(sock, self._ready, READ)

        def stop(self) -> None:  # noqa: D102 - TCPServer.stop
            for sock in getattr(self, "_listening", []):
                try:
                    self._io.remove_handler(sock)
                except (KeyError, ValueError):
                    pass
                sock.close()
            self._listening = []

    return CappedHTTPServer(app, **settings)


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
        max_connections: The most connections open at once (default :func:`connection_cap`).

    """

    def __init__(self, session, runner, *, port: int = 0, fps: float = DEFAULT_FPS, scene=None,
                 token: str | None = None, max_connections: int | None = None) -> None:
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
        self.connections = Connections(connection_cap() if max_connections is None else max_connections)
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
                                          websocket_max_message_size=MAX_BODY, compress_response=False,
                                          log_function=_log_request)
            self._http = _capped_http_server(self.connections, app, max_body_size=MAX_BODY,
                                             max_buffer_size=1 << 20, idle_connection_timeout=60)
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
        c = self.connections
        c.prune()  # (the server's thread: GET /state) the count of the connections open now
        snap["server"] = {"clients": len(self.clients), "fps": self.fps, "frames_sent": self.frames_sent,
                          "frames_dropped": self.frames_dropped, "connections": len(c), "connection_cap": c.cap,
                          "connections_shed": c.shed, "connections_refused": c.refused}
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
        stream = getattr(req.connection, "stream", None)
        if stream is not None:
            server.connections.trust(stream)  # never shed for another connection

    class Redacted:
        """tornado's own log lines about a request, the token redacted (the access log is :func:`_log_request`)."""

        def _request_summary(self) -> str:
            return f"{self.request.method} {redact(self.request.uri)} ({self.request.remote_ip})"

        def log_exception(self, typ, value, tb) -> None:
            if isinstance(value, tornado.web.HTTPError):
                logging.getLogger("tornado.general").warning("%d %s: %s", value.status_code,
                                                             self._request_summary(), value.log_message or "")
            else:  # tornado's line adds repr(request), whose uri holds the token
                logging.getLogger("tornado.application").error("Uncaught exception %s", self._request_summary(),
                                                               exc_info=(typ, value, tb))

    class Base(Redacted, tornado.web.RequestHandler):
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
                body = parse_body(self.request.body)
            except BodyError as e:
                self.send_json(400, {"error": str(e), "field": None})
                return
            try:
                changes = server.session.request(body)
            except ParameterError as e:
                self.send_json(400, {"error": str(e), "field": e.name})
                return
            self.send_json(200, {"ok": True, "queued": changes})

    class Socket(Redacted, tornado.websocket.WebSocketHandler):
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

    class Favicon(Redacted, tornado.web.RequestHandler):
        """The page's icon, without the token (a browser asks for it without one; it tells nothing)."""

        def get(self) -> None:
            if self.request.host not in server.hosts:
                self.set_status(403)
                self.finish()
                return
            self.set_header("Content-Type", "image/svg+xml")
            self.set_header("Cache-Control", "max-age=86400")
            self.set_header("X-Content-Type-Options", "nosniff")
            self.set_header("Content-Security-Policy", "default-src 'none'; style-src 'unsafe-inline'")
            self.finish(FAVICON.read_bytes())

    class NotFound(Base):
        def get(self, *_) -> None:
            self.send_json(404, {"error": "not found"})

    return [(r"/", Page), (r"/static/([A-Za-z0-9_.]+)", Static), (r"/state", State), (r"/control", Control),
            (r"/favicon\.(?:ico|svg)", Favicon),
            (r"/ws", Socket), (r"/(.*)", NotFound)]


class _Refused(Exception):
    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status, self.message = status, message
