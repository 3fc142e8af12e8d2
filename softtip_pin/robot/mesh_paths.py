"""Which files the viewer may read: meshes and their textures, inside the robot's own folders only.

Pinocchio's Meshcat code reads every visual mesh of a URDF and, for a Collada (``.dae``)
mesh, every texture its ``<library_images>`` names, and embeds them as base64 in the page.
A URDF that names ``file://…``, a relative path or a ``package://`` URI that lands outside
the robot's folders, or a ``.dae`` whose ``<init_from>`` is ``/etc/passwd``, would carry that
file into ``rollout.html``. So the viewer resolves every such path here first:

* the roots are the URDF's folder and the package folders given to :func:`~softtip_pin.load_arm`
  (``ROS_PACKAGE_PATH`` is never consulted);
* ``package://pkg/rest`` is looked up as ``<dir>/pkg/rest`` in each package folder,
  ``file://rest`` and ``rest`` relative to the URDF's folder;
* the path is resolved (symbolic links followed) and must stay inside one of the roots,
  name a regular file (not /proc, a FIFO or a device) and be at most :data:`MAX_MESH_BYTES`;
* a Collada texture goes through the same normalisation (``file://`` stripped, relative to
  the ``.dae``'s folder, as Pinocchio reads it) and the same check; one that resolves outside
  is refused, naming the mesh and the texture.

:func:`viewer_urdf_text` returns the URDF with every visual mesh replaced by its checked
absolute path and the collision geometry removed, so Pinocchio opens exactly the files checked
here, and relative meshes (which the validator allows) are found wherever the command runs.
"""

from __future__ import annotations

import os
import re
import stat
from pathlib import Path
from urllib.parse import unquote

from .._io import _pseudo_devices, read_regular_file
from ..exceptions import URDFError

__all__ = ["MAX_MESH_BYTES", "mesh_roots", "resolve_mesh", "check_collada_textures", "viewer_urdf_text"]

MAX_MESH_BYTES = 200 * 1024 * 1024
"""Largest mesh or texture file the viewer reads [bytes]."""

_DTD = re.compile(rb"<!\s*(DOCTYPE|ENTITY)", re.IGNORECASE)


def mesh_roots(urdf_path: str | Path, package_dirs=()) -> tuple[Path, ...]:
    """The folders the viewer may read from: the URDF's folder, then each package folder."""
    roots = [Path(urdf_path).resolve().parent]
    roots += [Path(d).resolve() for d in package_dirs if str(d)]
    return tuple(dict.fromkeys(roots))


def _inside(path: Path, roots: tuple[Path, ...]) -> bool:
    return any(path == r or r in path.parents for r in roots)


def _checked_file(where: str, shown: str, candidate: Path, roots: tuple[Path, ...], what: str) -> Path:
    try:
        resolved = candidate.resolve(strict=True)
    except (OSError, RuntimeError):
        raise URDFError(where, f"{what} '{shown}' not found (looked for {candidate}).") from None
    if not _inside(resolved, roots):
        raise URDFError(
            where, f"{what} '{shown}' resolves to {resolved}, outside the robot's folder and its package folders "
            f"({', '.join(map(str, roots))}); refused, so no other file can end up in the viewer's page."
        )
    _check_regular(where, shown, resolved, what)  # not /proc, a FIFO or a device; not too large
    return resolved


def _check_regular(where: str, shown: str, path: Path, what: str) -> None:
    st = os.stat(path)
    if not stat.S_ISREG(st.st_mode) or st.st_dev in _pseudo_devices():
        raise URDFError(where, f"{what} '{shown}' is not a regular file; refused.")
    if st.st_size > MAX_MESH_BYTES:
        raise URDFError(where, f"{what} '{shown}' is {st.st_size} bytes, over the {MAX_MESH_BYTES}-byte limit.")


def _strip_file_scheme(name: str) -> str:
    if name.lower().startswith("file://"):
        return unquote(name[len("file://"):])
    return name


def resolve_mesh(filename: str, urdf_path: str | Path, package_dirs=()) -> Path:
    """The checked absolute path of a URDF ``<mesh filename=…>``; raise :class:`URDFError` otherwise."""
    where = str(urdf_path)
    roots = mesh_roots(urdf_path, package_dirs)
    name = filename.strip()
    if name.startswith("package://"):
        rest = name[len("package://"):]
        tried = []
        for d in roots[1:]:
            candidate = d / rest
            tried.append(str(candidate))
            if candidate.exists():
                return _checked_file(where, name, candidate, roots, "mesh")
        raise URDFError(where, f"mesh '{name}' not found in the package folders ({', '.join(tried) or 'none given'}).")
    if "://" in name and not name.lower().startswith("file://"):
        raise URDFError(where, f"mesh '{name}': only package://, file:// and relative paths are read.")
    rel = _strip_file_scheme(name)
    candidate = Path(rel)
    if not candidate.is_absolute():
        candidate = roots[0] / candidate
    return _checked_file(where, name, candidate, roots, "mesh")


def _locked_parser():
    from lxml import etree

    return etree.XMLParser(resolve_entities=False, no_network=True, load_dtd=False, dtd_validation=False,
                           huge_tree=False, recover=False)


def check_collada_textures(dae: Path, roots: tuple[Path, ...], where: str) -> None:
    """Refuse a Collada mesh whose textures (``<library_images>`` … ``<init_from>``) resolve outside ``roots``.

    Pinocchio reads each texture as ``Path(text)``, relative to the ``.dae``'s folder unless
    absolute; we check that path and the ``file://``-stripped one, both resolved.
    """
    from lxml import etree

    data = read_regular_file(dae, MAX_MESH_BYTES, lambda fault: URDFError(where, f"mesh {dae}: {fault}"),
                             "a mesh file", " for a mesh")
    if _DTD.search(data):
        raise URDFError(where, f"mesh {dae} contains a <!DOCTYPE> or <!ENTITY> declaration; refused.")
    try:
        root = etree.fromstring(data, _locked_parser())
    except etree.XMLSyntaxError as e:
        raise URDFError(where, f"mesh {dae} is not well-formed Collada XML ({e.msg}).") from None
    for lib in root.iter():
        if not isinstance(lib.tag, str) or etree.QName(lib).localname != "library_images":
            continue
        for e in lib.iter():
            if not isinstance(e.tag, str) or "init_from" not in e.tag:
                continue
            text = (e.text or "").strip()
            if not text:
                continue
            shown = f"{text} (in {dae.name})"
            form = _strip_file_scheme(text)
            if "://" in form:
                raise URDFError(where, f"texture '{shown}' uses a URL scheme; only files beside the mesh are read.")
            p = Path(form)
            _checked_file(where, shown, p if p.is_absolute() else dae.parent / p, roots, "texture")
            raw = Path(text)  # what Pinocchio opens: the text as a path, relative to the .dae
            raw = raw if raw.is_absolute() else dae.parent / raw
            if raw.exists():
                _checked_file(where, shown, raw, roots, "texture")


def viewer_urdf_text(urdf_path: str | Path, package_dirs=()) -> str:
    """The URDF for the viewer: visual meshes as checked absolute paths, no collision geometry."""
    from lxml import etree

    from .urdf_check import read_urdf_text

    where = str(urdf_path)
    text = read_urdf_text(urdf_path)
    root = etree.fromstring(text.encode("utf-8"), _locked_parser())
    roots = mesh_roots(urdf_path, package_dirs)
    for coll in list(root.iter("collision")):
        coll.getparent().remove(coll)
    for me in root.iter("mesh"):
        path = resolve_mesh(me.get("filename") or "", urdf_path, package_dirs)
        if path.suffix.lower() == ".dae":
            check_collada_textures(path, roots, where)
        me.set("filename", str(path))
    return etree.tostring(root, encoding="unicode")
