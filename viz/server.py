"""Meshcat's servers, made safe: the live one on loopback only and tied to its parent; the export needs none.

meshcat 0.3.2 (ECOSYSTEM.md) starts its web server with tornado's ``app.listen(port)`` and no
address, so it listens on every interface although its URL says 127.0.0.1; its stderr is a
pipe nobody reads, so enough client churn fills it and the server blocks; and it outlives a
parent killed by SIGKILL or SIGHUP. Here:

* :func:`offline_visualizer` keeps the scene tree in this process with meshcat's own
  bookkeeping (``ZMQWebSocketBridge.handle_zmq`` run without sockets), and builds
  ``static_html()`` from it: the export opens no port at all.
* :func:`live_visualizer` starts this file as a script in a child process. The child binds
  the web server to 127.0.0.1 (``listen(port, address=…)``) and ZeroMQ to 127.0.0.1, sends
  its stdout and stderr to /dev/null once it has printed its two URLs (nothing can fill a
  pipe), ignores Ctrl-C (the parent stops it), and dies with its parent twice over:
  ``PR_SET_PDEATHSIG`` (SIGKILL) set at its start, and a watchdog pipe whose write end only
  the parent holds; end of file on it ends the child.
"""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys

__all__ = ["offline_visualizer", "live_visualizer", "LOOPBACK", "SERVER_START_TIMEOUT"]

LOOPBACK = "127.0.0.1"
SERVER_START_TIMEOUT = 60.0  # [s] for the child to print its URLs (2 shared cores: imports are slow)
REPLY_TIMEOUT = 60.0  # [s] for the server to answer one command
_PR_SET_PDEATHSIG = 1


# --- offline: the scene tree in this process -------------------------------------------------
class _Reply:
    """The REP socket meshcat's bridge answers on, as a buffer."""

    def __init__(self) -> None:
        self.last = b""

    def send(self, data: bytes) -> None:
        self.last = data


def _offline_bridge():
    from meshcat.servers.tree import SceneTree
    from meshcat.servers.zmqserver import ZMQWebSocketBridge

    bridge = ZMQWebSocketBridge.__new__(ZMQWebSocketBridge)  # no __init__: no socket, no port
    bridge.tree = SceneTree()
    bridge.websocket_pool = set()
    bridge.zmq_socket = _Reply()
    return bridge


class OfflineWindow:
    """meshcat's ``ViewerWindow`` without a server: commands go into a scene tree kept here."""

    server_proc = None
    zmq_url = None
    web_url = None

    def __init__(self) -> None:
        self._bridge = _offline_bridge()

    def send(self, command) -> None:  # noqa: D102 - ViewerWindow.send
        import umsgpack

        cmd = command.lower()
        self._bridge.handle_zmq([cmd["type"].encode("utf-8"), cmd["path"].encode("utf-8"), umsgpack.packb(cmd)])

    def get_scene(self) -> str:
        """The self-contained page: meshcat's viewer script plus the recorded commands."""
        self._bridge.handle_zmq([b"get_scene"])
        return self._bridge.zmq_socket.last.decode("utf-8")

    def connect_zmq(self) -> None:  # the scene lives here: nothing to reconnect
        pass

    def close(self) -> None:  # noqa: D102
        pass


def offline_visualizer():
    """A ``meshcat.Visualizer`` that records into this process and opens no port."""
    import meshcat

    return meshcat.Visualizer(window=OfflineWindow())


# --- live: a child process on loopback, tied to this one -------------------------------------
def _live_window_class():
    from meshcat.visualizer import ViewerWindow

    class LiveWindow(ViewerWindow):
        """meshcat's window on a server started by :func:`_start_server`; ``close()`` stops it."""

        def __init__(self) -> None:  # noqa: D107 - does not start meshcat's own server
            self.server_proc, self.zmq_url, self.web_url, self._watchdog = _start_server()
            self.connect_zmq()

        def connect_zmq(self) -> None:  # noqa: D102
            import zmq

            old = getattr(self, "zmq_socket", None)
            if old is not None:
                old.close(linger=0)
            self.zmq_socket = self.context.socket(zmq.REQ)
            self.zmq_socket.setsockopt(zmq.LINGER, 0)
            self.zmq_socket.setsockopt(zmq.RCVTIMEO, int(REPLY_TIMEOUT * 1000))  # never block forever
            self.zmq_socket.setsockopt(zmq.SNDTIMEO, int(REPLY_TIMEOUT * 1000))
            self.zmq_socket.connect(self.zmq_url)

        def send(self, command) -> None:  # noqa: D102
            import zmq

            from softtip_pin.exceptions import SofttipError

            try:
                super().send(command)
            except zmq.Again:
                raise SofttipError(f"the Meshcat server did not answer within {REPLY_TIMEOUT:g} s; it was stopped "
                                   "(run the command again)") from None

        def close(self) -> None:
            """Stop the server (terminate, then kill after 5 s) and release the sockets."""
            stop_server(self.server_proc)
            sock = getattr(self, "zmq_socket", None)
            if sock is not None:
                sock.close(linger=0)
            if self._watchdog is not None:
                os.close(self._watchdog)
                self._watchdog = None

    return LiveWindow


def stop_server(proc) -> None:
    """Terminate the server process, kill it if it lingers, and reap it."""
    if proc is None:
        return
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _start_server():
    from softtip_pin.exceptions import SofttipError

    read_end, write_end = os.pipe()  # both non-inheritable: only the server gets read_end (pass_fds)
    env = dict(os.environ)
    import meshcat

    # the child runs this file as a script, with meshcat importable as in this process
    env["PYTHONPATH"] = os.pathsep.join(
        [os.path.dirname(os.path.dirname(meshcat.__file__))] + [p for p in [env.get("PYTHONPATH")] if p])
    args = [sys.executable, "-u", os.path.abspath(__file__), "--watchdog-fd", str(read_end),
            "--parent-pid", str(os.getpid())]
    try:
        proc = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                stderr=subprocess.DEVNULL, pass_fds=(read_end,), env=env)
    except OSError as e:
        os.close(read_end)
        os.close(write_end)
        raise SofttipError(f"cannot start the Meshcat server: {e.strerror}") from None
    os.close(read_end)
    urls: dict[str, str] = {}
    buf = b""
    try:
        import time

        deadline = time.monotonic() + SERVER_START_TIMEOUT
        while len(urls) < 2:
            left = deadline - time.monotonic()
            if left <= 0 or proc.poll() is not None:
                break
            ready, _, _ = select.select([proc.stdout], [], [], min(left, 0.5))
            if not ready:
                continue
            chunk = os.read(proc.stdout.fileno(), 4096)
            if not chunk:
                break
            buf += chunk
            for line in buf.decode("utf-8", "replace").splitlines():
                key, _, val = line.partition("=")
                if key in ("zmq_url", "web_url") and val:
                    urls[key] = val
    except BaseException:
        stop_server(proc)
        os.close(write_end)
        raise
    finally:
        proc.stdout.close()  # the child writes nothing more to it (its stdout is /dev/null now)
    if len(urls) < 2:
        stop_server(proc)
        os.close(write_end)
        raise SofttipError("the Meshcat server did not start (no URL within "
                           f"{SERVER_START_TIMEOUT:g} s); check that meshcat is installed: pip install meshcat")
    return proc, urls["zmq_url"], urls["web_url"], write_end


def live_visualizer():
    """A ``meshcat.Visualizer`` on a new server bound to 127.0.0.1; ``vis.window.close()`` stops it."""
    import meshcat

    return meshcat.Visualizer(window=_live_window_class()())


# --- the child ------------------------------------------------------------------------------
def _die_with_parent(parent_pid: int) -> None:
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):  # not Linux: the watchdog pipe still ends us
        pass
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(0)


def _serve(watchdog_fd: int, parent_pid: int) -> None:
    _die_with_parent(parent_pid)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the parent, which stops us
    signal.signal(signal.SIGTERM, lambda *_: os._exit(0))
    import tornado.ioloop
    from meshcat.servers.zmqserver import ZMQWebSocketBridge

    class LoopbackBridge(ZMQWebSocketBridge):
        def forward_to_websockets(self, frames):
            # meshcat writes to every websocket of its pool; one a client has just closed raises
            # WebSocketClosedError, the ZeroMQ request is never answered and the parent blocks
            _, _, data = frames
            for ws in list(self.websocket_pool):
                try:
                    ws.write_message(data, binary=True)
                except Exception:  # noqa: BLE001 - a closed or broken client is dropped, not fatal
                    self.websocket_pool.discard(ws)

        def make_app(self):
            app = super().make_app()
            listen = app.listen

            def listen_on_loopback(port, **kw):
                return listen(port, address=LOOPBACK, **kw)

            app.listen = listen_on_loopback
            return app

    bridge = LoopbackBridge(host=LOOPBACK)
    sys.stdout.write(f"zmq_url={bridge.zmq_url}\nweb_url={bridge.web_url}\n")
    sys.stdout.flush()
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)  # the server prints a line per websocket: into nothing, so it never blocks
    os.dup2(devnull, 2)
    loop = tornado.ioloop.IOLoop.current()
    loop.add_handler(watchdog_fd, lambda fd, events: os._exit(0), tornado.ioloop.IOLoop.READ)
    bridge.run()


if __name__ == "__main__":
    _argv = sys.argv[1:]
    _serve(int(_argv[_argv.index("--watchdog-fd") + 1]), int(_argv[_argv.index("--parent-pid") + 1]))
