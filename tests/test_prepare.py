"""The prepare stage is deterministic: the same seed writes the same bytes, and a resumed or
repeated prepare writes the bytes a fresh one writes, reusing no stale work."""
import hashlib
import importlib.util
import json
import os
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import trimesh
import yaml
from scipy.spatial import cKDTree

from l2g.config import Simulation, load_params
from l2g.data import prepare as prep
from l2g.data.layout import GPNetData
from l2g.data.prepare import PRETRAIN_POINTS, data_summary, prepare_benchmark, write_pretraining_shapes
from l2g.objects import read_obj_parts
from l2g.pretraining import pretraining_clouds, probe_accuracy
from l2g.sim.protocol import Status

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
DATASETS = Path(os.environ.get("L2G_SHARED", ROOT.parent / "shared")) / "datasets"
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


# --------------------------------------------------------------------------- the resumable store
# prepare_benchmark with each object's job replaced by a stand-in that returns, at once,
# files that are a function of the whole job (its mesh and given parts included): the
# store's reuse, placing and clean-up are what these tests are about, not the simulator.

_URDF = """<?xml version="1.0" ?>
<robot name="model.urdf"><link name="baseLink">
<inertial><origin rpy="0 0 0" xyz="0 0 0"/><mass value="0.05"/>
<inertia ixx="1e-3" ixy="0" ixz="0" iyy="1e-3" iyz="0" izz="1e-3"/></inertial>
<visual><geometry><mesh filename="visual.obj" scale="1 1 1"/></geometry></visual>
<collision><geometry><mesh filename="collision.obj" scale="1 1 1"/></geometry></collision>
</link></robot>
"""
BLOCK = (0.04, 0.06, 0.08)


def _obj(parts) -> str:
    """An OBJ file of one ``o`` group per part (trimesh meshes)."""
    lines, base = [], 0
    for k, part in enumerate(parts):
        lines.append(f"o part{k}")
        lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in part.vertices]
        lines += [f"f {a + 1 + base} {b + 1 + base} {c + 1 + base}" for a, b, c in part.faces]
        base += len(part.vertices)
    return "\n".join(lines) + "\n"


def _box(extents, centre=(0.0, 0.0, 0.0)):
    box = trimesh.creation.box(extents)
    box.apply_translation(centre)
    return box


ONE_PART = [_box(BLOCK)]
#: the same block as two halves: the same hull, rest pose and mesh, another decomposition
TWO_HALVES = [_box((0.04, 0.03, 0.08), (0, -0.015, 0)), _box((0.04, 0.03, 0.08), (0, 0.015, 0))]


def _block_folder(folder: Path, parts) -> Path:
    """A pybullet-object-models style folder holding one block (YcbBlock/model.urdf) whose
    visual mesh is the block and whose collision mesh is `parts`."""
    block = folder / "YcbBlock"
    block.mkdir(parents=True, exist_ok=True)
    (block / "model.urdf").write_text(_URDF)
    (block / "visual.obj").write_text(_obj([_box(BLOCK)]))
    (block / "collision.obj").write_text(_obj(parts))
    return folder


def _stand_in_job(job: dict) -> dict:
    """Files that are a function of every field of the job (mesh and given parts too):
    an annotation, one depth file per view and the camera info."""
    tag = hashlib.sha256(json.dumps({k: hashlib.sha256(v).hexdigest() if isinstance(v, bytes) else v
                                      for k, v in job.items()}, sort_keys=True).encode()).hexdigest()
    name = job["name"]
    files = {f"annotations/candidate/{name}_c.npy": f"{tag} annotations".encode(),
             **{f"images/{name}/render{v}Depth0001.exr": f"{tag} view {v}".encode() for v in range(job["n_views"])},
             f"images/{name}/CameraInfo.npy": f"{tag} {job['n_views']} views".encode()}
    row = {**dict.fromkeys(prep.ROW_COLUMNS, 0), "name": name, "parts": 1, "candidates": job["n_pairs"]}
    return {"row": row, "files": files}


@pytest.fixture
def stand_in(monkeypatch):
    """The stand-in job; returns the list of the objects whose job ran."""
    ran = []
    monkeypatch.setattr(prep, "_object_job", lambda job: ran.append(job["name"]) or _stand_in_job(job))
    return ran


def _store_params(tmp_path, parts=ONE_PART, **changes):
    smoke = load_params(ROOT / "params.yaml", scale="smoke").prepare
    shift = _block_folder(tmp_path / "shift_objects", parts)
    return replace(smoke, **{"n_train": 2, "n_test": 1, "n_shift": 1, "pairs_per_object": 4, "train_views": 3,
                             "test_views": 2, "workers": 1, "shift_objects": str(shift), **changes})


def _interrupted_after_every_object(root: Path, p, monkeypatch) -> Path:
    """A prepare stopped after every object's job finished and was stored, before the
    benchmark was written: returns the store (``.<root>.partial/``, beside the root)."""
    def stop_after_the_last(name):
        if name == "shift_ycb_block":
            raise KeyboardInterrupt("stopped")
    monkeypatch.setattr(prep, "_object_done", stop_after_the_last)
    with pytest.raises(KeyboardInterrupt):
        prep.prepare_benchmark(root, p, seed=3, progress=False)
    monkeypatch.setattr(prep, "_object_done", lambda name: None)
    store = root.parent / f".{root.name}.partial"
    assert len(list(store.glob("*.json"))) == p.n_train + p.n_test + p.n_shift      # every object kept
    return store


def test_job_fingerprint_follows_the_given_convex_parts():
    """Two jobs that differ only in their object's given convex parts (e.g. a GPNet
    object's processed/ decomposition) are two fingerprints: neither reuses the other's work."""
    job = {"name": "a", "split": "train", "mesh": b"v 0 0 0\n", "parts": b"o p0\nv 0 0 0\n", "mass": 0.1,
           "n_pairs": 4, "n_views": 2, "seed": 3, "index": 0}
    base = prep.job_fingerprint(job)
    assert prep.job_fingerprint(dict(job)) == base
    assert prep.job_fingerprint({**job, "parts": b"o p0\nv 0 0 1\n"}) != base
    assert prep.job_fingerprint({**job, "parts": b"o p0\nv 0 0 0\no p1\nv 0 0 0\n"}) != base
    assert prep.job_fingerprint({**job, "parts": None}) != base
    assert prep.job_fingerprint({**job, "parts": job["mesh"]}) != base


def test_a_resumed_prepare_recomputes_an_object_whose_convex_parts_changed(tmp_path, stand_in, monkeypatch):
    """The simulator builds an object from its convex parts: an object whose decomposition
    changed after an interrupted run (its mesh unchanged) is prepared again, and the
    benchmark is the one a fresh prepare of the new parts writes."""
    p = _store_params(tmp_path)
    root = tmp_path / "benchmark"
    _interrupted_after_every_object(root, p, monkeypatch)
    mesh = (root / "objects" / "shift_ycb_block.obj").read_bytes()
    _block_folder(tmp_path / "shift_objects", TWO_HALVES)
    stand_in.clear()
    prep.prepare_benchmark(root, p, seed=3, progress=False)
    assert stand_in == ["shift_ycb_block"]                      # the others were reused, it was not
    assert (root / "objects" / "shift_ycb_block.obj").read_bytes() == mesh       # only the parts changed
    assert len(read_obj_parts(root / "objects" / "shift_ycb_block_vhacd.obj")) == 2
    prep.prepare_benchmark(tmp_path / "fresh", p, seed=3, progress=False)
    assert digest(root) == digest(tmp_path / "fresh")


def test_a_stray_file_in_a_finished_objects_folder_never_reaches_the_benchmark(tmp_path, stand_in, monkeypatch):
    """A finished object's kept folder that holds a file its job did not write (a view of
    an older run, say) is not reused as it is: the benchmark holds only the files the
    object's job writes, the same as a fresh prepare's."""
    p = _store_params(tmp_path)
    root = tmp_path / "benchmark"
    store = _interrupted_after_every_object(root, p, monkeypatch)
    name = sorted(f.stem for f in store.glob("*.json"))[0]
    views = store / name / "images" / name
    assert (views / "render0Depth0001.exr").is_file()
    (views / "render7Depth0001.exr").write_bytes(b"a view of another run")
    (store / name / "notes.txt").write_text("stray")
    prep.prepare_benchmark(root, p, seed=3, progress=False)
    assert not (root / "images" / name / "render7Depth0001.exr").exists() and not (root / "notes.txt").exists()
    prep.prepare_benchmark(tmp_path / "fresh", p, seed=3, progress=False)
    assert digest(root) == digest(tmp_path / "fresh")


def test_a_rerun_with_fewer_views_leaves_no_view_of_the_earlier_run(tmp_path, stand_in):
    """prepare over the benchmark of an earlier run with more views (not emptied first):
    each object's images/<name>/ holds this run's views only, and the benchmark is the one
    a prepare into an empty folder writes."""
    root = tmp_path / "benchmark"
    prep.prepare_benchmark(root, _store_params(tmp_path), seed=3, progress=False)
    fewer = _store_params(tmp_path, train_views=2, test_views=1)
    table = prep.prepare_benchmark(root, fewer, seed=3, progress=False)
    for name, split in zip(table["name"], table["split"]):
        n = fewer.train_views if split == "train" else fewer.test_views
        assert sorted(f.name for f in (root / "images" / name).iterdir()) == \
            ["CameraInfo.npy", *(f"render{v}Depth0001.exr" for v in range(n))], name
    prep.prepare_benchmark(tmp_path / "fresh", fewer, seed=3, progress=False)
    assert digest(root) == digest(tmp_path / "fresh")


def test_a_rerun_decomposes_again_rather_than_take_an_earlier_decomposition_as_given_parts(tmp_path, stand_in):
    """A procedural object's decomposition, left in objects/ by an earlier run into the same
    folder, is not read as parts the object came with: the rerun's benchmark is a fresh
    prepare's."""
    root = tmp_path / "benchmark"
    table = prep.prepare_benchmark(root, _store_params(tmp_path), seed=3, progress=False)
    name = table.loc[table["split"] == "train", "name"].iloc[0]
    (root / "objects" / f"{name}_vhacd.obj").write_text(_obj(TWO_HALVES))   # as a real run leaves it
    stand_in.clear()
    more = _store_params(tmp_path, pairs_per_object=5)
    prep.prepare_benchmark(root, more, seed=3, progress=False)
    assert name in stand_in
    prep.prepare_benchmark(tmp_path / "fresh", more, seed=3, progress=False)
    assert digest(root) == digest(tmp_path / "fresh")


def test_the_objects_mass_follows_the_density_asked_for(tmp_path, stand_in):
    """``prepare.density`` (kg/m^3) sets every object's mass, the simulated one included,
    over GPNet's 2 x volume and over a mass the object came with."""
    table = prep.prepare_benchmark(tmp_path / "b", _store_params(tmp_path, density=750.0), seed=3, progress=False)
    np.testing.assert_allclose(table["mass"], 750.0 * table["volume"], rtol=1e-12)
    for name, mass in zip(table["name"], table["mass"]):
        urdf = (tmp_path / "b" / "objects" / f"{name}.urdf").read_text()
        assert float(urdf.split('<mass value="')[1].split('"')[0]) == pytest.approx(mass, rel=1e-9), name


def test_the_objects_run_where_the_simulation_params_say_with_a_progress_bar(tmp_path, stand_in, monkeypatch, capsys):
    """``simulation`` picks the backend and cluster that run the objects' jobs, with
    ``prepare.workers`` processes; the benchmark's folder is made with its parents; a bar
    counts the objects unless asked not to."""
    calls = []
    real = prep.run_tasks
    monkeypatch.setattr(prep, "run_tasks", lambda fn, tasks, **kw: calls.append(kw) or real(fn, tasks))
    p = _store_params(tmp_path, workers=3)
    root = tmp_path / "not" / "yet" / "there"
    prep.prepare_benchmark(root, p, seed=3, simulation=Simulation("ray", "ray://head:10001"))
    assert calls == [{"workers": 3, "backend": "ray", "address": "ray://head:10001"}]
    assert (root / "train_set.csv").is_file()
    assert "objects: 100%" in capsys.readouterr().err
    prep.prepare_benchmark(tmp_path / "local", p, seed=3, progress=False)
    assert calls[-1] == {"workers": 3, "backend": "local", "address": None}


def test_objects_a_backend_never_returned_are_named_and_nothing_is_written(tmp_path, stand_in, monkeypatch):
    """A backend that ends without one object's result (a lost worker): the prepare fails
    naming that object, keeps what finished for a resume and writes no benchmark."""
    real = prep.run_tasks
    monkeypatch.setattr(prep, "run_tasks", lambda fn, tasks, **kw: ((k, r) for k, r in real(fn, tasks)
                                                                     if tasks[k]["name"] != "shift_ycb_block"))
    root = tmp_path / "benchmark"
    with pytest.raises(RuntimeError, match=r"1 objects were not prepared \(first: shift_ycb_block\)"):
        prep.prepare_benchmark(root, _store_params(tmp_path), seed=3, progress=False)
    assert len(list((tmp_path / ".benchmark.partial").glob("*.json"))) == 3
    assert not (root / "images").exists() and not (root / "train_set.csv").exists()


def _prepare_module_of(package: Path):
    """l2g.data.prepare as the copy of the package under `package` has it (its own file,
    so the code it digests is the copy's)."""
    spec = importlib.util.spec_from_file_location("l2g_prepare_copy", package / "data" / "prepare.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_fingerprint_follows_every_source_file_the_prepare_stage_runs(tmp_path):
    """A changed line of the code that computes an object's files (the prepare stage's
    dvc.yaml dependencies under src/l2g, and the simulator in any case) changes every
    job's fingerprint: a resumed prepare never reuses labels of the old code."""
    package = Path(prep.__file__).resolve().parents[1]
    copy = tmp_path / "l2g"
    shutil.copytree(package, copy, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    deps = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]["prepare"]["deps"]
    entries = {d.removeprefix("src/l2g/") for d in deps if d.startswith("src/l2g/")} | {"sim"}
    files = sorted(f for e in entries for f in ([copy / e] if (copy / e).is_file() else (copy / e).rglob("*.py")))
    assert any(f.parent.name == "sim" for f in files) and len(files) > len(entries)
    job = {"name": "a", "split": "train", "mesh": b"v 0 0 0\n", "parts": None, "mass": 0.1, "n_pairs": 4,
           "n_views": 2, "seed": 3, "index": 0}
    copied = _prepare_module_of(copy)

    def fingerprint() -> str:
        """The copy's fingerprint as a fresh process computes it (the code digest read
        again: it is computed once per process).  Loading the copy once, not per file,
        keeps the test fast, most of all under mutmut, whose prepare.py is ~10x longer."""
        copied._code_digest.cache_clear()
        return copied.job_fingerprint(job)

    base = fingerprint()
    assert base == prep.job_fingerprint(job)               # the copy is this code
    unchanged = []
    for f in files:
        text = f.read_bytes()
        f.write_bytes(text + b"\n# one more line\n")
        if fingerprint() == base:
            unchanged.append(f.relative_to(copy).as_posix())
        f.write_bytes(text)
    assert unchanged == [], f"a change to {unchanged} keeps the fingerprint"
    assert fingerprint() == base


# --------------------------------------------------------------------------- one object's job
def _block_job(parts, **changes) -> dict:
    """The job of the block, resting on z = 0, with its given convex parts (None: none)."""
    lifted = [_box(BLOCK, (0, 0, 0.04))]
    given = None if parts is None else _obj([_box(p.extents, p.centroid + [0, 0, 0.04]) for p in parts]).encode()
    return {"name": "block", "split": "train", "mesh": _obj(lifted).encode(), "parts": given, "mass": 0.05,
            "n_pairs": 3, "n_views": 2, "seed": 3, "index": 0, **changes}


def _npy(data: bytes) -> np.ndarray:
    import io
    return np.load(io.BytesIO(data))


def test_an_objects_job_writes_its_annotation_and_views_and_summarises_them():
    """One object's job (what every worker runs): the annotated candidates and the depth
    views in the layout's files, never its inputs (mesh, given parts, the layout marker);
    its summary row counts the candidates, the positives and each simulator status as
    those files hold them, and the parts the simulator built the object from."""
    job = _block_job(TWO_HALVES)
    result = prep._object_job(job)
    files, row = result["files"], result["row"]
    annotation = {f"annotations/candidate/block_{k}.npy" for k in ("c", "q", "d", "contact", "cos")}
    assert set(files) == annotation | {"annotations/simulateResult/block.npy", "annotations/status/block.npy",
                                       "images/block/CameraInfo.npy", "images/block/render0Depth0001.exr",
                                       "images/block/render1Depth0001.exr"}
    status, success = _npy(files["annotations/status/block.npy"]), _npy(files["annotations/simulateResult/block.npy"])
    assert list(row) == prep.ROW_COLUMNS            # the order of the rows a resumed run reads back
    assert row["name"] == "block" and row["parts"] == 2                 # the given parts, not a decomposition
    assert row["candidates"] == len(status) == len(_npy(files["annotations/candidate/block_c.npy"])) > 0
    assert row["positives"] == int(success.sum()) == int((status == Status.SUCCESS).sum()) > 0
    assert {s: row[f"status_{s}"] for s in (0, 1, 2, 3, 5, 6)} == \
        {s: int((status == s).sum()) for s in (0, 1, 2, 3, 5, 6)}
    assert sum(row[f"status_{s}"] for s in (0, 1, 2, 3, 5, 6)) == row["candidates"]
    assert prep._object_job(dict(job)) == result                     # pure: the same job, the same bytes
    other = prep._object_job({**job, "index": 1})                      # each object draws from its own seed
    for name in ("annotations/candidate/block_c.npy", "images/block/CameraInfo.npy"):   # grasps and views
        assert other["files"][name] != files[name], name
    heavy = prep._object_job({**job, "mass": 5.0})["row"]               # the job's mass is simulated
    assert heavy["positives"] < row["positives"]


def test_the_annotation_simulates_the_object_built_from_its_given_parts(monkeypatch):
    """The simulator's object is made of the given convex parts (GPNet's decomposition), not of
    the mesh's hull: the annotation receives those parts, as the layout's file holds them."""
    seen = []

    def annotate(*args, **kwargs):
        seen.append(kwargs.get("parts"))
        return real(*args, **kwargs)
    real = prep.annotate
    monkeypatch.setattr(prep, "annotate", annotate)
    job = _block_job(TWO_HALVES, n_views=1)
    prep._object_job(job)
    assert len(seen) == 1 and seen[0] is not None and len(seen[0]) == 2
    given = sorted(tuple(np.round(p.bounds, 6).ravel()) for p in TWO_HALVES)
    got = sorted(tuple(np.round(np.stack([v.min(0), v.max(0)]) - [0, 0, 0.04], 6).ravel()) for v in seen[0])
    assert got == given


def test_the_store_s_folders_hold_only_their_files_copies_stand_in_for_links_and_removal_is_whole(tmp_path, monkeypatch):
    """A folder written over a stale temporary one of the same name holds only the files given;
    where the file system has no hard links, a placed file is a copy of the same bytes; removing
    the progress removes its whole folder."""
    final = tmp_path / "store" / "block"
    stale = final.with_name(f".block.{os.getpid()}.tmp")
    stale.mkdir(parents=True)
    (stale / "stray.npy").write_bytes(b"old")
    prep._write_folder(final, {"a/b.npy": b"new"})
    assert sorted(p.relative_to(final).as_posix() for p in final.rglob("*") if p.is_file()) == ["a/b.npy"]
    assert not stale.exists()

    def no_links(src, dst):
        raise OSError("no hard links here")
    monkeypatch.setattr(prep.os, "link", no_links)
    dest = tmp_path / "benchmark" / "a" / "b.npy"
    prep._link_into_place(final / "a" / "b.npy", dest)
    assert dest.read_bytes() == b"new" and not os.path.samefile(dest, final / "a" / "b.npy")
    progress = prep._Progress(tmp_path / "benchmark")
    progress.put("block", "fp", {"files": {"x.npy": b"1"}, "row": {"name": "block"}})
    assert progress.row("block", "fp") == {"name": "block"}
    progress.remove()
    assert not progress.dir.exists()


def test_an_object_without_given_parts_ships_its_decomposition():
    """An object that came without convex parts is decomposed by its job, and that
    decomposition (what the simulator built it from) is one of the files it writes."""
    result = prep._object_job(_block_job(None, n_views=1))
    parts = result["files"]["objects/block_vhacd.obj"]
    assert result["row"]["parts"] >= 1
    with_given = prep._object_job(_block_job(ONE_PART, n_views=1))["files"]
    assert "objects/block_vhacd.obj" not in with_given and parts


# --------------------------------------------------------------------------- summary and DeCo's shapes
def test_data_summary_counts_each_split_and_category_and_names_the_statuses():
    """The data summary (Table 4.1's counts): per (split, category) that has objects, its
    objects, candidates, positives and positive rate (0 for an object without candidates,
    not NaN), an object without a category under ``(no category)``; per split the
    candidates' simulator statuses, by name."""
    statuses = {0: [5, 5, 0, 1, 2, 4, 1], 1: [1, 0, 0, 0, 0, 0, 0], 2: [2, 10, 0, 2, 1, 1, 0],
                3: [1, 3, 0, 1, 1, 2, 0], 5: [1, 1, 0, 1, 0, 1, 0], 6: [0, 1, 0, 0, 1, 0, 0]}
    objects = pd.DataFrame({
        "name": ["box_000", "box_001", "cup_000", "blob", "blank", "box_002", "cup_001"],
        "split": ["train", "train", "train", "train", "train", "test", "test"],
        "category": ["box", "box", "cup", None, " ", "box", "cup"],
        "candidates": [10, 20, 0, 5, 5, 8, 1], "positives": [5, 5, 0, 1, 2, 4, 1],
        **{f"status_{s}": v for s, v in statuses.items()}})
    per_cat, hist = data_summary(objects)
    expected = pd.DataFrame({"split": ["test", "test", "train", "train", "train"],
                             "category": ["box", "cup", "(no category)", "box", "cup"],
                             "objects": [1, 1, 2, 2, 1], "candidates": [8, 1, 10, 30, 0], "positives": [4, 1, 3, 10, 0],
                             "positive_rate": [0.5, 1.0, 0.3, 1 / 3, 0.0]})
    pd.testing.assert_frame_equal(per_cat, expected, check_dtype=False)
    assert list(hist.columns) == ["success", "collide_ground", "collide_object", "untouched", "fallen", "timeout"]
    assert list(hist.index) == ["test", "train"]
    assert hist.loc["train"].tolist() == [13, 1, 15, 6, 3, 2] and hist.loc["test"].tolist() == [5, 0, 1, 2, 1, 0]


def test_pretraining_shapes_are_even_surface_samples_of_the_training_objects(tmp_path, stand_in):
    """DeCo's unlabelled shapes: PRETRAIN_POINTS points on the surface of each training
    object (never a test or shift object), then pybullet_data shapes; spread evenly
    (points of a shape at least sqrt(area / 3 count) apart, repeats only to pad); the
    file holds what is returned; the same seed gives the same shapes, another seed others."""
    root = tmp_path / "benchmark"
    prep.prepare_benchmark(root, _store_params(tmp_path), seed=3, progress=False)
    data = GPNetData(root)
    shapes = write_pretraining_shapes(tmp_path / "pre.npz", root, n_extra=1, seed=3)
    assert list(shapes["sources"]) == [f"train:{s}" for s in data.train_shapes] + ["pybullet_data:0"]
    assert shapes["points"].shape == (3, PRETRAIN_POINTS, 3) and shapes["points"].dtype == np.float32
    with np.load(tmp_path / "pre.npz") as saved:
        assert sorted(saved.files) == ["points", "sources"]
        np.testing.assert_array_equal(saved["points"], shapes["points"])
        np.testing.assert_array_equal(saved["sources"], shapes["sources"])
    for name, cloud in zip(data.train_shapes, shapes["points"]):
        mesh = trimesh.load(root / "objects" / f"{name}.obj", process=False, force="mesh")
        _, distance, _ = trimesh.proximity.closest_point(mesh, cloud.astype(np.float64))
        assert distance.max() < 1e-6, name                               # on the object's surface
        unique = np.unique(cloud, axis=0).astype(np.float64)
        nearest = cKDTree(unique).query(unique, k=2)[0][:, 1]
        assert nearest.min() >= np.sqrt(mesh.area / (3 * PRETRAIN_POINTS)) * 0.999, name    # evenly spread
        assert len(unique) > PRETRAIN_POINTS / 4, name
    again = write_pretraining_shapes(tmp_path / "again.npz", root, n_extra=1, seed=3)
    np.testing.assert_array_equal(again["points"], shapes["points"])
    other = write_pretraining_shapes(tmp_path / "other.npz", root, n_extra=1, seed=4)
    assert all(not np.array_equal(a, b) for a, b in zip(other["points"], shapes["points"]))


def test_pretraining_shapes_repeat_points_only_to_pad(tmp_path, stand_in, monkeypatch):
    """A shape whose even sample has PRETRAIN_POINTS points keeps each of them once; one
    with fewer (rejection removed more) is padded with its own points."""
    root = tmp_path / "benchmark"
    prep.prepare_benchmark(root, _store_params(tmp_path), seed=3, progress=False)
    full = np.random.default_rng(0).uniform(size=(PRETRAIN_POINTS, 3))
    few = np.random.default_rng(1).uniform(size=(100, 3))
    samples = iter([full, few])
    monkeypatch.setattr(prep, "_even_surface_points", lambda mesh, count, seed: next(samples))
    points = write_pretraining_shapes(tmp_path / "pre.npz", root, n_extra=0, seed=3)["points"]
    np.testing.assert_array_equal(np.unique(points[0], axis=0), np.unique(full.astype(np.float32), axis=0))
    np.testing.assert_array_equal(np.unique(points[1], axis=0), np.unique(few.astype(np.float32), axis=0))
