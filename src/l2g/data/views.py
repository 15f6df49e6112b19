"""Depth views of one object on the table, and the point clouds made from them.

Camera (GPNet's, see ``docs/data.md``): a 320 x 240 pinhole with f = 350 px and the
principal point at (160, 120).  Poses are camera-to-world (position, quaternion
w, x, y, z), OpenGL / Blender style: the camera looks along its own -z axis with +y
up.  Pixel (u, v) (u the column, v the row, integer indices from 0) with depth d,
metres along the optical axis, is the camera-frame point::

    ((u - cx) d / fx,  -(v - cy) d / fy,  -d)        then   R(q) p + position

which is exactly GPNet's and L2G's back-projection (integer pixel indices, no half
pixel shift).  :func:`render_depth` casts its rays through the same image points,
so a render -> :func:`depth_to_cloud` round trip lands on the mesh surface.

Background: rays that hit nothing (neither object nor table) get
:data:`BACKGROUND` = 1e10 m, the far value Blender writes in GPNet's EXRs.  Readers
treat any depth that is not finite or outside (0, :data:`MAX_VALID_DEPTH`) as
invalid (GPNet drops points with a coordinate beyond 100 m).

Cleaning (:func:`clean_cloud`): table points (z <= 2 mm) dropped, the cloud cropped
to |x|, |y| <= 0.11 m and z <= 0.22 m (GPNet's workspace), then statistical outlier
removal (open3d).  Networks see ``cloud / NORMALIZER``.

Quaternions and rotations come from :mod:`l2g.geometry`.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from l2g.geometry import matrix_to_quat, normalize, quat_to_matrix

WIDTH = 320
HEIGHT = 240
FOCAL = 350.0
CX = 160
CY = 120
#: Divide world-frame clouds by this to get the network's normalised frame.
NORMALIZER = np.array([0.11, 0.11, 0.22])
#: A grasp contact this close to a view point is visible (metres; L2G and GPNet, 3.5 mm).
CONTACT_TOLERANCE = 0.0035
#: Workspace crop: |x| <= 0.11, |y| <= 0.11, z <= 0.22 (metres).
CROP = (0.11, 0.11, 0.22)
#: Points at or below this height belong to the table (metres).
TABLE_Z = 0.002
#: Depth written for rays that hit nothing (Blender's far value in GPNet's EXRs).
BACKGROUND = 1e10
#: Depths at or beyond this are invalid (GPNet drops coordinates beyond 100 m).
MAX_VALID_DEPTH = 100.0
#: Default point the cameras look at (metres): above the table centre.
DEFAULT_TARGET = (0.0, 0.0, 0.04)
#: Half side of the square table quad at z = 0 in the rendered scene (metres).
TABLE_HALF_SIZE = 5.0


def intrinsics(fx: float = FOCAL, fy: float = FOCAL, cx: float = CX, cy: float = CY
               ) -> np.ndarray:
    """3 x 3 calibration matrix K (what ``CameraInfo.npy`` stores, flattened)."""
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def _split_k(K) -> tuple[float, float, float, float]:
    if K is None:
        return FOCAL, FOCAL, float(CX), float(CY)
    K = np.asarray(K, dtype=np.float64).reshape(3, 3)
    return K[0, 0], K[1, 1], K[0, 2], K[1, 2]


def _pose(position, quat) -> tuple[np.ndarray, np.ndarray]:
    position = np.asarray(position, dtype=np.float64).reshape(-1)
    quat = np.asarray(quat, dtype=np.float64).reshape(-1)
    if position.shape != (3,) or quat.shape != (4,):
        raise ValueError(f"camera pose must be position (3,) and quaternion (4,), "
                         f"got {position.shape} and {quat.shape}")
    if not (np.all(np.isfinite(position)) and np.all(np.isfinite(quat))) \
            or np.linalg.norm(quat) < 1e-9:
        raise ValueError("camera pose must be finite with a non-zero quaternion")
    return position, quat_to_matrix(quat)


# --------------------------------------------------------------------------- poses
def look_at(positions: np.ndarray, target=DEFAULT_TARGET) -> np.ndarray:
    """Quaternions (V, 4) w,x,y,z of cameras at ``positions`` (V, 3) looking at ``target``.

    OpenGL convention: camera -z towards the target, camera +y as close to world +z
    as possible (image "up" is world up); a camera straight above the target uses
    world +y as its image up.
    """
    positions = np.atleast_2d(np.asarray(positions, dtype=np.float64))
    back = positions - np.asarray(target, dtype=np.float64)
    if np.any(np.linalg.norm(back, axis=-1) < 1e-9):
        raise ValueError("a camera sits on its target")
    z = normalize(back)
    x = np.cross(np.array([0.0, 0.0, 1.0]), z)
    overhead = np.linalg.norm(x, axis=-1) < 1e-8
    x[overhead] = np.cross(np.array([0.0, 1.0, 0.0]), z[overhead])
    x = normalize(x)
    y = np.cross(z, x)
    return matrix_to_quat(np.stack([x, y, z], axis=-1))


def _icosphere_directions(n_views: int, min_elevation_deg: float) -> np.ndarray:
    import trimesh

    sin_min = np.sin(np.radians(min_elevation_deg))
    for sub in range(8):
        v = np.asarray(trimesh.creation.icosphere(subdivisions=sub).vertices, np.float64)
        v = v[v[:, 2] >= sin_min - 1e-12]
        if len(v) >= n_views:
            # Fixed order (by elevation, then azimuth) so the seeded pick below does
            # not depend on trimesh's vertex numbering.
            az = np.arctan2(v[:, 1], v[:, 0])
            order = np.lexsort((np.round(az, 9), np.round(v[:, 2], 9)))
            return normalize(v[order])
    raise ValueError(f"n_views={n_views} exceeds the icosphere directions available")


def camera_poses(n_views: int, rng=0, dist_range=(0.4, 0.6), min_elevation_deg: float = 15.0,
                 target=DEFAULT_TARGET) -> tuple[np.ndarray, np.ndarray]:
    """Camera-to-world poses on the upper hemisphere, looking at ``target``.

    Directions are vertices of the smallest icosphere (subdivision 0, 1, 2, ...:
    2562 vertices at subdivision 4, 961 of them at >= 15 deg elevation, GPNet's
    ~1000 views) with at least ``n_views`` vertices at elevation >=
    ``min_elevation_deg``; ``n_views`` of them are picked in a seeded random order,
    each at a distance drawn uniformly from ``dist_range`` (metres) from ``target``.

    Returns positions (V, 3) and quaternions (V, 4) w,x,y,z, both float64 holding
    float32-representable values (``CameraInfo.npy`` stores float32, so what is
    rendered is exactly what is read back).
    """
    if int(n_views) != n_views or n_views < 1:
        raise ValueError(f"n_views must be a positive integer, got {n_views!r}")
    lo, hi = float(dist_range[0]), float(dist_range[1])
    if not 0 < lo <= hi:
        raise ValueError(f"dist_range must satisfy 0 < lo <= hi, got {dist_range!r}")
    rng = np.random.default_rng(rng)
    dirs = _icosphere_directions(int(n_views), min_elevation_deg)
    pick = rng.permutation(len(dirs))[: int(n_views)]
    dist = rng.uniform(lo, hi, size=int(n_views))
    positions = np.asarray(target, np.float64) + dirs[pick] * dist[:, None]
    positions = positions.astype(np.float32).astype(np.float64)
    quats = look_at(positions, target).astype(np.float32).astype(np.float64)
    return positions, quats


# --------------------------------------------------------------------------- rendering
def _mesh_arrays(mesh) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(mesh, (tuple, list)) and len(mesh) == 2:
        vertices, faces = mesh
    elif hasattr(mesh, "vertices") and hasattr(mesh, "faces"):
        vertices, faces = mesh.vertices, mesh.faces
    else:
        raise ValueError("mesh must be a trimesh.Trimesh or a (vertices, faces) pair")
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or faces.ndim != 2 \
            or faces.shape[1] != 3 or len(faces) == 0:
        raise ValueError(f"mesh must have (V, 3) vertices and (F, 3) faces, got "
                         f"{vertices.shape} and {faces.shape}")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise ValueError("mesh faces index missing vertices")
    return vertices, faces.astype(np.int64)


def _pixel_rays(fx, fy, cx, cy, width, height) -> np.ndarray:
    """Camera-frame ray directions (H*W, 3) with z = -1, row-major over (v, u)."""
    u, v = np.meshgrid(np.arange(width, dtype=np.float64),
                       np.arange(height, dtype=np.float64))
    return np.stack([(u - cx) / fx, -(v - cy) / fy, -np.ones_like(u)], -1).reshape(-1, 3)


class DepthRenderer:
    """Ray-casting depth renderer of one mesh on the table plane z = 0.

    Builds the open3d scene once; :meth:`render` then costs a few ms per view.
    ``table=False`` leaves the table out (the background then shows below it).
    """

    def __init__(self, mesh, table: bool = True, K=None, width: int = WIDTH,
                 height: int = HEIGHT):
        import open3d as o3d

        self._o3d = o3d
        vertices, faces = _mesh_arrays(mesh)
        self.width, self.height = int(width), int(height)
        self._dirs = _pixel_rays(*_split_k(K), self.width, self.height)
        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(o3d.core.Tensor(vertices.astype(np.float32)),
                                 o3d.core.Tensor(faces.astype(np.uint32)))
        if table:
            s = TABLE_HALF_SIZE
            tv = np.array([[-s, -s, 0], [s, -s, 0], [s, s, 0], [-s, s, 0]], np.float32)
            tf = np.array([[0, 1, 2], [0, 2, 3]], np.uint32)
            self.scene.add_triangles(o3d.core.Tensor(tv), o3d.core.Tensor(tf))

    def render(self, position, quat) -> np.ndarray:
        """Depth (H, W) float32, metres along the optical axis; misses = BACKGROUND."""
        position, rot = _pose(position, quat)
        dirs = self._dirs @ rot.T
        rays = np.empty((len(dirs), 6), np.float32)
        rays[:, :3] = position
        rays[:, 3:] = dirs
        hit = self.scene.cast_rays(self._o3d.core.Tensor(rays))["t_hit"].numpy()
        # The camera-frame direction has z = -1, so the ray parameter is the depth.
        depth = np.where(np.isfinite(hit), hit, BACKGROUND).astype(np.float32)
        return depth.reshape(self.height, self.width)


def render_depth(mesh, position, quat, table: bool = True) -> np.ndarray:
    """Depth image (240, 320) float32 of ``mesh`` on the table seen from one pose.

    For many views of the same mesh build one :class:`DepthRenderer` instead.
    """
    return DepthRenderer(mesh, table=table).render(position, quat)


# --------------------------------------------------------------------------- clouds
def valid_depth(depth: np.ndarray) -> np.ndarray:
    """Mask of the pixels holding a real measurement."""
    depth = np.asarray(depth)
    with np.errstate(invalid="ignore"):
        return np.isfinite(depth) & (depth > 0) & (depth < MAX_VALID_DEPTH)


def depth_to_cloud(depth: np.ndarray, position, quat, K=None) -> np.ndarray:
    """World-frame points (P, 3) float64 of the valid pixels, in row-major pixel order.

    ``K`` is the 3 x 3 (or flat 9) calibration matrix; ``None`` means GPNet's camera.
    """
    depth = np.asarray(depth)
    if depth.ndim != 2:
        raise ValueError(f"depth must be a 2-D image, got shape {depth.shape}")
    position, rot = _pose(position, quat)
    fx, fy, cx, cy = _split_k(K)
    v, u = np.nonzero(valid_depth(depth))
    d = depth[v, u].astype(np.float64)
    cam = np.stack([(u - cx) * d / fx, -(v - cy) * d / fy, -d], axis=-1)
    return cam @ rot.T + position


def crop_mask(points: np.ndarray) -> np.ndarray:
    """Points above the table and inside GPNet's workspace."""
    p = np.asarray(points)
    return ((p[:, 2] > TABLE_Z) & (np.abs(p[:, 0]) <= CROP[0])
            & (np.abs(p[:, 1]) <= CROP[1]) & (p[:, 2] <= CROP[2]))


def clean_cloud(points: np.ndarray, rng=None, nb_neighbors: int = 16, std_ratio: float = 4.0,
                return_index: bool = False):
    """Drop table points, crop to the workspace, prune statistical outliers.

    Outliers: open3d's statistical outlier removal (a point goes when its mean
    distance to its ``nb_neighbors`` nearest neighbours exceeds the cloud's mean by
    more than ``std_ratio`` standard deviations); deterministic, ``rng`` is unused
    (kept for a uniform signature).  ``std_ratio=None`` skips that step.  The
    default 4.0 is deliberately mild: on a noiseless render it drops ~0.3 % of the
    points, where open3d's usual 2.0 drops ~8 % (whole faces seen at grazing angles,
    whose points are sparse), and with them contacts the grasps need.  Returns
    the kept points (K, 3) in their input order, and their indices if asked.
    """
    del rng
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must be (P, 3), got {points.shape}")
    keep = np.nonzero(crop_mask(points))[0]
    if std_ratio is not None and len(keep) > nb_neighbors:
        import open3d as o3d

        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points[keep]))
        _, inliers = pcd.remove_statistical_outlier(nb_neighbors=int(nb_neighbors),
                                                    std_ratio=float(std_ratio))
        keep = keep[np.sort(np.asarray(inliers, dtype=np.int64))]
    return (points[keep], keep) if return_index else points[keep]


def render_view(mesh, position, quat) -> np.ndarray:
    """Rendered, back-projected and cleaned world-frame cloud (P, 3) of one view."""
    return clean_cloud(depth_to_cloud(render_depth(mesh, position, quat), position, quat))


# --------------------------------------------------------------------------- grasps / sampling
def visible_grasps(cloud: np.ndarray, contacts: np.ndarray, tol: float = CONTACT_TOLERANCE,
                   details: bool = False):
    """Grasps seen in a view: a contact within ``tol`` metres of the cloud.

    Returns ``index`` (K,) int64 of the visible grasps (ascending) and ``swap`` (K,)
    bool, True where contact 1 is the visible one and contact 0 is not (the caller
    then swaps them so that c1 is the visible contact); contact 0 is preferred when
    both are visible.  With ``details=True`` also ``both`` (K,) bool (both contacts
    visible) and ``point`` (K,) int64: the cloud point nearest to the visible contact
    (contact 0 when both are).
    """
    contacts = np.asarray(contacts, dtype=np.float64)
    if contacts.ndim != 3 or contacts.shape[1:] != (2, 3):
        raise ValueError(f"contacts must be (N, 2, 3), got {contacts.shape}")
    cloud = np.asarray(cloud, dtype=np.float64).reshape(-1, 3)
    if len(cloud) == 0 or len(contacts) == 0:
        empty = np.zeros(0, np.int64), np.zeros(0, bool)
        return (*empty, np.zeros(0, bool), np.zeros(0, np.int64)) if details else empty
    tree = cKDTree(cloud)
    d0, i0 = tree.query(contacts[:, 0], k=1, distance_upper_bound=tol * (1 + 1e-9))
    d1, i1 = tree.query(contacts[:, 1], k=1, distance_upper_bound=tol * (1 + 1e-9))
    vis0, vis1 = d0 <= tol, d1 <= tol
    index = np.nonzero(vis0 | vis1)[0].astype(np.int64)
    swap = ~vis0[index]
    if not details:
        return index, swap
    point = np.where(swap, i1[index], i0[index]).astype(np.int64)
    return index, swap, (vis0 & vis1)[index], point


def sample_points(cloud: np.ndarray, n: int, rng=0, return_index: bool = False):
    """``n`` points of ``cloud``: without replacement, unless it has fewer than ``n``
    (then every point once plus random repeats).  Order is random (seeded)."""
    cloud = np.asarray(cloud)
    if len(cloud) == 0:
        raise ValueError("cannot sample points from an empty cloud")
    if int(n) != n or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    rng = np.random.default_rng(rng)
    n, m = int(n), len(cloud)
    if m >= n:
        idx = rng.choice(m, size=n, replace=False)
    else:
        idx = rng.permutation(np.concatenate([np.arange(m), rng.integers(0, m, n - m)]))
    return (cloud[idx], idx) if return_index else cloud[idx]
