"""Meshcat scenes of rollouts: the arm from its URDF, the surface, force arrows, O5/Op, the tip's trail.

meshcat 0.3.2 quirks handled here (docs/ECOSYSTEM notes): Pinocchio's camera helpers are broken
(we set ``/Cameras/default/rotated/<object>`` directly, three.js being Y-up); a plane geometry is
skipped, so the surface is a thin box; there is no arrow primitive (a cylinder and a cone);
animation tracks keep position and rotation only, so arrow lengths get their own scale track;
the server subprocess is stopped by :class:`Viewer` itself.
"""

from __future__ import annotations

import html
import sys
import time
from pathlib import Path

import numpy as np

from softtip_pin import Rollout, load_arm
from softtip_pin._io import atomic_write_text
from softtip_pin.contact import skew
from softtip_pin.exceptions import SofttipError

__all__ = ["Viewer", "export_html", "FPS"]

FPS = 30  # animation frame rate [1/s]
FORCE_SCALE = 0.1  # [m/N] arrow length per newton
ROOT = "softtip"


def _rot_y_to(d: np.ndarray) -> np.ndarray:
    """Rotation matrix taking +y to the unit vector d."""
    y = np.array([0.0, 1.0, 0.0])
    n = np.linalg.norm(d)
    if n < 1e-12:
        return np.eye(3)
    d = d / n
    v = np.cross(y, d)
    c = float(y @ d)
    if np.linalg.norm(v) < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    vx = skew(v)
    return np.eye(3) + vx + vx @ vx * (1.0 / (1.0 + c))


def _tf(R=np.eye(3), p=(0.0, 0.0, 0.0)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


class Viewer:
    """A Meshcat visualizer of a rollout's robot; use as a context manager so the server stops.

    Args:
        rollout: The rollout to draw (its URDF and tip frame are in ``rollout.meta``).
        live: Start a live server (on 127.0.0.1, stopped by :meth:`close`, dying with this
            process); ``False`` records the scene in this process only, for :meth:`static_html`.

    """

    def __init__(self, rollout: Rollout, live: bool = True) -> None:
        try:
            import meshcat  # noqa: F401
            import pinocchio as pin
            from pinocchio.visualize import MeshcatVisualizer
        except ImportError as e:  # pragma: no cover
            raise SofttipError(f"the viewer needs meshcat and pinocchio: pip install meshcat pin ({e})") from None
        self.rollout = rollout
        urdf = rollout.meta.get("urdf")
        if not urdf or not Path(urdf).is_file():
            urdf = None  # the rollout came from another machine: use the shipped arm
        self.arm = load_arm(urdf, tip_frame=rollout.meta.get("tip_frame", "tip"))
        import contextlib
        import io

        from softtip_pin.mesh_paths import viewer_urdf_text

        from .server import live_visualizer, offline_visualizer

        # every mesh and texture checked inside the robot's folders before anything is started or read
        urdf_text = viewer_urdf_text(self.arm.urdf_path, self.arm.package_dirs)
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            self.vis = live_visualizer() if live else offline_visualizer()
        self.url = self.vis.url()
        try:
            geom = pin.buildGeomFromUrdfString(self.arm.model, urdf_text, pin.GeometryType.VISUAL, package_dirs=[])
        except BaseException:
            self.close()
            raise
        self.pviz = MeshcatVisualizer(self.arm.model, geom, geom)
        self.pviz.initViewer(viewer=self.vis)
        self.pviz.loadViewerModel(rootNodeName=ROOT)
        self._static_objects()

    # --- lifetime -------------------------------------------------------------------------
    def close(self) -> None:
        """Stop the meshcat server subprocess (no orphan process)."""
        window = getattr(getattr(self, "vis", None), "window", None)
        if window is not None:
            window.close()

    def __enter__(self) -> Viewer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --- scene ------------------------------------------------------------------------------
    def _static_objects(self) -> None:
        import meshcat.geometry as g

        r = self.rollout
        surf = r.meta.get("surface", {})
        n = np.array(surf.get("normal", (0, 0, 1)), float)
        s0 = np.array(surf.get("point", (0, 0, 0)), float)
        vis = self.vis
        xc = float(np.nanmean(r.o4[:, 0])) if len(r) else 0.5
        R = _rot_y_to(n) @ np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]])  # box z -> n
        centre = s0 + np.array([xc, 0, 0]) - (np.array([xc, 0, 0]) @ n) * n - 0.003 * n
        vis["surface"].set_object(g.Box([1.0, 0.5, 0.006]), g.MeshLambertMaterial(color=0x8899AA, opacity=0.85,
                                                                                   transparent=True))
        vis["surface"].set_transform(_tf(R, centre))
        # unit arrows along +y that END at their node's origin (the point the force acts on), so a
        # force on the tip is drawn coming from the surface side instead of hiding inside link 3
        for name, color in (("normal", 0xD62728), ("tangent", 0x2CA02C)):
            vis[f"arrows/{name}/shaft"].set_object(g.Cylinder(0.8, 0.006), g.MeshLambertMaterial(color=color))
            vis[f"arrows/{name}/shaft"].set_transform(_tf(p=(0, -0.6, 0)))
            vis[f"arrows/{name}/head"].set_object(g.Cylinder(0.2, radiusTop=0.0, radiusBottom=0.016),
                                                  g.MeshLambertMaterial(color=color))
            vis[f"arrows/{name}/head"].set_transform(_tf(p=(0, -0.1, 0)))
        vis["markers/O5"].set_object(g.Sphere(0.005), g.MeshLambertMaterial(color=0xFF0000))
        vis["markers/Op"].set_object(g.Sphere(0.005), g.MeshLambertMaterial(color=0x00AA00))
        pts = np.asarray(r.o4[:: max(1, len(r) // 2000)], float).T
        if pts.shape[1] >= 2:
            vis["trail"].set_object(g.Line(g.PointsGeometry(pts), g.LineBasicMaterial(color=0xFF7F0E)))
        # camera in front of the x-z plane (three.js is Y-up: [x, z, -y])
        vis["/Cameras/default"].set_transform(_tf(p=(0.45 * xc, 0.0, 0.05)))
        vis["/Cameras/default/rotated/<object>"].set_property("position", [0.05, 0.35, 1.0])

    def _frame_objects(self, target, k: int) -> None:
        """Arrows and markers of sample k on ``target`` (the visualizer or an animation frame)."""
        r = self.rollout
        o4, o5, op = r.o4[k], r.o5[k], r.op[k]
        surf = r.meta.get("surface", {})
        n = np.array(surf.get("normal", (0, 0, 1)), float)
        t1 = np.cross(np.array(surf.get("bend_axis", (0, 1, 0)), float), n)
        u = o4 - op if np.all(np.isfinite(op)) else n
        d_n = u / max(np.linalg.norm(u), 1e-12)  # restitution force along link 3, into the tip
        base = op if np.all(np.isfinite(op)) and r.contact[k] else o5
        fn, ft = (float(r.f_n[k]), float(r.f_t[k])) if r.contact[k] else (0.0, 0.0)
        for name, d, f, at in (("normal", d_n, fn, base), ("tangent", t1 * np.sign(ft or 1.0), abs(ft), o5)):
            target[f"arrows/{name}"].set_transform(_tf(_rot_y_to(d), at))
            scale = [1.0, max(f * FORCE_SCALE, 1e-4), 1.0]
            node = target[f"arrows/{name}"]
            if target is self.vis:
                node.set_property("scale", scale)
            else:  # an animation frame takes the three.js type of the track
                node.set_property("scale", "vector3", scale)
        target["markers/O5"].set_transform(_tf(p=o5))
        target["markers/Op"].set_transform(_tf(p=op if np.all(np.isfinite(op)) else o5))

    def show(self, k: int = -1) -> None:
        """Draw sample k (default: the last) without animation."""
        r = self.rollout
        k = k % len(r)
        self.pviz.display(r.q[k])
        self._frame_objects(self.vis, k)

    def animate(self, fps: int = FPS, play: bool = True, repetitions: int = 1) -> int:
        """Record the rollout as a Meshcat animation (frame k at simulation time k / fps)."""
        from meshcat.animation import Animation

        r = self.rollout
        if len(r) == 0:
            raise SofttipError("the rollout is empty: nothing to animate")
        anim = Animation(default_framerate=fps)
        times = np.arange(0.0, r.t[-1] + 1e-9, 1.0 / fps)
        idx = np.clip(np.searchsorted(r.t, times), 0, len(r) - 1)
        for frame_no, k in enumerate(idx):
            with anim.at_frame(self.vis, frame_no) as frame:
                self.pviz.viewer = frame
                self.pviz.display(r.q[k])
                self._frame_objects(frame, k)
        self.pviz.viewer = self.vis
        self.show(0)
        self.vis.set_animation(anim, play=play, repetitions=repetitions)
        return len(idx)

    def static_html(self) -> str:
        """The scene as one self-contained HTML page, with a caption naming what is shown."""
        page = self.vis.static_html()
        r = self.rollout
        c = html.escape(str(r.meta.get("controller", "")))
        cap = (f'<div id="softtip-caption" style="position:fixed;left:8px;bottom:8px;z-index:10;'
               f'font:13px sans-serif;background:rgba(255,255,255,.85);padding:4px 8px;border-radius:4px">'
               f"softtip-pin · {c} controller · {r.duration:.2f} s simulated · red: normal force (along link 3), "
               f"green: tangent force, dots: O5 (red) and Op (green), orange: tip trail · "
               f"simulation time = Animations ▸ time [s] (play, pause, scrub, timeScale)</div>")
        return page.replace("<body>", "<body>" + cap, 1) if "<body>" in page else page + cap


def export_html(rollout: Rollout, path: str | Path, fps: int = FPS) -> Path:
    """Write the rollout's animation as a self-contained, offline HTML file (atomically)."""
    with Viewer(rollout, live=False) as v:  # recorded in this process: no server, no port
        v.animate(fps=fps)
        page = v.static_html()
    return atomic_write_text(Path(path), page)


def serve(rollout: Rollout, seconds: float | None = None, fps: int = FPS, out=sys.stdout) -> None:
    """Replay ``rollout`` on a live local server (127.0.0.1) until Ctrl-C or ``seconds`` pass."""
    import signal
    import threading

    def _stop(signum, frame):  # SIGTERM ends the replay like Ctrl-C, so the server is stopped too
        raise KeyboardInterrupt

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _stop)
    with Viewer(rollout, live=True) as v:
        print(f"Meshcat viewer at {v.url}  (open it in a browser; Ctrl-C to stop)", file=out, flush=True)
        n = v.animate(fps=fps, repetitions=1000)
        print(f"replaying {n} frames at {fps} fps, {rollout.duration:.2f} s of simulation", file=out, flush=True)
        t0 = time.monotonic()
        try:
            while seconds is None or time.monotonic() - t0 < seconds:
                time.sleep(0.1)
        except KeyboardInterrupt:
            print("stopping the viewer", file=out, flush=True)
        finally:
            v.close()
