"""Simulate many grasps on many objects, optionally over a pool of processes.

Work is cut into chunks of at most ``CHUNK`` grasps of one object.  Each worker
keeps the world of the object it simulated last and reuses it while chunks of the
same object keep coming; a grasp's verdict does not depend on which worker ran it or
on what ran before (the world is restored bit for bit), so ``workers=1`` and
``workers=N`` give the same statuses, and so do the backends (``local``, ``ray``:
:mod:`l2g.sim.backend`).
"""
from __future__ import annotations

import numpy as np
import trimesh
from tqdm.auto import tqdm

from l2g.sim.backend import check_backend, check_workers, run_tasks
from l2g.sim.protocol import (FAST_SOLVER_ITERATIONS, MODES, PROTOCOL_OFFSET, check_offset, protocol_pose, run_batch,
                              validate_grasps)
from l2g.sim.world import ObjectSpec, World, object_spec

CHUNK = 64

# per-process state of a pool worker
_SPECS: dict[str, ObjectSpec] = {}
_WORLD: tuple[str, World] | None = None


def _init_worker(specs: dict[str, ObjectSpec] | None) -> None:
    """Set a worker's objects (None: none; closes the world kept from a last run)."""
    global _SPECS, _WORLD
    if _WORLD is not None:
        _WORLD[1].close()
    _SPECS, _WORLD = specs or {}, None


def _world_for(name: str) -> World:
    global _WORLD
    if _WORLD is None or _WORLD[0] != name:
        if _WORLD is not None:
            _WORLD[1].close()
        _WORLD = (name, World(_SPECS[name], FAST_SOLVER_ITERATIONS))
    return _WORLD[1]


def _run_chunk(task):
    name, index, centers, quats, mode, precheck = task
    world = _world_for(name) if mode == "fast" else None
    return index, run_batch(_SPECS[name], centers, quats, mode, precheck, world)


def _check_workers(workers: int) -> int:
    return check_workers(workers)


def simulate_shapes(meshes: dict[str, trimesh.Trimesh | None], shapes, centers, quats, widths=None,
                    masses: dict[str, float | None] | None = None, workers: int = 1,
                    progress: bool = True, *, precheck: bool = True,
                    mode: str = "fast", parts: dict | None = None,
                    offset: float = PROTOCOL_OFFSET, backend: str = "local",
                    ray_address: str | None = None) -> np.ndarray:
    """Statuses (N,) int8 of grasps on several objects, each in its own frame at rest.

    ``shapes[i]`` names the object (a key of ``meshes``) of grasp i; ``centers`` (N, 3)
    are contact midpoints and ``quats`` (N, 4) w,x,y,z, in that object's frame; each
    grasp is simulated at the protocol pose ``centre + offset * Z``
    (:func:`l2g.sim.protocol.protocol_pose`; GPNet's 15 mm by default, 0 = as given).
    ``widths`` are checked for shape but not used: the gripper always starts fully
    open, as in GPNet.  ``parts`` maps names to convex decompositions (lists of vertex
    arrays, e.g. :func:`l2g.objects.load_collision_parts`); an object without parts is
    simulated as its mesh's convex hull.  ``masses`` maps names to masses in kg
    (missing or None: GPNet's 2 x volume).  ``workers`` > 1 runs a pool of that many
    processes; ``mode`` is ``"fast"`` or ``"reference"`` (see :mod:`l2g.sim.protocol`).
    ``backend``: ``"local"`` (this machine) or ``"ray"`` (Ray tasks on the cluster at
    ``ray_address`` / ``$RAY_ADDRESS``, else a local Ray instance of ``workers`` CPUs);
    the statuses are the same on either (:mod:`l2g.sim.backend`).
    """
    workers = _check_workers(workers)
    check_backend(backend)
    offset = check_offset(offset)
    if mode not in MODES:
        raise ValueError(f"unknown simulation mode {mode!r} (expected one of {MODES})")
    centers, quats = validate_grasps(centers, quats, widths)
    centers = protocol_pose(centers, quats, offset)
    shapes = np.asarray(shapes, dtype=str)
    if shapes.shape != (len(centers),):
        raise ValueError(f"shapes must have shape ({len(centers)},), got {shapes.shape}")
    unknown = sorted(set(shapes.tolist()) - set(meshes))
    if unknown:
        raise ValueError(f"unknown shape {unknown[0]!r} (not among the {len(meshes)} objects given)")
    masses, parts = masses or {}, parts or {}
    specs = {name: object_spec(meshes[name], masses.get(name), parts=parts.get(name))
             for name in sorted(set(shapes.tolist()))}

    tasks = []
    for name in specs:
        idx = np.flatnonzero(shapes == name)
        for start in range(0, len(idx), CHUNK):
            part = idx[start:start + CHUNK]
            tasks.append((name, part, centers[part], quats[part], mode, precheck))
    left = {name: int(np.sum(shapes == name)) for name in specs}   # grasps not yet simulated

    out = np.empty(len(centers), dtype=np.int8)
    done = np.zeros(len(centers), dtype=bool)
    with tqdm(total=len(centers), disable=not progress, desc="simulate", unit="grasp") as bar:
        for t, (index, status) in run_tasks(_run_chunk, tasks, workers=workers, backend=backend,
                                            address=ray_address, initializer=_init_worker, shared=specs):
            if done[index].any():      # a retried task's result is taken once, never twice
                raise RuntimeError(f"grasps {index[done[index]][:3].tolist()} were simulated twice")
            out[index], done[index] = status, True
            left[tasks[t][0]] -= len(index)
            bar.update(len(index))
            bar.set_postfix(objects=f"{sum(v == 0 for v in left.values())}/{len(left)}", refresh=False)
    if not done.all():
        raise RuntimeError(f"{int((~done).sum())} grasps were not simulated")
    return out


def simulate_grasps(mesh: trimesh.Trimesh | None, centers, quats, widths=None, *,
                    mass: float | None = None, workers: int = 1, progress: bool = False,
                    precheck: bool = True, mode: str = "fast", parts=None,
                    offset: float = PROTOCOL_OFFSET, backend: str = "local",
                    ray_address: str | None = None) -> np.ndarray:
    """Statuses (N,) int8 (:class:`l2g.sim.Status` values) of grasps on one object.

    The object rests in its own frame on the plane z = 0; ``centers`` (N, 3) (contact
    midpoints, simulated at ``centre + offset * Z``, GPNet's protocol pose) and
    ``quats`` (N, 4) w,x,y,z are in that frame.  ``parts``: the object's convex
    decomposition (None: the mesh's convex hull).  ``widths`` are accepted for the
    grasp format only (GPNet's gripper always starts fully open).  ``mass`` in kg,
    None = GPNet's (twice the volume in m^3, inertia 0.001).  ``precheck`` decides
    placement collisions and missed objects geometrically, without stepping.
    ``backend``, ``ray_address``: where it runs (:func:`simulate_shapes`).
    """
    n = len(np.asarray(centers))
    return simulate_shapes({"object": mesh}, np.full(n, "object"), centers, quats, widths,
                           masses={"object": mass}, workers=workers, progress=progress,
                           precheck=precheck, mode=mode, parts={"object": parts},
                           offset=offset, backend=backend, ray_address=ray_address)
