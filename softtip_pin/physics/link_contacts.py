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
  penetrating mesh query stops at the first overlapping triangle, ECOSYSTEM.md), the touch itself is exact.

:class:`LinkContacts` gathers the events over a run: for each link its first time and its deepest depth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..robot.geometry import CollisionGeometry, collision_geometry, support_points

__all__ = ["LinkCheck", "LinkContacts", "phi_concave"]


def phi_concave(surface) -> bool:
    """True where φ is concave (a plane, a bowl, a pipe): the support-point test is exact there."""
    return surface.kind == "plane" or (surface.kind in ("sphere", "cylinder") and bool(surface.inside))


def _phi_many(surface, X: np.ndarray) -> np.ndarray:
    """φ at the points X (n, 3, m) (n samples of m points, coordinates along axis 1): (n, m).

    The concave shapes' φ (the same as Surface.phi), vectorised.
    """
    if surface.kind == "plane":
        nrm = np.asarray(surface.normal)
        return np.einsum("i,nim->nm", nrm, X) - float(nrm @ np.asarray(surface.point))
    W = X - np.asarray(surface.center)[None, :, None]
    if surface.kind == "cylinder":
        a = np.asarray(surface.axis)
        W = W - np.einsum("i,nim->nm", a, W)[:, None, :] * a[None, :, None]
    return surface.radius - np.sqrt(np.einsum("nim,nim->nm", W, W))


@dataclass
class _Joint:
    joint: int
    points: np.ndarray  # (m, 3) in the joint's frame
    radii: np.ndarray  # (m,)
    objects: np.ndarray  # the indices into LinkCheck.objects of its objects, in order
    starts: np.ndarray  # where each object's points start (np.maximum.reduceat)

    def __post_init__(self) -> None:
        self.points_t = np.ascontiguousarray(self.points.T)  # (3, m)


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
            per: dict[int, list] = {}
            for k, i in enumerate(self.objects):
                o = gm.geometryObjects[i]
                pts, radii = support_points(o.geometry)
                M = o.placement
                pts = pts @ np.asarray(M.rotation).T + np.asarray(M.translation)
                per.setdefault(int(o.parentJoint), []).append((pts, radii, np.full(len(pts), k)))
            self._joints = []
            for j, v in sorted(per.items()):
                sizes = [len(p) for p, _, _ in v]
                self._joints.append(_Joint(j, np.ascontiguousarray(np.concatenate([p for p, _, _ in v])),
                                           np.concatenate([r for _, r, _ in v]), np.array([w[0] for _, _, w in v]),
                                           np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.intp)))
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
            self._bounds = []
            for i in self.objects:
                o = gm.geometryObjects[i]
                o.geometry.computeLocalAABB()
                self._bounds.append((int(o.parentJoint), o.placement, np.asarray(o.geometry.aabb_center, float),
                                     float(o.geometry.aabb_radius), o.geometry))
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
            R, p = self._placements(Q, [J.joint for J in self._joints])
            for J in self._joints:
                m = len(J.points)
                step = max(1, block // max(m, 1))
                for a in range(0, N, step):
                    b = min(N, a + step)
                    X = np.matmul(R[J.joint][a:b], J.points_t) + p[J.joint][a:b, :, None]  # (n, 3, m)
                    d = J.radii[None, :] - _phi_many(self.surface, X)
                    out[a:b, J.objects] = np.maximum.reduceat(d, J.starts, axis=1)
            return out
        import coal

        pin = self._pin
        geom_s, T_s = self.collision
        phi = self.surface.phi
        R, p = self._placements(Q, sorted({b[0] for b in self._bounds}))
        for k, (j, placement, c_local, rho, geom) in enumerate(self._bounds):
            Mr, Mt = np.asarray(placement.rotation), np.asarray(placement.translation)
            C = np.einsum("nij,j->ni", R[j], Mr @ c_local + Mt) + p[j]  # the bounding spheres' centres
            for n in range(N):
                clearance = phi(C[n]) - rho  # the broad phase: no point of the object is nearer than this
                if clearance > 0.0:
                    out[n, k] = -clearance
                    continue
                oMg = pin.SE3(R[j][n], p[j][n]) * placement
                out[n, k] = -float(coal.distance(geom, oMg, geom_s, T_s, self._request, coal.DistanceResult()))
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
