"""Depth rendering, back-projection, cleaning and view membership (l2g.data.views)."""
import numpy as np
import pytest
import trimesh

from l2g.data import views as V
from l2g.geometry import quat_to_matrix


def box(size=(0.05, 0.06, 0.08)):
    m = trimesh.creation.box(size)
    m.apply_translation((0, 0, size[2] / 2))
    return m


def surface_distance(mesh, points):
    """Unsigned distance (metres) of points to a mesh surface (open3d, fast)."""
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.asarray(mesh.vertices, np.float32)),
                        o3d.core.Tensor(np.asarray(mesh.faces, np.uint32)))
    return scene.compute_distance(o3d.core.Tensor(np.asarray(points, np.float32))).numpy()


def pixel_dirs_world(position, quat):
    u, v = np.meshgrid(np.arange(V.WIDTH), np.arange(V.HEIGHT))
    cam = np.stack([(u - V.CX) / V.FOCAL, -(v - V.CY) / V.FOCAL, -np.ones(u.shape)], -1)
    return cam @ quat_to_matrix(np.asarray(quat, float)).T


def test_constants():
    assert (V.WIDTH, V.HEIGHT, V.FOCAL, V.CX, V.CY) == (320, 240, 350.0, 160, 120)
    np.testing.assert_array_equal(V.NORMALIZER, [0.11, 0.11, 0.22])
    assert V.CROP == (0.11, 0.11, 0.22)
    np.testing.assert_array_equal(V.intrinsics(), [[350, 0, 160], [0, 350, 120], [0, 0, 1]])


def test_overhead_box_depth_is_analytic():
    m = box((0.10, 0.10, 0.05))
    pos = np.array([0.0, 0.0, 0.5])
    quat = V.look_at(pos[None], (0, 0, 0))[0]
    rot = quat_to_matrix(quat)
    np.testing.assert_allclose(rot[:, 2], [0, 0, 1], atol=1e-12)   # camera z up: looks down
    depth = V.render_depth(m, pos, quat)
    assert depth.shape == (240, 320) and depth.dtype == np.float32
    dirs = pixel_dirs_world(pos, quat)
    top = pos + dirs * 0.45                                     # where rays meet z = 0.05
    inside = (np.abs(top[..., 0]) < 0.05 - 1e-4) & (np.abs(top[..., 1]) < 0.05 - 1e-4)
    outside = (np.abs(top[..., 0]) > 0.05 + 1e-4) | (np.abs(top[..., 1]) > 0.05 + 1e-4)
    assert inside.sum() > 1000 and outside.sum() > 1000
    np.testing.assert_allclose(depth[inside], 0.45, atol=1e-6)
    np.testing.assert_allclose(depth[outside], 0.5, atol=1e-6)  # the table
    assert depth[120, 160] == pytest.approx(0.45, abs=1e-6)


def test_oblique_table_depth_and_background():
    tiny = box((0.001, 0.001, 0.001))
    tiny.apply_translation((0, 0, 0.3))                          # out of sight, above the camera
    pos = np.array([0.4, 0.0, 0.1])
    quat = V.look_at(pos[None], (0, 0, 0.1))[0]                  # looking horizontally
    depth = V.render_depth(tiny, pos, quat)
    dirs = pixel_dirs_world(pos, quat)
    down = dirs[..., 2] < -1e-9
    t = np.where(down, -pos[2] / np.where(down, dirs[..., 2], -1), 1e9)
    hits_table = down & (np.abs(pos[0] + t * dirs[..., 0]) < V.TABLE_HALF_SIZE - 0.01) \
        & (np.abs(pos[1] + t * dirs[..., 1]) < V.TABLE_HALF_SIZE - 0.01)
    np.testing.assert_allclose(depth[hits_table], t[hits_table], rtol=1e-5)
    assert np.all(depth[:120] == V.BACKGROUND)                  # above the horizon: nothing
    assert not V.valid_depth(depth[:120]).any()


def test_camera_poses():
    pos, quat = V.camera_poses(20, rng=3)
    assert pos.shape == (20, 3) and quat.shape == (20, 4)
    target = np.array(V.DEFAULT_TARGET)
    dist = np.linalg.norm(pos - target, axis=-1)
    assert np.all((dist > 0.4 - 1e-6) & (dist < 0.6 + 1e-6))
    elev = np.degrees(np.arcsin((pos[:, 2] - target[2]) / dist))
    assert np.all(elev >= 15 - 1e-4)
    rot = quat_to_matrix(quat)
    forward = -rot[:, :, 2]                                      # OpenGL: looks along -z
    np.testing.assert_allclose(forward, (target - pos) / dist[:, None], atol=1e-6)
    assert np.all(rot[:, 2, 1] > 0)                              # image up has world +z
    np.testing.assert_allclose(np.linalg.norm(quat, axis=-1), 1, atol=1e-6)
    np.testing.assert_array_equal(pos, pos.astype(np.float32))  # float32-representable
    assert len(np.unique(np.round(pos, 6), axis=0)) == 20
    p2, q2 = V.camera_poses(20, rng=np.random.default_rng(3))
    np.testing.assert_array_equal(pos, p2)
    np.testing.assert_array_equal(quat, q2)
    assert not np.allclose(V.camera_poses(20, rng=4)[0], pos)
    assert len(V.camera_poses(900, rng=0)[0]) == 900            # icosphere subdivision 4
    with pytest.raises(ValueError):
        V.camera_poses(0)


@pytest.mark.parametrize("mesh", [box(), trimesh.creation.cylinder(0.03, 0.1)],
                         ids=["box", "cylinder"])
def test_round_trip_lands_on_the_surface(mesh):
    if mesh.bounds[0, 2] < 0:
        mesh.apply_translation((0, 0, -mesh.bounds[0, 2]))
    pos, quat = V.camera_poses(4, rng=1)
    renderer = V.DepthRenderer(mesh)
    for p, q in zip(pos, quat):
        raw = V.depth_to_cloud(renderer.render(p, q), p, q)
        low = raw[(raw[:, 2] <= V.TABLE_Z) & (np.abs(raw[:, :2]) < 0.2).all(axis=1)]
        dist = surface_distance(mesh, low)
        assert np.all((np.abs(low[:, 2]) < 1e-6) | (dist < 1e-3))  # table or object
        cloud = V.clean_cloud(raw)
        assert len(cloud) > 500
        dist = surface_distance(mesh, cloud)
        assert dist.max() < 1e-3 and np.median(dist) < 1e-5
        np.testing.assert_array_equal(cloud, V.render_view(mesh, p, q))


def test_depth_to_cloud_skips_invalid_and_uses_k():
    depth = np.full((240, 320), V.BACKGROUND, np.float32)
    depth[120, 160], depth[0, 0], depth[5, 5] = 0.5, np.nan, 0.0
    pos, quat = np.array([0.0, 0, 0.5]), V.look_at(np.array([[0.0, 0, 0.5]]), (0, 0, 0))[0]
    pts = V.depth_to_cloud(depth, pos, quat)
    np.testing.assert_allclose(pts, [[0, 0, 0]], atol=1e-12)
    k = V.intrinsics(cx=150.0)
    np.testing.assert_allclose(V.depth_to_cloud(depth, pos, quat, K=k)[0, 0], 10 * 0.5 / 350)
    with pytest.raises(ValueError):
        V.depth_to_cloud(depth[None], pos, quat)


def test_clean_cloud_table_crop_outliers():
    rng = np.random.default_rng(0)
    blob = rng.uniform([-0.03, -0.03, 0.01], [0.03, 0.03, 0.07], (3000, 3))
    table = np.column_stack([rng.uniform(-0.1, 0.1, (200, 2)), np.full(200, 0.0015)])
    outside = np.array([[0.12, 0, 0.05], [0, -0.111, 0.05], [0, 0, 0.23], [0.2, 0.2, 0.3]])
    stray = np.array([[0.09, 0.09, 0.2]])                        # isolated, inside the crop
    pts = np.concatenate([blob, table, outside, stray])
    out, idx = V.clean_cloud(pts, return_index=True)
    assert np.all(out[:, 2] > 0.002) and np.all(np.abs(out[:, :2]) <= 0.11)
    assert np.all(out[:, 2] <= 0.22)
    assert not np.any(np.all(out == stray, axis=1))
    assert len(out) > 0.97 * len(blob)
    np.testing.assert_array_equal(out, pts[idx])
    assert np.all(np.diff(idx) > 0)
    np.testing.assert_array_equal(out, V.clean_cloud(pts))       # deterministic
    assert len(V.clean_cloud(pts, std_ratio=None)) == len(blob) + 1
    assert V.clean_cloud(np.zeros((0, 3))).shape == (0, 3)


def test_visible_grasps_with_swap():
    cloud = np.array([[0.0, 0, 0.05], [0.05, 0, 0.05], [0.0, 0.05, 0.05]])
    far = np.array([0.5, 0.5, 0.5])
    contacts = np.array([
        [cloud[0] + [0.003, 0, 0], far],          # contact 0 visible
        [far, cloud[1] + [0, 0.0034, 0]],         # only contact 1 visible -> swap
        [far, far + 0.01],                        # none
        [cloud[2], cloud[1]],                     # both: keep contact 0
        [cloud[0] + [0, 0, 0.0036], far],         # just beyond 3.5 mm
    ])
    idx, swap = V.visible_grasps(cloud, contacts)
    np.testing.assert_array_equal(idx, [0, 1, 3])
    np.testing.assert_array_equal(swap, [False, True, False])
    idx, swap, both, point = V.visible_grasps(cloud, contacts, details=True)
    np.testing.assert_array_equal(idx, [0, 1, 3])
    np.testing.assert_array_equal(both, [False, False, True])
    np.testing.assert_array_equal(point, [0, 1, 2])     # nearest to the visible (first) contact
    idx, swap = V.visible_grasps(cloud, contacts, tol=0.004)
    np.testing.assert_array_equal(idx, [0, 1, 3, 4])
    idx, swap = V.visible_grasps(np.zeros((0, 3)), contacts)
    assert idx.shape == (0,) and swap.shape == (0,)
    with pytest.raises(ValueError):
        V.visible_grasps(cloud, contacts[:, 0])


def test_sample_points():
    cloud = np.arange(30, dtype=float).reshape(10, 3)
    few, idx = V.sample_points(cloud, 4, rng=0, return_index=True)
    assert few.shape == (4, 3) and len(set(idx)) == 4
    np.testing.assert_array_equal(few, cloud[idx])
    many, idx = V.sample_points(cloud, 25, rng=0, return_index=True)
    assert many.shape == (25, 3) and set(idx) == set(range(10))
    np.testing.assert_array_equal(many, V.sample_points(cloud, 25, rng=0))
    with pytest.raises(ValueError):
        V.sample_points(np.zeros((0, 3)), 5)
