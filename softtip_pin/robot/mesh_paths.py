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

**Every external reference a mesh format can carry** is checked the same way
(:func:`check_mesh_file`), because the libraries that read the meshes follow them: assimp (through
Pinocchio's coal, which builds the geometry) reads a glTF's external buffers and turns their bytes
into vertices, which reach the page; trimesh and Pinocchio's Meshcat code read textures and
material files. Per format:

=============  =====================================================================================
``.stl``       no references
``.off``       no references
``.obj``       every ``mtllib`` (the whole rest of the line, as trimesh reads it, and each word, as
               assimp does), then in each ``.mtl`` every texture line (``map_*``, ``bump``, ``disp``,
               ``decal``, ``refl``, ``norm``: the rest of the line and each word)
``.ply``       the header's ``comment TextureFile`` names
``.dae``       every ``<init_from>`` (and Collada 1.5's ``<ref>`` in it) of ``<library_images>`` and of
               every ``<image>``
``.zae``       a zip of Collada: its members' uncompressed sizes (what assimp allocates) against
               :data:`MAX_MESH_BYTES` before any library opens it; its images are members of the archive
``.gltf``      every ``"uri"`` in the JSON (buffers, images, extensions); ``data:`` URIs are inline
``.glb``       the same, in the JSON chunk of the binary container
=============  =====================================================================================

A reference is refused if it has a URL scheme (but ``data:``), if it resolves (raw and
percent-decoded, symbolic links followed) outside the robot's folders, or if it names something
other than a regular file; a reference to a missing file inside the folders is let be (the library
skips it). Any other mesh format is refused by the viewer (the simulation never reads meshes), as
is a robot whose meshes add up to more than :data:`MAX_TOTAL_MESH_BYTES`. The commands check all
this before anything is written (:func:`check_viewer_meshes`): ``softtip run`` (unless
``--no-html``), ``plot --html``, ``view`` and ``check-urdf``.

:func:`viewer_urdf_text` returns the URDF with every visual mesh replaced by its checked
absolute path and the collision geometry removed, so Pinocchio opens exactly the files checked
here, and relative meshes (which the validator allows) are found wherever the command runs.
"""

from __future__ import annotations

import json
import os
import re
import stat
import struct
import zipfile
from pathlib import Path
from urllib.parse import unquote

from .._io import _pseudo_devices, read_regular_file
from ..exceptions import URDFError

__all__ = ["MAX_MESH_BYTES", "MAX_TOTAL_MESH_BYTES", "VIEWER_MESH_FORMATS", "mesh_roots", "resolve_mesh",
           "check_collada_textures", "check_mesh_file", "viewer_urdf_text", "check_viewer_meshes"]

MAX_MESH_BYTES = 200 * 1024 * 1024
"""Largest mesh or texture file the viewer reads [bytes] (for a ``.zae``: its members unpacked)."""

MAX_TOTAL_MESH_BYTES = 400 * 1024 * 1024
"""Most bytes of mesh files one robot's page is built from (assimp holds every mesh at once, a few
times its file size)."""

VIEWER_MESH_FORMATS = (".stl", ".obj", ".ply", ".off", ".dae", ".zae", ".gltf", ".glb")
"""The mesh formats the viewer draws: those whose every external reference :func:`check_mesh_file` knows."""

_SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*:")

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
    absolute; we check that path, the ``file://``-stripped and the percent-decoded one
    (:func:`check_reference`). The images of ``<library_images>`` and of every ``<image>`` element
    (Collada 1.4 allows them in effects) count, with Collada 1.5's ``<init_from><ref>``.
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
    refs: dict[int, object] = {}
    for lib in root.iter():
        if not isinstance(lib.tag, str) or etree.QName(lib).localname not in ("library_images", "image"):
            continue
        for e in lib.iter():  # <init_from>file</init_from>, and Collada 1.5's <init_from><ref>file</ref>
            if isinstance(e.tag, str) and etree.QName(e).localname in ("init_from", "ref"):
                refs[id(e)] = e
    for e in refs.values():
        # Pinocchio opens the text as a path relative to the .dae; trimesh and assimp as a URI
        check_reference(where, dae, e.text or "", roots, "texture")


def _lexically_inside(path: Path, roots: tuple[Path, ...]) -> bool:
    return _inside(Path(os.path.normpath(path)), roots)


def check_reference(where: str, mesh: Path, ref: str, roots: tuple[Path, ...], what: str,
                    inline_data: bool = False) -> None:
    """Refuse a file a mesh names (a texture, a buffer, a material file) unless it stays inside ``roots``.

    ``ref`` is read as the libraries read it: relative to the mesh's folder unless absolute, with or
    without ``file://``, raw and percent-decoded. ``inline_data``: a ``data:`` URI is inline (glTF).
    """
    text = ref.strip()
    if not text:
        return
    shown = f"{text[:120]} (in {mesh.name})"
    if inline_data and text[:5].lower() == "data:":
        return
    form = _strip_file_scheme(text)
    if _SCHEME.match(form):
        raise URDFError(where, f"{what} '{shown}' uses a URL scheme; only files beside the mesh are read.")
    for cand in dict.fromkeys((form, unquote(form), text)):
        p = Path(cand)
        p = p if p.is_absolute() else mesh.parent / p
        if os.path.lexists(p):
            _checked_file(where, shown, p, roots, what)
        elif not _lexically_inside(p, roots):
            raise URDFError(where, f"{what} '{shown}' names {os.path.normpath(p)}, outside the robot's folder and its "
                            f"package folders ({', '.join(map(str, roots))}); refused, so no other file can end up "
                            "in the viewer's page.")


def _references_line(where: str, mesh: Path, rest: str, roots, what: str) -> None:
    """A reference written on the rest of a line: the whole rest (trimesh) and each word of it (assimp)."""
    for ref in dict.fromkeys((rest, *rest.split())):
        check_reference(where, mesh, ref, roots, what)


def _mesh_bytes(where: str, path: Path) -> bytes:
    return read_regular_file(path, MAX_MESH_BYTES, lambda fault: URDFError(where, f"mesh {path}: {fault}"),
                             "a mesh file", " for a mesh")


_MTL_TEXTURES = re.compile(r"^\s*(map_\S+|bump|disp|decal|refl|norm)\s+(.*)$", re.IGNORECASE | re.MULTILINE)


def _check_obj(where: str, path: Path, roots) -> None:
    text = _mesh_bytes(where, path).decode("utf-8", "replace")
    # trimesh takes the line after the first "mtllib" anywhere; assimp each word of every mtllib line
    for m in re.finditer(r"mtllib", text):
        rest = text[m.end():].split("\n", 1)[0].strip()
        if not rest:
            continue
        _references_line(where, path, rest, roots, "material file")
        for ref in dict.fromkeys((rest, *rest.split())):
            mtl = Path(_strip_file_scheme(ref))
            mtl = mtl if mtl.is_absolute() else path.parent / mtl
            if mtl.is_file():
                mtl_text = _mesh_bytes(where, mtl.resolve()).decode("utf-8", "replace")
                for t in _MTL_TEXTURES.finditer(mtl_text):
                    _references_line(where, mtl, t.group(2).strip(), roots, "texture")


def _check_ply(where: str, path: Path, roots) -> None:
    data = _mesh_bytes(where, path)
    end = data.find(b"end_header")
    header = data[: end if end >= 0 else 64 * 1024].decode("ascii", "replace")
    for line in header.splitlines():
        words = line.split(None, 2)
        if len(words) >= 2 and words[0] in ("comment", "obj_info") and words[1].lower() == "texturefile":
            _references_line(where, path, words[2] if len(words) > 2 else "", roots, "texture")


def _gltf_uris(where: str, path: Path, doc) -> list[str]:
    """Every string under a ``"uri"`` key anywhere in a glTF document (iterative: no recursion limit)."""
    uris, stack = [], [doc]
    while stack:
        node = stack.pop()
        if isinstance(node, dict):
            for k, v in node.items():
                if k == "uri":
                    if not isinstance(v, str):
                        raise URDFError(where, f"mesh {path.name}: a glTF \"uri\" that is not a string; refused.")
                    uris.append(v)
                else:
                    stack.append(v)
        elif isinstance(node, list):
            stack.extend(node)
    return uris


def _gltf_json(where: str, path: Path, raw: bytes):
    try:
        return json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError):
        raise URDFError(where, f"mesh {path.name} is not a readable glTF (its JSON is damaged); refused.") from None


def _check_gltf(where: str, path: Path, roots) -> None:
    data = _mesh_bytes(where, path)
    if path.suffix.lower() == ".glb":
        if len(data) < 20 or data[:4] != b"glTF":
            raise URDFError(where, f"mesh {path.name} is not a binary glTF (no 'glTF' header); refused.")
        length, kind = struct.unpack_from("<II", data, 12)
        if kind != 0x4E4F534A or 20 + length > len(data):  # 'JSON', the first chunk
            raise URDFError(where, f"mesh {path.name}: a binary glTF whose first chunk is not its JSON; refused.")
        doc = _gltf_json(where, path, data[20:20 + length])
    else:
        doc = _gltf_json(where, path, data)
    for uri in _gltf_uris(where, path, doc):
        check_reference(where, path, uri, roots, "glTF resource", inline_data=True)


def _check_zae(where: str, path: Path, roots) -> int:
    """A zipped Collada: refused by its members' uncompressed sizes before any library inflates it."""
    st = os.stat(path)
    try:
        with zipfile.ZipFile(path) as z:
            infos = z.infolist()
    except (zipfile.BadZipFile, OSError, ValueError, EOFError):
        raise URDFError(where, f"mesh {path.name} is not a readable zip (a .zae is a zipped Collada); "
                        "refused.") from None
    unpacked = sum(i.file_size for i in infos)
    if len(infos) > 10000 or unpacked > MAX_MESH_BYTES:
        raise URDFError(where, f"mesh {path.name} ({st.st_size} bytes) unpacks to {unpacked} bytes in {len(infos)} "
                        f"members, over the {MAX_MESH_BYTES}-byte limit for a mesh; refused before it is opened.")
    return unpacked


def check_mesh_file(where: str, path: Path, roots: tuple[Path, ...]) -> int:
    """Refuse a mesh whose format the viewer does not check, or that names a file outside ``roots``.

    Returns the bytes the mesh stands for (its size; a ``.zae``'s members unpacked).
    """
    ext = path.suffix.lower()
    if ext not in VIEWER_MESH_FORMATS:
        raise URDFError(where, f"mesh '{path.name}': the viewer draws {', '.join(VIEWER_MESH_FORMATS)} meshes, whose "
                        "every external reference it checks; convert it to one of them, or run with --no-html.")
    size = os.stat(path).st_size
    if ext == ".dae":
        check_collada_textures(path, roots, where)
    elif ext == ".obj":
        _check_obj(where, path, roots)
    elif ext == ".ply":
        _check_ply(where, path, roots)
    elif ext in (".gltf", ".glb"):
        _check_gltf(where, path, roots)
    elif ext == ".zae":
        size = _check_zae(where, path, roots)
    return size


def check_mesh_elements(root, urdf_path, package_dirs, roots, remedy: str, what: str) -> None:
    """Every ``<mesh>`` of ``root`` resolved, checked (:func:`check_mesh_file`) and set to its absolute path.

    Together they may stand for at most :data:`MAX_TOTAL_MESH_BYTES`; past it one line names ``what``
    and the ``remedy``. The viewer's URDF and the links' collision URDF both go through here.
    """
    where = str(urdf_path)
    total, checked = 0, {}
    for me in root.iter("mesh"):
        path = resolve_mesh(me.get("filename") or "", urdf_path, package_dirs)
        if path not in checked:
            checked[path] = check_mesh_file(where, path, roots)
            total += checked[path]
        if total > MAX_TOTAL_MESH_BYTES:
            raise URDFError(where, f"its {what} add up to more than {MAX_TOTAL_MESH_BYTES} bytes ({len(checked)} "
                            f"files so far){remedy}.")
        me.set("filename", str(path))


def viewer_urdf_text(urdf_path: str | Path, package_dirs=()) -> str:
    """The URDF for the viewer: visual meshes as checked absolute paths, no collision geometry.

    Every mesh is resolved inside the robot's folders and checked with :func:`check_mesh_file`;
    together they may stand for at most :data:`MAX_TOTAL_MESH_BYTES`.
    """
    from lxml import etree

    from .urdf_check import read_urdf_text

    text = read_urdf_text(urdf_path)
    root = etree.fromstring(text.encode("utf-8"), _locked_parser())
    roots = mesh_roots(urdf_path, package_dirs)
    for coll in list(root.iter("collision")):
        coll.getparent().remove(coll)
    check_mesh_elements(root, urdf_path, package_dirs, roots,
                        ", over what the viewer builds a page from; simplify them, or run with --no-html", "meshes")
    return etree.tostring(root, encoding="unicode")


def check_viewer_meshes(arm) -> None:
    """Check everything the viewer would read for ``arm`` (:func:`viewer_urdf_text`), before a command writes."""
    viewer_urdf_text(arm.urdf_path, arm.package_dirs)
