"""The prepare stage is deterministic: the same seed writes the same bytes."""
import hashlib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from l2g.config import load_params
from l2g.data.layout import GPNetData
from l2g.data.prepare import PRETRAIN_POINTS, data_summary, prepare_benchmark, write_pretraining_shapes
from l2g.pretraining import pretraining_clouds, probe_accuracy

ROOT = Path(__file__).resolve().parents[1]


def digest(root: Path) -> dict:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def test_same_seed_same_files_and_readable(tmp_path):
    smoke = load_params(ROOT / "params.yaml", scale="smoke").prepare
    p = replace(smoke, n_train=3, n_test=2, n_shift=1, pairs_per_object=4, train_views=2, test_views=1,
                workers=1)
    a = prepare_benchmark(tmp_path / "a", p, seed=3, progress=False)
    prepare_benchmark(tmp_path / "b", replace(p, workers=2), seed=3, progress=False)
    assert digest(tmp_path / "a") == digest(tmp_path / "b")      # workers do not change the output
    c = prepare_benchmark(tmp_path / "c", p, seed=4, progress=False)
    assert digest(tmp_path / "a") != digest(tmp_path / "c")
    data = GPNetData(tmp_path / "a")
    assert len(data.train_shapes) == 3 and len(data.test_shapes) == 2 and len(data.shift_shapes) == 1
    assert a["candidates"].sum() == sum(len(data.grasps(s)["success"]) for s in a["name"])
    assert len(c) == 6
    assert [data.num_views(s) for s in data.train_shapes] == [2, 2, 2]     # train_views
    assert [data.num_views(s) for s in data.test_shapes + data.shift_shapes] == [1, 1, 1]
    # DeCo's unlabelled shapes: the training objects and pybullet_data meshes, never test or shift
    shapes = write_pretraining_shapes(tmp_path / "pre.npz", tmp_path / "a", n_extra=1, seed=3)
    assert list(shapes["sources"]) == [f"train:{s}" for s in data.train_shapes] + ["pybullet_data:0"]
    assert shapes["points"].shape == (4, PRETRAIN_POINTS, 3)
    # the probe's categories (objects.csv) are the procedural names' <category>_<NNN>
    pre = replace(load_params(ROOT / "params.yaml", scale="smoke").pretrain, views_per_shape=1, n_points=64)
    _, probe = pretraining_clouds(data, str(tmp_path / "pre.npz"), pre, seed=3)
    names = sorted(data.train_shapes)
    assert [probe["categories"][i] for i in probe["train_labels"]] == [n.rsplit("_", 1)[0] for n in names[::2]]
    assert [probe["categories"][i] for i in probe["test_labels"]] == [n.rsplit("_", 1)[0] for n in names[1::2]]


# Copies of GPNet-simulator's gpnet_data/ and pybullet-object-models' ycb_objects/ beside
# the repository (not part of it): the test is skipped where they are absent.
DATASETS = ROOT / ".." / "shared" / "datasets"
GPNET, YCB = DATASETS / "gpnet_objects", DATASETS / "ycb_objects"


@pytest.mark.skipif(not ((GPNET / "urdf").is_dir() and YCB.is_dir()),
                    reason=f"no copies of GPNet's and the YCB objects under {DATASETS}")
def test_prepare_real_objects(tmp_path):
    from l2g.objects import load_collision_parts, object_mass, read_obj_parts
    gpnet = tmp_path / "gpnet_data"          # two train, one test shape of GPNet's, by name
    gpnet.mkdir()
    for sub in ("urdf", "processed"):
        (gpnet / sub).symlink_to(GPNET / sub, target_is_directory=True)
    (gpnet / "train_set.csv").write_text("box003\n1d4480abe9aa45ce51a99c0e19a8a54\n")
    (gpnet / "test_set.csv").write_text("cylinder005\n")
    smoke = load_params(ROOT / "params.yaml", scale="smoke")
    p = replace(smoke.prepare, n_train=2, n_test=1, n_shift=2, pairs_per_object=3, train_views=2, test_views=1,
                workers=1, objects=str(gpnet), shift_objects=str(YCB))
    table = prepare_benchmark(tmp_path / "b", p, seed=0, progress=False)
    data = GPNetData(tmp_path / "b")
    assert data.train_shapes == ["box003", "1d4480abe9aa45ce51a99c0e19a8a54"]
    assert data.test_shapes == ["cylinder005"] and data.shift_shapes == ["shift_ycb_banana", "shift_ycb_chips_can"]
    assert (table["candidates"] > 0).all() and [data.num_views(s) for s in data.shift_shapes] == [1, 1]
    csv = pd.read_csv(tmp_path / "b" / "objects" / "objects.csv")
    urdfs = {"box003": GPNET / "urdf" / "box003.urdf", "cylinder005": GPNET / "urdf" / "cylinder005.urdf",
             "1d4480abe9aa45ce51a99c0e19a8a54": GPNET / "urdf" / "1d4480abe9aa45ce51a99c0e19a8a54.urdf",
             "shift_ycb_banana": YCB / "YcbBanana" / "model.urdf",
             "shift_ycb_chips_can": YCB / "YcbChipsCan" / "model.urdf"}
    for row in csv.itertuples():
        written = tmp_path / "b" / "objects" / f"{row.name}.urdf"
        assert row.mass == object_mass(urdfs[row.name])      # the URDF's mass, kept (and simulated)
        assert object_mass(written) == pytest.approx(row.mass, rel=1e-9)   # written to 10 digits
        # the simulator's parts are the URDF's collision parts (turned and moved for YCB's)
        assert len(read_obj_parts(tmp_path / "b" / "objects" / f"{row.name}_vhacd.obj")) == \
            len(load_collision_parts(urdfs[row.name]))
    ycb = csv[csv.split == "shift"]
    assert ycb["extent_x"].tolist()[0] > 0.19          # the banana at its real 19.6 cm
    per_cat, _ = data_summary(table)
    assert sorted(zip(per_cat.split, per_cat.category)) == [
        ("shift", "ycb_banana"), ("shift", "ycb_chips_can"), ("test", "cylinder"),
        ("train", "box"), ("train", "shapenetsem")]
    assert (per_cat["objects"] > 0).all()
    # the probe over categories: its two train objects split one / one, so there is
    # nothing to learn from one category; it says so instead of printing 0 %
    write_pretraining_shapes(tmp_path / "pre.npz", tmp_path / "b", n_extra=0, seed=0)
    pre = replace(smoke.pretrain, views_per_shape=1, n_points=64)
    _, probe = pretraining_clouds(data, str(tmp_path / "pre.npz"), pre, seed=0)
    assert probe["categories"] == ["box", "shapenetsem"] and np.isnan(probe_accuracy(None, probe))
    assert "one category" in probe["note"] and "\n" not in probe["note"]


def test_probe_note_and_majority():
    from l2g.pretraining import _majority, probe_note
    ok = {"train_labels": [0, 0, 1], "test_labels": [0, 1, 2], "categories": ["a", "b", "c"]}
    assert probe_note(ok) == "" and _majority(ok) == pytest.approx(1 / 3)
    assert "appears among its train" in probe_note({**ok, "test_labels": [2, 2]})
    assert "one category (a)" in probe_note({**ok, "train_labels": [0, 0]})
    assert "no held-out" in probe_note({**ok, "test_labels": []})
    assert np.isnan(probe_accuracy(None, {**ok, "test_labels": [2]}))
