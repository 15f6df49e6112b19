"""`python -m l2g predict` / `demo`: a cloud in, grasps out, usable by `simulate`; clear errors,
warnings for clouds outside the benchmark's frame; the shipped example clouds."""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

from l2g.data.views import camera_poses, render_view
from l2g import inference
from l2g.models.l2g import L2G, save_checkpoint

REPO = Path(__file__).resolve().parents[1]


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "l2g", *map(str, args)], capture_output=True, text=True,
                          timeout=180)


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("predict")
    box = trimesh.creation.box((0.04, 0.06, 0.08))
    box.apply_translation([0, 0, 0.04])
    box.export(tmp / "box.obj")
    positions, quats = camera_poses(1, np.random.default_rng(0))
    cloud = render_view(box, positions[0], quats[0])
    np.save(tmp / "cloud.npy", cloud)
    torch.manual_seed(0)
    # An untrained model with the score threshold at 0 so that every sampled grasp comes out
    # (with PyTorch's default init its second contacts fall within the gripper's width).
    model = L2G(encoder="pointnet", n_samples=32, neighbourhood=16, score_threshold=0.0, init="torch")
    save_checkpoint(model, tmp / "model.pt")
    return tmp, cloud


def test_predict_writes_valid_grasps_that_simulate_accepts(scene):
    tmp, cloud = scene
    r = run_cli("predict", "--cloud", tmp / "cloud.npy", "--model", tmp / "model.pt", "--out", tmp / "g.npz",
                "--html", tmp / "view.html", "--top", 20)
    assert r.returncode == 0, r.stderr
    g = np.load(tmp / "g.npz")
    n = len(g["scores"])
    assert 0 < n <= 20
    assert g["centers"].shape == (n, 3) and g["quaternions"].shape == (n, 4) and g["contacts"].shape == (n, 2, 3)
    assert np.allclose(np.linalg.norm(g["quaternions"], axis=1), 1, atol=1e-6)
    assert (g["widths"] < 0.085).all() and (g["centers"][:, 2] > 0).all()
    assert (np.diff(g["scores"]) <= 0).all()
    # The first contact is a point of the input cloud (hard matching), in the input's frame.
    d = np.linalg.norm(g["contacts"][:, None, 0] - cloud[None], axis=2).min(axis=1)
    assert d.max() < 1e-6
    assert (tmp / "view.html").stat().st_size > 10_000
    r = run_cli("simulate", "--object", tmp / "box.obj", "--grasps", tmp / "g.npz", "--out", tmp / "s.npz")
    assert r.returncode == 0, r.stderr
    s = np.load(tmp / "s.npz")
    assert len(s["status"]) == n and set(np.unique(s["status"])) <= {0, 1, 2, 3, 5, 6}


@pytest.mark.parametrize("case,needle", [
    ("empty", "empty"), ("nan", "NaN"), ("millimetres", "metres"), ("shape", "(N, 3)"), ("txt", "format")])
def test_bad_clouds_get_one_line_and_exit_2(scene, case, needle):
    tmp, cloud = scene
    path = tmp / f"{case}.npy"
    if case == "empty":
        np.save(path, np.zeros((0, 3)))
    elif case == "nan":
        bad = cloud.copy(); bad[3, 1] = np.nan; np.save(path, bad)
    elif case == "millimetres":
        np.save(path, cloud * 1000)
    elif case == "shape":
        np.save(path, cloud[:, :2])
    else:
        path = tmp / "cloud.txt"; path.write_text("1 2 3\n")
    r = run_cli("predict", "--cloud", path, "--model", tmp / "model.pt", "--out", tmp / "x.npz")
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and needle in lines[0]


def test_missing_and_incompatible_checkpoints(scene):
    tmp, _ = scene
    r = run_cli("predict", "--cloud", tmp / "cloud.npy", "--model", tmp / "nope.pt", "--out", tmp / "x.npz")
    assert r.returncode == 2 and "no such checkpoint" in r.stderr and "dvc repro train_l2g@" in r.stderr
    assert "dvc pull" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
    torch.save({"weights": torch.zeros(3)}, tmp / "foreign.pt")
    r = run_cli("predict", "--cloud", tmp / "cloud.npy", "--model", tmp / "foreign.pt", "--out", tmp / "x.npz")
    assert r.returncode == 2 and "not an l2g checkpoint" in r.stderr
    (tmp / "garbage.pt").write_bytes(b"not a checkpoint")
    r = run_cli("predict", "--cloud", tmp / "cloud.npy", "--model", tmp / "garbage.pt", "--out", tmp / "x.npz")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1


def test_table_points_are_dropped_on_request_and_the_cloud_meets_the_trained_density(scene, monkeypatch):
    """--remove-table drops the points at or below 2 mm; predict_cloud subsamples the cloud
    to the point count recorded in the checkpoint's training fingerprint."""
    from l2g.inference import load_cloud, predict_cloud
    tmp, cloud = scene
    table = np.column_stack([np.random.default_rng(1).uniform(-0.1, 0.1, (50, 2)), np.full(50, 0.001)])
    np.save(tmp / "with_table.npy", np.concatenate([cloud, table]))
    assert len(load_cloud(tmp / "with_table.npy")) == len(cloud) + 50
    np.testing.assert_array_equal(load_cloud(tmp / "with_table.npy", remove_table=True), cloud)
    torch.manual_seed(0)
    model = L2G(encoder="pointnet", n_samples=8, neighbourhood=8, score_threshold=0.0)
    save_checkpoint(model, tmp / "m64.pt", extra={"fingerprint": {"n_points": 64}})
    seen = []
    original = L2G.predict
    monkeypatch.setattr(L2G, "predict", lambda self, pts, **k: seen.append(len(pts)) or original(self, pts, **k))
    assert len(cloud) > 64
    predict_cloud(cloud, tmp / "m64.pt")
    predict_cloud(cloud, tmp / "m64.pt", n_points=100)
    assert seen == [64, 100]


def test_clouds_outside_the_benchmark_frame_get_a_warning_and_still_give_grasps(scene):
    """Off-centre (recentred), below the table, the table's own points: one `warning:` line
    each on stderr, the grasps still computed; the benchmark's own clouds get none."""
    from l2g.inference import load_cloud, predict_cloud
    tmp, cloud = scene
    np.save(tmp / "off.npy", cloud + [0.2, -0.1, 0.0])
    r = run_cli("predict", "--cloud", tmp / "off.npy", "--model", tmp / "model.pt", "--out", tmp / "off.npz")
    assert r.returncode == 0 and len(np.load(tmp / "off.npz")["scores"]) > 0
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("warning:") and "centroid is 0.23 m" in lines[0]
    assert "recentred" in lines[0] and "moved by (-0.200, " in lines[0]
    cases = {"camera_frame": (cloud - [0, 0, 0.5], "below the table plane"),
             "table": (np.concatenate([cloud, np.column_stack([np.random.default_rng(2).uniform(-0.05, 0.05, (
                 len(cloud) // 5, 2)), np.zeros(len(cloud) // 5)])]), "--remove-table")}
    for name, (points, needle) in cases.items():
        np.save(tmp / f"{name}.npy", points)
        seen = []
        load_cloud(tmp / f"{name}.npy", warn=seen.append)
        assert len(seen) == 1 and needle in seen[0] and str(tmp / name) in seen[0], (name, seen)
    seen = []
    load_cloud(tmp / "table.npy", remove_table=True, warn=seen.append)
    load_cloud(tmp / "cloud.npy", warn=seen.append)
    assert seen == []
    # 6 cm off the axis is recentred, 4 cm (inside the benchmark's 3.3 cm spread plus margin) is not
    centroid = np.r_[cloud[:, :2].mean(axis=0), 0.0]
    for shift, recentred in ((0.06, True), (0.04, False)):
        seen = []
        predict_cloud(cloud - centroid + [shift, 0, 0], tmp / "model.pt", warn=seen.append)
        assert len(seen) == int(recentred) and all("recentred" in line for line in seen), (shift, seen)


def test_an_off_centre_cloud_is_recentred_and_gives_the_centred_clouds_grasps_moved_back(tmp_path, capsys):
    """examples/box.npy centred on the z axis, and the same cloud 0.3 m off in x: the
    shipped model finds grasps on both, the off-centre cloud's are the centred cloud's
    moved 0.3 m in x (orientations, widths and scores the same), and one stderr line
    says it was recentred and by how much; the centred one gets no line."""
    from l2g.cli import main
    box = np.load(REPO / "examples" / "box.npy").astype(np.float64)
    centred = box - np.r_[box[:, :2].mean(axis=0), 0.0]
    np.save(tmp_path / "centred.npy", centred)
    np.save(tmp_path / "off.npy", centred + [0.3, 0.0, 0.0])
    model = REPO / "release" / "procedural" / "l2g_deco.pt"
    assert main(["predict", "--cloud", str(tmp_path / "centred.npy"), "--model", str(model),
                 "--out", str(tmp_path / "centred.npz")]) == 0
    assert capsys.readouterr().err == ""
    assert main(["predict", "--cloud", str(tmp_path / "off.npy"), "--model", str(model),
                 "--out", str(tmp_path / "off.npz")]) == 0
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("warning:") and "recentred" in lines[0], lines
    assert "0.30 m from the z axis" in lines[0] and "(-0.300, 0.000, 0) m" in lines[0]
    a, b = np.load(tmp_path / "centred.npz"), np.load(tmp_path / "off.npz")
    assert len(a["scores"]) > 0 and len(b["scores"]) == len(a["scores"])
    np.testing.assert_allclose(b["centers"], a["centers"] + [0.3, 0, 0], atol=1e-6)
    np.testing.assert_allclose(b["contacts"], a["contacts"] + [0.3, 0, 0], atol=1e-6)
    for key in ("quaternions", "widths", "scores"):
        np.testing.assert_allclose(b[key], a[key], atol=1e-6, err_msg=key)


def test_no_grasp_is_said_in_one_line_and_the_run_still_succeeds(scene):
    """A model whose threshold no score reaches: exit 0, an empty grasp file, and one
    `warning:` line naming the threshold and the best score reached."""
    tmp, _ = scene
    torch.manual_seed(0)
    model = L2G(encoder="pointnet", n_samples=32, neighbourhood=16, score_threshold=1.0, init="torch")
    save_checkpoint(model, tmp / "strict.pt")
    r = run_cli("predict", "--cloud", tmp / "cloud.npy", "--model", tmp / "strict.pt", "--out", tmp / "none.npz")
    assert r.returncode == 0, r.stderr
    assert len(np.load(tmp / "none.npz")["scores"]) == 0 and r.stdout.startswith("0 grasps -> ")
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("warning:") and "no grasp" in lines[0], lines
    assert "threshold (1)" in lines[0] and "the best scored 0." in lines[0]


def test_help_and_the_examples_page_name_the_quaternion_order_and_the_frame():
    r = run_cli("predict", "--help")
    assert r.returncode == 0
    text = " ".join(r.stdout.split())
    assert "quaternions (w, x, y, z)" in text and "(w, x, y, z) order" in text
    assert "in the cloud's frame" in text and "recentred" in text
    page = (REPO / "examples" / "README.md").read_text()
    assert "(w, x, y, z)" in page and "recentred" in page


def test_the_example_clouds_are_benchmark_views_in_its_frame(load_script):
    """examples/*.npy: small (N, 3) float32 views in metres, z up, the table at z = 0, centred;
    examples/make_examples.py rewrites them exactly."""
    from l2g.inference import cloud_warnings
    files = sorted((REPO / "examples").glob("*.npy"))
    assert [f.name for f in files] == ["box.npy", "mug.npy"] and inference.DEMO_CLOUD in files
    make = load_script("examples/make_examples.py")
    for f in files:
        assert f.stat().st_size < 200_000
        points = np.load(f, allow_pickle=False)
        assert points.dtype == np.float32 and points.ndim == 2 and points.shape[1] == 3
        assert 2000 <= len(points) <= 5000
        assert points[:, 2].min() > 0.002 and np.ptp(points, axis=0).max() < 0.15
        assert cloud_warnings(points) == []
    category, k, camera = make.EXAMPLES["mug"]
    regenerated, name = make.example_cloud(category, k, camera)
    np.testing.assert_array_equal(regenerated, np.load(REPO / "examples" / "mug.npy"))
    assert name == "mug_025"


def test_the_default_model_is_the_shipped_one_the_docs_name_and_its_absence_names_the_fix(tmp_path, monkeypatch):
    """`predict` and `demo` default to inference.DEFAULT_MODEL, a shipped release file, the one
    README.md, examples/README.md and docs/benchmarks.md name as the default beside the
    command that measures it (benchmarks/predict_models.py)."""
    name = inference.DEFAULT_MODEL.relative_to(REPO).as_posix()
    assert name.startswith("release/") and inference.DEFAULT_MODEL.is_file()
    assert inference.default_model() == inference.DEFAULT_MODEL
    assert name in inference.MODEL_HELP and name in inference.PREDICT_EPILOG      # --help says which
    for doc in ("README.md", "examples/README.md", "docs/benchmarks.md"):
        text = " ".join((REPO / doc).read_text().split())
        assert f"default `--model` is `{name}`" in text, doc
        assert "benchmarks/predict_models.py" in text, doc
    from l2g.cli import build_parser
    for command in ("predict", "demo"):
        args = build_parser().parse_args([command, "--cloud", "x.npy", "--out", "o"])
        assert args.model is None            # resolved by default_model()
    missing = tmp_path / "release" / "gpnet" / "l2g_deco.pt"
    monkeypatch.setattr(inference, "REPO", tmp_path)
    monkeypatch.setattr(inference, "DEFAULT_MODEL", missing)
    with pytest.raises(inference.InputError) as err:
        inference.default_model()
    message = str(err.value)
    assert "git checkout -- release/gpnet/l2g_deco.pt" in message and "--model" in message and "\n" not in message


def test_demo_writes_grasps_and_a_page_and_says_how_long_it_took(scene):
    tmp, _ = scene
    r = run_cli("demo", "--model", tmp / "model.pt", "--out", tmp / "demo")
    assert r.returncode == 0, r.stderr
    g = np.load(tmp / "demo" / "grasps.npz")   # an untrained model: maybe no grasp at all
    # the shipped example is in the benchmark's frame: no warning, but the one line saying
    # why when no grasp comes back
    lines = r.stderr.strip().splitlines()
    assert lines == [] if len(g["scores"]) else (len(lines) == 1 and "no grasp" in lines[0]), lines
    assert g["centers"].shape == (len(g["scores"]), 3) and (tmp / "demo" / "grasps.html").stat().st_size > 10_000
    out = r.stdout
    assert f"{len(g['scores'])} grasps -> " in out and "mug.npy (3069 points)" in out and "done in " in out


def test_demo_with_the_default_model_finds_grasps_on_the_example(tmp_path):
    r = run_cli("demo", "--out", tmp_path)
    assert r.returncode == 0, r.stderr
    g = np.load(tmp_path / "grasps.npz")
    assert len(g["scores"]) > 0 and (np.diff(g["scores"]) <= 0).all()
