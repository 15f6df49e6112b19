"""Convex decomposition of objects for the simulator (GPNet's ``processed/*.obj``).

GPNet simulates every object as a V-HACD decomposition: an OBJ whose ``o`` groups
are convex parts, one convex hull each in PyBullet, so a bowl keeps its cavity and a
mug the space inside its wall.  :func:`decompose` runs the V-HACD built into pybullet
(``pybullet.vhacd``, no extra dependency; deterministic: the same mesh gives the same
parts, byte for byte) and :func:`write_parts` / :func:`l2g.objects.loader.read_obj_parts`
store and read such files.  The watertight mesh stays what rendering and annotation use.
"""
from __future__ import annotations

import os
import pathlib
import tempfile

import numpy as np
import trimesh

from l2g import atomic

#: V-HACD settings: pybullet's defaults but a 50k-voxel grid (as fine as GPNet's parts
#: on our 5-15 cm objects, 2-4x faster than 100k) and at most 32 vertices per hull.
VHACD_PARAMS = dict(resolution=50000, concavity=0.0025, maxNumVerticesPerCH=32,
                    minVolumePerCH=0.0001)


def _fmt(x: float) -> str:
    s = f"{x:.8f}"
    return "0.00000000" if s == "-0.00000000" else s


def parts_obj_text(parts) -> str:
    """OBJ text with one ``o part<k>`` group per convex part (its hull's triangles)."""
    lines, base = [], 1
    for k, verts in enumerate(parts):
        hull = trimesh.Trimesh(np.asarray(verts, float)).convex_hull
        lines.append(f"o part{k}")
        lines += [f"v {_fmt(x)} {_fmt(y)} {_fmt(z)}" for x, y, z in hull.vertices]
        lines += [f"f {a + base} {b + base} {c + base}" for a, b, c in hull.faces]
        base += len(hull.vertices)
    return "\n".join(lines) + "\n"


def write_parts(parts, path) -> None:
    """Write convex parts (each (k, 3) vertices) as an OBJ with ``o`` groups."""
    atomic.write_text(path, parts_obj_text(parts))


class _Silenced:
    """Redirect the C-level stdout / stderr (V-HACD prints its progress) to /dev/null."""

    def __enter__(self):
        self._saved = [os.dup(1), os.dup(2)]
        self._null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(self._null, 1)
        os.dup2(self._null, 2)

    def __exit__(self, *exc):
        for fd, saved in zip((1, 2), self._saved):
            os.dup2(saved, fd)
            os.close(saved)
        os.close(self._null)


def decompose(mesh: trimesh.Trimesh) -> list[np.ndarray]:
    """Convex parts (vertex arrays, object frame) of a watertight mesh by V-HACD."""
    import pybullet as pb

    from l2g.objects.loader import read_obj_parts

    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError("decompose needs a non-empty triangle mesh")
    with tempfile.TemporaryDirectory() as tmp:
        src, out, log = (os.path.join(tmp, n) for n in ("in.obj", "out.obj", "log.txt"))
        lines = [f"v {_fmt(x)} {_fmt(y)} {_fmt(z)}" for x, y, z in mesh.vertices]
        lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in mesh.faces]
        pathlib.Path(src).write_text("\n".join(lines) + "\n")
        import sys
        sys.stdout.flush()
        sys.stderr.flush()
        with _Silenced():
            pb.vhacd(src, out, log, **VHACD_PARAMS)
        parts = read_obj_parts(out) if os.path.isfile(out) else []
    if not parts:  # V-HACD found nothing (a degenerate mesh): one hull
        parts = [np.asarray(mesh.convex_hull.vertices, float)]
    return parts


def simulation_parts(path) -> list[np.ndarray]:
    """The convex parts the simulator builds an object file from.

    A URDF: its collision mesh's ``o`` parts (GPNet's ``processed/*.obj``, l2g's
    ``<name>_vhacd.obj``).  A mesh file: ``<stem>_vhacd.obj`` beside it when there is
    one, else the OBJ's own ``o`` parts when it has several, else its V-HACD
    decomposition (computed now, not cached).
    """
    from l2g.objects.loader import load_collision_parts, load_object

    path = pathlib.Path(path)
    if path.suffix.lower() == ".urdf":
        return load_collision_parts(path)
    cached = path.with_name(f"{path.stem}_vhacd.obj")
    if cached.is_file() and cached != path:
        return load_collision_parts(cached)
    if path.suffix.lower() == ".obj":
        parts = load_collision_parts(path)
        if len(parts) > 1:
            return parts
    return decompose(load_object(path))
