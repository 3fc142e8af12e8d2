r"""Every link against the surface: a link other than the tip that touches or enters the surface is an event.

:class:`LinkCheck` evaluates, at a configuration q, how deep each checked link is in the solid behind the
surface (docs/scene.md): ``depth > 0`` inside, ``depth = 0`` touching, ``depth < 0`` clear (a lower bound on
the clearance where only the broad phase ran). Two tests, chosen by the surface's shape:

* **φ concave** (a plane, a bowl, a pipe: φ linear, R − |x − c|, R − ρ): the depth of a convex hull of balls
  :math:`(x_i, r_i)` is :math:`\max_i (r_i - \varphi(x_i))`, exact, over the links' support points
  (:func:`softtip_pin.robot.geometry.support_points`: a mesh's vertices, a box's corners, a sphere's centre, a
  capsule's ends, 64 points on each of a cylinder's end circles). Vectorised over all of a joint's points.
* **otherwise** (a ball, a cylinder, a mesh: the solid is convex or arbitrary): coal's signed distance between
  each link's object and the surface's :meth:`~softtip_pin.physics.surface.Surface.collision_object`, after a
  broad phase: a link whose bounding sphere (centre c, radius ρ) has φ(c) > ρ cannot touch (φ is a distance,
  1-Lipschitz) and is not asked. For a mesh link inside a convex solid, coal's depth is its estimate (a
  penetrating mesh query stops at the first overlapping triangle, coal#357), the touch itself is exact.

:class:`LinkContacts` gathers the events over a run: for each link its first time and its deepest depth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..robot.geometry import CollisionGeometry, collision_geometry, support_points

__all__ = ["LinkCheck", "LinkContacts", "phi_concave", "CLEAR"]

CLEAR = -5e-324
"""The depth of a mesh link that coal's collide finds clear of a convex solid: clear, by an amount not computed."""


def phi_concave(surface) -> bool:
    """True where φ is concave (a plane, a bowl, a pipe): the support-point test is exact there."""
    return surface.kind == "plane" or (surface.kind in ("sphere", "cylinder") and bool(surface.inside))


def _phi_many(surface, X: np.ndarray) -> np.ndarray:
    """φ at the points X (n, 3, m) (n samples of m points, coordinates along axis 1): (n, m).

    Today's shapes' φ (the same as Surface.phi), vectorised.
    """
    if surface.kind == "plane":
        nrm = np.asarray(surface.normal)
        return np.einsum("i,nim->nm", nrm, X) - float(nrm @ np.asarray(surface.point))
    W = X - np.asarray(surface.center)[None, :, None]
    if surface.kind == "cylinder":
        a = np.asarray(surface.axis)
        W = W - np.einsum("i,nim->nm", a, W)[:, None, :] * a[None, :, None]
    rho = np.sqrt(np.einsum("nim,nim->nm", W, W))
    return surface.radius - rho if surface.inside else rho - surface.radius


def _longest_edge(geometry, V: np.ndarray) -> float:
    """[m] The longest edge L of a mesh's triangles / √3: every point of a triangle is within it of a vertex.

    (The farthest point from the nearest vertex is the circumcentre of an acute triangle, at L/(2 sin A) with A ≥ 60°
    the angle opposite L, or on L itself, within L/2, for an obtuse one.)
    """
    tri = np.array([[t[0], t[1], t[2]] for t in (geometry.tri_indices(i) for i in range(geometry.num_tris))], int) \
        if geometry.num_tris else np.zeros((0, 3), int)
    if not len(tri):
        return 0.0
    A, B, C = V[tri[:, 0]], V[tri[:, 1]], V[tri[:, 2]]
    return float(max(np.linalg.norm(B - A, axis=1).max(), np.linalg.norm(C - B, axis=1).max(),
                     np.linalg.norm(A - C, axis=1).max())) / math.sqrt(3.0)


def _phi_points(surface, C: np.ndarray) -> np.ndarray:
    """φ at the rows of C (N, 3): vectorised for today's shapes, the surface's own ``phi`` a point otherwise."""
    if surface.kind in ("plane", "sphere", "cylinder"):
        return _phi_many(surface, C[:, :, None])[:, 0]
    return np.array([surface.phi(c) for c in C])


@dataclass
class _Object:
    joint: int
    points_t: np.ndarray  # (3, m) support points in the joint's frame
    radii: np.ndarray  # (m,)
    center: np.ndarray  # the bounding sphere's centre in the joint's frame
    rho: float  # and its radius (the balls' included)


class LinkCheck:
    """How deep each checked link of ``arm`` is in ``surface`` at a configuration (module docstring).

    Args:
        arm: The robot.
        surface: The rigid surface.
        geometry: The links' :class:`~softtip_pin.robot.geometry.CollisionGeometry` (built from the URDF if
            None; pass it to check many surfaces with one load).

    """

    def __init__(self, arm, surface, geometry: CollisionGeometry | None = None) -> None:
        import pinocchio as pin

        self._pin = pin
        self.arm, self.surface = arm, surface
        self.geometry = geometry if geometry is not None else collision_geometry(arm)
        self.model = arm.model
        self.data = arm.model.createData()
        gm = self.geometry.model
        self.objects = list(self.geometry.checked)  # geometry object indices
        self.links = [self.geometry.links[i] for i in self.objects]
        self.link_names = list(dict.fromkeys(self.links))
        self._link_of = np.array([self.link_names.index(n) for n in self.links], int)
        self.concave = phi_concave(surface)
        if self.concave:
            self._objects = []
            for i in self.objects:
                o = gm.geometryObjects[i]
                pts, radii = support_points(o.geometry)
                M = o.placement
                pts = pts @ np.asarray(M.rotation).T + np.asarray(M.translation)  # in the joint's frame
                c = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
                rho = float(np.max(np.linalg.norm(pts - c, axis=1) + radii))
                self._objects.append(_Object(int(o.parentJoint), np.ascontiguousarray(pts.T), radii, c, rho))
            self.collision = None
        else:
            import coal

            self.collision = surface.collision_object()
            if self.collision is None:
                from ..exceptions import ParameterError

                raise ParameterError("surface", surface.kind, "a surface that gives a collision object "
                                     "(Surface.collision_object) for the links' check")
            self._request = coal.DistanceRequest()
            self._request.enable_signed_distance = True
            self._collide = coal.CollisionRequest()
            self._collide.enable_contact = True
            self._collide.num_max_contacts = 1
            self._bounds = []
            for i in self.objects:
                o = gm.geometryObjects[i]
                o.geometry.computeLocalAABB()
                self._bounds.append((int(o.parentJoint), o.placement, np.asarray(o.geometry.aabb_center, float),
                                     float(o.geometry.aabb_radius), o.geometry))
            # a mesh link: its vertices (in the joint's frame) and its longest edge, for the vertex pre-test
            self._meshes = {}
            if surface.kind in ("plane", "sphere", "cylinder"):
                for k, i in enumerate(self.objects):
                    o = gm.geometryObjects[i]
                    if isinstance(o.geometry, coal.BVHModelBase) and o.geometry.num_vertices:
                        V = np.asarray(o.geometry.vertices(), float).reshape(-1, 3)
                        M = o.placement
                        Vj = V @ np.asarray(M.rotation).T + np.asarray(M.translation)
                        self._meshes[k] = (np.ascontiguousarray(Vj.T), _longest_edge(o.geometry, V))
            self._hulls = {}
            for k, i in enumerate(self.objects):  # a mesh's convex hull: GJK on it bounds the mesh's clearance
                geom = gm.geometryObjects[i].geometry
                if isinstance(geom, coal.BVHModelBase) and geom.num_vertices >= 4:
                    try:
                        geom.buildConvexHull(False, "Qt")
                        self._hulls[k] = geom.convex
                    except Exception:  # noqa: BLE001 - a flat or degenerate mesh: coal's collide alone
                        pass
        self.n_objects = len(self.objects)
        self._one_each = len(self.link_names) == self.n_objects and bool(np.all(self._link_of == np.arange(
            self.n_objects)))

    def object_depths(self, q) -> np.ndarray:
        """The depth [m] of each checked object in the surface's solid at q (> 0 inside, < 0 clear)."""
        return self.object_depths_many(np.asarray(q, float)[None, :])[0]

    def _placements(self, Q: np.ndarray, joints) -> tuple[dict, dict]:
        """The rotations (N, 3, 3) and translations (N, 3) of ``joints`` at the rows of Q (views of one array)."""
        pin, model, data = self._pin, self.model, self.data
        N = len(Q)
        H = {j: np.empty((N, 4, 4)) for j in joints}
        oMi = data.oMi
        for n in range(N):
            pin.forwardKinematics(model, data, Q[n])
            for j in joints:
                H[j][n] = oMi[j].homogeneous
        return {j: h[:, :3, :3] for j, h in H.items()}, {j: h[:, :3, 3] for j, h in H.items()}

    def object_depths_many(self, Q, block: int = 16_384) -> np.ndarray:
        """:meth:`object_depths` at each row of Q (N, nq): (N, objects), vectorised over the rows.

        ``block``: the most points transformed at once (24 bytes each: small blocks stay in the cache).
        """
        Q = np.atleast_2d(np.asarray(Q, float))
        N = len(Q)
        out = np.full((N, self.n_objects), -math.inf)
        if self.concave:
            R, p = self._placements(Q, sorted({ob.joint for ob in self._objects}))
            for k, ob in enumerate(self._objects):
                Rj, pj = R[ob.joint], p[ob.joint]
                C = Rj @ ob.center + pj  # (N, 3): the bounding spheres' centres
                clearance = _phi_points(self.surface, C) - ob.rho  # the broad phase
                out[:, k] = -clearance
                near = np.flatnonzero(clearance <= 0.0)
                step = max(1, block // ob.points_t.shape[1])
                for a in range(0, len(near), step):
                    rows = near[a:a + step]
                    X = np.matmul(Rj[rows], ob.points_t) + pj[rows, :, None]  # (n, 3, m)
                    out[rows, k] = np.max(ob.radii[None, :] - _phi_many(self.surface, X), axis=1)
            return out
        import coal

        pin = self._pin
        geom_s, T_s = self.collision
        R, p = self._placements(Q, sorted({b[0] for b in self._bounds}))
        for k, (j, placement, c_local, rho, geom) in enumerate(self._bounds):
            Mr, Mt = np.asarray(placement.rotation), np.asarray(placement.translation)
            C = np.einsum("nij,j->ni", R[j], Mr @ c_local + Mt) + p[j]  # the bounding spheres' centres
            clearance = _phi_points(self.surface, C) - rho  # the broad phase: no point of it is nearer than this
            out[:, k] = -clearance
            near = np.flatnonzero(clearance <= 0.0)
            if k in self._meshes and len(near):
                # the vertex pre-test: a vertex inside is a touch (depth >= its depth); a point of a triangle is
                # within the longest edge e of a vertex and φ is 1-Lipschitz, so depth <= vertex depth + e
                Vt, e = self._meshes[k]
                X = np.matmul(R[j][near], Vt) + p[j][near, :, None]
                dv = np.max(-_phi_many(self.surface, X), axis=1)
                out[near, k] = np.where(dv + e < 0.0, dv + e, CLEAR)  # clear unless coal says otherwise
                ask = dv + e >= 0.0
                lower = dict(zip(near[ask].tolist(), dv[ask].tolist(), strict=True))
                near = near[ask]
            else:
                lower = {}
            for n in near:
                oMg = pin.SE3(R[j][n], p[j][n]) * placement
                if not isinstance(geom, coal.BVHModelBase):  # a shape: the exact signed distance (GJK/EPA)
                    out[n, k] = -float(coal.distance(geom, oMg, geom_s, T_s, self._request, coal.DistanceResult()))
                    continue
                dv = lower.get(int(n), -math.inf)
                if dv >= 0.0:  # a vertex inside: a touch; its depth is the deepest vertex's (at most e short)
                    out[n, k] = dv
                    continue
                hull = self._hulls.get(k)
                if hull is not None:  # the hull contains the mesh: clear of it is clear
                    dh = float(coal.distance(hull, oMg, geom_s, T_s, self._request, coal.DistanceResult()))
                    if dh > 0.0:
                        out[n, k] = -dh
                        continue
                # a mesh: coal's collide (cheaper than its distance on a mesh); its depth is coal's estimate
                res = coal.CollisionResult()
                if coal.collide(geom, oMg, geom_s, T_s, self._collide, res):
                    out[n, k] = max(0.0, -min(c.penetration_depth for c in res.getContacts()))
                else:
                    out[n, k] = CLEAR
        return out

    def depths_many(self, Q) -> np.ndarray:
        """The depth [m] of each checked link at each row of Q: (N, links), :attr:`link_names`' order."""
        d = self.object_depths_many(Q)
        if self._one_each:
            return d
        out = np.full((len(d), len(self.link_names)), -math.inf)
        for k, li in enumerate(self._link_of):
            np.maximum(out[:, li], d[:, k], out=out[:, li])
        return out

    def depths(self, q) -> np.ndarray:
        """The depth [m] of each checked link (the deepest of its objects), in :attr:`link_names`' order."""
        return self.depths_many(np.asarray(q, float)[None, :])[0]


class LinkContacts:
    """The link-contact events of a run: for each link that touched, its first time and deepest depth."""

    def __init__(self, check: LinkCheck) -> None:
        self.check = check
        self.t_first: dict[str, float] = {}
        self.max_depth: dict[str, float] = {}

    def update(self, t: float, q) -> list[str]:
        """Check q at time t; return the links that touch now for the first time."""
        return self.update_many(np.array([float(t)]), np.asarray(q, float)[None, :])

    def update_many(self, T, Q) -> list[str]:
        """Check the rows of Q (N, nq) at the times T (N,), in order; return the links that touched first here."""
        return self.update_depths(T, self.check.depths_many(Q))

    def update_depths(self, T, D) -> list[str]:
        """Record the links' depths D (N, links) at the times T (N,); return the links that touched first here."""
        T = np.asarray(T, float)
        new = []
        for li, name in enumerate(self.check.link_names):
            hit = np.flatnonzero(D[:, li] >= 0.0)
            if not len(hit):
                continue
            if name not in self.t_first:
                self.t_first[name] = float(T[hit[0]])
                new.append(name)
            self.max_depth[name] = max(self.max_depth.get(name, 0.0), float(D[hit, li].max()))
        return new

    @property
    def first_time(self) -> float:
        """[s] the earliest event's time (inf: none)."""
        return min(self.t_first.values(), default=math.inf)

    def events(self) -> list[dict]:
        """``[{"link", "t_first", "max_depth"}, ...]`` in the order they first touched (summary.json)."""
        names = sorted(self.t_first, key=lambda n: (self.t_first[n], self.check.link_names.index(n)))
        return [{"link": n, "t_first": self.t_first[n], "max_depth": self.max_depth[n]} for n in names]
