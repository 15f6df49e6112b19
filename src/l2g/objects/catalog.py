"""The benchmark's objects: GPNet-style train / test splits, the domain-shift set,
and unlabelled shapes for pretraining; writing them as OBJ + URDF + objects.csv.

Train and test objects are procedural (:mod:`l2g.objects.procedural`), spread evenly
over GPNet's eight categories in each split (leftovers go to the first categories),
so the category proportions are the same in both.  Object ``k`` of a category in a
split is drawn from ``numpy.random.default_rng([seed, split_code, category_index, k])``
(split codes: train 0, test 1, shift 2, pretraining 3), so changing the size of one
split never changes the objects of another.

The shift set (split ``"shift"``, for Table 5.2) alternates meshes shipped with
pybullet's data package (duck, bunny, torus, teddy, soccer ball, lego brick, mug,
jenga block) with procedural shapes outside the eight categories (cone, wine glass,
banana, ...): of its 15 objects, 13 come from categories outside GPNet's eight.
Each pybullet mesh is made a closed solid (see ``_SHIFT_ITEMS``), turned to a
stable pose (``trimesh.poses.compute_stable_poses``, deterministic: the most upright
one for meshes with a natural up axis, else the most probable one), rescaled to a
random 5-12 cm largest side (4-8 cm for the ball) and put at rest.

Real objects can replace the procedural ones (:func:`benchmark_objects` ``objects=`` /
``shift_objects=``):

- train and test: GPNet-simulator's ``gpnet_data/`` folder (``urdf/<shape>.urdf``,
  ``processed/<shape>.obj`` convex-decomposed, ``train_set.csv`` / ``test_set.csv``),
  :func:`gpnet_objects`.  A GPNet object keeps its frame, its URDF mass and its parts
  (the simulator uses them as given); its rendering mesh is the union of the parts.
  Category: ``box`` / ``cylinder`` for GPNet's synthetic shapes, ``shapenetsem`` for
  the ShapeNetSem hashes (GPNet ships no finer category; :func:`category_from_name`).
- the shift set: a folder of mesh / URDF files, or pybullet-object-models'
  ``ycb_objects/`` (``<Name>/model.urdf`` per object), :func:`folder_objects`: the
  first ``n_shift`` by sorted name, at the files' real size (never rescaled).  A URDF
  object keeps its URDF's scale and origins, its mass and its collision (V-HACD)
  parts; its rendering mesh is the visual mesh when its files exist, else the union
  of the parts (``ObjectSpec.source`` says which); it is turned to its most probable
  stable pose on the parts' hull and its parts rest on z = 0.  A plain mesh file is
  made solid, turned to its most probable stable pose and put at rest.

A missing or malformed folder raises :class:`ObjectLoadError` (a ``ValueError``)
with one line naming the ``prepare.`` parameter, the path and what was expected.

Every object is written with its convex decomposition ``<name>_vhacd.obj`` (``o``
parts; the URDF's collision mesh, :mod:`l2g.objects.decompose`) beside the watertight
``<name>.obj`` (the URDF's visual mesh: rendering and annotation).

Every ``ObjectSpec.source`` says where its mesh came from, e.g.
``procedural:bowl seed=[0, 0, 0, 3]`` (the argument of ``default_rng``),
``pybullet_data:duck_vhacd.obj scale=0.05321 (...)`` (scale applied to the file's units),
``gpnet:urdf/box003.urdf (...)`` or ``urdf:YcbBanana/model.urdf (visual mesh ...)``.
"""
from __future__ import annotations

import functools
import itertools
import pathlib
import re
from dataclasses import dataclass

import numpy as np
import pandas as pd
import trimesh

from l2g import atomic

from .loader import (ObjectLoadError, load_collision_parts, load_object, load_object_folder, object_mass,
                     urdf_meshes)
from .procedural import CATEGORIES, make_object, rest_on_table
from .splits import SPLIT_FILES, read_split

SPLIT_CODES = {"train": 0, "test": 1, "shift": 2, "pretrain": 3}
MAX_FACES = 3000
SIZE_RANGE = (0.05, 0.12)  # largest side of a rescaled external mesh (m)
_SIZE_RANGES = {"ball": (0.04, 0.08)}  # a ball must fit in the 8.5 cm gripper

# (category, source, how to make it a closed solid, the file's up axis); a source
# ending in .obj/.urdf is a file of pybullet_data, anything else a procedural category.
#   as_is: already closed;  weld: overlapping convex parts (V-HACD), each grown 3 %
#   about its centre so that neighbours touch, then united;  close: open parts, each
#   boundary loop closed by a fan, then united;  hull: convex hull.
_SHIFT_ITEMS = (
    ("duck", "duck_vhacd.obj", "weld", "y"),
    ("cone", "cone", None, None),
    ("bunny", "bunny.obj", "as_is", "z"),
    ("wine_glass", "wine_glass", None, None),
    ("torus", "torus/torus_textured.obj", "as_is", None),
    ("banana", "banana", None, None),
    ("teddy", "teddy2_VHACD_CHs.obj", "weld", "y"),
    ("pyramid", "pyramid", None, None),
    ("ball", "soccerball.obj", "as_is", None),
    ("hex_nut", "hex_nut", None, None),
    ("lego_brick", "lego/lego.urdf", "hull", None),
    ("dumbbell", "dumbbell", None, None),
    ("mug", "objects/mug.obj", "close", "z"),
    ("egg", "egg", None, None),
    ("cuboid", "jenga/jenga.urdf", "as_is", None),
)


@dataclass
class ObjectSpec:
    """One benchmark object: its mesh (metres, at rest) and where it came from."""
    name: str
    category: str
    split: str
    source: str
    mesh: trimesh.Trimesh
    parts: list | None = None    # convex decomposition given with the object (its URDF's collision mesh), else None
    mass: float | None = None    # given with the object (its URDF's), else from the volume


# --------------------------------------------------------------------------- mesh repair
def _pybullet_dir() -> pathlib.Path:
    import pybullet_data
    return pathlib.Path(pybullet_data.getDataPath())


def _close_holes(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Close every boundary loop with a fan of triangles around the loop's centroid."""
    outline = mesh.outline()  # boundary edges; entity points index mesh.vertices
    verts, faces, n = [mesh.vertices], [mesh.faces], len(mesh.vertices)
    for entity in outline.entities:
        loop = np.asarray(entity.points)
        if loop[0] == loop[-1]:
            loop = loop[:-1]
        verts.append(mesh.vertices[loop].mean(axis=0)[None])
        faces.append(np.c_[loop, np.roll(loop, -1), np.full(len(loop), n)])
        n += 1
    closed = trimesh.Trimesh(np.vstack(verts), np.vstack(faces), process=True)
    trimesh.repair.fix_normals(closed)
    return closed


def _grow(part: trimesh.Trimesh, factor: float) -> trimesh.Trimesh:
    """``part`` scaled by ``factor`` about the mean of its vertices."""
    c = part.vertices.mean(axis=0)
    return trimesh.Trimesh((part.vertices - c) * factor + c, part.faces, process=False)


def _to_manifold(mesh: trimesh.Trimesh):
    import manifold3d
    return manifold3d.Manifold(manifold3d.Mesh64(
        vert_properties=np.array(mesh.vertices, dtype=np.float64),  # a fresh writable copy
        tri_verts=np.array(mesh.faces, dtype=np.uint64)))


def _from_manifold(solid) -> trimesh.Trimesh:
    out = solid.to_mesh64()
    # process=False: merging vertices again could pinch the surface
    return trimesh.Trimesh(np.asarray(out.vert_properties)[:, :3], np.asarray(out.tri_verts), process=False)


def _unite(parts) -> trimesh.Trimesh | None:
    """Union of the closed parts (None if there is none) with manifold3d."""
    import manifold3d
    solids = []
    for p in parts:
        if not p.is_watertight or p.volume == 0:
            continue
        if p.volume < 0:
            p = p.copy()
            p.invert()
        solid = _to_manifold(p)
        if solid.status() == manifold3d.Error.NoError and not solid.is_empty():
            solids.append(solid)
    if not solids:
        return None
    return _from_manifold(manifold3d.Manifold.batch_boolean(solids, manifold3d.OpType.Add))


def _simplify(mesh: trimesh.Trimesh, max_faces: int = MAX_FACES) -> trimesh.Trimesh:
    """Fewer faces with manifold3d's simplification (tolerance grown until it fits)."""
    solid = _to_manifold(mesh)
    tol = 0.002 * mesh.extents.max()
    while solid.num_tri() > max_faces:
        solid = solid.simplify(tol)
        tol *= 1.5
    return _from_manifold(solid)


def _hull(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Convex hull with at most MAX_FACES faces (hull of every k-th hull vertex if needed)."""
    hull = mesh.convex_hull
    k = 2
    while len(hull.faces) > MAX_FACES:
        hull = trimesh.Trimesh(mesh.convex_hull.vertices[::k]).convex_hull
        k += 1
    return hull


def make_solid(mesh: trimesh.Trimesh, method: str = "auto") -> tuple[trimesh.Trimesh, str]:
    """A closed, outward-facing version of ``mesh`` with at most ``MAX_FACES`` faces,
    and a short note of what was done.  ``method``: as_is | weld | close | hull | auto
    (auto: as is if closed, else unite the closed parts if all are, else the hull)."""
    parts = mesh.split(only_watertight=False)
    if method == "auto":
        if mesh.is_watertight and len(parts) == 1:
            method = "as_is"
        else:
            method = "weld" if all(p.is_watertight for p in parts) else "hull"
    if method == "as_is":
        out, note = mesh.copy(), "closed mesh"
    elif method == "weld":
        out = _unite([_grow(p, 1.03) for p in parts])
        note = f"union of {len(parts)} parts grown 3 %"
    elif method == "close":
        out = _unite([p if p.is_watertight else _close_holes(p) for p in parts])
        note = f"holes closed, union of {len(parts)} parts"
    elif method == "hull":
        out, note = _hull(mesh), "convex hull"
    else:
        raise ValueError(f"unknown make_solid method {method!r}")
    if out is not None and out.volume < 0:
        out.invert()
    if out is None or not out.is_watertight or out.volume <= 0:
        out, note = _hull(mesh), "convex hull"  # the repair failed: fall back
    if len(out.faces) > MAX_FACES:
        simple = _simplify(out)
        if simple.is_watertight and simple.volume > 0:
            out, note = simple, note + ", simplified"
        else:
            out, note = _hull(out), note + ", convex hull"
    return out, note


@functools.lru_cache(maxsize=None)
def _prepared_pybullet(relpath: str, method: str, up: str | None) -> tuple[trimesh.Trimesh, str]:
    """A pybullet_data mesh made solid and turned to a stable pose (file units):
    with ``up`` (the file's up axis, "y" or "z") the stable pose that keeps it most
    vertical, else the most probable one.  Cached: callers get copies."""
    mesh, note = make_solid(load_object(_pybullet_dir() / relpath), method)
    if up == "y":
        mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    transforms, probs = trimesh.poses.compute_stable_poses(mesh)
    if up is None:
        best, how = int(np.argmax(probs)), "most probable stable pose"
    else:  # transforms[k][2, 2]: the z component of the turned up axis
        best, how = int(np.argmax([t[2, 2] for t in transforms])), f"{up} up, most upright stable pose"
    mesh.apply_transform(transforms[best])
    return mesh, f"{note}, {how}"


def _external(relpath: str, method: str, up: str | None, rng: np.random.Generator,
              size_range=SIZE_RANGE) -> tuple[trimesh.Trimesh, str]:
    mesh, note = _prepared_pybullet(relpath, method, up)
    mesh = mesh.copy()
    scale = rng.uniform(*size_range) / mesh.extents.max()
    mesh.apply_scale(scale)
    return rest_on_table(mesh), f"pybullet_data:{relpath} scale={scale:.5g} ({note})"


# --------------------------------------------------------------------------- catalog
def _per_category(n: int) -> list[int]:
    """n objects spread evenly over the categories; the first ones get the leftovers."""
    k = len(CATEGORIES)
    return [n // k + (i < n % k) for i in range(k)]


def _check_count(name: str, n) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise ValueError(f"{name} must be a non-negative integer, got {n!r}")
    return int(n)


_HASH = re.compile(r"[0-9a-f]{16,}")      # a ShapeNetSem id (GPNet's file names)
_NUMBERED = re.compile(r"([a-z][a-z_]*?)_?\d+")   # box007, cylinder019, bowl_003


def category_from_name(name: str) -> str:
    """The category an object's name implies, for data without an ``objects.csv``:
    ``<category><NNN>`` / ``<category>_<NNN>`` (GPNet's box007 / cylinder019, l2g's
    bowl_003) -> the category; a ShapeNetSem hash -> ``shapenetsem`` (GPNet ships no
    category names for them, so its grouping allows nothing finer); else the name."""
    if _HASH.fullmatch(name):
        return "shapenetsem"
    m = _NUMBERED.fullmatch(name)
    return m.group(1) if m else name


def _parts_mesh(parts) -> tuple[trimesh.Trimesh, str]:
    """A watertight rendering mesh from convex parts: the union of their hulls (the
    convex hull of all of them when the union fails), at most MAX_FACES faces."""
    hulls = [trimesh.Trimesh(p).convex_hull for p in parts]
    mesh = _unite(hulls)
    note = f"union of {len(parts)} parts" if len(parts) > 1 else "hull of 1 part"
    if mesh is None or not mesh.is_watertight:
        mesh, note = _hull(trimesh.util.concatenate(hulls)), "convex hull of the parts"
    if len(mesh.faces) > MAX_FACES:
        mesh, note = make_solid(mesh)[0], note + ", simplified"
    return mesh, note


def _param_error(param: str, exc: ObjectLoadError) -> ObjectLoadError:
    """``exc`` prefixed with the params.yaml key it came from (still one line)."""
    return ObjectLoadError(f"prepare.{param}: {exc}")


GPNET_EXPECTED = ("GPNet-simulator's gpnet_data/: urdf/<shape>.urdf, processed/<shape>.obj, "
                  "train_set.csv and test_set.csv")


def gpnet_objects(root, n_train: int, n_test: int) -> list[ObjectSpec]:
    """The first ``n_train`` / ``n_test`` shapes of GPNet-simulator's ``train_set.csv`` /
    ``test_set.csv`` under ``root`` (``urdf/<shape>.urdf`` + ``processed/<shape>.obj``),
    each in its own frame (GPNet's meshes rest on z = 0), with its URDF's mass and its
    convex parts as given; category :func:`category_from_name` (box, cylinder,
    shapenetsem).  A split with fewer shapes gives them all; a missing folder, file or
    split, or no shape at all, raises :class:`ObjectLoadError` (one line, the path)."""
    root = pathlib.Path(root)
    if not root.is_dir():
        raise ObjectLoadError(f"prepare.objects: {root}: no such folder (expected 'procedural' "
                              f"or {GPNET_EXPECTED})")
    for split in ("train", "test"):
        csv = root / SPLIT_FILES[split]
        if not csv.is_file():
            raise ObjectLoadError(f"prepare.objects: {csv}: no such split file (expected one shape "
                                  f"name per line, as in {GPNET_EXPECTED})")
    if not (root / "urdf").is_dir():
        raise ObjectLoadError(f"prepare.objects: {root}: no urdf/ folder (expected {GPNET_EXPECTED})")
    specs = []
    for split, n in (("train", n_train), ("test", n_test)):
        csv = root / SPLIT_FILES[split]
        names = read_split(csv)
        if n and not names:
            raise ObjectLoadError(f"prepare.objects: {csv}: lists no shape (expected one shape name per line)")
        for name in names[:n]:
            urdf = root / "urdf" / f"{name}.urdf"
            if not urdf.is_file():
                raise ObjectLoadError(f"prepare.objects: {urdf}: no such file (shape {name!r} listed in "
                                      f"{csv.name})")
            try:
                parts = load_collision_parts(urdf)
                mass = object_mass(urdf)
            except ObjectLoadError as exc:
                raise _param_error("objects", exc) from None
            mesh, note = _parts_mesh(parts)
            specs.append(ObjectSpec(name, category_from_name(name), split,
                                    f"gpnet:{urdf.relative_to(root)} ({note})", mesh,
                                    parts=parts, mass=mass))
    return specs


def _snake(name: str) -> str:
    """YcbMasterChefCan -> ycb_master_chef_can; anything not alphanumeric -> _."""
    name = re.sub(r"(?<=[a-z0-9])(?=[A-Z])", "_", name).lower()
    return "".join(ch if ch.isalnum() else "_" for ch in name)


def _urdf_object(urdf: pathlib.Path, where: pathlib.Path) -> tuple[trimesh.Trimesh, list | None, float | None, str]:
    """(mesh, parts, mass, note) of a URDF object (e.g. pybullet-object-models' YCB
    ``model.urdf``) at its real size: the URDF's own scale and visual / collision
    origins, no rescaling; its mass; its collision mesh's convex parts (None without
    a collision mesh: V-HACD later).  The mesh (rendering and annotation) is the
    visual mesh made solid when all its files exist, else the union of the parts.

    Turned to its most probable stable pose (``trimesh.poses.compute_stable_poses``,
    deterministic) on the collision parts' hull with the mesh's centre of mass, both as
    the simulator has them, so that the object does not tip when simulated; then
    moved so that the parts (what touches the simulated table) rest on z = 0, centred
    in x and y.  The visual mesh keeps its place relative to the parts (V-HACD's
    parts differ from it by a few millimetres)."""
    rel = urdf.relative_to(where)
    visual = urdf_meshes(urdf, "visual")
    collision = urdf_meshes(urdf, "collision")
    if not visual and not collision:
        raise ObjectLoadError(f"{urdf}: URDF has no mesh in its first link")
    parts = load_collision_parts(urdf, visual_fallback=False) if collision else None
    missing = [f for f, _ in visual if not f.is_file()]
    mesh = None
    if visual and not missing:
        meshes = []
        for f, tf in visual:
            m = load_object(f)
            m.apply_transform(tf)
            meshes.append(m)
        raw = trimesh.util.concatenate(meshes) if len(meshes) > 1 else meshes[0]
        if raw.volume < 0:
            raw.invert()
        mesh, how = make_solid(raw, "auto")
        files = ", ".join(sorted({f.name for f, _ in visual}))
        note = f"visual mesh {files}: {how}"
        if how.startswith("convex hull") and parts:   # not solid: the parts keep the concavities
            mesh = None
            note = f"visual mesh {files} is not solid"
    if mesh is None:
        if not parts:
            raise ObjectLoadError(f"{urdf}: visual mesh {missing[0].name} not found and no collision mesh")
        mesh, how = _parts_mesh(parts)
        reason = note if visual and not missing else (
            f"visual mesh {missing[0].name} not found" if missing else "no visual mesh")
        note = f"{reason}: mesh from the collision parts ({how})"
    support = trimesh.convex.convex_hull(np.vstack(parts)) if parts else mesh
    transforms, probs = trimesh.poses.compute_stable_poses(support, center_mass=mesh.center_mass)
    pose = transforms[int(np.argmax(probs))]
    mesh.apply_transform(pose)
    if parts:
        parts = [trimesh.transform_points(p, pose) for p in parts]
        lo, hi = np.vstack(parts).min(axis=0), np.vstack(parts).max(axis=0)
        shift = np.array([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]])
        parts = [p + shift for p in parts]
        mesh.apply_translation(shift)
    else:
        rest_on_table(mesh)
    mass = object_mass(urdf)
    note += (f"; simulated as its {len(parts)} collision part{'s' if len(parts) > 1 else ''}" if parts
             else "; no collision mesh") + (
        "; URDF mass" if mass is not None else "") + "; most probable stable pose"
    return mesh, parts, mass, f"urdf:{rel} ({note})"


def _model_folders(folder: pathlib.Path) -> dict[str, pathlib.Path]:
    """pybullet-object-models' layout: ``<Name>/model.urdf`` per object (hidden and
    ``_``-prefixed folders such as __pycache__ skipped).  {} when no subfolder has a
    model.urdf; a subfolder without one raises :class:`ObjectLoadError`."""
    subs = sorted(d for d in folder.iterdir() if d.is_dir() and not d.name.startswith((".", "_")))
    with_model = [d for d in subs if (d / "model.urdf").is_file()]
    if not with_model:
        return {}
    lacking = [d for d in subs if d not in with_model]
    if lacking:
        raise ObjectLoadError(f"prepare.shift_objects: {lacking[0]}: no model.urdf (expected one per "
                              f"subfolder, as in pybullet-object-models' ycb_objects/)")
    return {d.name: d / "model.urdf" for d in with_model}


SHIFT_EXPECTED = ("mesh / URDF files, or subfolders each with a model.urdf "
                  "(pybullet-object-models' ycb_objects/)")


def folder_objects(folder, n: int, split: str = "shift") -> list[ObjectSpec]:
    """The first ``n`` objects (sorted by name) of a folder (metres, real size: never
    rescaled), named ``<split>_<name>``, category ``<name>``:

    - a folder of object files (:func:`l2g.objects.load_object_folder`; name = the
      file stem): a mesh is made solid, turned to its most probable stable pose and
      put at rest; a URDF keeps its mass and collision parts (:func:`_urdf_object`);
    - else pybullet-object-models' layout, ``<Name>/model.urdf`` per object (its
      ``ycb_objects/``; name = the folder's in snake case, ``YcbBanana`` ->
      ``ycb_banana``), each as :func:`_urdf_object`.

    A missing folder, a subfolder without model.urdf, or no object at all raises
    :class:`ObjectLoadError` (one line, the path)."""
    folder = pathlib.Path(folder)
    if not folder.is_dir():
        raise ObjectLoadError(f"prepare.shift_objects: {folder}: no such folder (expected "
                              f"'procedural' or a folder of {SHIFT_EXPECTED})")
    files = load_object_folder(folder)
    # object files at the top level win; subfolders are only looked at without them
    entries = files or {_snake(name): urdf for name, urdf in _model_folders(folder).items()}
    if not entries and n:
        raise ObjectLoadError(f"prepare.shift_objects: {folder}: no object (expected {SHIFT_EXPECTED})")
    specs = []
    for stem, path in sorted(entries.items())[:n]:
        cat = "".join(ch if ch.isalnum() else "_" for ch in stem)
        try:
            if path.suffix.lower() == ".urdf":
                mesh, parts, mass, source = _urdf_object(path, folder)
            else:
                mesh, note = make_solid(load_object(path), "auto")
                transforms, probs = trimesh.poses.compute_stable_poses(mesh)
                mesh.apply_transform(transforms[int(np.argmax(probs))])
                mesh, parts, mass, source = rest_on_table(mesh), None, None, f"folder:{path.name} ({note})"
        except ObjectLoadError as exc:
            raise _param_error("shift_objects", exc) from None
        specs.append(ObjectSpec(f"{split}_{cat}", cat, split, source, mesh, parts=parts, mass=mass))
    return specs


def benchmark_objects(seed: int, n_train: int = 195, n_test: int = 30, n_shift: int = 15,
                      objects="procedural", shift_objects="procedural") -> list[ObjectSpec]:
    """The benchmark's objects: ``n_train`` + ``n_test`` objects of GPNet's categories
    and ``n_shift`` domain-shift objects.  ``objects`` "procedural" (names
    ``<category>_<NNN>``, numbered through train then test) or a GPNet-simulator
    ``gpnet_data/`` folder (:func:`gpnet_objects`); ``shift_objects`` "procedural"
    (names ``shift_<category>_<NNN>``) or a folder of meshes / URDFs or of
    ``<Name>/model.urdf`` subfolders such as pybullet-object-models' ``ycb_objects/``
    (:func:`folder_objects`)."""
    seed = _check_count("seed", seed)
    n_train, n_test, n_shift = (_check_count(k, v) for k, v in
                                (("n_train", n_train), ("n_test", n_test), ("n_shift", n_shift)))
    specs = []
    if str(objects) != "procedural":
        specs += gpnet_objects(objects, n_train, n_test)
        n_train = n_test = 0
    if str(shift_objects) != "procedural":
        shift = folder_objects(shift_objects, n_shift)
        n_shift = 0
    else:
        shift = []
    numbered = dict.fromkeys(CATEGORIES, 0)
    for split, n in (("train", n_train), ("test", n_test)):
        for ci, (cat, count) in enumerate(zip(CATEGORIES, _per_category(n))):
            for k in range(count):
                key = [seed, SPLIT_CODES[split], ci, k]
                mesh = make_object(cat, np.random.default_rng(key))
                specs.append(ObjectSpec(f"{cat}_{numbered[cat]:03d}", cat, split,
                                        f"procedural:{cat} seed={key}", mesh))
                numbered[cat] += 1
    shift_numbered: dict[str, int] = {}
    for i in range(n_shift):  # beyond 15 the list repeats with fresh draws
        cat, source, method, up = _SHIFT_ITEMS[i % len(_SHIFT_ITEMS)]
        key = [seed, SPLIT_CODES["shift"], i]
        rng = np.random.default_rng(key)
        if method is None:
            mesh, src = make_object(source, rng), f"procedural:{source} seed={key}"
        else:
            mesh, src = _external(source, method, up, rng, _SIZE_RANGES.get(cat, SIZE_RANGE))
        k = shift_numbered.get(cat, 0)
        shift_numbered[cat] = k + 1
        specs.append(ObjectSpec(f"shift_{cat}_{k:03d}", cat, "shift", src, mesh))
    names = [s.name for s in specs + shift]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"object name {dup[0]!r} appears twice among the benchmark objects")
    blank = [s.name for s in specs + shift if not s.category]
    if blank:  # per-category tables must never show an empty category
        raise ValueError(f"object {blank[0]!r} has no category")
    return specs + shift


def pretraining_shapes(seed: int, n: int) -> list[trimesh.Trimesh]:
    """``n`` unlabelled shapes for self-supervised pretraining: pybullet_data's
    random_urdfs objects (1000 random blobs) in an order drawn from ``seed``, their
    overlapping parts united, rescaled to a random 5-12 cm largest side, at rest.
    Beyond 1000 the order repeats with new sizes.  Never a benchmark object."""
    seed, n = _check_count("seed", seed), _check_count("n", n)
    root = _pybullet_dir() / "random_urdfs"
    names = sorted(d.name for d in root.iterdir() if (d / f"{d.name}.obj").is_file())
    rng = np.random.default_rng([seed, SPLIT_CODES["pretrain"]])
    order = rng.permutation(len(names))
    shapes = []
    for i in itertools.count():
        if len(shapes) == n:
            return shapes
        if i >= len(names) and not shapes:
            raise ObjectLoadError(f"{root}: no readable random_urdfs mesh")
        name = names[order[i % len(names)]]
        try:
            mesh, _ = make_solid(load_object(root / name / f"{name}.obj"), "auto")
        except ObjectLoadError:  # a few files are broken (168.obj has NaN vertices)
            continue
        mesh.apply_scale(rng.uniform(*SIZE_RANGE) / mesh.extents.max())
        shapes.append(rest_on_table(mesh))


# --------------------------------------------------------------------------- writing
def _fmt(x: float) -> str:
    """Fixed 10 nm precision, without a sign on zero."""
    s = f"{x:.8f}"
    return "0.00000000" if s == "-0.00000000" else s


def _obj_text(mesh: trimesh.Trimesh) -> str:
    """A minimal, deterministic OBJ (vertices and 1-based triangles only)."""
    lines = [f"v {_fmt(x)} {_fmt(y)} {_fmt(z)}" for x, y, z in mesh.vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in mesh.faces]
    return "\n".join(lines) + "\n"


def _urdf_text(name: str, mass: float, com) -> str:
    # GPNet-style: one link, inertia 0.001, the inertial origin the mesh's centre of
    # mass; the watertight OBJ as visual mesh, its convex decomposition as collision.
    mesh = f'<mesh filename="{name}.obj" scale="1 1 1"/>'
    parts = f'<mesh filename="{name}_vhacd.obj" scale="1 1 1"/>'
    return f"""<?xml version="1.0"?>
<robot name="{name}">
  <link name="base_link">
    <contact>
      <lateral_friction value="0.5"/>
      <rolling_friction value="0.1"/>
      <spinning_friction value="0.1"/>
    </contact>
    <inertial>
      <origin xyz="{_fmt(com[0])} {_fmt(com[1])} {_fmt(com[2])}" rpy="0 0 0"/>
      <mass value="{mass:.10g}"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry>
        {mesh}
      </geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry>
        {parts}
      </geometry>
    </collision>
  </link>
</robot>
"""


def write_objects(specs, out_dir, density: float | None = None, decompose: bool = True) -> pd.DataFrame:
    """Write ``<name>.obj``, ``<name>_vhacd.obj``, ``<name>.urdf`` per object and
    ``objects.csv`` into ``out_dir``; returns the table.  Mass: the object's own when
    it came with one (GPNet's URDF), else numerically 2 * volume (m^3), GPNet's
    convention, or ``density`` (kg/m^3) * volume when given.  The decomposition is the
    object's own parts, else V-HACD's (:func:`l2g.objects.decompose.decompose`;
    ``decompose=False`` leaves it to the caller, e.g. a pool of workers)."""
    from .decompose import decompose as vhacd
    from .decompose import write_parts
    if density is not None and not density > 0:
        raise ValueError(f"density must be positive (kg/m^3), got {density!r}")
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for spec in specs:
        volume = float(spec.mesh.volume)
        mass = 2.0 * volume if density is None else float(density) * volume
        if spec.mass is not None and density is None:
            mass = float(spec.mass)
        atomic.write_text(out / f"{spec.name}.obj", _obj_text(spec.mesh))
        if spec.parts is not None:
            write_parts(spec.parts, out / f"{spec.name}_vhacd.obj")
        elif decompose:
            write_parts(vhacd(spec.mesh), out / f"{spec.name}_vhacd.obj")
        atomic.write_text(out / f"{spec.name}.urdf", _urdf_text(spec.name, mass, spec.mesh.center_mass))
        ex, ey, ez = spec.mesh.extents
        rows.append(dict(name=spec.name, category=spec.category, split=spec.split, source=spec.source,
                         extent_x=ex, extent_y=ey, extent_z=ez, volume=volume, mass=mass))
    columns = ["name", "category", "split", "source", "extent_x", "extent_y", "extent_z", "volume", "mass"]
    table = pd.DataFrame(rows, columns=columns)
    atomic.write_csv(table, out / "objects.csv")
    return table
