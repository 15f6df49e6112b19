"""GPNet release layout: writer, reader, original-release offset (l2g.data.layout)."""
import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from l2g.data import layout as L
from l2g.data import views as V
from l2g.geometry import contacts_to_grasp, grasp_to_contacts, quat_to_matrix

SIZE = (0.05, 0.06, 0.08)


def box_mesh():
    m = trimesh.creation.box(SIZE)
    m.apply_translation((0, 0, SIZE[2] / 2))
    return m


def box_grasps(n=60, seed=0):
    """Antipodal grasps across the box's side faces, random pitch, labels and codes."""
    rng = np.random.default_rng(seed)
    sx, sy, sz = SIZE
    c1, c2 = np.zeros((n, 3)), np.zeros((n, 3))
    for i in range(n):
        z = rng.uniform(0.016, sz - 0.003)
        if i % 2:
            y = rng.uniform(-sy / 2 + 0.003, sy / 2 - 0.003)
            c1[i], c2[i] = [-sx / 2, y, z], [sx / 2, y, z]
        else:
            x = rng.uniform(-sx / 2 + 0.003, sx / 2 - 0.003)
            c1[i], c2[i] = [x, -sy / 2, z], [x, sy / 2, z]
    centers, quats, widths = contacts_to_grasp(c1, c2, rng.uniform(-1, 1, n))
    a, b, cos = grasp_to_contacts(centers, quats, widths)
    status = rng.choice(np.array([0, 1, 2, 3, 5], np.int8), n)
    return dict(centers=centers, quats=quats, widths=widths, contacts=np.stack([a, b], 1),
                cos=cos, success=status == 0, status=status)


def write_shape(root, shape="box_000", n_views=3, seed=0, **kw):
    mesh = box_mesh()
    pos, quat = V.camera_poses(n_views, rng=seed)
    renderer = V.DepthRenderer(mesh)
    depths = np.stack([renderer.render(p, q) for p, q in zip(pos, quat)])
    L.write_view_images(root, shape, depths, pos, quat)
    grasps = box_grasps(seed=seed)
    L.write_annotations(root, shape, grasps, **kw)
    return depths, pos, quat, grasps


def test_exr_round_trip_is_exact(tmp_path):
    import OpenEXR

    rng = np.random.default_rng(0)
    depth = rng.uniform(0.3, 0.7, (240, 320)).astype(np.float32)
    depth[:10] = V.BACKGROUND
    depth[10, 10] = np.float32(1e-7)
    path = tmp_path / "render0Depth0001.exr"
    L.write_exr(path, depth)
    back = L.read_exr(path)
    assert back.dtype == np.float32 and back.shape == (240, 320)
    np.testing.assert_array_equal(back, depth)
    with OpenEXR.File(str(path), separate_channels=True) as f:
        assert set(f.channels()) == {"R", "G", "B"}
        keys = set(f.header())
    # Nothing time- or host-dependent in the header (no capDate, owner, ...).
    assert keys == {"channels", "compression", "dataWindow", "displayWindow", "lineOrder",
                    "pixelAspectRatio", "screenWindowCenter", "screenWindowWidth", "type"}
    first = path.read_bytes()
    L.write_exr(path, depth)
    assert path.read_bytes() == first
    with pytest.raises(ValueError, match="missing depth image"):
        L.read_exr(tmp_path / "nope.exr")


def test_camera_info_dtype(tmp_path):
    _, pos, quat, _ = write_shape(tmp_path)
    info = np.load(L.camera_info_path(tmp_path, "box_000"))
    assert info.dtype == np.dtype([("id", "S16"), ("position", "<f4", (3,)),
                                   ("orientation", "<f4", (4,)),
                                   ("calibration_matrix", "<f8", (9,)), ("distance", "<f8")])
    assert list(info["id"]) == [b"view0", b"view1", b"view2"]
    np.testing.assert_array_equal(info["position"], pos.astype(np.float32))
    np.testing.assert_array_equal(info["orientation"], quat.astype(np.float32))
    np.testing.assert_array_equal(info["calibration_matrix"][0], V.intrinsics().ravel())
    np.testing.assert_allclose(info["distance"],
                               np.linalg.norm(pos - V.DEFAULT_TARGET, axis=-1))


def test_write_read_round_trip(tmp_path):
    depths, pos, quat, grasps = write_shape(tmp_path)
    write_shape(tmp_path, "box_001", n_views=2, seed=1)
    L.write_splits(tmp_path, ["box_000"], ["box_001"], shift=["duck"])
    assert (tmp_path / "train_set.csv").read_text() == "box_000\n"
    assert json.loads((tmp_path / L.MARKER).read_text())["center_offset_m"] == 0.015
    # what GPNet's release holds: centres at the protocol pose, contacts the contacts
    z = quat_to_matrix(grasps["quats"])[:, :, 2]
    released = np.load(L.candidate_path(tmp_path, "box_000", "c"))
    np.testing.assert_allclose(released, grasps["centers"] + 0.015 * z, atol=1e-15)
    np.testing.assert_array_equal(np.load(L.candidate_path(tmp_path, "box_000", "contact")),
                                  grasps["contacts"])

    data = L.GPNetData(tmp_path)
    assert data.is_l2g
    assert (data.train_shapes, data.test_shapes, data.shift_shapes) == \
        (["box_000"], ["box_001"], ["duck"])
    got = data.grasps("box_000")
    for key in ("quats", "widths", "contacts", "cos", "success", "status"):
        np.testing.assert_array_equal(got[key], grasps[key])
    np.testing.assert_allclose(got["centers"], grasps["centers"], atol=1e-15)   # midpoints again
    assert got["success"].dtype == bool and got["status"].dtype == np.int8
    assert data.center_offset("box_000") == 0.015
    # without our marker the files read like GPNet's release: +15 mm detected
    (tmp_path / L.MARKER).rename(tmp_path / "marker.bak")
    plain = L.GPNetData(tmp_path)
    assert plain.center_offset("box_000") == pytest.approx(0.015)
    np.testing.assert_allclose(plain.grasps("box_000")["centers"], grasps["centers"], atol=1e-15)
    (tmp_path / "marker.bak").rename(tmp_path / L.MARKER)

    info = data.camera_info("box_000")
    assert info["ids"] == ["view0", "view1", "view2"] and data.num_views("box_000") == 3
    np.testing.assert_array_equal(info["positions"], pos)
    np.testing.assert_array_equal(info["quats"], quat)
    assert data.num_views("box_001") == 2
    for v in range(3):
        np.testing.assert_array_equal(data.depth("box_000", v), depths[v])
        expected = V.clean_cloud(V.depth_to_cloud(depths[v], pos[v], quat[v]))
        np.testing.assert_array_equal(data.cloud("box_000", v), expected)

    # Visible grasps of a read-back view: contacts lie on the observed box faces.
    cloud = data.cloud("box_000", 0)
    idx, swap = V.visible_grasps(cloud, got["contacts"])
    assert len(idx) > 0
    c1 = np.where(swap[:, None], got["contacts"][idx, 1], got["contacts"][idx, 0])
    assert np.linalg.norm(cloud[None] - c1[:, None], axis=-1).min(axis=1).max() <= 0.0035

    # Status is optional.
    no_status = dict(grasps, status=None)
    L.write_annotations(tmp_path, "box_000", no_status)
    assert L.GPNetData(tmp_path).grasps("box_000")["status"] is None


def test_rewrite_with_fewer_views_drops_stale_images(tmp_path):
    write_shape(tmp_path, n_views=3)
    write_shape(tmp_path, n_views=2)
    names = sorted(p.name for p in (tmp_path / "images" / "box_000").iterdir())
    assert names == ["CameraInfo.npy", "render0Depth0001.exr", "render1Depth0001.exr"]
    with pytest.raises(ValueError, match="no view 2"):
        L.GPNetData(tmp_path).depth("box_000", 2)


def test_written_bytes_are_deterministic(tmp_path):
    roots = [tmp_path / "a", tmp_path / "b"]
    for root in roots:
        write_shape(root, contact_v2=True)
        L.write_splits(root, ["box_000"], [], shift=[])
    files = [sorted(p.relative_to(r) for p in r.rglob("*") if p.is_file()) for r in roots]
    assert files[0] == files[1] and len(files[0]) == 18
    for rel in files[0]:
        assert (roots[0] / rel).read_bytes() == (roots[1] / rel).read_bytes(), rel


def _original_release(root, grasps, with_contacts=True, contacts_from_offset=False,
                      v2=False):
    """A GPNet-style folder with the original +15 mm centres and no l2g marker."""
    z = quat_to_matrix(grasps["quats"])[:, :, 2]
    shifted = grasps["centers"] + L.GPNET_CENTER_OFFSET * z
    cand = Path(root) / "annotations" / "candidate"
    cand.mkdir(parents=True)
    shape = "1a2b3c"
    np.save(cand / f"{shape}_c.npy", shifted)
    np.save(cand / f"{shape}_q.npy", grasps["quats"])
    np.save(cand / f"{shape}_d.npy", grasps["widths"])
    if with_contacts:
        contacts = grasps["contacts"]
        if contacts_from_offset:
            contacts = contacts + L.GPNET_CENTER_OFFSET * z[:, None, :]
        np.save(cand / f"{shape}_contact.npy", contacts)
        np.save(cand / f"{shape}_cos.npy", grasps["cos"])
    if v2:
        folder = Path(root) / "annotations" / "candidate_contact_v2"
        folder.mkdir()
        np.save(folder / f"{shape}_c.npy", grasps["centers"])
        np.save(folder / f"{shape}_contact.npy", grasps["contacts"])
        np.save(folder / f"{shape}_cos.npy", grasps["cos"])
    res = Path(root) / "annotations" / "simulateResult"
    res.mkdir()
    np.save(res / f"{shape}.npy", grasps["success"].reshape(-1, 1))
    (Path(root) / "test_set.csv").write_text(f"{shape}\n\nbox005.obj\n")
    (Path(root) / "train_set.csv").write_text("4eefe941048189bdb8046e84ebdc62d2\nx1\n")
    return shape


def _assert_corrected(got, grasps):
    np.testing.assert_allclose(got["centers"], grasps["centers"], atol=1e-12)
    np.testing.assert_allclose(got["contacts"], grasps["contacts"], atol=1e-12)
    np.testing.assert_allclose(got["cos"], grasps["cos"], atol=1e-12)
    np.testing.assert_array_equal(got["success"], grasps["success"])
    assert got["status"] is None


def test_original_release_offset_is_detected_and_corrected(tmp_path):
    grasps = box_grasps()
    shape = _original_release(tmp_path, grasps)
    data = L.GPNetData(tmp_path)
    assert not data.is_l2g
    assert data.test_shapes == [shape, "box005"]
    assert data.train_shapes == ["x1"]                     # GPNet's loader skips 4eefe...
    assert data.shift_shapes == []
    _assert_corrected(data.grasps(shape), grasps)
    assert data.center_offset(shape) == pytest.approx(0.015)
    # Explicit offset 0: the file's centres as they are.
    raw = L.GPNetData(tmp_path, offset=0.0).grasps(shape)
    z = quat_to_matrix(grasps["quats"])[:, :, 2]
    np.testing.assert_allclose(raw["centers"], grasps["centers"] + 0.015 * z, atol=1e-12)


def test_candidate_contact_v2_is_preferred(tmp_path):
    grasps = box_grasps()
    shape = _original_release(tmp_path, grasps, contacts_from_offset=True, v2=True)
    data = L.GPNetData(tmp_path)
    _assert_corrected(data.grasps(shape), grasps)
    assert data.center_offset(shape) == 0.0


def test_original_release_without_contacts_needs_an_explicit_offset(tmp_path):
    grasps = box_grasps()
    shape = _original_release(tmp_path, grasps, with_contacts=False)
    with pytest.raises(ValueError, match="offset=0.015"):
        L.GPNetData(tmp_path).grasps(shape)
    _assert_corrected(L.GPNetData(tmp_path, offset=0.015).grasps(shape), grasps)


def test_contacts_computed_from_offset_centres_are_recomputed(tmp_path):
    grasps = box_grasps()
    shape = _original_release(tmp_path, grasps, contacts_from_offset=True)
    # Consistent files cannot reveal the offset: auto reads them as corrected ...
    assert L.GPNetData(tmp_path).center_offset(shape) == 0.0
    # ... and the explicit offset fixes centres and contacts together.
    _assert_corrected(L.GPNetData(tmp_path, offset=0.015).grasps(shape), grasps)


def test_missing_files_name_the_path(tmp_path):
    with pytest.raises(ValueError, match="missing data root"):
        L.GPNetData(tmp_path / "absent")
    data = L.GPNetData(tmp_path)
    with pytest.raises(ValueError, match="train_set.csv"):
        data.train_shapes
    with pytest.raises(ValueError, match=r"candidate/nope_c\.npy"):
        data.grasps("nope")
    with pytest.raises(ValueError, match=r"images/nope/CameraInfo\.npy"):
        data.cloud("nope", 0)
    write_shape(tmp_path)
    (tmp_path / "annotations" / "simulateResult" / "box_000.npy").unlink()
    with pytest.raises(ValueError, match=r"simulateResult/box_000\.npy"):
        data.grasps("box_000")
    (tmp_path / "images" / "box_000" / "render1Depth0001.exr").unlink()
    with pytest.raises(ValueError, match=r"render1Depth0001\.exr"):
        data.depth("box_000", 1)


def test_writer_validation(tmp_path):
    grasps = box_grasps(n=5)
    with pytest.raises(ValueError, match="box_000"):
        L.write_splits(tmp_path, ["box_000"], ["box_000"])
    with pytest.raises(ValueError, match="shape name"):
        L.write_splits(tmp_path, ["bad name.obj"], [])
    with pytest.raises(ValueError, match="lacks"):
        L.write_annotations(tmp_path, "s", {k: grasps[k] for k in ("centers", "quats")})
    bad = dict(grasps, contacts=grasps["contacts"] + 0.001)
    with pytest.raises(ValueError, match="midpoint"):
        L.write_annotations(tmp_path, "s", bad)
    with pytest.raises(ValueError, match="widths"):
        L.write_annotations(tmp_path, "s", dict(grasps, widths=grasps["widths"][:3]))
    with pytest.raises(ValueError, match="positions"):
        L.write_view_images(tmp_path, "s", np.zeros((2, 240, 320)), np.zeros((3, 3)),
                            np.zeros((2, 4)))
    L.write_annotations(tmp_path, "empty", {k: np.asarray(v)[:0] for k, v in grasps.items()})
    assert len(L.GPNetData(tmp_path).grasps("empty")["centers"]) == 0
