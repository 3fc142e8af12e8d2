"""Robot meshes for Meshcat as compact binary triangle buffers, decimated to a budget.

What made UR5's rollout.html 18.9 MB: its visual meshes are Collada (.dae) text files (6.4 MB),
which Pinocchio's MeshcatVisualizer embeds verbatim (base64: 8.9 MB), and it embedded them twice,
once more as the collision model (the viewer was given the visual model for both). The
animation itself (151 frames of transforms and arrow scales) is 0.2 MB, the viewer script 0.8 MB.

Here every mesh file is read with trimesh, its duplicate vertices merged, and sent as a
``TriangularMeshGeometry`` (float32 vertices, uint32 faces: 12 bytes each); a robot whose
meshes together exceed :data:`FACE_BUDGET` triangles is decimated by vertex clustering (a grid
whose cell grows until the budget holds). Only geometry travels: no texture file is read or
embedded. The colour is the URDF's material when it sets one, else the mesh's own main colour.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["FACE_BUDGET", "load_mesh_arrays", "cluster_decimate", "CompactMeshcatVisualizer"]

FACE_BUDGET = 120_000
"""Triangles for the whole robot (about 1.4 MB of face and 0.7 MB of vertex data, base64 ×4/3)."""


def load_mesh_arrays(path: str | Path) -> tuple[np.ndarray, np.ndarray, int | None]:
    """Vertices (V, 3) [file units], faces (F, 3) and the main colour (0xRRGGBB or None) of a mesh file."""
    from softtip_pin._interrupts import raise_pending

    try:
        import trimesh

        mesh = trimesh.load(str(path), force="mesh", process=True)
    finally:  # trimesh catches BaseException (imports, materials): a signal it swallowed is raised here
        raise_pending()
    v = np.asarray(mesh.vertices, float)
    f = np.asarray(mesh.faces, np.int64)
    color = None
    try:
        rgba = mesh.visual.material.main_color if mesh.visual.kind == "texture" else mesh.visual.main_color
        color = int(rgba[0]) << 16 | int(rgba[1]) << 8 | int(rgba[2])
    except (AttributeError, TypeError, IndexError):
        pass
    return v, f, color


def cluster_decimate(v: np.ndarray, f: np.ndarray, max_faces: int) -> tuple[np.ndarray, np.ndarray]:
    """Vertex clustering: merge the vertices in each cell of a grid, drop collapsed faces.

    The cell starts at 1/200 of the mesh's size and grows by 1.5 until at most ``max_faces`` remain.
    """
    if len(f) <= max_faces:
        return v, f
    lo, hi = v.min(axis=0), v.max(axis=0)
    cell = float(np.max(hi - lo)) / 200.0 or 1e-3
    for _ in range(30):
        key = np.floor((v - lo) / cell).astype(np.int64)
        _, inverse = np.unique(key, axis=0, return_inverse=True)
        inverse = inverse.reshape(-1)
        g = inverse[f]
        keep = (g[:, 0] != g[:, 1]) & (g[:, 1] != g[:, 2]) & (g[:, 0] != g[:, 2])
        g = np.unique(np.sort(g[keep], axis=1), axis=0) if keep.any() else g[:0]
        if len(g) <= max_faces:
            counts = np.bincount(inverse, minlength=inverse.max() + 1)[:, None]
            verts = np.zeros((inverse.max() + 1, 3))
            np.add.at(verts, inverse, v)
            # keep the orientation of the original faces: re-take them unsorted
            g_full = inverse[f][keep]
            _, first = np.unique(np.sort(g_full, axis=1), axis=0, return_index=True)
            return verts / np.maximum(counts, 1), g_full[first]
        cell *= 1.5
    return v, f


def _make_class():
    import meshcat.geometry as mg
    from pinocchio.visualize import MeshcatVisualizer

    class _Compact(MeshcatVisualizer):
        """Pinocchio's MeshcatVisualizer with meshes sent as decimated binary triangle buffers."""

        face_share: dict[str, int] = {}

        def loadViewerGeometryObject(self, geometry_object, geometry_type, color=None):  # noqa: N802 - Pinocchio's name
            path = getattr(geometry_object, "meshPath", "")
            if not path or not Path(path).is_file():
                return super().loadViewerGeometryObject(geometry_object, geometry_type, color)
            try:
                v, f, own = load_mesh_arrays(path)  # meshScale: Pinocchio scales the placement
            except Exception:  # noqa: BLE001 - an unreadable mesh is skipped, like Pinocchio does
                return super().loadViewerGeometryObject(geometry_object, geometry_type, color)
            v, f = cluster_decimate(v, f, self.face_share.get(geometry_object.name, FACE_BUDGET))
            obj = mg.TriangularMeshGeometry(v.astype(np.float32), f.astype(np.uint32))
            rgba = np.asarray(geometry_object.meshColor if color is None else color, float)
            hex_color = int(rgba[0] * 255) << 16 | int(rgba[1] * 255) << 8 | int(rgba[2] * 255)
            if own is not None and not geometry_object.overrideMaterial and color is None:
                hex_color = own
            material = mg.MeshPhongMaterial(color=hex_color)
            if float(rgba[3]) < 1.0:
                material.transparent, material.opacity = True, float(rgba[3])
            self.viewer[self.getViewerNodeName(geometry_object, geometry_type)].set_object(obj, material)

    return _Compact


def CompactMeshcatVisualizer(model, visual_model):  # noqa: N802 - a class factory
    """A MeshcatVisualizer that draws ``visual_model`` only, with budgeted binary meshes."""
    cls = _make_class()
    faces = {}
    for g in visual_model.geometryObjects:
        path = getattr(g, "meshPath", "")
        if path and Path(path).is_file():
            try:
                faces[g.name] = len(load_mesh_arrays(path)[1])
            except Exception:  # noqa: BLE001
                continue
    total = sum(faces.values())
    share = {k: max(200, int(FACE_BUDGET * n / total)) for k, n in faces.items()} if total > FACE_BUDGET else {}
    viz = cls(model, None, visual_model)
    viz.face_share = share
    return viz
