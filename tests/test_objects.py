"""Tests of l2g.objects: procedural meshes, the benchmark catalog, writing and loading."""
import os
from collections import Counter
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import trimesh

from l2g.objects import (CATEGORIES, SHIFT_CATEGORIES, ObjectLoadError, benchmark_objects,
                         load_collision_parts, read_obj_parts,
                         load_object, load_object_folder, make_object, object_mass,
                         pretraining_shapes, write_objects)

ALL = CATEGORIES + SHIFT_CATEGORIES
GRIPPER_OPENING = 0.085


def at_rest(mesh: trimesh.Trimesh) -> bool:
    lo, hi = mesh.bounds
    return abs(lo[2]) < 1e-9 and np.abs((lo[:2] + hi[:2]) / 2).max() < 1e-9


@pytest.fixture(scope="module")
def full():
    return benchmark_objects(0)


# --------------------------------------------------------------------------- procedural
@pytest.mark.parametrize("category", ALL)
def test_category_is_a_closed_solid_at_rest(category):
    for seed in range(3):
        mesh = make_object(category, np.random.default_rng(seed))
        assert mesh.is_watertight and mesh.volume > 0
        assert len(mesh.split(only_watertight=False)) == 1
        assert at_rest(mesh)
        assert len(mesh.faces) <= 3000
        assert 0.013 <= mesh.extents.min() and mesh.extents.max() <= 0.15
        if category != "bowl":  # only most bowls fit (test_most_bowls_fit_the_gripper)
            assert mesh.extents[:2].min() < GRIPPER_OPENING


def test_most_bowls_fit_the_gripper():
    # the simulator grasps convex hulls, so a bowl is grasped whole, across its rim
    widths = {cat: np.array([make_object(cat, np.random.default_rng(seed)).extents[:2].min()
                             for seed in range(40)]) for cat in ("bowl", "mug", "soda_can")}
    assert 0.55 <= np.mean(widths["bowl"] < GRIPPER_OPENING) <= 0.85
    assert widths["bowl"].min() >= 0.05 - 1e-9 and widths["bowl"].max() <= 0.13 + 1e-9
    assert np.all((0.055 - 1e-9 <= widths["mug"]) & (widths["mug"] < 0.084))
    assert np.all((0.05 - 1e-9 <= widths["soda_can"]) & (widths["soda_can"] <= 0.07 + 1e-9))


@pytest.mark.parametrize("category", ALL)
def test_variety_and_determinism(category):
    a = make_object(category, np.random.default_rng(1))
    b = make_object(category, np.random.default_rng(1))
    c = make_object(category, np.random.default_rng(2))
    assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.faces, b.faces)
    assert not np.allclose(a.extents, c.extents)


def test_category_features():
    rng = np.random.default_rng(0)
    bowl = make_object("bowl", rng)
    assert bowl.volume < 0.4 * bowl.convex_hull.volume  # hollow, thin wall
    mug = make_object("mug", rng)
    assert mug.extents[0] > mug.extents[1] + 0.01  # the handle sticks out along x
    assert mug.volume < 0.6 * mug.convex_hull.volume  # hollow
    bottle = make_object("bottle", rng)
    top = bottle.vertices[bottle.vertices[:, 2] > 0.9 * bottle.extents[2]]
    assert np.linalg.norm(top[:, :2], axis=1).max() < 0.3 * bottle.extents[0]  # a neck
    can = make_object("soda_can", rng)
    highest = can.vertices[can.vertices[:, 2] > can.extents[2] - 1e-9]
    assert np.linalg.norm(highest[:, :2], axis=1).min() > 0.3 * can.extents[0]  # a rim, lid below it
    box = make_object("tissue_box", rng)
    assert box.volume < 0.98 * np.prod(box.extents)  # an opening in the top
    car = make_object("toy_car", rng)
    ground = car.vertices[car.vertices[:, 2] < 1e-6]
    assert len({(sx, sy) for sx, sy in np.sign(ground[:, :2])}) == 4  # four wheels touch the ground
    assert np.abs(ground[:, 0]).min() > 0.1 * car.extents[0]


def test_unknown_category():
    with pytest.raises(ValueError, match="spaceship"):
        make_object("spaceship", np.random.default_rng(0))


# --------------------------------------------------------------------------- catalog
def test_full_benchmark(full):
    assert len(full) == 240
    names = [s.name for s in full]
    assert len(set(names)) == len(names)
    splits = Counter(s.split for s in full)
    assert splits == {"train": 195, "test": 30, "shift": 15}
    for split, n in (("train", 195), ("test", 30)):
        counts = Counter(s.category for s in full if s.split == split)
        assert set(counts) == set(CATEGORIES)
        assert max(counts.values()) - min(counts.values()) <= 1 and sum(counts.values()) == n
    for s in full:
        assert s.mesh.is_watertight and s.mesh.volume > 0 and at_rest(s.mesh), s.name
        assert len(s.mesh.faces) <= 3000, s.name
        assert 0.013 <= s.mesh.extents.min() and s.mesh.extents.max() <= 0.15, s.name
    ext = np.concatenate([s.mesh.extents for s in full if s.split != "shift"])
    assert 0.05 < np.median(ext) < 0.09
    # the test objects are drawn afresh, not copies of training objects
    train_sizes = {tuple(np.round(s.mesh.extents, 9)) for s in full if s.split == "train"}
    assert not any(tuple(np.round(s.mesh.extents, 9)) in train_sizes for s in full if s.split == "test")


def test_shift_set(full):
    shift = [s for s in full if s.split == "shift"]
    assert sum(s.category not in CATEGORIES for s in shift) >= 8
    external = [s for s in shift if s.source.startswith("pybullet_data:")]
    assert len(external) >= 5
    for s in external:
        assert 0.05 - 1e-9 <= s.mesh.extents.max() <= 0.12 + 1e-9 or s.category == "ball"
        assert s.mesh.extents[:2].min() < GRIPPER_OPENING or s.category == "torus"
    assert all(s.name.startswith("shift_") for s in shift)


def test_small_splits_and_independence():
    small = benchmark_objects(3, n_train=5, n_test=3, n_shift=3)
    assert [s.category for s in small if s.split == "train"] == list(CATEGORIES[:5])
    assert [s.category for s in small if s.split == "test"] == list(CATEGORIES[:3])
    shift = [s for s in small if s.split == "shift"]
    assert len(shift) == 3 and any(s.source.startswith("pybullet_data:") for s in shift)
    # the train objects do not depend on the size of the other splits
    other = benchmark_objects(3, n_train=5, n_test=0, n_shift=0)
    assert [s.name for s in other] == [s.name for s in small if s.split == "train"]
    for a, b in zip(other, small):
        assert np.array_equal(a.mesh.vertices, b.mesh.vertices)
    assert benchmark_objects(0, 0, 0, 0) == []
    with pytest.raises(ValueError, match="n_test"):
        benchmark_objects(0, 1, -1, 0)


def test_write_is_deterministic_and_round_trips(tmp_path):
    specs = benchmark_objects(0, n_train=8, n_test=0, n_shift=3)
    table = write_objects(specs, tmp_path / "a")
    write_objects(benchmark_objects(0, n_train=8, n_test=0, n_shift=3), tmp_path / "b")
    for f in sorted((tmp_path / "a").iterdir()):
        assert f.read_bytes() == (tmp_path / "b" / f.name).read_bytes(), f.name
    assert list(table.columns) == ["name", "category", "split", "source",
                                   "extent_x", "extent_y", "extent_z", "volume", "mass"]
    csv = pd.read_csv(tmp_path / "a" / "objects.csv")
    assert list(csv.name) == [s.name for s in specs] and np.allclose(csv.volume, table.volume)
    for spec, row in zip(specs, table.itertuples()):
        urdf = tmp_path / "a" / f"{spec.name}.urdf"
        mesh = load_object(urdf)
        assert mesh.is_watertight
        assert mesh.volume == pytest.approx(spec.mesh.volume, rel=1e-5)
        assert row.mass == pytest.approx(2 * spec.mesh.volume)  # GPNet's convention
        assert object_mass(urdf) == pytest.approx(row.mass, rel=1e-9)
        assert object_mass(tmp_path / "a" / f"{spec.name}.obj") is None
    dense = write_objects(specs[:2], tmp_path / "c", density=500.0)
    assert np.allclose(dense.mass, 500.0 * dense.volume)


def test_pybullet_loads_written_urdf(tmp_path):
    import pybullet as pb
    specs = benchmark_objects(0, n_train=2, n_test=0, n_shift=0)
    write_objects(specs, tmp_path)
    client = pb.connect(pb.DIRECT)
    try:
        body = pb.loadURDF(str(tmp_path / f"{specs[0].name}.urdf"), physicsClientId=client)
        assert pb.getDynamicsInfo(body, -1, physicsClientId=client)[0] == pytest.approx(2 * specs[0].mesh.volume)
    finally:
        pb.disconnect(client)


def test_pretraining_shapes():
    a, b = pretraining_shapes(0, 3), pretraining_shapes(0, 3)
    assert len(a) == 3
    for x, y in zip(a, b):
        assert np.array_equal(x.vertices, y.vertices)
        assert x.is_watertight and at_rest(x) and len(x.faces) <= 3000
        assert 0.05 - 1e-9 <= x.extents.max() <= 0.12 + 1e-9
    assert not np.array_equal(pretraining_shapes(1, 1)[0].extents, a[0].extents)


# --------------------------------------------------------------------------- loader
def _box_obj(path, extents=(0.02, 0.04, 0.06)):
    trimesh.creation.box(extents=extents).export(str(path))
    return path


def test_urdf_scale_and_origin(tmp_path):
    _box_obj(tmp_path / "part.obj")
    (tmp_path / "thing.urdf").write_text("""
<?xml version="1.0"?>
<robot name="thing"><link name="a">
      <visual><origin xyz="0 0 1" rpy="0 0 1.5707963267948966"/>
        <geometry><mesh filename="part.obj" scale="2 1 1"/></geometry></visual>
      <collision><origin xyz="0 0 2"/><geometry><mesh filename="part.obj"/></geometry></collision>
      <collision><geometry><box size="1 1 1"/></geometry></collision>
    </link></robot>""")   # a blank line before <?xml, as in GPNet-simulator's files
    mesh = load_object(tmp_path / "thing.urdf")
    # the visual mesh: scaled to 0.04 x 0.04 x 0.06, then turned a quarter about z and lifted by 1
    assert np.allclose(mesh.extents, [0.04, 0.04, 0.06])
    assert np.allclose(mesh.bounds.mean(axis=0), [0, 0, 1])
    assert mesh.volume == pytest.approx(0.04 * 0.04 * 0.06)
    # the simulator's parts: the collision mesh, lifted by 2
    parts = load_collision_parts(tmp_path / "thing.urdf")
    assert len(parts) == 1 and np.allclose(parts[0].mean(axis=0), [0, 0, 2])
    assert np.allclose(np.ptp(parts[0], axis=0), [0.02, 0.04, 0.06])


def test_urdf_combines_meshes_and_parts_fall_back_to_visual(tmp_path):
    _box_obj(tmp_path / "a.obj")
    _box_obj(tmp_path / "b.stl")
    (tmp_path / "two.urdf").write_text("""<robot name="two"><link name="l">
      <visual><geometry><mesh filename="a.obj"/></geometry></visual>
      <visual><origin xyz="1 0 0"/><geometry><mesh filename="b.stl"/></geometry></visual>
      <collision><geometry><box size="1 1 1"/></geometry></collision>
    </link></robot>""")
    mesh = load_object(tmp_path / "two.urdf")
    assert mesh.volume == pytest.approx(2 * 0.02 * 0.04 * 0.06)
    assert mesh.extents[0] == pytest.approx(1.02)
    parts = load_collision_parts(tmp_path / "two.urdf")   # no collision mesh: the visual ones
    assert len(parts) == 2 and parts[1][:, 0].min() == pytest.approx(0.99)


def test_obj_parts_are_its_o_groups(tmp_path):
    path = tmp_path / "parts.obj"
    path.write_text("o a\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n"
                    "o b\nv 5 0 0\nv 6 0 0\nv 5 1 0\nv 5 0 1\nf 5 6 7\nf -4 -3 -1\nf 5 7 8\nf 6 7 8\n")
    parts = read_obj_parts(path)
    assert len(parts) == 2 and parts[1][:, 0].min() == 5
    (tmp_path / "bad.obj").write_text("v 0 0 0\nf 1 2 9\n")
    with pytest.raises(ObjectLoadError, match="bad.obj"):
        read_obj_parts(tmp_path / "bad.obj")


def test_written_urdf_collides_as_its_decomposition(tmp_path):
    from l2g.objects.decompose import simulation_parts
    bowl = [s for s in benchmark_objects(0, n_train=1, n_test=0, n_shift=0)]
    assert bowl[0].category == "bowl"
    write_objects(bowl, tmp_path)
    name = bowl[0].name
    assert 'filename="%s_vhacd.obj"' % name in (tmp_path / f"{name}.urdf").read_text()
    parts = simulation_parts(tmp_path / f"{name}.urdf")
    assert len(parts) >= 4                                 # a bowl is not one hull
    assert load_object(tmp_path / f"{name}.urdf").is_watertight   # rendering: the mesh
    # the parts keep the cavity: the bowl's centre, 1 cm above its floor, is outside them
    import trimesh as tm
    floor = bowl[0].mesh.bounds[0, 2]
    probe = np.array([[0.0, 0.0, bowl[0].mesh.extents[2] * 0.8 + floor]])
    inside = [tm.Trimesh(p).convex_hull.contains(probe)[0] for p in parts]
    assert not any(inside) and bowl[0].mesh.convex_hull.contains(probe)[0]


def test_folder_objects_for_the_shift_set(tmp_path):
    from l2g.objects.catalog import folder_objects
    _box_obj(tmp_path / "003_cracker_box.obj", (0.06, 0.16, 0.21))
    _box_obj(tmp_path / "005_tomato_soup_can.stl")
    specs = folder_objects(tmp_path, 5)
    assert [s.name for s in specs] == ["shift_003_cracker_box", "shift_005_tomato_soup_can"]
    box = specs[0].mesh
    assert at_rest(box) and box.is_watertight
    assert box.extents[2] == pytest.approx(0.06)          # most probable pose: lying flat
    assert len(benchmark_objects(0, 2, 0, 1, shift_objects=str(tmp_path))) == 3


def test_load_object_folder(tmp_path):
    _box_obj(tmp_path / "mug_000.obj")
    (tmp_path / "mug_000.urdf").write_text(
        '<robot name="m"><link name="l"><visual><geometry><mesh filename="mug_000.obj"/>'
        '</geometry></visual></link></robot>')
    _box_obj(tmp_path / "can.stl")
    (tmp_path / "objects.csv").write_text("name\n")
    _box_obj(tmp_path / "mug_000_vhacd.obj")       # the mug's decomposition: not an object
    _box_obj(tmp_path / "duck_vhacd.obj")          # no duck beside it: an object
    found = load_object_folder(tmp_path)
    assert found == {"can": tmp_path / "can.stl", "duck_vhacd": tmp_path / "duck_vhacd.obj",
                     "mug_000": tmp_path / "mug_000.urdf"}
    assert object_mass(found["mug_000"]) is None  # no <inertial>
    with pytest.raises(ObjectLoadError):
        load_object_folder(tmp_path / "nowhere")


def test_loader_errors(tmp_path):
    (tmp_path / "notes.txt").write_text("hello")
    (tmp_path / "points.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    (tmp_path / "nomesh.urdf").write_text(
        '<robot name="r"><link name="l"><collision><geometry><box size="1 1 1"/></geometry>'
        '</collision></link></robot>')
    (tmp_path / "lost.urdf").write_text(
        '<robot name="r"><link name="l"><visual><geometry><mesh filename="gone.obj"/></geometry>'
        '</visual></link></robot>')
    (tmp_path / "bad.urdf").write_text("<robot><link>")
    cases = {"missing.obj": "no such file", "notes.txt": "unknown mesh extension",
             "points.obj": "no faces", "nomesh.urdf": "no mesh", "lost.urdf": "gone.obj",
             "bad.urdf": "not valid XML"}
    for name, problem in cases.items():
        with pytest.raises(ObjectLoadError, match=problem) as err:
            load_object(tmp_path / name)
        assert isinstance(err.value, ValueError)
        assert name in str(err.value) and "\n" not in str(err.value)


# --------------------------------------------------------------------------- real objects
# Copies of GPNet-simulator's gpnet_data/ and pybullet-object-models' ycb_objects/, kept
# beside the repository (not part of it): skipped where they are absent.
DATASETS = Path(os.environ.get("L2G_SHARED", Path(__file__).resolve().parents[2] / "shared")) / "datasets"
GPNET, YCB = DATASETS / "gpnet_objects", DATASETS / "ycb_objects"
needs_gpnet = pytest.mark.skipif(not (GPNET / "urdf").is_dir(), reason=f"no copy of GPNet's objects at {GPNET}")
needs_ycb = pytest.mark.skipif(not YCB.is_dir(), reason=f"no copy of pybullet-object-models' YCB objects at {YCB}")


def small_gpnet(tmp_path, train=("box003", "1d4480abe9aa45ce51a99c0e19a8a54"), test=("cylinder005",)):
    """A gpnet_data/ folder with its own split files over the copy's urdf/ and processed/."""
    root = tmp_path / "gpnet_data"
    root.mkdir()
    for sub in ("urdf", "processed"):
        (root / sub).symlink_to(GPNET / sub, target_is_directory=True)
    (root / "train_set.csv").write_text("".join(f"{n}\n" for n in train))
    (root / "test_set.csv").write_text("".join(f"{n}\n" for n in test))
    return root


def test_category_from_name():
    from l2g.objects import category_from_name
    assert [category_from_name(n) for n in ("box007", "cylinder019", "bowl_003", "soda_can_012",
                                            "1d4480abe9aa45ce51a99c0e19a8a54", "mug")] == \
        ["box", "cylinder", "bowl", "soda_can", "shapenetsem", "mug"]


@needs_gpnet
def test_gpnet_objects_keep_urdf_mass_and_parts(tmp_path):
    from l2g.objects import gpnet_objects
    specs = gpnet_objects(small_gpnet(tmp_path), 5, 1)   # a split with fewer shapes gives them all
    assert [(s.name, s.category, s.split) for s in specs] == [
        ("box003", "box", "train"), ("1d4480abe9aa45ce51a99c0e19a8a54", "shapenetsem", "train"),
        ("cylinder005", "cylinder", "test")]
    for s in specs:
        urdf = GPNET / "urdf" / f"{s.name}.urdf"
        assert s.mass == object_mass(urdf) and s.mass < 0.002       # GPNet's sub-gram masses, as given
        given = load_collision_parts(urdf)
        assert len(s.parts) == len(given) and all(np.array_equal(a, b) for a, b in zip(s.parts, given))
        assert s.mesh.is_watertight and abs(s.mesh.bounds[0, 2]) < 1e-3     # its own frame, on z = 0
        assert s.source.startswith(f"gpnet:urdf/{s.name}.urdf")


@needs_ycb
def test_ycb_objects_real_size_urdf_mass_at_rest():
    from l2g.objects import folder_objects
    specs = folder_objects(YCB, 2)                      # the first two by sorted name
    assert [(s.name, s.category) for s in specs] == [("shift_ycb_banana", "ycb_banana"),
                                                     ("shift_ycb_chips_can", "ycb_chips_can")]
    banana, can = specs
    assert "visual mesh textured_simple_reoriented.obj" in banana.source        # it has one
    assert "textured.obj not found: mesh from the collision parts" in can.source  # the copy lacks it
    for s, folder in zip(specs, ("YcbBanana", "YcbChipsCan")):
        urdf = YCB / folder / "model.urdf"
        assert s.mass == object_mass(urdf) and s.mass > 0.05      # the URDF's real mass (kg)
        given = np.vstack(load_collision_parts(urdf))              # with the URDF's scale and origin
        parts = np.vstack(s.parts)
        assert len(s.parts) == len(load_collision_parts(urdf))
        # real size: the same solid turned (distances kept), extents those of the collision mesh
        def diameter(v):
            return np.linalg.norm(v[:, None] - v[None], axis=-1).max()
        assert diameter(parts) == pytest.approx(diameter(given), rel=1e-9)
        assert np.allclose(np.sort(np.ptp(parts, axis=0)), np.sort(np.ptp(given, axis=0)), atol=0.003)
        assert np.allclose(np.sort(s.mesh.extents), np.sort(np.ptp(given, axis=0)), atol=0.005)
        # at rest: the collision parts (what the simulator stands on the table) on z = 0, centred
        lo, hi = parts.min(axis=0), parts.max(axis=0)
        assert abs(lo[2]) < 1e-12 and np.abs((lo[:2] + hi[:2]) / 2).max() < 1e-12
        assert abs(s.mesh.bounds[0, 2]) < 0.003          # the visual mesh within V-HACD's mm of them
        assert s.mesh.is_watertight and len(s.mesh.faces) <= 3000
    assert banana.mesh.extents.max() > 0.19 and can.mesh.extents.max() > 0.24   # never rescaled
    # deterministic, and the same object whatever n
    again = folder_objects(YCB, 1)[0]
    assert np.array_equal(again.mesh.vertices, banana.mesh.vertices) and again.source == banana.source


def _one_line(exc_info, *words):
    msg = str(exc_info.value)
    assert isinstance(exc_info.value, ValueError) and "\n" not in msg, msg
    for w in words:
        assert str(w) in msg, msg


@needs_gpnet
def test_real_object_folder_errors(tmp_path):
    from l2g.objects import folder_objects, gpnet_objects
    with pytest.raises(ObjectLoadError) as err:
        benchmark_objects(0, 1, 1, 0, objects=str(tmp_path / "nowhere"))
    _one_line(err, "prepare.objects", tmp_path / "nowhere", "no such folder", "gpnet_data")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ObjectLoadError) as err:
        gpnet_objects(tmp_path / "empty", 1, 1)
    _one_line(err, "prepare.objects", tmp_path / "empty" / "train_set.csv", "no such split file")
    for split in ("train", "test"):
        (tmp_path / "empty" / f"{split}_set.csv").write_text("box003\n")
    with pytest.raises(ObjectLoadError) as err:
        gpnet_objects(tmp_path / "empty", 1, 1)
    _one_line(err, "prepare.objects", tmp_path / "empty", "no urdf/ folder")
    for split in ("train", "test"):
        (tmp_path / "empty" / f"{split}_set.csv").unlink()
    root = small_gpnet(tmp_path)
    (root / "test_set.csv").unlink()
    with pytest.raises(ObjectLoadError) as err:
        gpnet_objects(root, 1, 1)
    _one_line(err, "prepare.objects", root / "test_set.csv", "no such split file")
    (root / "test_set.csv").write_text("box003_typo\n")
    with pytest.raises(ObjectLoadError) as err:
        gpnet_objects(root, 1, 1)
    _one_line(err, root / "urdf" / "box003_typo.urdf", "no such file", "test_set.csv")
    (root / "test_set.csv").write_text("\n")
    with pytest.raises(ObjectLoadError) as err:
        gpnet_objects(root, 1, 1)
    _one_line(err, root / "test_set.csv", "lists no shape")
    # the shift set: a missing folder, one without objects, a subfolder without model.urdf
    with pytest.raises(ObjectLoadError) as err:
        benchmark_objects(0, 0, 0, 1, shift_objects=str(tmp_path / "nowhere"))
    _one_line(err, "prepare.shift_objects", tmp_path / "nowhere", "no such folder")
    with pytest.raises(ObjectLoadError) as err:
        folder_objects(tmp_path / "empty", 1)
    _one_line(err, "prepare.shift_objects", tmp_path / "empty", "no object", "model.urdf")
    ycb = tmp_path / "ycb_objects"
    (ycb / "YcbThing").mkdir(parents=True)
    (ycb / "YcbOther").mkdir()
    (ycb / "YcbOther" / "model.urdf").write_text("<robot><link>")
    with pytest.raises(ObjectLoadError) as err:
        folder_objects(ycb, 1)
    _one_line(err, "prepare.shift_objects", ycb / "YcbThing", "no model.urdf")
    (ycb / "YcbThing").rmdir()
    with pytest.raises(ObjectLoadError) as err:   # a malformed URDF: its path, one line
        folder_objects(ycb, 1)
    _one_line(err, "prepare.shift_objects", ycb / "YcbOther" / "model.urdf", "not valid XML")
