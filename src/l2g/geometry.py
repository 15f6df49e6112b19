"""Grasp geometry: frames, conversions and distances.

Conventions (GPNet's ``parallel_simple`` gripper, used everywhere in l2g):

* Units are metres; the world z axis points up; objects rest on the plane z = 0.
* Quaternions are (w, x, y, z), unit norm.
* A grasp is (centre, quaternion, width).  In the gripper frame x is the closing
  axis, the fingers sit at x = -/+ width / 2 around the origin (the centre) and the
  palm lies along +z, so the gripper approaches the object along -z.
* Contacts: ``c1 = centre - width/2 * X`` and ``c2 = centre + width/2 * X`` with X
  the gripper x axis in the world.
* Pitch: flip X so that X_z >= 0 (a horizontal X towards +x, then +y), let ``tangentY = normalize(z_world x X)`` and
  ``tangentZ = X x tangentY``.  The gripper z axis is
  ``Z = cos * tangentY + sin * tangentZ`` with ``sin = +sqrt(1 - cos^2)``
  (palm above the contacts); ``cos = 0`` is a top-down grasp.  ``Y = Z x X``.
* The gripper is symmetric under a half turn about its z axis (X, Y -> -X, -Y),
  so a grasp and its flipped twin are the same grasp; :func:`rotation_angle`
  and :func:`grasp_distance` take the smaller of the two angles.

Every function is vectorized over a leading batch dimension (N, ...).
"""
from __future__ import annotations

import numpy as np

_EPS = 1e-9


def normalize(v: np.ndarray) -> np.ndarray:
    """Unit vectors along the last axis (zero vectors stay zero)."""
    v = np.asarray(v, dtype=np.float64)
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, _EPS)


# --------------------------------------------------------------------------- quaternions
def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(N, 4) w,x,y,z -> (N, 3, 3) rotation matrices (columns = frame axes)."""
    q = normalize(np.asarray(q, dtype=np.float64))
    w, x, y, z = np.moveaxis(q, -1, 0)
    m = np.empty(q.shape[:-1] + (3, 3))
    m[..., 0, 0] = 1 - 2 * (y * y + z * z)
    m[..., 0, 1] = 2 * (x * y - z * w)
    m[..., 0, 2] = 2 * (x * z + y * w)
    m[..., 1, 0] = 2 * (x * y + z * w)
    m[..., 1, 1] = 1 - 2 * (x * x + z * z)
    m[..., 1, 2] = 2 * (y * z - x * w)
    m[..., 2, 0] = 2 * (x * z - y * w)
    m[..., 2, 1] = 2 * (y * z + x * w)
    m[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return m


def matrix_to_quat(m: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation matrices -> (N, 4) unit quaternions w,x,y,z with w >= 0."""
    m = np.asarray(m, dtype=np.float64)
    # Shepperd's method, branch-free: compute all four candidates, keep the best-conditioned.
    t = np.stack([
        1 + m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2],
        1 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2],
        1 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2],
        1 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2],
    ], axis=-1)
    k = np.argmax(t, axis=-1)
    s = np.sqrt(np.maximum(np.take_along_axis(t, k[..., None], -1)[..., 0], _EPS)) * 2
    c = [
        np.stack([s / 4, (m[..., 2, 1] - m[..., 1, 2]) / s, (m[..., 0, 2] - m[..., 2, 0]) / s,
                  (m[..., 1, 0] - m[..., 0, 1]) / s], -1),
        np.stack([(m[..., 2, 1] - m[..., 1, 2]) / s, s / 4, (m[..., 0, 1] + m[..., 1, 0]) / s,
                  (m[..., 0, 2] + m[..., 2, 0]) / s], -1),
        np.stack([(m[..., 0, 2] - m[..., 2, 0]) / s, (m[..., 0, 1] + m[..., 1, 0]) / s, s / 4,
                  (m[..., 1, 2] + m[..., 2, 1]) / s], -1),
        np.stack([(m[..., 1, 0] - m[..., 0, 1]) / s, (m[..., 0, 2] + m[..., 2, 0]) / s,
                  (m[..., 1, 2] + m[..., 2, 1]) / s, s / 4], -1),
    ]
    q = np.choose(k[..., None], c)
    q = normalize(q)
    return np.where(q[..., :1] < 0, -q, q)


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of (N, 4) w,x,y,z quaternions."""
    aw, ax, ay, az = np.moveaxis(np.asarray(a, float), -1, 0)
    bw, bx, by, bz = np.moveaxis(np.asarray(b, float), -1, 0)
    return np.stack([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ], axis=-1)


def quat_wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    """PyBullet order (x, y, z, w) from ours (w, x, y, z)."""
    return np.asarray(q)[..., [1, 2, 3, 0]]


def quat_xyzw_to_wxyz(q: np.ndarray) -> np.ndarray:
    return np.asarray(q)[..., [3, 0, 1, 2]]


# --------------------------------------------------------------------------- grasp frames
def _pitch_tangents(x_axis: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Canonical closing axis (z >= 0) and GPNet's tangentY, tangentZ for it."""
    x = normalize(x_axis)
    # Flip so that X_z >= 0; a horizontal axis (|X_z| ~ 0, where round-off would decide)
    # is made to point towards +x (then +y), so both orders of a pair agree.
    horizontal = np.abs(x[..., 2:3]) <= 1e-9
    tie = np.where(np.abs(x[..., 0:1]) > 1e-9, x[..., 0:1], x[..., 1:2])
    flip = np.where(horizontal, tie < 0, x[..., 2:3] < 0)
    x = np.where(flip, -x, x)
    up = np.broadcast_to(np.array([0.0, 0.0, 1.0]), x.shape)
    ty = np.cross(up, x)
    # A vertical closing axis has no horizontal tangent; any horizontal direction will do.
    vertical = np.linalg.norm(ty, axis=-1, keepdims=True) < 1e-8
    ty = np.where(vertical, np.array([0.0, 1.0, 0.0]), ty)
    ty = normalize(ty)
    tz = normalize(np.cross(x, ty))
    return x, ty, tz


def contacts_to_grasp(c1: np.ndarray, c2: np.ndarray, cos_pitch: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(c1, c2, cos pitch) -> (centres (N,3), quaternions (N,4) w,x,y,z, widths (N,)).

    ``cos_pitch`` is clipped to [-1, 1]; the palm always ends up above the contacts.
    """
    c1 = np.asarray(c1, dtype=np.float64)
    c2 = np.asarray(c2, dtype=np.float64)
    cos = np.clip(np.asarray(cos_pitch, dtype=np.float64), -1.0, 1.0)
    centres = (c1 + c2) / 2
    widths = np.linalg.norm(c2 - c1, axis=-1)
    x, ty, tz = _pitch_tangents(c2 - c1)
    sin = np.sqrt(np.maximum(1 - cos**2, 0.0))
    z = normalize(cos[..., None] * ty + sin[..., None] * tz)
    y = normalize(np.cross(z, x))
    rot = np.stack([x, y, z], axis=-1)
    return centres, matrix_to_quat(rot), widths


def grasp_to_contacts(centres: np.ndarray, quats: np.ndarray, widths: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(centres, quaternions, widths) -> (c1 (N,3), c2 (N,3), cos pitch (N,)).

    ``c1 = centre - w/2 X`` and ``c2 = centre + w/2 X`` with X the gripper's own
    x axis, so a grasp built by :func:`contacts_to_grasp` gives its contacts back
    in the order they went in, up to the canonical flip (X_z >= 0).
    """
    centres = np.asarray(centres, dtype=np.float64)
    widths = np.asarray(widths, dtype=np.float64)
    rot = quat_to_matrix(quats)
    x_axis, z_axis = rot[..., :, 0], rot[..., :, 2]
    half = (widths / 2)[..., None] * x_axis
    _, ty, _ = _pitch_tangents(x_axis)
    cos = np.clip(np.sum(z_axis * ty, axis=-1), -1.0, 1.0)
    return centres - half, centres + half, cos


def approach_from_above(quats: np.ndarray) -> np.ndarray:
    """True where the palm is not below the contacts (sin pitch >= 0)."""
    rot = quat_to_matrix(quats)
    _, _, tz = _pitch_tangents(rot[..., :, 0])
    return np.sum(rot[..., :, 2] * tz, axis=-1) >= -1e-9


# --------------------------------------------------------------------------- protocol pose
#: GPNet's protocol: a grasp is simulated (and matched) at its contact midpoint + 15 mm
#: along its gripper z (l2g.sim.protocol explains where GPNet does this).
PROTOCOL_OFFSET = 0.015


def protocol_pose(centers, quats, offset: float = PROTOCOL_OFFSET) -> np.ndarray:
    """Where the gripper is simulated: ``centers + offset * Z`` (N, 3), Z the gripper z
    axis of the (N, 4) w,x,y,z ``quats`` (pointing away from the object, to the palm)."""
    centers = np.asarray(centers, dtype=np.float64)
    if len(centers) == 0 or offset == 0:
        return centers.copy()
    return centers + float(offset) * quat_to_matrix(np.asarray(quats, np.float64))[:, :, 2]


# --------------------------------------------------------------------------- distances
_HALF_TURN_Z = np.array([0.0, 0.0, 0.0, 1.0])  # w,x,y,z of a half turn about z


def rotation_angle(q1: np.ndarray, q2: np.ndarray, symmetric: bool = True) -> np.ndarray:
    """Angle (radians) of the rotation between orientations q1 and q2 (broadcasting).

    ``2 acos |<q1, q2>|``; with ``symmetric`` the gripper's half-turn symmetry about
    its approach axis is taken into account (the smaller of the two angles).
    """
    q1 = normalize(q1)
    q2 = normalize(q2)
    dot = np.abs(np.sum(q1 * q2, axis=-1))
    if symmetric:
        q2f = quat_multiply(q2, np.broadcast_to(_HALF_TURN_Z, q2.shape))
        dot = np.maximum(dot, np.abs(np.sum(q1 * q2f, axis=-1)))
    return 2 * np.arccos(np.clip(dot, 0.0, 1.0))


def grasp_distance(centres1: np.ndarray, quats1: np.ndarray,
                   centres2: np.ndarray, quats2: np.ndarray,
                   symmetric: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Pairwise (centre distance (N, M) metres, rotation angle (N, M) radians)."""
    c1 = np.asarray(centres1, float)[:, None, :]
    c2 = np.asarray(centres2, float)[None, :, :]
    dist = np.linalg.norm(c1 - c2, axis=-1)
    ang = rotation_angle(np.asarray(quats1, float)[:, None, :],
                         np.asarray(quats2, float)[None, :, :], symmetric=symmetric)
    return dist, ang


def transform_points(points: np.ndarray, rot: np.ndarray, trans: np.ndarray) -> np.ndarray:
    """Apply x -> R x + t to (N, 3) points."""
    return np.asarray(points) @ np.asarray(rot).T + np.asarray(trans)
