"""Writer and reader of the GPNet release layout (and the original GPNet / L2G data).

The layout, under one root folder (``docs/data.md`` is the full contract)::

    images/<shape>/render{v}Depth0001.exr       depth, metres, R channel (also G, B)
    images/<shape>/CameraInfo.npy               structured, one row per view
    annotations/candidate/<shape>_c.npy         centres (N, 3)
    annotations/candidate/<shape>_q.npy         quaternions (N, 4) w, x, y, z
    annotations/candidate/<shape>_d.npy         widths (N,)
    annotations/candidate/<shape>_contact.npy   contacts (N, 2, 3)
    annotations/candidate/<shape>_cos.npy       pitch cosines (N,)
    annotations/simulateResult/<shape>.npy      success (N,) bool
    train_set.csv, test_set.csv                 one shape name per line, no header
  our extras, beside it:
    annotations/status/<shape>.npy              simulator status codes (N,) int8
    shift_set.csv                               the domain-shift shapes (same format)
    l2g_layout.json                             marker: written by l2g (see below)

The ``candidate/`` centres are GPNet's protocol poses, not contact midpoints: the
gripper placed 15 mm further along its +z axis (away from the object) than the
contacts' midpoint.  That is GPNet's protocol, not an error: its ``test.py`` moves
every prediction ``+0.015 * Z`` before simulating it, GPNet-simulator's ``--z_move``
does the same, and its ``get_contact_cos.py`` derives the contacts from the released
centres with ``-0.015 * Z`` ("move away from object: avoid collision").  Its authors
later published contact-midpoint centres, contacts and cosines in
``annotations/candidate_contact_v2/``.  l2g writes what the release holds
(``candidate/<shape>_c.npy`` = midpoint + 0.015 * Z, ``_contact`` the contacts, the
marker's ``center_offset_m`` 0.015), so GPNet's own tools read our data correctly.
:class:`GPNetData` returns contact-midpoint centres: it reads ``_c``, ``_contact``
and ``_cos`` from ``candidate_contact_v2/`` whenever they are there (never shifted),
else from ``candidate/``, whose centres it moves by ``offset`` metres along -Z:

* ``offset="auto"`` (default): under an ``l2g_layout.json`` marker, its
  ``center_offset_m`` (0.015; 0 in data written before layout version 2).  Otherwise
  decided per shape from ``candidate/``: when the contacts' midpoints lie 15 mm
  (+/- 3 mm, median over the grasps) below the centres along Z, the centres are the
  protocol poses (0.015); when they coincide (+/- 3 mm), the centres are midpoints
  (0).  Anything else, or no contacts file, raises ``ValueError`` asking for an
  explicit ``offset``.  Caveat: a release whose contacts were themselves computed
  from the shifted centres looks consistent and is read as midpoints; the files
  alone cannot tell (depth views do not either: the shift is along Z, tangent to the
  surface at antipodal contacts), so pass ``offset=0.015`` for such data.
* ``offset=0.015`` (GPNet's release) or ``offset=0.0``: no detection.

After the correction, contacts that are missing, or whose midpoints are more than
1 mm from the corrected centres, are recomputed from the grasp
(:func:`l2g.geometry.grasp_to_contacts`), as GPNet's fix script does; so are missing
cosines.

Writes are deterministic: ``np.save`` of fixed dtypes, EXR files with ZIP
compression and no time-stamp attribute, csv/json text with ``\\n`` line ends;
every file is written to a temporary name and renamed into place
(:mod:`l2g.atomic`).
"""
from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from l2g import atomic
from l2g.data import views
from l2g.geometry import grasp_to_contacts, quat_to_matrix
from l2g.objects.splits import SPLIT_FILES, read_split

#: ``CameraInfo.npy`` row: GPNet's fields, camera-to-world pose, OpenGL camera.
CAMERA_INFO_DTYPE = np.dtype([
    ("id", "S16"),
    ("position", "<f4", (3,)),
    ("orientation", "<f4", (4,)),
    ("calibration_matrix", "<f8", (9,)),
    ("distance", "<f8"),
])
#: GPNet's protocol: released centres = contact midpoint + this many metres along gripper +z.
GPNET_CENTER_OFFSET = 0.015
MARKER = "l2g_layout.json"
LAYOUT_VERSION = 2   # 2: candidate/ centres are protocol poses (+15 mm), as GPNet's
CANDIDATE_KEYS = ("c", "q", "d", "contact", "cos")

_NAME_RE = re.compile(r"^[A-Za-z0-9_\-]+$")
_EXR_RE = re.compile(r"^render(\d+)Depth0001\.exr$")


# --------------------------------------------------------------------------- paths
def depth_path(root, shape: str, view: int) -> Path:
    return Path(root) / "images" / shape / f"render{int(view)}Depth0001.exr"


def camera_info_path(root, shape: str) -> Path:
    return Path(root) / "images" / shape / "CameraInfo.npy"


def candidate_path(root, shape: str, key: str, v2: bool = False) -> Path:
    if key not in CANDIDATE_KEYS:
        raise ValueError(f"unknown candidate key {key!r} (one of {CANDIDATE_KEYS})")
    folder = "candidate_contact_v2" if v2 else "candidate"
    return Path(root) / "annotations" / folder / f"{shape}_{key}.npy"


def result_path(root, shape: str) -> Path:
    return Path(root) / "annotations" / "simulateResult" / f"{shape}.npy"


def status_path(root, shape: str) -> Path:
    return Path(root) / "annotations" / "status" / f"{shape}.npy"


def _check_name(shape: str) -> str:
    if not isinstance(shape, str) or not _NAME_RE.match(shape):
        raise ValueError(f"shape name must be letters, digits, '_' or '-', got {shape!r}")
    return shape


# --------------------------------------------------------------------------- low-level io
# Every file goes through l2g.atomic: written beside its target, then renamed into place.
def _save_npy(path: Path, array: np.ndarray) -> None:
    with atomic.atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.save(f, array, allow_pickle=False)


def _save_text(path: Path, text: str) -> None:
    atomic.write_text(path, text)


def _load_npy(path: Path, what: str) -> np.ndarray:
    if not path.is_file():
        raise ValueError(f"missing {what}: {path}")
    return np.load(path, allow_pickle=False)


def write_exr(path, depth: np.ndarray) -> None:
    """Write a depth image (H, W) as float32 R, G and B channels (Blender / GPNet style).

    ZIP compression, the OpenEXR default header only (no time stamp): the same
    array always gives the same bytes.
    """
    import OpenEXR

    depth = np.ascontiguousarray(depth, dtype=np.float32)
    if depth.ndim != 2:
        raise ValueError(f"depth must be (H, W), got {depth.shape}")
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with atomic.atomic_path(path) as tmp, OpenEXR.File(header, {"R": depth, "G": depth, "B": depth}) as f:
        f.write(str(tmp))


def read_exr(path) -> np.ndarray:
    """Depth image (H, W) float32 from an EXR: its R channel (or its only channel)."""
    import OpenEXR

    path = Path(path)
    if not path.is_file():
        raise ValueError(f"missing depth image: {path}")
    with OpenEXR.File(str(path), separate_channels=True) as f:
        channels = f.channels()
        if "R" in channels:
            pixels = channels["R"].pixels
        elif len(channels) == 1:
            pixels = next(iter(channels.values())).pixels
        else:
            raise ValueError(f"{path}: no R channel (channels {sorted(channels)})")
        return np.array(pixels, dtype=np.float32, copy=True)


def _write_marker(root: Path) -> None:
    info = {
        "format": "l2g GPNet-style benchmark",
        "version": LAYOUT_VERSION,
        "center_offset_m": GPNET_CENTER_OFFSET,
        "depth_background_m": views.BACKGROUND,
        "quaternion_order": "wxyz",
        "contract": "docs/data.md",
    }
    text = json.dumps(info, indent=1, sort_keys=True) + "\n"
    path = root / MARKER
    if not (path.is_file() and path.read_text(encoding="utf-8") == text):
        _save_text(path, text)


# --------------------------------------------------------------------------- writers
def write_view_images(root, shape: str, depths, positions, quats, K=None, distances=None
                      ) -> None:
    """Write a shape's depth views and ``CameraInfo.npy``.

    ``depths`` (V, H, W) metres (background ``views.BACKGROUND``), ``positions``
    (V, 3) and ``quats`` (V, 4) w,x,y,z camera-to-world, ``K`` one 3 x 3 matrix for all
    views (default GPNet's camera), ``distances`` (V,) metres (default: from each
    camera to ``views.DEFAULT_TARGET``).  Views from an earlier, longer write of the
    same shape are removed.
    """
    root = Path(root)
    _check_name(shape)
    depths = np.asarray(depths)
    positions = np.asarray(positions, dtype=np.float64)
    quats = np.asarray(quats, dtype=np.float64)
    if depths.ndim != 3 or len(depths) == 0:
        raise ValueError(f"depths must be (V, H, W) with V >= 1, got {depths.shape}")
    n = len(depths)
    if positions.shape != (n, 3) or quats.shape != (n, 4):
        raise ValueError(f"positions (V, 3) and quats (V, 4) must match V={n}, got "
                         f"{positions.shape} and {quats.shape}")
    if not (np.all(np.isfinite(positions)) and np.all(np.isfinite(quats))):
        raise ValueError("camera poses must be finite")
    K = views.intrinsics() if K is None else np.asarray(K, dtype=np.float64).reshape(3, 3)
    if distances is None:
        distances = np.linalg.norm(positions - np.asarray(views.DEFAULT_TARGET), axis=-1)
    distances = np.asarray(distances, dtype=np.float64).reshape(-1)
    if distances.shape != (n,):
        raise ValueError(f"distances must be (V,) with V={n}, got {distances.shape}")

    info = np.zeros(n, dtype=CAMERA_INFO_DTYPE)
    info["id"] = [f"view{v}".encode() for v in range(n)]
    info["position"] = positions
    info["orientation"] = quats
    info["calibration_matrix"] = K.reshape(1, 9)
    info["distance"] = distances
    for v in range(n):
        write_exr(depth_path(root, shape, v), depths[v])
    _save_npy(camera_info_path(root, shape), info)
    for f in (root / "images" / shape).iterdir():
        m = _EXR_RE.match(f.name)
        if m and int(m.group(1)) >= n:
            f.unlink()
    _write_marker(root)


def write_annotations(root, shape: str, grasps: dict, contact_v2: bool = False) -> None:
    """Write a shape's annotated grasps.

    ``grasps``: ``centers`` (N, 3), ``quats`` (N, 4) w,x,y,z, ``widths`` (N,),
    ``contacts`` (N, 2, 3), ``cos`` (N,), ``success`` (N,) bool, and optionally
    ``status`` (N,) int codes (``None`` or absent: no status file).  Stored float64 /
    bool / int8.  The contacts must be the grasp's (midpoint = centre within 10 um,
    separation = width).  ``candidate/<shape>_c.npy`` gets GPNet's protocol poses
    (centre + 0.015 * Z, as the release); the contacts stay the contacts.
    ``contact_v2=True`` also writes ``_c`` (the midpoints), ``_contact``, ``_cos`` to
    ``candidate_contact_v2/`` (where GPNet's latest loader reads them).
    """
    root = Path(root)
    _check_name(shape)
    missing = [k for k in ("centers", "quats", "widths", "contacts", "cos", "success")
               if k not in grasps]
    if missing:
        raise ValueError(f"grasps dict lacks {missing}")
    c = np.asarray(grasps["centers"], dtype=np.float64)
    n = len(c)
    # file key -> (grasps key, expected shape)
    spec = {"c": ("centers", (n, 3)), "q": ("quats", (n, 4)), "d": ("widths", (n,)),
            "contact": ("contacts", (n, 2, 3)), "cos": ("cos", (n,))}
    arrays = {}
    for key, (name, shape_) in spec.items():
        a = np.asarray(grasps[name], dtype=np.float64)
        if a.shape != shape_:
            raise ValueError(f"grasps[{name!r}] must have shape {shape_}, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"grasps[{name!r}] has non-finite values")
        arrays[key] = a
    success = np.asarray(grasps["success"])
    if success.shape != (n,) or not (success.dtype == bool or np.isin(success, (0, 1)).all()):
        raise ValueError(f"grasps['success'] must be (N,) booleans, got {success.shape} "
                         f"{success.dtype}")
    status = grasps.get("status")
    if status is not None:
        status = np.asarray(status)
        if status.shape != (n,) or (n and (not np.issubdtype(status.dtype, np.integer)
                                           or status.min() < -128 or status.max() > 127)):
            raise ValueError(f"grasps['status'] must be (N,) int8 codes, got {status.shape} "
                             f"{status.dtype}")
    contacts, widths = arrays["contact"], arrays["d"]
    if n and (np.abs(contacts.mean(axis=1) - c).max() > 1e-5
              or np.abs(np.linalg.norm(contacts[:, 1] - contacts[:, 0], axis=-1)
                        - widths).max() > 1e-5):
        raise ValueError("contacts must be centre -/+ width/2 * X (midpoint or separation "
                         "off by > 10 um)")

    released = dict(arrays, c=c + GPNET_CENTER_OFFSET * quat_to_matrix(arrays["q"])[:, :, 2]
                    if n else c)
    for key, a in released.items():
        _save_npy(candidate_path(root, shape, key), a)
    if contact_v2:
        for key in ("c", "contact", "cos"):
            _save_npy(candidate_path(root, shape, key, v2=True), arrays[key])
    _save_npy(result_path(root, shape), success.astype(bool))
    if status is not None:
        _save_npy(status_path(root, shape), status.astype(np.int8))
    elif status_path(root, shape).exists():
        status_path(root, shape).unlink()
    _write_marker(root)


def write_splits(root, train, test, shift=()) -> None:
    """Write ``train_set.csv``, ``test_set.csv`` and ``shift_set.csv``.

    GPNet's format: one shape name per line, no header, ``\\n``-terminated (an
    empty split is an empty file).  Names must be unique across the three splits.
    """
    root = Path(root)
    splits = {"train": list(train), "test": list(test), "shift": list(shift)}
    seen: dict[str, str] = {}
    for split, names in splits.items():
        for s in names:
            _check_name(s)
            if s in seen:
                raise ValueError(f"shape {s!r} is listed in {seen[s]} and {split}")
            seen[s] = split
    for split, names in splits.items():
        _save_text(root / SPLIT_FILES[split], "".join(f"{s}\n" for s in names))
    _write_marker(root)


# --------------------------------------------------------------------------- reader
class GPNetData:
    """Read access to a GPNet-layout root (ours, GPNet's or L2G's release).

    ``offset``: ``"auto"`` or the centre correction in metres (see the module doc).
    """

    def __init__(self, root, offset="auto"):
        self.root = Path(root)
        if not self.root.is_dir():
            raise ValueError(f"missing data root: {self.root}")
        if not (offset == "auto" or isinstance(offset, (int, float))):
            raise ValueError(f"offset must be 'auto' or metres, got {offset!r}")
        self.offset = offset
        self.is_l2g = (self.root / MARKER).is_file()
        self._marker_offset = 0.0
        if self.is_l2g:
            try:
                marker = json.loads((self.root / MARKER).read_text(encoding="utf-8"))
                self._marker_offset = float(marker.get("center_offset_m", 0.0))
            except (ValueError, TypeError, AttributeError) as exc:
                raise ValueError(f"{self.root / MARKER}: unreadable marker ({exc})") from None
        self._camera: dict[str, dict] = {}
        self._offsets: dict[str, float] = {}

    def __repr__(self) -> str:
        return f"GPNetData({str(self.root)!r}, offset={self.offset!r})"

    # splits
    @property
    def train_shapes(self) -> list[str]:
        return read_split(self.root / SPLIT_FILES["train"])

    @property
    def test_shapes(self) -> list[str]:
        return read_split(self.root / SPLIT_FILES["test"])

    @property
    def shift_shapes(self) -> list[str]:
        path = self.root / SPLIT_FILES["shift"]
        return read_split(path) if path.is_file() else []

    # grasps
    def _candidate(self, shape: str, key: str, required: bool = True):
        for v2 in (True, False):
            path = candidate_path(self.root, shape, key, v2=v2)
            if path.is_file():
                return np.load(path, allow_pickle=False), v2
        if required:
            raise ValueError(f"missing grasp annotation: "
                             f"{candidate_path(self.root, shape, key)}")
        return None, False

    def grasps(self, shape: str) -> dict:
        """All annotated grasps of a shape, centres corrected, float64 / bool / int8.

        dict(centers (N, 3), quats (N, 4) w,x,y,z, widths (N,), contacts (N, 2, 3),
        cos (N,), success (N,) bool, status (N,) int8 or None).
        """
        centers, c_v2 = self._candidate(shape, "c")
        quats, _ = self._candidate(shape, "q")
        widths, _ = self._candidate(shape, "d")
        contacts, _ = self._candidate(shape, "contact", required=False)
        cos, _ = self._candidate(shape, "cos", required=False)
        centers = np.asarray(centers, np.float64).reshape(-1, 3)
        n = len(centers)
        quats = np.asarray(quats, np.float64).reshape(-1, 4)
        widths = np.asarray(widths, np.float64).reshape(-1)
        success = _load_npy(result_path(self.root, shape), "simulation result")
        success = np.asarray(success).reshape(-1).astype(bool)
        if contacts is not None:
            contacts = np.asarray(contacts, np.float64).reshape(-1, 2, 3)
        if cos is not None:
            cos = np.asarray(cos, np.float64).reshape(-1)
        for name, a in (("quaternions", quats), ("widths", widths), ("contacts", contacts),
                        ("cos", cos), ("simulateResult", success)):
            if a is not None and len(a) != n:
                raise ValueError(f"{shape}: {len(a)} {name} for {n} grasp centres")

        if shape not in self._offsets:
            self._offsets[shape] = 0.0 if c_v2 else self._center_offset(shape, centers,
                                                                        quats, contacts)
        offset = self._offsets[shape]
        if offset:
            centers = centers - offset * quat_to_matrix(quats)[:, :, 2]
        if contacts is not None and n and not self.is_l2g and \
                np.abs(contacts.mean(axis=1) - centers).max() > 1e-3:
            contacts = None  # inconsistent with the (corrected) centres: recompute
        if contacts is None or cos is None:
            c1, c2, cos_calc = grasp_to_contacts(centers, quats, widths)
            contacts = np.stack([c1, c2], axis=1) if contacts is None else contacts
            cos = cos_calc if cos is None else cos

        status = None
        spath = status_path(self.root, shape)
        if spath.is_file():
            status = np.load(spath, allow_pickle=False).reshape(-1).astype(np.int8)
            if len(status) != n:
                raise ValueError(f"{spath}: {len(status)} status codes for {n} grasps")
        return dict(centers=centers, quats=quats, widths=widths, contacts=contacts,
                    cos=cos, success=success, status=status)

    def center_offset(self, shape: str) -> float:
        """The correction (metres along -Z) :meth:`grasps` applies to a shape's centres."""
        if shape not in self._offsets:
            self.grasps(shape)
        return self._offsets[shape]

    def _center_offset(self, shape, centers, quats, contacts) -> float:
        if self.offset != "auto":
            return float(self.offset)
        if self.is_l2g:
            return self._marker_offset
        if len(centers) == 0:
            return 0.0
        z_axis = quat_to_matrix(quats)[:, :, 2]
        if contacts is not None:
            along = np.median(np.sum((centers - contacts.mean(axis=1)) * z_axis, axis=-1))
            if abs(along - GPNET_CENTER_OFFSET) < 0.003:
                return GPNET_CENTER_OFFSET
            if abs(along) < 0.003:
                return 0.0
            raise ValueError(f"{shape}: centres sit {along * 1000:.1f} mm from the "
                             f"contacts' midpoints along the gripper z axis; pass "
                             f"GPNetData(..., offset=<metres>)")
        raise ValueError(f"{shape}: no contacts file, so the +15 mm centre offset of the "
                         f"original release cannot be detected; pass "
                         f"GPNetData(..., offset=0.015) (original) or offset=0.0 (corrected)")

    # views
    def camera_info(self, shape: str) -> dict:
        """dict(ids [str], views (V,) int, positions (V, 3), quats (V, 4) w,x,y,z,
        K (V, 3, 3), distances (V,)), float64, rows in view order."""
        if shape not in self._camera:
            path = camera_info_path(self.root, shape)
            info = _load_npy(path, "camera info")
            names = info.dtype.names or ()
            if not {"id", "position", "orientation", "calibration_matrix"} <= set(names):
                raise ValueError(f"{path}: unexpected fields {names}")
            ids = [i.decode() if isinstance(i, bytes) else str(i) for i in info["id"]]
            try:
                numbers = np.array([int(i[len("view"):]) for i in ids])
            except ValueError:
                raise ValueError(f"{path}: view ids must read 'view<k>', got {ids[:3]}") \
                    from None
            order = np.argsort(numbers, kind="stable")
            positions = np.asarray(info["position"], np.float64)[order]
            dist = (np.asarray(info["distance"], np.float64)[order] if "distance" in names
                    else np.linalg.norm(positions, axis=-1))
            self._camera[shape] = dict(
                ids=[ids[i] for i in order], views=numbers[order], positions=positions,
                quats=np.asarray(info["orientation"], np.float64)[order],
                K=np.asarray(info["calibration_matrix"], np.float64)[order].reshape(-1, 3, 3),
                distances=dist)
        return self._camera[shape]

    def num_views(self, shape: str) -> int:
        return len(self.camera_info(shape)["ids"])

    def _row(self, shape: str, view: int) -> int:
        info = self.camera_info(shape)
        rows = np.nonzero(info["views"] == int(view))[0]
        if len(rows) == 0:
            raise ValueError(f"{shape}: no view {view} in {camera_info_path(self.root, shape)}")
        return int(rows[0])

    def depth(self, shape: str, view: int) -> np.ndarray:
        """Depth image (H, W) float32, metres along the optical axis."""
        self._row(shape, view)
        return read_exr(depth_path(self.root, shape, view))

    def cloud(self, shape: str, view: int, clean: bool = True) -> np.ndarray:
        """World-frame cloud (P, 3) float64 of a view, cleaned by ``views.clean_cloud``."""
        info, r = self.camera_info(shape), self._row(shape, view)
        pts = views.depth_to_cloud(self.depth(shape, view), info["positions"][r],
                                   info["quats"][r], info["K"][r])
        return views.clean_cloud(pts) if clean else pts
