"""``softtip live``: the closed loop in real time, in the browser, steered while it runs (docs/live.md)."""

from __future__ import annotations

import argparse
import gc
import os
import signal
import sys
import threading
import time

from .._interrupts import raise_pending
from ..exceptions import SofttipError
from .flags import HelpFormatter, add_robot_flags, add_scenario_flags, check_run_flags, float_flag, scenario_from_args

LIVE_EPILOG = """\
the page (http://127.0.0.1:PORT/?token=..., printed on stdout):
  the Meshcat scene moving live; sliders for the set-points, the surface's tilt and height, the Young
  modulus, Kv and ki; the controller (switched bumplessly); pause, reset, push; the speed; strip charts
  of the true and measured forces and their set-points over the last 10 s; sim time, real-time factor
  and contact state

the API (scripts and tests; every request carries the token, ?token= or "Authorization: token ..."):
  GET  /state                  t, f_n, f_t, f_n_des, f_t_des, controller, realtime_factor, paused,
                               in_contact, timing (step lag percentiles), ...
  POST /control {"f_n_des": 1.5}    any of the panel's fields; a bad field or value: HTTP 400, nothing applied
       {"controller": "adaptive"} {"surface_tilt": 0.2} {"pause": true} {"push": [0, 0, -2]} {"reset": true}

safe by default: 127.0.0.1 only, a random token on every request and on the websocket (401 without it,
403 with another; never in a log line), the websocket's Origin checked, slow clients get fewer frames
(never a queue), at most 512 connections (fewer under a low ulimit -n: the oldest without the token is
closed first); the server is a thread of this process: Ctrl-C or SIGTERM ends everything (exit 130 /
143), at any moment, start-up included.

examples:
  softtip live                                 the paper scenario, MiFRENN, in your browser
  softtip live --robot ur5 --controller oracle
  softtip live --no-browser --port 0           print the URL only (any free port)
  softtip live --speed 0.25 --scenario tilt    a quarter of real time on the tilted plane
  curl -s "http://127.0.0.1:PORT/state?token=TOKEN"
  curl -s -X POST -H 'Content-Type: application/json' -d '{"f_n_des": 1.5}' "http://127.0.0.1:PORT/control?token=TOKEN"
"""


def _has_display() -> bool:
    return sys.platform in ("darwin", "win32") or bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _open_browser(url: str) -> None:
    """Open the page in a daemon thread (a console browser would block the command)."""
    import webbrowser

    threading.Thread(target=webbrowser.open, args=(url,), name="softtip-live-browser", daemon=True).start()


class _EndAtOnce:
    """Within the block (the start-up), SIGTERM and Ctrl-C end the process at once: exit 143 / 130.

    The start-up imports trimesh (through Pinocchio's viewers), loads the kernel, runs the preview and
    starts the server: seconds on a loaded machine. An exception raised from a signal handler there can
    be swallowed (trimesh's optional imports catch ``BaseException``: 6 of 20 SIGTERMs were lost, and the
    process went on to serve), and a flag checked between the phases would wait for a phase of 3 s. The
    start-up has nothing to keep (no file written, the socket closes with the process), so the handler
    itself ends the process (``os._exit``, after one line on stderr), whatever the main thread is doing.
    Main thread only (elsewhere it changes nothing). :meth:`release` (or leaving the block) puts the
    previous handlers back (the CLI's, which raise) and raises a signal that arrived before the block and
    was swallowed.
    """

    def __enter__(self):
        self._previous = {}
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGTERM, signal.SIGINT):
                self._previous[sig] = signal.signal(sig, _end_at_once)
        raise_pending()  # one that came before the block and was swallowed on the way
        return self

    def release(self) -> None:
        """The start-up is over: the previous handlers again; a swallowed signal raised now."""
        previous, self._previous = self._previous, {}
        for sig, handler in previous.items():
            signal.signal(sig, handler if handler is not None else signal.SIG_DFL)
        raise_pending()

    def __exit__(self, kind, value, tb):
        if kind is None:
            self.release()
        else:
            previous, self._previous = self._previous, {}
            for sig, handler in previous.items():
                signal.signal(sig, handler if handler is not None else signal.SIG_DFL)
        return False


def _end_at_once(signum, frame):
    """The start-up's handler: one line, then exit 143 (SIGTERM) or 130 (Ctrl-C), at once."""
    term = signum == signal.SIGTERM
    try:
        os.write(2, b"softtip: terminated\n" if term else b"softtip: interrupted\n")  # print() is not reentrant
    except OSError:
        pass
    os._exit(143 if term else 130)


def _cmd_live(args: argparse.Namespace) -> int:
    guard = _EndAtOnce().__enter__()
    try:
        started = _start(args)
    except BaseException:
        guard.__exit__(*sys.exc_info())
        raise
    return _serve(guard, *started)


def _start(args: argparse.Namespace):
    """Everything up to the URL printed: the session, the scene, the server listening, the pacing thread."""
    from ..sim.live import LiveSession
    from ..sim.realtime import RealTimeRunner

    check_run_flags(args)
    float_flag(args, "speed", 0.1, 10.0, "x real time")
    float_flag(args, "fps", 1.0, 120.0, "1/s")
    if not 0 <= args.port <= 65535:
        raise SofttipError(f"--port {args.port}: expected 0 (any free port) to 65535")
    stop_after = args.duration
    args.duration = None  # a live session is not a rollout: --duration only stops it
    sc = scenario_from_args(args)
    print(f"softtip live: {sc.name} scenario, {args.controller} controller, preparing...", file=sys.stderr, flush=True)
    session = LiveSession(sc, args.controller, backend=args.backend, integrator=args.integrator, speed=args.speed)
    session.stop_at = stop_after  # the loop stops there exactly (the serve loop only notices it)
    import softtip_viz.live as vl

    scene = vl.LiveScene(session)
    runner = RealTimeRunner(session)
    try:
        server = vl.LiveServer(session, runner, port=args.port, fps=args.fps, scene=scene)
    except OSError as e:
        raise SofttipError(f"cannot listen on 127.0.0.1:{args.port} ({e.strerror}); choose another --port, or "
                           "--port 0 for any free one") from None
    # the pacing thread shares the interpreter with the server's: hand the GIL over within 0.5 ms; and the
    # collector's full passes (milliseconds with the GIL held, over every object the set-up made) see only
    # what is made from now on
    previous_interval = sys.getswitchinterval()
    sys.setswitchinterval(5e-4)
    gc.collect()
    gc.freeze()
    server.start()
    runner.start()
    print(server.url, flush=True)
    for note in session.notes:
        print(f"  {note}", file=sys.stderr)
    print(f"  {session.arm.nv} joints, dt = {sc.dt:g} s, {args.speed:g} x real time; Ctrl-C to stop",
          file=sys.stderr, flush=True)
    if not args.no_browser:
        if _has_display():
            _open_browser(server.url)
        else:
            print("  no display here: open the URL above in a browser", file=sys.stderr, flush=True)
    return session, runner, server, stop_after, previous_interval


def _serve(guard: _EndAtOnce, session, runner, server, stop_after, previous_interval) -> int:
    """Serve until Ctrl-C, SIGTERM or ``--duration``; then stop the threads."""
    try:
        guard.release()  # from here a signal raises (Terminated, KeyboardInterrupt) and the threads are stopped
        while runner.alive:
            if stop_after is not None and session.t >= stop_after:
                break
            time.sleep(0.05)  # Ctrl-C (KeyboardInterrupt) and SIGTERM (Terminated) arrive here
            raise_pending()  # and one that something swallowed is raised here, within 50 ms
        timing = runner.timing(60.0)
        print(f"softtip live: stopped at t = {session.t:.2f} s; step lag p50 {_ms(timing['lag_p50_ms'])}, "
              f"p99 {_ms(timing['lag_p99_ms'])}, max {_ms(timing['lag_max_ms'])} (last 60 s)", file=sys.stderr)
        return 0 if session.error is None else 1
    finally:
        runner.stop()
        server.stop()
        sys.setswitchinterval(previous_interval)
        gc.unfreeze()  # the set-up's objects are freed at exit again (nanobind counts the frozen ones as leaks)


def _ms(x) -> str:
    return "-" if x is None else f"{x:.2f} ms"


def add_command(sub) -> None:
    """Register ``softtip live``."""
    p = sub.add_parser("live", help="run the closed loop in real time in the browser and steer it while it runs",
                       description="Run the closed loop on the compiled kernel at real time (or --speed times it) "
                       "and serve one page on 127.0.0.1: the Meshcat scene moving live, a control panel, strip "
                       "charts and a readout. Runs until Ctrl-C.",
                       epilog=LIVE_EPILOG, formatter_class=HelpFormatter)
    add_scenario_flags(p)
    add_robot_flags(p)
    for action in p._actions:  # a live session runs until stopped: --duration only stops it
        if "--duration" in action.option_strings:
            action.help = "stop when the simulated time reaches S [s] (default: run until Ctrl-C)"
    g = p.add_argument_group("the live session")
    g.add_argument("--port", type=int, default=0, metavar="N", help="port on 127.0.0.1 (default 0: any free one)")
    g.add_argument("--no-browser", action="store_true", help="only print the URL (default: open it in the browser)")
    g.add_argument("--speed", type=float, default=1.0, metavar="X", help="simulated seconds per wall second, 0.1 to "
                   "10 (default 1: real time; the page's slider changes it)")
    g.add_argument("--fps", type=float, default=40.0, metavar="N", help="frames a second pushed to the page "
                   "(default 40)")
    g.add_argument("--backend", choices=("kernel", "python"), default=None,
                   help="the compiled kernel (default when installed) or the pure-Python reference loop (slower)")
    p.set_defaults(func=_cmd_live)
