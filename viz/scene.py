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
from softtip_pin._linalg import skew
from softtip_pin.exceptions import SofttipError

__all__ = ["Viewer", "export_html", "FPS"]

FPS = 30  # animation frame rate [1/s]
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


def _hemisphere(radius: float, n_lat: int = 8, n_lon: int = 24):
    """A hemisphere of ``radius`` [m] with its dome towards +y (the arrows' axis), as a triangle mesh."""
    import meshcat.geometry as g

    lat = np.linspace(0.0, np.pi / 2, n_lat + 1)  # 0 at the rim, pi/2 at the pole
    lon = np.linspace(0.0, 2 * np.pi, n_lon, endpoint=False)
    verts = [[radius * np.cos(a) * np.cos(b), radius * np.sin(a), radius * np.cos(a) * np.sin(b)]
             for a in lat[:-1] for b in lon] + [[0.0, radius, 0.0]]
    faces = []
    for i in range(n_lat - 1):
        for j in range(n_lon):
            a, b = i * n_lon + j, i * n_lon + (j + 1) % n_lon
            faces += [[a, a + n_lon, b], [b, a + n_lon, b + n_lon]]
    top = len(verts) - 1
    ring = (n_lat - 1) * n_lon
    faces += [[ring + j, top, ring + (j + 1) % n_lon] for j in range(n_lon)]
    return g.TriangularMeshGeometry(np.array(verts, np.float32), np.array(faces, np.uint32))


CAMERA_FOV = 75.0
"""meshcat 0.3.2's camera: a three.js PerspectiveCamera with a 75° vertical field of view."""


def robot_boxes(model, geom_model, qs) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The robot's visual geometry as oriented boxes over the configurations ``qs``.

    Each visual's local bounding box (coal's ``aabb_local``, times its mesh scale), placed by Pinocchio:
    ``(centre (3,), rotation (3, 3), half extents (3,))`` in the world frame [m]. A joint without a visual
    still counts as a 2 cm box, so a robot drawn from primitives only is framed too.
    """
    import pinocchio as pin

    data = model.createData()
    gdata = geom_model.createData() if geom_model is not None else None
    local = []
    for obj in geom_model.geometryObjects if geom_model is not None else ():
        try:
            obj.geometry.computeLocalAABB()
            lo, hi = np.asarray(obj.geometry.aabb_local.min_), np.asarray(obj.geometry.aabb_local.max_)
        except (AttributeError, RuntimeError):
            continue
        scale = np.asarray(obj.meshScale, float)
        local.append((0.5 * (lo + hi) * scale, 0.5 * np.abs(hi - lo) * scale))
    boxes = []
    for q in qs:
        pin.forwardKinematics(model, data, np.asarray(q, float))
        for i in range(1, model.njoints):
            boxes.append((np.array(data.oMi[i].translation), np.eye(3), np.full(3, 0.01)))
        if gdata is not None and local:
            pin.updateGeometryPlacements(model, data, geom_model, gdata)
            for k, (c, half) in enumerate(local):
                M = gdata.oMg[k]
                R = np.asarray(M.rotation)
                boxes.append((R @ c + np.asarray(M.translation), R, half))
    return boxes


def box_corners(boxes) -> np.ndarray:
    """The 8 corners of every box, (8 k, 3) [m]."""
    signs = np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)], float)
    if not boxes:
        return np.zeros((0, 3))
    return np.vstack([c + (signs * half) @ R.T for c, R, half in boxes])


def _segment_hits_box(a: np.ndarray, b: np.ndarray, box, shrink: float = 1.0) -> bool:
    """Whether the segment a-b crosses the box (slab test in the box's frame)."""
    c, R, half = box
    pa, pb = R.T @ (a - c), R.T @ (b - c)
    d = pb - pa
    h = shrink * half
    t0, t1 = 0.0, 1.0
    for k in range(3):
        if abs(d[k]) < 1e-12:
            if abs(pa[k]) > h[k]:
                return False
            continue
        u, v = (-h[k] - pa[k]) / d[k], (h[k] - pa[k]) / d[k]
        t0, t1 = max(t0, min(u, v)), min(t1, max(u, v))
        if t0 > t1:
            return False
    return True


def _occlusion(cam: np.ndarray, looks: np.ndarray, boxes) -> int:
    """How many (box, point looked at) pairs hide the point: the sight line from ``cam`` crosses the box."""
    hits = 0
    for p in looks:
        d = p - cam
        end = p - 0.002 * d / np.linalg.norm(d)  # stop 2 mm short: the point's own surface does not count
        hits += sum(_segment_hits_box(cam, end, box) for box in boxes)
    return hits


def tip_look_points(o5: np.ndarray, o4: np.ndarray, axis: np.ndarray, radius: float) -> np.ndarray:
    """What must be seen of the tip: the contact O5, and the soft dome's middle and its two sides (4, 3) [m].

    ``axis`` is the tip axis in the world (from the robot into the tip); the dome is the half of the
    sphere of centre O4 on that side. The sides are taken across the axis and the normal-free direction.
    """
    u = axis / np.linalg.norm(axis)
    side = np.cross(u, np.array([0.0, 0.0, 1.0]))
    if np.linalg.norm(side) < 1e-6:
        side = np.cross(u, np.array([1.0, 0.0, 0.0]))
    side = side / np.linalg.norm(side)
    mid = o4 + 0.5 * radius * u
    return np.array([o5, mid, mid + 0.6 * radius * side, mid - 0.6 * radius * side])


def frame_view(fit: np.ndarray, looks: np.ndarray, obstacles, base: np.ndarray, n: np.ndarray,
               t1: np.ndarray, aspect: float = 4 / 3, fov: float = CAMERA_FOV, margin: float = 0.9):
    """Where a camera sees the contact from the side where nothing hides it, with the whole robot in view.

    Args:
        fit: Points that must all be in the picture (the robot over the rollout, the contact, the arrows).
        looks: Points that must be visible (the contact O5 and the tip centre O4).
        obstacles: Boxes of the robot that can hide them (:func:`robot_boxes`, the tip's own left out).
        base: The robot's base [m].
        n: The surface normal (up in the picture).
        t1: The surface's tangent t1 (the tangent force's direction).
        aspect: Width / height of the picture.
        fov: Vertical field of view [deg].
        margin: The share of the half-width and half-height the points may use.

    Returns:
        ``(target, offset)``: the point the camera looks at (halfway between the contact and the middle
        of ``fit``'s bounding box), and the camera's position relative to it (world frame) [m]. Of 16
        directions around the normal at 20°, 10°, 35° and 5° above the plane, the one whose sight lines to
        ``looks`` cross the fewest boxes wins; ties go to the view that sees the arm in profile (across
        the base-to-contact direction), then to 20°, then to −y (the shipped arm's front).

    """
    n = n / np.linalg.norm(n)
    t1 = t1 - float(t1 @ n) * n
    t1 = t1 / np.linalg.norm(t1)
    t2 = np.cross(n, t1)
    contact = looks[0]
    middle = 0.5 * (fit.min(axis=0) + fit.max(axis=0))
    target = 0.5 * (contact + middle)
    fwd = contact - base
    fwd = fwd - float(fwd @ n) * n
    fwd = fwd / np.linalg.norm(fwd) if np.linalg.norm(fwd) > 1e-6 else t1
    half_h = np.tan(np.radians(fov) / 2.0) * margin
    half_w = half_h * aspect
    span = float(np.max(np.linalg.norm(fit - target, axis=1))) + 0.05
    best = None
    for elevation in (20.0, 10.0, 35.0, 5.0):
        for k in range(16):
            phi = 2 * np.pi * k / 16
            horiz = np.cos(phi) * t1 + np.sin(phi) * t2
            e = np.radians(elevation)
            d = np.cos(e) * horiz + np.sin(e) * n
            occl = _occlusion(target + 2.0 * span * d, looks, obstacles)
            cost = (occl, round(abs(float(horiz @ fwd)), 2), abs(elevation - 20.0),
                    round(float(horiz @ np.array([0.0, 1.0, 0.0])), 2))
            if best is None or cost < best[0]:
                best = (cost, d)
    d = best[1]
    # the distance that fits every point: in camera axes (right, up, towards the camera)
    right = np.cross(n, d)
    right = right / np.linalg.norm(right) if np.linalg.norm(right) > 1e-9 else t1
    up = np.cross(d, right)
    rel = fit - target
    depth, x, y = rel @ d, rel @ right, rel @ up
    dist = float(np.max(np.concatenate([depth + np.abs(x) / half_w, depth + np.abs(y) / half_h, [0.3]])))
    return target, dist * d


def _overlay(color: int):
    """A material drawn over everything (no depth test): force arrows and contact markers stay visible."""
    import meshcat.geometry as g

    return g.MeshLambertMaterial(color=color, transparent=True, opacity=1.0, depthTest=False)


def _tf(R=None, p=(0.0, 0.0, 0.0)) -> np.ndarray:
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    T[:3, 3] = p
    return T


def rollout_arm(rollout: Rollout):
    """The robot a rollout's scene draws: its URDF and tip frame from ``rollout.meta`` (the shipped arm if gone)."""
    meta = rollout.meta if isinstance(rollout.meta, dict) else {}
    urdf = meta.get("urdf")
    if not isinstance(urdf, str) or not urdf or not Path(urdf).is_file():
        urdf = None  # the rollout came from another machine: use the shipped arm
    tip = meta.get("tip_frame", "tip")
    return load_arm(urdf, tip_frame=tip if isinstance(tip, str) else "tip")


def check_meshes(rollout: Rollout) -> None:
    """Check every mesh of a rollout's scene and every file it names (``softtip_pin.robot.mesh_paths``).

    No mesh is read into a library: a command calls this before it writes anything.
    """
    from softtip_pin.robot.mesh_paths import check_viewer_meshes

    check_viewer_meshes(rollout_arm(rollout))


class Viewer:
    """A Meshcat visualizer of a rollout's robot; use as a context manager so the server stops.

    Args:
        rollout: The rollout to draw (its URDF and tip frame are in ``rollout.meta``).
        live: Start a live server (on 127.0.0.1, stopped by :meth:`close`, dying with this
            process); ``False`` records the scene in this process only, for :meth:`static_html`.
        window: A meshcat window to send the commands to instead (``softtip live``'s recorder,
            :mod:`softtip_viz.live`); then ``live`` is ignored and no server is started.

    """

    def __init__(self, rollout: Rollout, live: bool = True, window=None) -> None:
        try:
            import meshcat  # noqa: F401
            import pinocchio as pin
            from pinocchio.visualize import MeshcatVisualizer  # noqa: F401 - checked here, used in .meshes
        except ImportError as e:  # pragma: no cover
            raise SofttipError(f"the viewer needs meshcat and pinocchio: pip install meshcat pin ({e})") from None
        self.rollout = rollout
        self.arm = rollout_arm(rollout)
        import contextlib
        import io

        from softtip_pin.robot.mesh_paths import viewer_urdf_text

        from .server import live_visualizer, offline_visualizer

        # every mesh and texture checked inside the robot's folders before anything is started or read
        urdf_text = viewer_urdf_text(self.arm.urdf_path, self.arm.package_dirs)
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            if window is not None:  # commands recorded by the caller's window (softtip_viz.live)
                import meshcat

                self.vis = meshcat.Visualizer(window=window)
            else:
                self.vis = live_visualizer() if live else offline_visualizer()
        self.url = self.vis.url()
        try:
            geom = pin.buildGeomFromUrdfString(self.arm.model, urdf_text, pin.GeometryType.VISUAL, package_dirs=[])
        except BaseException:
            self.close()
            raise
        from .meshes import CompactMeshcatVisualizer

        # the visual model only (it used to be loaded a second time as the collision model), with
        # compact decimated meshes: viz/meshes.py says what made UR5's page 18.9 MB
        self.geom = geom
        self.pviz = CompactMeshcatVisualizer(self.arm.model, geom)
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
    def _surface(self):
        """The rollout's true surface (softtip_pin.Surface), rebuilt from its meta."""
        if getattr(self, "_surface_cache", None) is None:
            from softtip_pin.physics.surface import Surface

            d = self.rollout.meta.get("surface", {})
            if d.get("kind") in ("mesh", "heightmap") and not d.get("file"):
                # a mesh built in memory cannot be rebuilt from the meta: its reference tangent plane is drawn
                d = {"kind": "plane", "point": d["point"], "normal": d["normal"], "bend_axis": d["bend_axis"]}
            self._surface_cache = Surface.from_description(d)
        return self._surface_cache

    def _local(self, o4) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(n, t1, t2) of the true surface at a tip centre (the plane's constants on a plane)."""
        surf = self._surface()
        if not surf.curved or not np.all(np.isfinite(o4)):
            return self._plane()[1:]
        n = surf.normal_at(o4)
        t1, t2, _ = surf.tangents(n)
        return n, t1, t2

    def _plane(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(s0, n, t1, t2) of the rollout's true plane (a curved surface's reference tangent plane)."""
        surf = self.rollout.meta.get("surface", {})
        n = np.array(surf.get("normal", (0, 0, 1)), float)
        n /= np.linalg.norm(n)
        s0 = np.array(surf.get("point", (0, 0, 0)), float)
        t1 = np.cross(np.array(surf.get("bend_axis", (0, 1, 0)), float), n)
        t1 /= np.linalg.norm(t1)
        return s0, n, t1, np.cross(n, t1)

    def _contact_centre(self) -> np.ndarray:
        """The mean contact point O5 over the samples in contact (all samples if none) [m]."""
        r = self.rollout
        if not len(r):
            return self._plane()[0]
        sel = r.contact if np.any(r.contact) else np.ones(len(r), bool)
        return np.nanmean(r.o5[sel], axis=0)

    @property
    def three_d(self) -> bool:
        """Whether the rollout has a tangent force along t2 (a planar arm's is always 0: no t2 arrow then)."""
        f_t2 = self.rollout.f_t2
        return bool(f_t2 is not None and len(f_t2) and np.nanmax(np.abs(f_t2)) > 0.0)

    def _arrow_colours(self) -> tuple[tuple[str, int], ...]:
        arrows = (("normal", 0xD62728), ("tangent", 0x2CA02C))
        return (*arrows, ("tangent2", 0xFF7F0E)) if self.three_d else arrows

    def _static_objects(self) -> None:
        import meshcat.geometry as g

        r = self.rollout
        vis = self.vis
        s0, n, t1, t2 = self._plane()
        centre = self._contact_centre()
        centre = centre - float(n @ (centre - s0)) * n  # on the plane (the old code added x twice)
        # arrows sized to the robot: the set-point force is a third of the base-to-contact distance
        f_d = float(np.nanmax(r.f_n_des)) if len(r) and np.any(np.isfinite(r.f_n_des)) else 1.0
        self.force_scale = float(np.clip(0.33 * np.linalg.norm(centre) / max(f_d, 1e-6), 0.05, 0.5))  # [m/N]
        span = float(np.ptp(r.o5[:, :2], axis=0).max()) if len(r) > 1 else 0.0
        side = max(0.3, 2.0 * span + 0.2)  # [m]
        surf = self._surface()
        grey = 0x9FA8B3
        if surf.kind in ("mesh", "heightmap"):  # the triangles themselves (world frame), as the plant sees them
            vis["surface"].set_object(g.TriangularMeshGeometry(np.asarray(surf.vertices, np.float32),
                                                               np.asarray(surf.faces, np.uint32)),
                                      g.MeshLambertMaterial(color=grey, opacity=0.5, transparent=True))
            vis["surface"].set_transform(_tf())
        elif surf.kind == "sphere" and not surf.inside:  # a ball
            vis["surface"].set_object(g.Sphere(surf.radius), g.MeshLambertMaterial(color=grey, opacity=0.45))
            vis["surface"].set_transform(_tf(p=np.array(surf.center)))
        elif surf.kind == "sphere":  # a bowl: the half of the sphere below its centre (along -normal)
            vis["surface"].set_object(_hemisphere(surf.radius, 16, 48), g.MeshLambertMaterial(color=grey, opacity=0.4))
            vis["surface"].set_transform(_tf(_rot_y_to(-n), np.array(surf.center)))
        elif surf.kind == "cylinder":  # a cylinder, or a pipe seen through (more transparent: the tip is inside)
            length = max(0.2, 4.0 * surf.radius)
            vis["surface"].set_object(g.Cylinder(length, surf.radius),
                                      g.MeshLambertMaterial(color=grey, opacity=0.3 if surf.inside else 0.45))
            vis["surface"].set_transform(_tf(_rot_y_to(np.array(surf.axis)), np.array(surf.center)))
        else:
            vis["surface"].set_object(g.Box([side, side, 0.004]),
                                      g.MeshLambertMaterial(color=grey, opacity=0.45, transparent=True))
            self.place_surface(vis, s0, n, t1, t2, centre)
        # unit arrows along +y that START at their node's origin: placed at the contact, pointing
        # along the force the surface exerts on the tip, i.e. into the free side above the plane
        # meshcat's grid and axes: the grid lies in the XY plane only through its own rotation, which a
        # transform replaced (a grey streak across the sky), and the axes are long lines from the base;
        # the surface box is the ground here
        for path in ("/Grid", "/Axes"):
            vis[path].set_property("visible", False)
        for name, color in self._arrow_colours():
            # drawn over the robot (no depth test, in the transparent pass after the opaque links): a force
            # along the normal runs up through the tip and the wrist, which hid it on UR5 and Panda
            vis[f"arrows/{name}/shaft"].set_object(g.Cylinder(0.8, 0.004), _overlay(color))
            vis[f"arrows/{name}/shaft"].set_transform(_tf(p=(0, 0.4, 0)))
            vis[f"arrows/{name}/head"].set_object(g.Cylinder(0.2, radiusTop=0.0, radiusBottom=0.012), _overlay(color))
            vis[f"arrows/{name}/head"].set_transform(_tf(p=(0, 0.9, 0)))
        vis["markers/O5"].set_object(g.Sphere(0.004), _overlay(0xD62728))
        vis["markers/Op"].set_object(g.Sphere(0.004), _overlay(0x2CA02C))
        # the soft hemisphere at the tip frame of any URDF, dome towards the tip axis
        radius = float(r.meta.get("tip", {}).get("radius", 0.015))
        vis["tip"].set_object(_hemisphere(radius), g.MeshPhongMaterial(color=0xFFC107))
        pts = np.asarray(r.o4[:: max(1, len(r) // 2000)], float).T
        if pts.shape[1] >= 2:  # magenta: no world axis (red, green, blue) and no force arrow has it
            vis["trail"].set_object(g.Line(g.PointsGeometry(pts), g.LineBasicMaterial(color=0xC2185B, linewidth=2)))
        # the camera frames the robot and looks at the contact from where nothing hides it (the tip's
        # path when there was no contact: a plane far below)
        look_at = centre if np.any(r.contact) or not len(r) else np.nanmean(r.o4, axis=0)
        self._set_camera(look_at, n, t1)

    @staticmethod
    def place_surface(target, s0, n, t1, t2, centre) -> None:
        """The surface box in the plane through ``s0`` of normal ``n``, centred under ``centre`` [m]."""
        R = np.column_stack([t1, t2, n])  # box x, y, z -> t1, t2, n
        c = centre - float(n @ (centre - s0)) * n
        target["surface"].set_transform(_tf(R, c - 0.002 * n))

    def _set_camera(self, centre: np.ndarray, n: np.ndarray, t1: np.ndarray) -> None:
        """Frame the robot from its own geometry (:func:`frame_view`), the contact near the centre.

        meshcat 0.3.2's orbit controls always look at the three.js origin, whatever
        ``/Cameras/default`` is moved to; so the scene (``/meshcat``) is shifted by −target instead,
        which puts the target at the centre of the view. The camera's offset is set on
        ``/Cameras/default/rotated/<object>`` (three.js is Y-up: a world offset (x, y, z) is written
        [x, z, −y]; ECOSYSTEM.md).
        """
        r = self.rollout
        radius = float(r.meta.get("tip", {}).get("radius", 0.015))
        idx = np.unique(np.linspace(0, len(r) - 1, min(len(r), 12)).astype(int)) if len(r) else np.zeros(0, int)
        qs = [r.q[k] for k in idx] if len(r) else [self.arm.neutral()]
        o4 = r.o4[idx] if len(r) else np.zeros((0, 3))
        boxes = robot_boxes(self.arm.model, self.geom, qs)
        fit = box_corners(boxes)
        f_max = float(np.nanmax(np.abs(r.f_n))) if len(r) and np.any(np.isfinite(r.f_n)) else 0.0
        arrow_tip = centre + n * f_max * self.force_scale
        fit = np.vstack([fit, centre[None], arrow_tip[None], o4.reshape(-1, 3)])
        if len(r):
            k = len(r) - 1
            looks = tip_look_points(centre, r.o4[k], self._tip_axis(r.q[k]), radius)
            # obstacles: the robot at the end (the pose it is seen in most), without the tip's own visuals (a
            # URDF's tip sphere, at most the tip's size around O4): what must be seen, not what hides it
            last = robot_boxes(self.arm.model, self.geom, [r.q[k]])
            obstacles = [b for b in last if not (np.linalg.norm(b[0] - r.o4[k]) < radius and
                                                 np.max(b[2]) <= 1.5 * radius)]
        else:
            looks, obstacles = centre[None], []
        target, offset = frame_view(fit, looks, obstacles, np.zeros(3), n, t1)
        self.camera_target, self.camera_offset = target, offset
        # a ring around the tip, facing the camera and drawn over everything: a 15 mm tip is small in a
        # view of the whole robot, and a link as wide as the tip (the shipped arm's link 3) covers half of it
        import meshcat.geometry as g

        d = offset / np.linalg.norm(offset)
        right = np.cross(n, d)
        right = right / np.linalg.norm(right) if np.linalg.norm(right) > 1e-9 else t1
        self._ring_rotation = np.column_stack([right, np.cross(d, right), d])
        a = np.linspace(0.0, 2 * np.pi, 65)
        ring = 2.2 * radius * np.vstack([np.cos(a), np.sin(a), np.zeros_like(a)])
        self.vis["tip_ring"].set_object(g.Line(g.PointsGeometry(ring.astype(np.float32)), g.LineBasicMaterial(
            color=0xFF8F00, linewidth=2, transparent=True, opacity=1.0, depthTest=False)))
        self.vis["/meshcat"].set_transform(_tf(p=-target))
        self.vis["/Cameras/default/rotated/<object>"].set_property(
            "position", [float(offset[0]), float(offset[2]), float(-offset[1])])

    def _tip_axis(self, q) -> np.ndarray:
        axis = np.array(self.rollout.meta.get("tip", {}).get("axis", (1.0, 0.0, 0.0)), float)
        return self.arm.tip_rotation(q) @ (axis / np.linalg.norm(axis))

    def _frame_objects(self, target, k: int) -> None:
        """Arrows, markers and tip of sample k on ``target`` (the visualizer or an animation frame)."""
        r = self.rollout
        on = bool(r.contact[k])
        f_t2 = float(r.f_t2[k]) if on and r.f_t2 is not None else 0.0
        self.draw_sample(target, r.q[k], r.o4[k], r.o5[k], r.op[k], on, float(r.f_n[k]), float(r.f_t[k]), f_t2,
                         self._local(r.o4[k]))  # the true surface's normal and tangents at this sample's O4

    def draw_sample(self, target, q, o4, o5, op, on: bool, f_n: float, f_t: float, f_t2: float, plane) -> None:
        """Arrows, markers and tip of one sample on ``target``; ``plane`` = (n, t1, t2) of the true surface."""
        n, t1, t2 = plane
        o4, o5, op = (np.asarray(x, float) for x in (o4, o5, op))
        f_n = f_n if on else 0.0
        f_t = f_t if on else 0.0
        f_t2 = f_t2 if on else 0.0
        lift = 0.002 * n  # tangent arrows just above the (semi-transparent) surface
        scale_n = self.force_scale
        arrows = [("normal", n * np.sign(f_n or 1.0), abs(f_n), o5),
                  ("tangent", t1 * np.sign(f_t or 1.0), abs(f_t), o5 + lift)]
        if self.three_d:
            arrows.append(("tangent2", t2 * np.sign(f_t2 or 1.0), abs(f_t2), o5 + lift))
        for name, d, f, at in arrows:
            target[f"arrows/{name}"].set_transform(_tf(_rot_y_to(d), at))
            scale = [1.0, max(f * scale_n, 1e-4), 1.0]
            node = target[f"arrows/{name}"]
            if target is self.vis:
                node.set_property("scale", scale)
            else:  # an animation frame takes the three.js type of the track
                node.set_property("scale", "vector3", scale)
        target["markers/O5"].set_transform(_tf(p=o5))
        target["markers/Op"].set_transform(_tf(p=op if np.all(np.isfinite(op)) else o5))
        target["tip"].set_transform(_tf(_rot_y_to(self._tip_axis(q)), o4))
        target["tip_ring"].set_transform(_tf(self._ring_rotation, o4))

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
        """The scene as one self-contained HTML page, with a caption and the simulation time shown."""
        page = self.vis.static_html()
        r = self.rollout
        m = r.meta
        c = html.escape(str(m.get("controller", "")))
        robot = html.escape(str(m.get("robot") or Path(str(m.get("urdf", "robot"))).stem))
        frame = html.escape(str(m.get("tip_frame", "tip")))
        sc = m.get("scenario", {}) if isinstance(m.get("scenario"), dict) else {}
        changed = ", ".join(html.escape(str(x)) for x in m.get("changed", []) or [])
        cap = (f'<div id="softtip-caption" style="position:fixed;left:8px;bottom:8px;z-index:10;'
               f'font:13px sans-serif;background:rgba(255,255,255,.85);padding:4px 8px;border-radius:4px">'
               f"softtip-pin · <b>{robot}</b> (tip frame {frame}) · {html.escape(str(sc.get('name', '')))} scenario · "
               f"{c} controller · {r.duration:.2f} s simulated{' · ' + changed if changed else ''}<br>"
               f"arrows from the contact O5: red normal force, green tangent t1"
               f"{', orange tangent t2' if self.three_d else ''} "
               f"({self.force_scale * 100:.3g} cm/N), drawn over the robot · dots: O5 (red), Op (green) · yellow, "
               f"ringed: the soft tip · "
               f"magenta: tip trail · Animations ▸ play, pause, scrub</div>"
               f'<div id="softtip-clock" style="position:fixed;left:8px;top:8px;z-index:10;'
               f'font:bold 16px monospace;background:rgba(255,255,255,.85);padding:4px 8px;border-radius:4px">'
               f"{robot} · t = 0.00 s</div>"
               # the clock shows the animator's own time, which is what its time slider shows: the clip's
               # time while playing (frame k at k/fps: the simulation time), the scrubbed time when the
               # slider moves (back to 0 too), and the last time when the clip has ended (meshcat then resets
               # the clips to 0 but leaves the last pose and the slider's value)
               "<script>(function(){var el=null;function tick(){el=el||document.getElementById('softtip-clock');"
               "try{var t=Number(viewer.animator.time)||0;"
               f"el.textContent='{robot} · t = '+t.toFixed(2)+' s';}}catch(e){{}}"
               "requestAnimationFrame(tick);}requestAnimationFrame(tick);})();</script>")
        return page.replace("</body>", cap + "</body>", 1) if "</body>" in page else page + cap


def export_html(rollout: Rollout, path: str | Path, fps: int = FPS) -> Path:
    """Write the rollout's animation as a self-contained, offline HTML file (atomically)."""
    with Viewer(rollout, live=False) as v:  # recorded in this process: no server, no port
        v.animate(fps=fps)
        page = v.static_html()
    return atomic_write_text(Path(path), page)


def serve(rollout: Rollout, seconds: float | None = None, fps: int = FPS, out=sys.stdout) -> None:
    """Replay ``rollout`` on a live local server (127.0.0.1) until Ctrl-C or ``seconds`` pass.

    Ctrl-C ends the replay (it returns); SIGTERM stops the server too and is raised on as
    :class:`softtip_pin._interrupts.Terminated` (``softtip view`` exits 143). A signal a library
    swallowed while the scene was built (trimesh catches ``BaseException``) is seen by the loop.
    """
    from softtip_pin._interrupts import Terminated, acknowledge, install, raise_pending, restore

    previous = install()  # SIGTERM and Ctrl-C recorded, so none is lost (main thread only)
    try:
        with Viewer(rollout, live=True) as v:
            try:
                raise_pending()
                print(f"Meshcat viewer at {v.url}  (open it in a browser; Ctrl-C to stop)", file=out, flush=True)
                n = v.animate(fps=fps, repetitions=1000)
                print(f"replaying {n} frames at {fps} fps, {rollout.duration:.2f} s of simulation", file=out,
                      flush=True)
                t0 = time.monotonic()
                while seconds is None or time.monotonic() - t0 < seconds:
                    time.sleep(0.1)
                    raise_pending()
            except Terminated:
                print("stopping the viewer (terminated)", file=out, flush=True)
                raise
            except KeyboardInterrupt:
                acknowledge()  # Ctrl-C is how a replay ends
                print("stopping the viewer", file=out, flush=True)
            finally:
                v.close()
    finally:
        restore(previous)
