"""Load object meshes from mesh files (.obj, .stl, .ply) or URDF files.

A URDF is read with ``xml.etree`` (leading blank lines before ``<?xml``, as in
GPNet-simulator's files, are allowed): :func:`load_object` takes the meshes of its
first link's ``<visual>`` elements (or, when none has a mesh, of its ``<collision>``
elements), each with its ``scale`` and ``<origin xyz rpy>``, file names relative to
the URDF, combined into one :class:`trimesh.Trimesh` in the link frame;
:func:`load_collision_parts` takes the ``<collision>`` meshes (else the visual ones)
and returns their convex parts: the ``o`` groups of an OBJ (GPNet's
``processed/*.obj``, l2g's ``<name>_vhacd.obj``), one part per other file;
:func:`urdf_meshes` lists one kind's mesh files and transforms without loading them
(pybullet-object-models' URDFs name visual meshes that a copy may lack).  Units
are whatever the files say (l2g's own objects are in metres).

Every problem raises :class:`ObjectLoadError` (a ``ValueError``) with one line that
names the file.
"""
from __future__ import annotations

import pathlib
import xml.etree.ElementTree as ET

import numpy as np
import trimesh

MESH_EXTENSIONS = (".obj", ".stl", ".ply")
OBJECT_EXTENSIONS = (".urdf",) + MESH_EXTENSIONS  # order = preference for the same stem


class ObjectLoadError(ValueError):
    """An object file is missing, unreadable or holds no usable mesh."""


def _existing(path) -> pathlib.Path:
    path = pathlib.Path(path)
    if not path.is_file():
        raise ObjectLoadError(f"{path}: no such file")
    return path


def _load_mesh_file(path: pathlib.Path) -> trimesh.Trimesh:
    path = _existing(path)
    if path.suffix.lower() not in MESH_EXTENSIONS:
        raise ObjectLoadError(f"{path}: unknown mesh extension {path.suffix!r} "
                              f"(expected one of {', '.join(MESH_EXTENSIONS)})")
    try:
        loaded = trimesh.load(str(path), process=False)
    except Exception as exc:  # trimesh raises many kinds; report them uniformly
        raise ObjectLoadError(f"{path}: cannot read mesh ({type(exc).__name__}: {exc})") from None
    parts = loaded.dump() if isinstance(loaded, trimesh.Scene) else [loaded]
    parts = [p for p in parts if isinstance(p, trimesh.Trimesh) and len(p.faces)]
    if not parts:
        raise ObjectLoadError(f"{path}: mesh has no faces")
    mesh = trimesh.util.concatenate(parts) if len(parts) > 1 else parts[0]
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    if not np.isfinite(vertices).all():
        raise ObjectLoadError(f"{path}: mesh has non-finite vertex coordinates")
    # rebuild without texture / normal attributes so that seams merge and the
    # solid can be closed (OBJ files split vertices along UV seams)
    mesh = trimesh.Trimesh(vertices, np.asarray(mesh.faces), process=True)
    if not len(mesh.faces):
        raise ObjectLoadError(f"{path}: mesh has no faces")
    return mesh


def _floats(text: str | None, n: int, default: float) -> np.ndarray:
    if text is None:
        return np.full(n, default, dtype=np.float64)
    vals = np.array([float(x) for x in text.split()], dtype=np.float64)
    return np.full(n, vals[0]) if vals.size == 1 else vals


def _urdf_root(path: pathlib.Path) -> ET.Element:
    try:
        # GPNet-simulator's URDFs start with a blank line before <?xml
        root = ET.fromstring(path.read_text(encoding="utf-8").lstrip())
    except (ET.ParseError, UnicodeDecodeError) as exc:
        raise ObjectLoadError(f"{path}: not valid XML ({exc})") from None
    if root.tag != "robot":
        raise ObjectLoadError(f"{path}: not a URDF (root element <{root.tag}>, expected <robot>)")
    return root


def _first_link(path: pathlib.Path) -> ET.Element:
    link = _urdf_root(path).find("link")
    if link is None:
        raise ObjectLoadError(f"{path}: URDF has no <link>")
    return link


def urdf_meshes(path, kind: str) -> list[tuple[pathlib.Path, np.ndarray]]:
    """[(mesh file, 4x4 transform incl. scale)] of the first link's ``kind`` elements
    ("visual" or "collision") that have a mesh; [] when none has.  The files need not
    exist (callers decide what a missing one means)."""
    path = _existing(path)
    elements = [e for e in _first_link(path).findall(kind) if e.find("geometry/mesh") is not None]
    return _mesh_transforms(path, elements)


def _urdf_meshes(path: pathlib.Path, prefer: str):
    """:func:`urdf_meshes` of ``prefer`` ("visual" or "collision"), or of the other kind
    when none of those has a mesh."""
    other = "collision" if prefer == "visual" else "visual"
    out = urdf_meshes(path, prefer) or urdf_meshes(path, other)
    if not out:
        raise ObjectLoadError(f"{path}: URDF has no mesh in its first link")
    return out


def _mesh_transforms(path: pathlib.Path, elements) -> list[tuple[pathlib.Path, np.ndarray]]:
    out = []
    for el in elements:
        mesh_el = el.find("geometry/mesh")
        filename = mesh_el.get("filename")
        if not filename:
            raise ObjectLoadError(f"{path}: <mesh> without a filename")
        filename = filename.removeprefix("file://")
        origin = el.find("origin")
        try:
            scale = _floats(mesh_el.get("scale"), 3, 1.0)
            xyz = _floats(origin.get("xyz") if origin is not None else None, 3, 0.0)
            rpy = _floats(origin.get("rpy") if origin is not None else None, 3, 0.0)
        except ValueError:
            raise ObjectLoadError(f"{path}: <{el.tag}> of {filename} has a malformed scale or origin") from None
        if scale.shape != (3,) or xyz.shape != (3,) or rpy.shape != (3,):
            raise ObjectLoadError(f"{path}: <{el.tag}> of {filename}: scale, xyz and rpy need 1 or 3 numbers")
        # URDF: p_link = T(xyz) Rz(yaw) Ry(pitch) Rx(roll) diag(scale) p_mesh
        tf = trimesh.transformations.euler_matrix(*rpy, axes="sxyz")
        tf[:3, 3] = xyz
        out.append((path.parent / filename, tf @ np.diag(np.r_[scale, 1.0])))
    return out


def _load_urdf(path: pathlib.Path) -> trimesh.Trimesh:
    meshes = []
    for file, tf in _urdf_meshes(path, "visual"):
        try:
            mesh = _load_mesh_file(file)
        except ObjectLoadError as exc:
            raise ObjectLoadError(f"{path}: mesh {exc}") from None
        mesh.apply_transform(tf)
        meshes.append(mesh)
    mesh = trimesh.util.concatenate(meshes) if len(meshes) > 1 else meshes[0]
    if mesh.volume < 0:  # a negative scale mirrors the mesh
        mesh.invert()
    return mesh


def read_obj_parts(path) -> list[np.ndarray]:
    """Vertex arrays (k, 3) of the ``o`` / ``g`` groups of an OBJ file (the whole file
    is one part when it has no groups); only vertices that faces use count."""
    path = _existing(path)
    verts, groups, current = [], [], []
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
        for line in text.splitlines():
            tok = line.split()
            if not tok:
                continue
            if tok[0] == "v":
                verts.append([float(x) for x in tok[1:4]])
            elif tok[0] in ("o", "g"):
                if current:
                    groups.append(current)
                current = []
            elif tok[0] == "f":
                for t in tok[1:]:
                    i = int(t.split("/")[0])
                    current.append(i - 1 if i > 0 else len(verts) + i)
    except (ValueError, IndexError) as exc:
        raise ObjectLoadError(f"{path}: cannot read OBJ ({exc})") from None
    if current:
        groups.append(current)
    verts = np.asarray(verts, dtype=np.float64).reshape(-1, 3)
    parts = []
    for g in groups:
        idx = np.unique(np.asarray(g))
        if idx.min() < 0 or idx.max() >= len(verts):
            raise ObjectLoadError(f"{path}: face index out of range")
        if len(idx) >= 4:
            parts.append(verts[idx])
    if not parts:
        raise ObjectLoadError(f"{path}: OBJ has no part with faces")
    if not all(np.isfinite(p).all() for p in parts):
        raise ObjectLoadError(f"{path}: mesh has non-finite vertex coordinates")
    return parts


def load_collision_parts(path, visual_fallback: bool = True) -> list[np.ndarray]:
    """Convex parts (vertex arrays, object frame) that the simulator builds the object
    from: the ``o`` groups of the URDF's collision OBJ (or of an OBJ given directly);
    an .stl / .ply file is one part (its convex hull).  A URDF without a collision mesh
    gives its visual meshes' parts, or [] with ``visual_fallback=False``."""
    path = _existing(path)
    if path.suffix.lower() == ".urdf":
        files = _urdf_meshes(path, "collision") if visual_fallback else urdf_meshes(path, "collision")
    else:
        files = [(path, np.eye(4))]
    parts = []
    for file, tf in files:
        if file.suffix.lower() == ".obj":
            try:
                raw = read_obj_parts(file)
            except ObjectLoadError as exc:
                raise ObjectLoadError(f"{path}: mesh {exc}" if file != path else str(exc)) from None
        else:
            raw = [np.asarray(_load_mesh_file(file).vertices)]
        parts += [trimesh.transform_points(p, tf) for p in raw]
    return parts


def load_object(path) -> trimesh.Trimesh:
    """The object's mesh from a .obj / .stl / .ply file or a .urdf file (its visual
    meshes, else its collision meshes, combined into one Trimesh)."""
    path = _existing(path)
    if path.suffix.lower() == ".urdf":
        return _load_urdf(path)
    return _load_mesh_file(path)


def load_object_folder(folder) -> dict[str, pathlib.Path]:
    """Map each object file stem in ``folder`` (not recursive) to its file,
    preferring a .urdf over a mesh of the same stem (then .obj, .stl, .ply).

    ``<stem>_vhacd`` beside ``<stem>`` is that object's convex decomposition (ours,
    and pybullet_data's), not an object of its own: it is left out.
    """
    folder = pathlib.Path(folder)
    if not folder.is_dir():
        raise ObjectLoadError(f"{folder}: no such folder")
    found: dict[str, pathlib.Path] = {}
    for f in sorted(folder.iterdir()):
        ext = f.suffix.lower()
        if not f.is_file() or ext not in OBJECT_EXTENSIONS:
            continue
        old = found.get(f.stem)
        if old is None or OBJECT_EXTENSIONS.index(ext) < OBJECT_EXTENSIONS.index(old.suffix.lower()):
            found[f.stem] = f
    parts = {stem for stem in found if stem.endswith("_vhacd") and stem[:-len("_vhacd")] in found}
    return {stem: f for stem, f in sorted(found.items()) if stem not in parts}


def object_mass(path) -> float | None:
    """The mass in the first link of a URDF (None when it gives none); None for a mesh file."""
    path = _existing(path)
    if path.suffix.lower() != ".urdf":
        return None
    mass = _first_link(path).find("inertial/mass")
    if mass is None or mass.get("value") is None:
        return None
    try:
        return float(mass.get("value"))
    except ValueError:
        raise ObjectLoadError(f"{path}: mass value {mass.get('value')!r} is not a number") from None
