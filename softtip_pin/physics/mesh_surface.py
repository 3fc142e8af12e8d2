r"""Surfaces from data: a triangle mesh or a height map, as the exact distance to the polyhedron (docs/model.md).

**The field.** φ(x) is the signed distance from x to the triangles, n = ∇φ and H = ∇²φ of that one
field, so the energy law's force stays a gradient (passive) and the rolling drift's ṅ = H v_O4 is right:

* coal (Pinocchio's collision library) finds the closest triangle to the point x: a point query
  (``coal.Sphere(0)`` against a ``coal.BVHModelOBBRSS`` of the triangles; never a penetrating sphere
  query, which stops at the first overlapping triangle: coal#357, fcl#491). Its triangle id
  (``b1``, the tree given first) is all this module takes from coal;
* the closest point c on that triangle and its Voronoi region (the face, one of the three edges, one
  of the three vertices) come from Ericson's barycentric test (*Real-Time Collision Detection* §5.1.5),
  written out scalar by scalar in the order ``kernel/include/softtip/mesh_surface.hpp`` uses, so the two
  backends give the same bits whenever coal names the same triangle (it is the same library);
* the sign from the region's pseudo-normal (Bærentzen & Aanæs 2005): the face normal, the sum of the
  two faces' normals at an edge, the angle-weighted normal at a vertex; φ = ±|x − c|, negative inside
  (below a height map): a tip centre that went through is seen as on every other shape (p > r);
* n = (x − c)/φ (continuous across convex edges: the closest point slides along the edge);
* H per region: 0 on a face's region (φ is affine there), (I − nnᵀ − eeᵀ)/φ in an edge's wedge
  (the distance to a line of direction e), (I − nnᵀ)/φ in a vertex's cone (the distance to a point).

**Concave edges.** Across a concave edge whose two faces turn by α the closest feature switches from
one face to the other on the bisecting plane and n jumps by α: the tip touches both faces at once.
Where both faces reach at least r·tan(α/2) from the edge (every edge of a tessellated smooth concave
surface whose radius exceeds r/2, and every large inside corner) the tip *does* touch both, so the tip
radius does not decide whether there is a jump; α does. The load therefore measures α at every
concave edge: above :data:`MAX_CONCAVE_TURN` (default 2°) the mesh is refused with the place
(one contact point cannot represent a groove or a corner); below it the jump is a tessellation error
of a smooth concave surface (like the sag of a convex one), and the count, the largest turn and its
place are recorded in :meth:`describe` (summary.json's ``surface``), never silently.

**Bounds** (stated before anything is built): at most :data:`MAX_TRIANGLES` triangles. Measured
(coal 3.0.3): the tree costs about 570 B and 8 µs of build a triangle, this module's arrays about
150 B; the kernel builds its own tree of the same triangles, so a mesh costs ≈ 1.3 kB a triangle
(0.65 GB at the limit of 5·10⁵, ≈ 5 s of build) and a 10⁶-triangle mesh (1.3 GB) or a 10⁴ × 10⁴ height
map (2·10⁸ triangles, ≈ 260 GB) is refused in one line with that estimate.

**A height map** ``z[i, j]`` at (x0 + i·dx, y0 + j·dy) is the triangle mesh of its surface, two
triangles a cell (split along the diagonal from (i, j) to (i+1, j+1)), an *open* surface whose up side
(+z) is outside: the tip stays above it; below it φ < 0. Beyond its footprint the closest feature is
its border (a rounded lip, a real distance): keep the path over the map. A plane is exact on any grid.
"""

from __future__ import annotations

import hashlib
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

import numpy as np

from ..exceptions import ParameterError, SofttipError
from . import surface as _surface_module
from .surface import Surface

__all__ = ["MeshSurface", "HeightMapSurface", "SurfaceFileError", "MAX_TRIANGLES", "MAX_CONCAVE_TURN",
           "MESH_FORMATS", "BYTES_PER_TRIANGLE", "closest_on_triangle", "load_heightmap_file"]

MAX_TRIANGLES = 500_000
"""Triangles a mesh or a height map may have (the module docstring's bound)."""
BYTES_PER_TRIANGLE = 1300
"""[B] Memory a triangle costs in both backends (trees and arrays, measured with coal 3.0.3)."""
MAX_CONCAVE_TURN = math.radians(2.0)
"""[rad] The largest normal jump accepted at a concave edge (module docstring)."""
MESH_FORMATS = (".stl", ".obj", ".ply", ".glb", ".gltf", ".off")
"""The mesh files :meth:`Surface.mesh` reads (through trimesh; their references checked first)."""
MAX_FILE_BYTES = 200 * 1024 * 1024

ALIGN_TOL = 1e-12
"""Within this (1 − cos, or a sine) a normal is a face's, or perpendicular to an edge (:meth:`MeshSurface._settle`)."""

# region codes (closest_on_triangle): the face, the edges AB, BC, CA, the vertices A, B, C
FACE, EDGE_AB, EDGE_BC, EDGE_CA, VERT_A, VERT_B, VERT_C = range(7)


class SurfaceFileError(SofttipError, ValueError):
    """A mesh or height-map file that cannot be used, with the file and the fault (one line)."""

    def __init__(self, path, fault: str) -> None:
        self.path = str(path)
        self.fault = fault
        super().__init__(f"surface file {self.path}: {fault}")


def _bound_check(n_tri: int, what: str) -> None:
    if n_tri > MAX_TRIANGLES:
        gb = n_tri * BYTES_PER_TRIANGLE / 1e9
        raise ParameterError(what, f"{n_tri} triangles",
                             f"at most {MAX_TRIANGLES} triangles (this one would take ≈ {gb:.3g} GB and "
                             f"≈ {n_tri * 8e-6:.3g} s of build in each backend); decimate or crop it")


def closest_on_triangle(p, a, b, c) -> tuple[float, float, float, int]:
    """The point of the triangle abc closest to p, and its region code (Ericson §5.1.5, written out).

    Returns ``(c0, c1, c2, region)``; the kernel's ``closest_on_triangle`` in the same order.
    """
    p0, p1, p2 = p
    a0, a1, a2 = a
    ab0, ab1, ab2 = b[0] - a0, b[1] - a1, b[2] - a2
    ac0, ac1, ac2 = c[0] - a0, c[1] - a1, c[2] - a2
    ap0, ap1, ap2 = p0 - a0, p1 - a1, p2 - a2
    d1 = ab0 * ap0 + ab1 * ap1 + ab2 * ap2
    d2 = ac0 * ap0 + ac1 * ap1 + ac2 * ap2
    if d1 <= 0.0 and d2 <= 0.0:
        return a0, a1, a2, VERT_A
    bp0, bp1, bp2 = p0 - b[0], p1 - b[1], p2 - b[2]
    d3 = ab0 * bp0 + ab1 * bp1 + ab2 * bp2
    d4 = ac0 * bp0 + ac1 * bp1 + ac2 * bp2
    if d3 >= 0.0 and d4 <= d3:
        return b[0], b[1], b[2], VERT_B
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)
        return a0 + v * ab0, a1 + v * ab1, a2 + v * ab2, EDGE_AB
    cp0, cp1, cp2 = p0 - c[0], p1 - c[1], p2 - c[2]
    d5 = ab0 * cp0 + ab1 * cp1 + ab2 * cp2
    d6 = ac0 * cp0 + ac1 * cp1 + ac2 * cp2
    if d6 >= 0.0 and d5 <= d6:
        return c[0], c[1], c[2], VERT_C
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        return a0 + w * ac0, a1 + w * ac1, a2 + w * ac2, EDGE_CA
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return b[0] + w * (c[0] - b[0]), b[1] + w * (c[1] - b[1]), b[2] + w * (c[2] - b[2]), EDGE_BC
    denom = 1.0 / (va + vb + vc)
    v = vb * denom
    w = vc * denom
    return (a0 + ab0 * v + ac0 * w, a1 + ab1 * v + ac1 * w, a2 + ab2 * v + ac2 * w, FACE)


def _rpy_matrix(rpy) -> np.ndarray:
    r, p, y = (float(x) for x in rpy)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def _content_hash(V: np.ndarray, F: np.ndarray) -> str:
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(V, "<f8").tobytes())
    h.update(np.ascontiguousarray(F, "<i8").tobytes())
    return h.hexdigest()[:16]


@dataclass(frozen=True, eq=False)
class MeshSurface(Surface):
    """A closed triangle mesh in the world frame, the tip outside it: see :meth:`Surface.mesh`.

    ``vertices`` (V×3, world, m) and ``faces`` (F×3, counter-clockwise seen from outside) are the
    triangles; ``source`` what was loaded (file, scale, pose: :meth:`describe`).
    """

    point: tuple[float, float, float] = field(default=(0.0, 0.0, 0.0), init=False)  # [m] derived
    vertices: np.ndarray = field(default=None, repr=False)
    faces: np.ndarray = field(default=None, repr=False)
    source: dict = field(default_factory=dict, repr=False)
    max_concave_turn: float = MAX_CONCAVE_TURN
    open_surface: ClassVar[bool] = False

    kind: ClassVar[str] = "mesh"
    curved: ClassVar[bool] = True
    radius: ClassVar[float] = math.inf  # no single radius: the plant's "flatter than the tip" check passes

    def __post_init__(self) -> None:
        V = np.ascontiguousarray(self.vertices, float)
        F = np.ascontiguousarray(self.faces, np.int64)
        if V.ndim != 2 or V.shape[1] != 3 or F.ndim != 2 or F.shape[1] != 3 or len(F) == 0:
            raise ParameterError("mesh", f"vertices {V.shape}, faces {F.shape}", "V×3 vertices and F×3 triangles")
        _bound_check(len(F), "mesh")
        if not np.all(np.isfinite(V)):
            raise ParameterError("mesh vertices", "non-finite numbers", "finite coordinates [m]")
        if F.min() < 0 or F.max() >= len(V):
            raise ParameterError("mesh faces", "an index outside the vertices", "indices into the vertices")
        e1, e2 = V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]
        cr = np.cross(e1, e2)
        area2 = np.linalg.norm(cr, axis=1)
        scale = float(np.ptp(V, axis=0).max()) or 1.0
        if np.any(area2 <= 1e-12 * scale * scale):
            k = int(np.argmin(area2))
            raise ParameterError("mesh", f"a degenerate triangle (#{k} at {V[F[k]].mean(axis=0).round(6).tolist()})",
                                 "triangles of non-zero area (clean the mesh: merge vertices, drop slivers)")
        fn = cr / area2[:, None]
        object.__setattr__(self, "vertices", V)
        object.__setattr__(self, "faces", F)
        object.__setattr__(self, "source", dict(self.source))
        object.__setattr__(self, "_face_normals", fn)
        self._topology(V, F, fn)
        V.setflags(write=False)
        F.setflags(write=False)
        self._reference()
        super().__post_init__()
        import coal

        bvh = coal.BVHModelOBBRSS()
        bvh.beginModel(len(F), len(V))
        bvh.addVertices(V)
        bvh.addTriangles(F)
        bvh.endModel()
        object.__setattr__(self, "_bvh", bvh)
        object.__setattr__(self, "_coal", coal)
        object.__setattr__(self, "_req", coal.DistanceRequest())
        object.__setattr__(self, "_I", coal.Transform3s())

    # --- built once ----------------------------------------------------------------------------
    def _topology(self, V: np.ndarray, F: np.ndarray, fn: np.ndarray) -> None:
        """Edges, their pseudo-normals and concavity; the vertices' angle-weighted normals."""
        nF = len(F)
        # the three directed edges of every face: AB, BC, CA (the region codes' order)
        a, b = F[:, [0, 1, 2]].reshape(-1), F[:, [1, 2, 0]].reshape(-1)
        face_of = np.repeat(np.arange(nF), 3)
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        key = lo * len(V) + hi
        order = np.argsort(key, kind="stable")
        ks = key[order]
        starts = np.flatnonzero(np.r_[True, ks[1:] != ks[:-1]])
        counts = np.diff(np.r_[starts, len(ks)])
        if np.any(counts > 2):
            k = order[starts[np.argmax(counts > 2)]]
            place = V[[a[k], b[k]]].mean(axis=0)
            raise ParameterError("mesh", f"a non-manifold edge (shared by more than two triangles) at "
                                 f"{place.round(6).tolist()}", "a manifold triangle mesh")
        boundary = order[starts[counts == 1]]
        if len(boundary) and not self.open_surface:
            place = V[[a[boundary[0]], b[boundary[0]]]].mean(axis=0)
            raise ParameterError("mesh", f"not closed ({len(boundary)} boundary edges, one at "
                                 f"{place.round(6).tolist()})", "a closed (watertight) mesh, the tip outside it; "
                                 "an open sheet as a height map")
        pairs = starts[counts == 2]
        i1, i2 = order[pairs], order[pairs + 1]
        if np.any(a[i1] == a[i2]):
            k = i1[np.argmax(a[i1] == a[i2])]
            place = V[[a[k], b[k]]].mean(axis=0)
            raise ParameterError("mesh", f"inconsistent winding at the edge at {place.round(6).tolist()}",
                                 "triangles wound consistently (trimesh's fix_normals)")
        f1, f2 = face_of[i1], face_of[i2]
        # the edge pseudo-normal: the sum of the two faces' normals (one face's on a border)
        epn = np.repeat(fn, 3, axis=0).copy()
        s = fn[f1] + fn[f2]
        epn[i1] = s
        epn[i2] = s
        # concavity: the far vertex of face 2 above face 1's plane; the turn is the angle between the normals
        opp2 = F.reshape(-1)[(np.arange(3 * nF) + 2) % 3 + 3 * face_of][i2]
        above = np.einsum("ij,ij->i", fn[f1], V[opp2] - V[a[i1]])
        cosang = np.clip(np.einsum("ij,ij->i", fn[f1], fn[f2]), -1.0, 1.0)
        turn = np.arccos(cosang)
        concave = (above > 1e-12 * max(1.0, float(np.ptp(V, axis=0).max()))) & (turn > 1e-9)
        info = {"concave_edges": int(concave.sum()), "max_concave_turn_deg": 0.0, "worst_concave_at": None}
        if concave.any():
            k = int(np.argmax(np.where(concave, turn, -1.0)))
            place = V[[a[i1[k]], b[i1[k]]]].mean(axis=0)
            info["max_concave_turn_deg"] = math.degrees(float(turn[k]))
            info["worst_concave_at"] = [float(x) for x in place]
            if turn[k] > self.max_concave_turn:
                raise ParameterError("mesh", f"a concave edge at {place.round(6).tolist()} turning the normal by "
                                     f"{math.degrees(float(turn[k])):.3g}°",
                                     f"concave edges turning by at most {math.degrees(self.max_concave_turn):.3g}° "
                                     "(there the tip touches both faces at once, which one contact point cannot "
                                     "represent): refine or round the groove, or raise max_concave_turn")
        # the angle-weighted vertex normals
        vpn = np.zeros_like(V)
        for k in range(3):
            p0, p1, p2 = V[F[:, k]], V[F[:, (k + 1) % 3]], V[F[:, (k + 2) % 3]]
            u, w = p1 - p0, p2 - p0
            ang = np.arccos(np.clip(np.einsum("ij,ij->i", u, w) / (np.linalg.norm(u, axis=1) *
                                                                   np.linalg.norm(w, axis=1)), -1.0, 1.0))
            np.add.at(vpn, F[:, k], ang[:, None] * fn)
        nb = np.full(3 * nF, -1, np.int64)  # the face across each edge (-1 on a border)
        nb[i1] = f2
        nb[i2] = f1
        object.__setattr__(self, "_edge_neighbors", np.ascontiguousarray(nb.reshape(nF, 3)))
        object.__setattr__(self, "_edge_normals", np.ascontiguousarray(epn.reshape(nF, 3, 3)))
        object.__setattr__(self, "_vertex_normals", vpn)
        object.__setattr__(self, "_concave", info)

    def _reference(self) -> None:
        """The reference tangent plane: where a vertical line through the bounding box's centre meets the top."""
        V = self.vertices
        lo, hi = V.min(axis=0), V.max(axis=0)
        top = np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, hi[2]])
        k = int(np.argmin(np.linalg.norm(V[:, :2] - top[:2], axis=1) - 1e-9 * V[:, 2]))
        object.__setattr__(self, "point", tuple(float(x) for x in V[k]))
        vn = self._vertex_normals[k]
        object.__setattr__(self, "normal", tuple(float(x) for x in vn / np.linalg.norm(vn)))

    # --- the interface the plant reads -----------------------------------------------------------
    def closest_triangle(self, x) -> int:
        """The id of a triangle closest to x (coal's point query; ``b1`` with the tree given first)."""
        coal = self._coal
        res = coal.DistanceResult()  # a fresh result: a reused one keeps min(old, new)
        coal.distance(self._bvh, self._I, _point(), coal.Transform3s(np.eye(3), np.asarray(x, float)), self._req, res)
        return int(res.b1)

    def feature(self, x) -> tuple[float, tuple, int, int]:
        """``(φ, c, triangle, region)``: the signed distance, the closest point, its triangle and region code."""
        tri = self.closest_triangle(x)
        return self._feature_on(x, tri)

    def _feature_on(self, x, tri: int):
        V, F = self.vertices, self.faces
        ia, ib, ic = int(F[tri, 0]), int(F[tri, 1]), int(F[tri, 2])
        x0, x1, x2 = float(x[0]), float(x[1]), float(x[2])
        c0, c1, c2, region = closest_on_triangle((x0, x1, x2), V[ia], V[ib], V[ic])
        w0, w1, w2 = x0 - c0, x1 - c1, x2 - c2
        d = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
        if region == FACE:
            pn = self._face_normals[tri]
        elif region <= EDGE_CA:
            pn = self._edge_normals[tri, region - EDGE_AB]
        else:
            pn = self._vertex_normals[(ia, ib, ic)[region - VERT_A]]
        s = w0 * pn[0] + w1 * pn[1] + w2 * pn[2]
        return (-d if s < 0.0 else d), (c0, c1, c2), tri, region

    def phi(self, x) -> float:
        """Signed distance [m] from the triangles (negative inside the mesh, below a height map)."""
        return self.feature(x)[0]

    def local(self, x) -> tuple[float, np.ndarray, np.ndarray]:
        """``(φ, n, H)`` at x (module docstring; the kernel's ``mesh_local``)."""
        phi, c, tri, region = self.feature(x)
        return self._local_from(x, phi, c, tri, region)

    def _local_from(self, x, phi, c, tri, region):
        H = np.zeros((3, 3))
        if phi == 0.0:  # on the surface: the face's normal, no curvature
            return phi, np.array(self._face_normals[tri]), H
        n0, n1, n2 = (float(x[0]) - c[0]) / phi, (float(x[1]) - c[1]) / phi, (float(x[2]) - c[2]) / phi
        n = (n0, n1, n2)
        if region == FACE:
            return phi, np.array(n), H
        region = self._settle(n, tri, region)
        if region == FACE:
            return phi, np.array(n), H
        inv = 1.0 / phi
        e = None
        if region <= EDGE_CA:
            F, V = self.faces, self.vertices
            k = region - EDGE_AB
            pa, pb = V[int(F[tri, k])], V[int(F[tri, (k + 1) % 3])]
            g0, g1, g2 = pb[0] - pa[0], pb[1] - pa[1], pb[2] - pa[2]
            gg = math.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
            e = (g0 / gg, g1 / gg, g2 / gg)
        return phi, np.array(n), _surface_module.projector_hessian(n, e, inv)

    def _settle(self, n, tri: int, region: int) -> int:
        """The region on its boundary, where Ericson's test names an edge or a vertex of a flat patch.

        A point straight above an edge between two coplanar faces (a height map's grid line, which a planar
        arm may follow for ever) or above a vertex of its own face's plane is in that face's region
        (H = 0): n within :data:`ALIGN_TOL` of a face normal (its own, or the neighbour's across the edge)
        means the face. A vertex whose n is perpendicular (within the same tolerance) to one of the
        triangle's two edges at it is on that edge's wedge. (The kernel's ``mesh_settle``.)
        """
        n0, n1, n2 = n
        f = self._face_normals[tri]
        if n0 * f[0] + n1 * f[1] + n2 * f[2] >= 1.0 - ALIGN_TOL:
            return FACE
        if region <= EDGE_CA:
            j = int(self._edge_neighbors[tri, region - EDGE_AB])
            if j >= 0:
                g = self._face_normals[j]
                if n0 * g[0] + n1 * g[1] + n2 * g[2] >= 1.0 - ALIGN_TOL:
                    return FACE
            return region
        F, V = self.faces, self.vertices
        k = region - VERT_A  # the vertex; its edges are k (to k+1) and k+2 (from k+2 to k)
        for edge in (k, (k + 2) % 3):
            pa, pb = V[int(F[tri, edge])], V[int(F[tri, (edge + 1) % 3])]
            g0, g1, g2 = pb[0] - pa[0], pb[1] - pa[1], pb[2] - pa[2]
            gg = math.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
            if abs(n0 * g0 + n1 * g1 + n2 * g2) <= ALIGN_TOL * gg:
                return EDGE_AB + edge
        return region

    def describe(self) -> dict:
        """The kind, what was loaded (file, triangle count, bounds, content hash) and the concave edges."""
        out = super().describe()
        lo, hi = self.vertices.min(axis=0), self.vertices.max(axis=0)
        out.update(self.source)
        out.update(triangles=int(len(self.faces)), vertices_count=int(len(self.vertices)),
                   bounds=[[float(v) for v in lo], [float(v) for v in hi]],
                   content_hash=self.content_hash,
                   max_concave_turn=float(self.max_concave_turn), **self._concave)
        return out

    @property
    def content_hash(self) -> str:
        """A hash of the world-frame triangles (16 hex digits: the kernel's cache key, summary.json's)."""
        h = self.__dict__.get("_hash")
        if h is None:
            h = _content_hash(self.vertices, self.faces)
            object.__setattr__(self, "_hash", h)
        return h

    def kernel_arrays(self) -> tuple:
        """What the kernel builds its twin from: (V, F, face normals, edge normals, vertex normals, neighbours)."""
        c = np.ascontiguousarray
        return (c(self.vertices, float), c(self.faces, np.int64), c(self._face_normals, float),
                c(self._edge_normals, float), c(self._vertex_normals, float), c(self._edge_neighbors, np.int64))

    def __reduce__(self):
        """Pickled as its triangles (coal's tree is rebuilt on the other side: worker processes)."""
        return (_rebuild, (type(self), np.array(self.vertices), np.array(self.faces), dict(self.source),
                           float(self.max_concave_turn), tuple(self.bend_axis)))

    # --- for others: the geometry ------------------------------------------------------------
    def coal_geometry(self):
        """The surface's coal collision object (a ``coal.BVHModelOBBRSS`` in the world frame, identity pose).

        Shared, not copied: do not modify it. ``coal.CollisionObject(surface.coal_geometry(), coal.Transform3s())``
        or a ``pinocchio.GeometryObject`` with an identity placement puts it in a scene.
        """
        return self._bvh

    def trimesh(self):
        """The triangles as a ``trimesh.Trimesh`` in the world frame (a copy; for drawing or other queries)."""
        import trimesh

        return trimesh.Trimesh(vertices=np.array(self.vertices), faces=np.array(self.faces), process=False)


_POINT = None


def _rebuild(cls, V, F, source, turn, bend):
    return cls(vertices=V, faces=F, source=source, max_concave_turn=turn, bend_axis=bend)


def _point():
    global _POINT
    if _POINT is None:
        import coal

        _POINT = coal.Sphere(0.0)
    return _POINT


@dataclass(frozen=True, eq=False)
class HeightMapSurface(MeshSurface):
    """A height map as an open triangle mesh, +z up and outside: see :meth:`Surface.heightmap`."""

    open_surface: ClassVar[bool] = True
    kind: ClassVar[str] = "heightmap"


def heightmap_mesh(z, spacing, origin) -> tuple[np.ndarray, np.ndarray]:
    """The vertices and triangles of the height map ``z[i, j]`` at (x0 + i·dx, y0 + j·dy, z0 + z[i, j])."""
    Z = np.asarray(z, float)
    if Z.ndim != 2 or Z.shape[0] < 2 or Z.shape[1] < 2:
        raise ParameterError("height map", f"shape {Z.shape}", "a 2-D array of at least 2 × 2 heights")
    ni, nj = Z.shape
    _bound_check(2 * (ni - 1) * (nj - 1), "height map")
    if not np.all(np.isfinite(Z)):
        raise ParameterError("height map", "non-finite heights", "finite heights [m]")
    dx, dy = (float(s) for s in spacing)
    for name, s in (("dx", dx), ("dy", dy)):
        if not (math.isfinite(s) and 0.0 < s <= 100.0):
            raise ParameterError(f"height map spacing {name}", s, "0 < spacing ≤ 100 [m]")
    o = np.asarray(origin, float)
    if o.shape != (3,) or not np.all(np.isfinite(o)):
        raise ParameterError("height map origin", origin, "a finite (x0, y0, z0) [m]")
    ii, jj = np.meshgrid(np.arange(ni), np.arange(nj), indexing="ij")
    V = np.column_stack([o[0] + ii.ravel() * dx, o[1] + jj.ravel() * dy, o[2] + Z.ravel()])
    idx = np.arange(ni * nj).reshape(ni, nj)
    v00, v10, v01, v11 = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel()
    # counter-clockwise seen from +z: (i,j) → (i+1,j) → (i+1,j+1) and (i,j) → (i+1,j+1) → (i,j+1)
    F = np.concatenate([np.column_stack([v00, v10, v11]), np.column_stack([v00, v11, v01])])
    return V, F


def _check_file(path: Path) -> Path:
    """The checks of a robot's meshes (softtip_pin/robot/mesh_paths.py): a regular file, its size, its references."""
    from ..exceptions import URDFError
    from ..robot.mesh_paths import check_mesh_file

    if not path.exists():
        raise SurfaceFileError(path, "no such file; give the path of an existing mesh (.stl, .obj, .ply, .glb, "
                               ".gltf, .off)")
    real = path.resolve()
    if not real.is_file():
        raise SurfaceFileError(path, "not a regular file")
    if real.suffix.lower() not in MESH_FORMATS:
        raise SurfaceFileError(path, f"a {real.suffix or 'suffix-less'} file; a mesh is one of "
                               f"{', '.join(MESH_FORMATS)}")
    size = os.stat(real).st_size
    if size > MAX_FILE_BYTES:
        raise SurfaceFileError(path, f"{size} bytes, over the {MAX_FILE_BYTES}-byte limit for a mesh")
    if size == 0:
        raise SurfaceFileError(path, "an empty file")
    try:
        check_mesh_file(str(path), real, (real.parent,))
    except URDFError as e:
        raise SurfaceFileError(path, e.fault) from None
    return real


def load_mesh_arrays(path_or_trimesh) -> tuple[np.ndarray, np.ndarray, dict]:
    """``(vertices, faces, source)`` of a mesh file (checked first) or a ``trimesh.Trimesh``."""
    import trimesh

    if isinstance(path_or_trimesh, trimesh.Trimesh):
        m = path_or_trimesh
        return np.asarray(m.vertices, float), np.asarray(m.faces, np.int64), {"file": None}
    path = Path(os.fspath(path_or_trimesh))
    real = _check_file(path)
    try:
        m = trimesh.load(str(real), force="mesh", process=True)
    except Exception as e:  # noqa: BLE001 - a damaged file in any format: one line
        raise SurfaceFileError(path, f"not a readable mesh ({type(e).__name__}: {str(e)[:120]})") from None
    if not isinstance(m, trimesh.Trimesh) or len(m.faces) == 0:
        raise SurfaceFileError(path, "no triangles in it")
    _bound_check(len(m.faces), "mesh")
    V, F = np.asarray(m.vertices, float), np.asarray(m.faces, np.int64)
    if not np.all(np.isfinite(V)):
        raise SurfaceFileError(path, "non-finite vertex coordinates")
    if m.is_watertight and m.volume < 0:  # wound inside out: outward normals
        F = F[:, ::-1].copy()
    return V, F, {"file": str(real)}


def make_mesh(path_or_trimesh, position=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0), scale: float = 1.0,
              max_concave_turn: float = MAX_CONCAVE_TURN, bend_axis=(0.0, 1.0, 0.0)) -> MeshSurface:
    """:meth:`Surface.mesh` (the vertices scaled, rotated by roll-pitch-yaw, then moved to ``position``)."""
    pos = np.asarray(position, float)
    rp = np.asarray(rpy, float)
    if pos.shape != (3,) or not np.all(np.isfinite(pos)):
        raise ParameterError("surface position", position, "a finite (x, y, z) [m]")
    if rp.shape != (3,) or not np.all(np.isfinite(rp)):
        raise ParameterError("surface rpy", rpy, "finite (roll, pitch, yaw) [rad]")
    s = float(scale)
    if not (math.isfinite(s) and 0.0 < s <= 1e3):
        raise ParameterError("surface scale", scale, "0 < scale ≤ 1000")
    V, F, src = load_mesh_arrays(path_or_trimesh)
    Vw = (V * s) @ _rpy_matrix(rp).T + pos
    src.update(position=[float(x) for x in pos], rpy=[float(x) for x in rp], scale=s)
    return MeshSurface(vertices=Vw, faces=F, source=src, max_concave_turn=float(max_concave_turn),
                       bend_axis=tuple(bend_axis))


def load_heightmap_file(path, z_scale: float | None = None) -> np.ndarray:
    """The heights of a ``.npy`` file (metres) or a 16-bit PNG (counts × ``z_scale`` metres a count)."""
    p = Path(os.fspath(path))
    if not p.exists():
        raise SurfaceFileError(p, "no such file; give a .npy of heights [m] or a 16-bit .png")
    real = p.resolve()
    if not real.is_file():
        raise SurfaceFileError(p, "not a regular file")
    size = os.stat(real).st_size
    if size > MAX_FILE_BYTES:
        raise SurfaceFileError(p, f"{size} bytes, over the {MAX_FILE_BYTES}-byte limit")
    ext = real.suffix.lower()
    if ext == ".npy":
        try:
            with open(real, "rb") as fh:
                fmt = np.lib.format
                version = fmt.read_magic(fh)
                read = fmt.read_array_header_1_0 if version == (1, 0) else fmt.read_array_header_2_0
                shape, _, dtype = read(fh)
            if len(shape) != 2 or dtype.kind not in "fiu":
                raise SurfaceFileError(p, f"a {dtype} array of shape {shape}; a 2-D array of heights [m]")
            _bound_check(2 * max(shape[0] - 1, 0) * max(shape[1] - 1, 0), "height map")
            z = np.load(real, allow_pickle=False)
        except SurfaceFileError:
            raise
        except ParameterError:
            raise
        except Exception as e:  # noqa: BLE001 - a damaged file: one line
            raise SurfaceFileError(p, f"not a readable .npy ({type(e).__name__})") from None
        return np.asarray(z, float)
    if ext == ".png":
        if z_scale is None or not (math.isfinite(float(z_scale)) and float(z_scale) > 0.0):
            raise SurfaceFileError(p, "a PNG height map needs --surface-z-scale (metres a count, > 0)")
        try:
            from PIL import Image
        except ImportError:
            raise SurfaceFileError(p, "reading a PNG needs pillow (pip install pillow), or give a .npy") from None
        try:
            with Image.open(real) as im:
                w, h = im.size
                _bound_check(2 * max(w - 1, 0) * max(h - 1, 0), "height map")
                if im.mode not in ("I;16", "I;16B", "I;16L", "I", "L"):
                    raise SurfaceFileError(p, f"a {im.mode} image; a grey (16-bit) PNG")
                a = np.asarray(im, dtype=np.float64)
        except (SurfaceFileError, ParameterError):
            raise
        except Exception as e:  # noqa: BLE001
            raise SurfaceFileError(p, f"not a readable PNG ({type(e).__name__})") from None
        # rows are y, columns x in an image: z[i, j] with i along x
        return a.T * float(z_scale)
    raise SurfaceFileError(p, "a height map is a .npy (metres) or a 16-bit .png")


def make_heightmap(z, spacing=(1e-3, 1e-3), origin=(0.0, 0.0, 0.0), *, source: dict | None = None,
                   max_concave_turn: float = MAX_CONCAVE_TURN, bend_axis=(0.0, 1.0, 0.0)) -> HeightMapSurface:
    """:meth:`Surface.heightmap`: ``z[i, j]`` [m] at (x0 + i·dx, y0 + j·dy), the tip above."""
    V, F = heightmap_mesh(z, spacing, origin)
    src = dict(source or {"file": None})
    Z = np.asarray(z, float)
    src.update(grid=[int(Z.shape[0]), int(Z.shape[1])], spacing=[float(s) for s in spacing],
               origin=[float(x) for x in origin])
    return HeightMapSurface(vertices=V, faces=F, source=src, max_concave_turn=float(max_concave_turn),
                            bend_axis=tuple(bend_axis))


def from_mesh_description(d: dict) -> MeshSurface:
    """The mesh or height map :meth:`MeshSurface.describe` wrote, loaded again from its file (hash checked)."""
    kind, path = d.get("kind"), d.get("file")
    if not path:
        raise ParameterError(f"{kind} surface", "built in memory",
                             "a surface loaded from a file, to be rebuilt from its description")
    bend = tuple(d.get("bend_axis", (0.0, 1.0, 0.0)))
    turn = float(d.get("max_concave_turn", MAX_CONCAVE_TURN))
    if turn == MAX_CONCAVE_TURN and bend == (0.0, 1.0, 0.0):  # the defaults: the scenario's cache serves it
        s = cached_surface(kind, path, tuple(d.get("position", d.get("origin", (0.0, 0.0, 0.0)))),
                           tuple(d.get("rpy", (0.0, 0.0, 0.0))), float(d.get("scale", 1.0)),
                           tuple(d["spacing"]) if kind == "heightmap" else None, d.get("z_scale"))
    elif kind == "mesh":
        s = make_mesh(path, d.get("position", (0, 0, 0)), d.get("rpy", (0, 0, 0)), d.get("scale", 1.0),
                      max_concave_turn=turn, bend_axis=bend)
    else:
        z = load_heightmap_file(path, d.get("z_scale"))
        s = make_heightmap(z, d["spacing"], d["origin"], source={"file": path, "z_scale": d.get("z_scale")},
                           max_concave_turn=turn, bend_axis=bend)
    want = d.get("content_hash")
    if want and s.describe()["content_hash"] != want:
        raise SurfaceFileError(path, f"changed since the rollout (content hash {want} expected)")
    return s


_CACHE: dict = {}


def cached_surface(kind: str, path, position, rpy, scale, spacing, z_scale) -> MeshSurface:
    """A scenario's mesh or height map, built once per file state and pose (the tree takes seconds to build)."""
    p = Path(os.fspath(path))
    try:
        st = os.stat(p)
        stamp = (str(p.resolve()), st.st_size, st.st_mtime_ns)
    except OSError:
        stamp = (str(p), None, None)
    key = (kind, stamp, position, rpy, scale, spacing, z_scale)
    hit = _CACHE.get(key)
    if hit is not None:
        return hit
    if kind == "mesh":
        s = make_mesh(p, position, rpy, scale)
    else:
        z = load_heightmap_file(p, z_scale)
        s = make_heightmap(z, spacing, position, source={"file": str(p.resolve()), "z_scale": z_scale})
    if len(_CACHE) >= 4:
        _CACHE.pop(next(iter(_CACHE)))
    _CACHE[key] = s
    return s


_surface_module._FROM_DATA.update(mesh=make_mesh, heightmap=make_heightmap, description=from_mesh_description)
