"""Grasp candidates and their simulated labels, GPNet style (DESIGN 2.2).

Candidates are antipodal contact pairs on the mesh surface.  A point p is sampled
uniformly on the surface (area weighted) with its face normal n, and a ray leaves p
into the object in a random direction d inside the friction cone about -n (as in
Dex-Net's antipodal sampler: d = normalize(-n + r t), t a random unit tangent and r
uniform in [0, ``ray_spread`` * friction]).  Every surface point q where the ray
leaves the object within ``max_width`` is a possible opposite contact; a pair (p, q)
is kept when d lies inside both friction cones (half-angle atan(friction)), both
contacts are above ``min_contact_z`` and the width |q - p| is at most ``max_width``.

Which exit points become pairs is ``pair_mode``:

- ``"first"``: the first exit (where the ray first leaves the material).  On a
  hollow object (bowl, mug, can rim) that is the pinch of one thin wall: a rim
  grasp, which the simulator can take now that it simulates the object's convex
  decomposition (GPNet's protocol) rather than its hull.
- ``"farthest"``: the farthest exit that passes the tests, i.e. the pair across the
  whole body (through a cavity).
- ``"both"`` (default): both, the first before the farthest for each p (one pair
  when they coincide, as on any convex solid).

Each pair becomes 9 to 18 grasps (a random count per pair) with pitch angles
linearly spaced in [0, pi], i.e. cos pitch from 1 to -1, built by
:func:`l2g.geometry.contacts_to_grasp` (approach from the upper half-space).

Why some shapes have no pairs at all: an axis must be within atan(0.25) = 14.0 deg of
both contact normals, so a cone or a pyramid whose side faces lean more than 14 deg
from vertical has no antipodal pair between its sides (its base is at z = 0, below
``min_contact_z``); a tube lying on the table (banana, a flat torus) only has pairs
whose contacts are within about 0.24 of its radius of its equator height, i.e.
none above 1.5 cm when it is thinner than about 2.4 cm.
"""
from __future__ import annotations

import numpy as np
import trimesh

from l2g.geometry import contacts_to_grasp, grasp_to_contacts, normalize
from l2g.sim import PROTOCOL_OFFSET, simulate_grasps
from l2g.sim.gripper import MIN_WIDTH

_RAY_OFFSET = 1e-5      # start rays this far inside the surface (m)
_MAX_ROUNDS = 50        # rounds of surface sampling before giving up
_MAX_HITS = 64          # surface crossings followed along one ray at most
PAIR_MODES = ("first", "farthest", "both")


def _rng(rng) -> np.random.Generator:
    return rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)


def _sample_surface(mesh: trimesh.Trimesh, rng: np.random.Generator, n: int):
    """n points uniformly on the surface with the normals of their faces."""
    area = mesh.area_faces
    faces = rng.choice(len(area), size=n, p=area / area.sum())
    u, v = rng.random((2, n))
    flip = u + v > 1
    u, v = np.where(flip, 1 - u, u), np.where(flip, 1 - v, v)
    tri = mesh.triangles[faces]
    points = tri[:, 0] + u[:, None] * (tri[:, 1] - tri[:, 0]) + v[:, None] * (tri[:, 2] - tri[:, 0])
    return points, mesh.face_normals[faces]


def _cone_directions(axis: np.ndarray, rng: np.random.Generator, radius: float) -> np.ndarray:
    """Unit directions normalize(axis + r t): t a random unit vector orthogonal to
    ``axis`` (n, 3, unit), r uniform in [0, radius) (the cone's half-angle is atan(radius))."""
    n = len(axis)
    r, phi = radius * rng.random(n), 2 * np.pi * rng.random(n)
    if radius == 0:
        return axis.copy()
    helper = np.where((np.abs(axis[:, 0]) < 0.9)[:, None], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    t1 = normalize(np.cross(axis, helper))
    t2 = np.cross(axis, t1)
    return normalize(axis + (r * np.cos(phi))[:, None] * t1 + (r * np.sin(phi))[:, None] * t2)


class _RayCaster:
    """Ray hits on a mesh: open3d's RaycastingScene, else trimesh."""

    def __init__(self, mesh: trimesh.Trimesh):
        self.mesh = mesh
        try:
            import open3d as o3d
            self._o3d = o3d
            self._scene = o3d.t.geometry.RaycastingScene()
            self._scene.add_triangles(
                o3d.core.Tensor(np.asarray(mesh.vertices, np.float32)),
                o3d.core.Tensor(np.asarray(mesh.faces, np.uint32)))
        except ImportError:  # pragma: no cover - open3d is in the environment
            self._scene = None

    def first_hits(self, origins: np.ndarray, directions: np.ndarray):
        """(distance (n,) inf where no hit, face index (n,) -1 where no hit)."""
        if self._scene is not None:
            rays = np.hstack([origins, directions]).astype(np.float32)
            ans = self._scene.cast_rays(self._o3d.core.Tensor(rays))
            t = ans["t_hit"].numpy().astype(np.float64)
            face = ans["primitive_ids"].numpy().astype(np.int64)
            face[~np.isfinite(t)] = -1
            return t, face
        tri, ray, loc = self.mesh.ray.intersects_id(  # pragma: no cover
            origins, directions, multiple_hits=False, return_locations=True)
        t = np.full(len(origins), np.inf)
        face = np.full(len(origins), -1, dtype=np.int64)
        t[ray] = np.linalg.norm(loc - origins[ray], axis=1)
        face[ray] = tri
        return t, face

    def all_hits(self, origins: np.ndarray, directions: np.ndarray, max_t: float):
        """Every surface crossing within ``max_t`` of the origins, found by casting again
        just past each hit: (ray index (m,), distance (m,), face (m,)), sorted by ray,
        then distance."""
        idx = np.arange(len(origins))
        offset = np.zeros(len(origins))
        rays, dists, faces = [], [], []
        for _ in range(_MAX_HITS):
            if not len(idx):
                break
            t, face = self.first_hits(origins[idx] + offset[:, None] * directions[idx], directions[idx])
            total = offset + t
            hit = (face >= 0) & (total <= max_t)
            idx, total, face = idx[hit], total[hit], face[hit]
            rays.append(idx)
            dists.append(total)
            faces.append(face)
            offset = total + _RAY_OFFSET
        ray, dist, face = (np.concatenate(a) if a else np.zeros(0, dt)
                           for a, dt in ((rays, np.int64), (dists, np.float64), (faces, np.int64)))
        order = np.lexsort((dist, ray))
        return ray[order], dist[order], face[order]


def _select_pairs(ray: np.ndarray, good: np.ndarray, pair_mode: str) -> np.ndarray:
    """Indices of the hits that make pairs, in the order of their rays (first before
    farthest).  ``ray`` is sorted; ``good`` marks the hits passing every test."""
    if not len(ray):
        return np.zeros(0, np.int64)
    new_ray = np.r_[True, ray[1:] != ray[:-1]]
    first = np.flatnonzero(new_ray & good)            # the ray's first crossing, if it passes
    g = np.flatnonzero(good)
    far = g[np.r_[ray[g][1:] != ray[g][:-1], True]] if len(g) else g   # last passing one
    if pair_mode == "first":
        return first
    if pair_mode == "farthest":
        return far
    return np.union1d(first, far)                     # sorted = by ray, first before farthest


def sample_antipodal(mesh: trimesh.Trimesh, rng, n_pairs: int, friction: float = 0.25,
                     max_width: float = 0.085, min_contact_z: float = 0.015,
                     n_pitch: tuple[int, int] = (9, 18), pair_mode: str = "both",
                     ray_spread: float = 1.0) -> dict[str, np.ndarray]:
    """Antipodal grasp candidates on ``mesh`` (object frame, resting on z = 0).

    Returns ``centers`` (N, 3), ``quats`` (N, 4) w,x,y,z, ``widths`` (N,), ``contacts``
    (N, 2, 3) with ``contacts[:, 0] = centre - width/2 X`` and ``contacts[:, 1] =
    centre + width/2 X`` (X the gripper's closing axis), and ``cos`` (N,) pitch
    cosines.  ``n_pairs`` contact pairs are drawn (fewer if the surface offers too few
    within 50 sampling rounds) and each expands into a random number of grasps in
    ``n_pitch`` (inclusive).  ``pair_mode`` ("first", "farthest" or "both") says which
    exits of a ray make pairs (module docstring); ``ray_spread`` in [0, 1] is the
    fraction of the friction cone the rays are spread over (0: along -n only).
    Deterministic for a given ``rng`` seed.
    """
    if n_pairs < 0:
        raise ValueError(f"n_pairs must be >= 0, got {n_pairs}")
    lo, hi = n_pitch
    if not 1 <= lo <= hi:
        raise ValueError(f"n_pitch must be (low, high) with 1 <= low <= high, got {n_pitch}")
    if pair_mode not in PAIR_MODES:
        raise ValueError(f"pair_mode must be one of {', '.join(PAIR_MODES)}, got {pair_mode!r}")
    if not 0 <= ray_spread <= 1:
        raise ValueError(f"ray_spread must be in [0, 1], got {ray_spread}")
    if len(mesh.faces) == 0:
        raise ValueError("mesh has no faces")
    rng = _rng(rng)
    caster = _RayCaster(mesh)
    cos_cone = np.cos(np.arctan(friction))
    batch = max(256, 4 * n_pairs)
    found_p, found_q = [], []
    total = 0
    for _ in range(_MAX_ROUNDS):
        if total >= n_pairs:
            break
        p, n_p = _sample_surface(mesh, rng, batch)
        direction = _cone_directions(-n_p, rng, ray_spread * friction)
        ok_p = (np.sum(direction * -n_p, 1) >= cos_cone) & (p[:, 2] > min_contact_z)
        p, direction = p[ok_p], direction[ok_p]
        ray, t, face = caster.all_hits(p + _RAY_OFFSET * direction, direction, max_width)
        width = t + _RAY_OFFSET
        q = p[ray] + width[:, None] * direction[ray]
        good = ((np.sum(direction[ray] * mesh.face_normals[face], 1) >= cos_cone)  # cone at q
                & (width > MIN_WIDTH) & (width <= max_width) & (q[:, 2] > min_contact_z))
        pick = _select_pairs(ray, good, pair_mode)
        found_p.append(p[ray[pick]])
        found_q.append(q[pick])
        total += len(pick)
    c1 = np.concatenate(found_p)[:n_pairs] if found_p else np.zeros((0, 3))
    c2 = np.concatenate(found_q)[:n_pairs] if found_q else np.zeros((0, 3))

    counts = rng.integers(lo, hi + 1, size=len(c1))
    cos = np.concatenate([np.cos(np.linspace(0, np.pi, k)) for k in counts]) if len(c1) else np.zeros(0)
    centers, quats, widths = contacts_to_grasp(np.repeat(c1, counts, axis=0),
                                               np.repeat(c2, counts, axis=0), cos)
    # The grasp frame decides which contact is c1 (geometry's canonical closing axis).
    g1, g2, _ = grasp_to_contacts(centers, quats, widths)
    return {"centers": centers, "quats": quats, "widths": widths,
            "contacts": np.stack([g1, g2], axis=1).reshape(-1, 2, 3), "cos": cos}


def annotate(mesh: trimesh.Trimesh, rng, n_pairs: int, mass: float | None = None,
             workers: int = 1, progress: bool = False, parts=None,
             offset: float = PROTOCOL_OFFSET, **sample_kwargs) -> dict[str, np.ndarray]:
    """Candidates of :func:`sample_antipodal` labelled by the simulator.

    Adds ``status`` (N,) int8 (:class:`l2g.sim.Status`) and ``success`` (N,) bool to
    the candidate arrays.  ``mass`` in kg, None = GPNet's 2 x volume.  ``parts``: the
    object's convex decomposition (None: its convex hull).  The centres stay contact
    midpoints; each candidate is simulated at GPNet's protocol pose, ``offset``
    metres along its gripper z (:func:`l2g.sim.protocol_pose`).
    """
    cand = sample_antipodal(mesh, rng, n_pairs, **sample_kwargs)
    status = simulate_grasps(mesh, cand["centers"], cand["quats"], cand["widths"], mass=mass,
                             workers=workers, progress=progress, parts=parts, offset=offset)
    return {**cand, "status": status, "success": status == 0}
