"""The prepare stage is deterministic: the same seed writes the same bytes."""
import hashlib
from dataclasses import replace
from pathlib import Path

from l2g.config import load_params
from l2g.data.layout import GPNetData
from l2g.data.prepare import PRETRAIN_POINTS, prepare_benchmark, write_pretraining_shapes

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
