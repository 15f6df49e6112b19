"""The evaluation path (l2g.evaluate) on cases whose answer is known: real simulator
verdicts written back to the right records, and the per-view rows scored from them."""
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import trimesh

from l2g import evaluate as E
from l2g.geometry import contacts_to_grasp

IDENTITY = np.array([1.0, 0, 0, 0])
HALF_TURN_Z = np.array([0.0, 0, 0, 1])     # the gripper turned 180 deg about its approach axis


def _record(shape, view, centers, quats, status, scores=None):
    n = len(centers)
    status = np.asarray(status, np.int8)
    return {"shape": shape, "view": view, "seconds": 0.0, "centers": np.asarray(centers, float).reshape(n, 3),
            "quaternions": np.asarray(quats, float).reshape(n, 4), "widths": np.full(n, 0.05),
            "scores": np.linspace(0.9, 0.6, n) if scores is None else np.asarray(scores, float),
            "status": status, "sim_success": status == 0}


def test_simulate_records_writes_each_verdict_back_to_its_own_record(tmp_path):
    """A 4 x 6 x 8 cm box: a top-down grasp across its 4 cm side succeeds (0), one in
    the air beside it touches nothing (3), one sunk into the table collides with it (1).
    Split over three records (one empty), each record gets its own grasps' verdicts."""
    box = trimesh.creation.box((0.04, 0.06, 0.08))
    box.apply_translation([0, 0, 0.04])
    box.export(tmp_path / "cuboid.obj")
    c1 = np.array([[-0.02, 0, 0.045], [0.13, 0, 0.045], [0.13, 0, 0.0]])
    centers, quats, widths = contacts_to_grasp(c1, c1 + [0.04, 0, 0], np.zeros(3))
    records = [{"shape": "cuboid", "view": v, "centers": centers[idx], "quaternions": quats[idx],
                "widths": widths[idx]} for v, idx in enumerate(([2, 0], [], [1]))]
    E.simulate_records(records, tmp_path, progress=False)
    assert [r["status"].tolist() for r in records] == [[1, 0], [], [3]]
    assert [r["sim_success"].tolist() for r in records] == [[False, True], [], [False]]


class _Data:
    """Two shapes' annotations: `a` has a positive grasp at the origin, a positive one
    at x = 0.1 m and a failed one at x = 0.3 m; `b` has no positive grasp at all."""

    def grasps(self, shape):
        if shape == "a":
            return {"centers": np.array([[0, 0, 0.0], [0.1, 0, 0], [0.3, 0, 0]]),
                    "quats": np.tile(IDENTITY, (3, 1)), "success": np.array([True, True, False])}
        return {"centers": np.array([[0.3, 0, 0.0]]), "quats": IDENTITY[None], "success": np.array([False])}


def _rows(df, shape, view, metric):
    return df[(df["shape"] == shape) & (df["view"] == view) & (df["metric"] == metric)].iloc[0]


def test_score_records_on_a_hand_built_case():
    records = [
        # view 0 of a: on gt 0 (sim ok), on the failed gt only (sim fails), the half-turned gt 1 (sim ok)
        _record("a", 0, [[0, 0, 0], [0.3, 0, 0], [0.1, 0, 0]], [IDENTITY, IDENTITY, HALF_TURN_Z], [0, 2, 0]),
        _record("a", 1, np.zeros((0, 3)), np.zeros((0, 4)), []),               # no grasp
        _record("b", 0, [[0.3, 0, 0]], [IDENTITY], [0]),                        # no positive ground truth
    ]
    per_view, precision = E.score_records(records, _Data())
    a0 = lambda m: _rows(per_view, "a", 0, m)  # noqa: E731
    # Headline protocol: the plain rotation distance, so the half-turned grasp matches nothing,
    # and the failed annotation is no ground truth.
    assert a0("rule_based_success")["top100"] == pytest.approx(1 / 3)
    assert a0("coverage")["top100"] == pytest.approx(1 / 2)
    assert a0("simulation_success")["top100"] == pytest.approx(2 / 3)
    assert a0("simulation_success")["top10"] == 1.0 and a0("rule_based_success")["top10"] == 1.0
    assert _rows(per_view, "a", 1, "simulation_success")[["top10", "top100"]].isna().all()  # left out
    b0 = lambda m: _rows(per_view, "b", 0, m)  # noqa: E731
    assert np.isnan(b0("rule_based_success")["top100"]) and np.isnan(b0("coverage")["top100"])
    assert b0("simulation_success")["top100"] == 1.0
    # precision-coverage at the lowest threshold: every grasp; the original's mean over the
    # views that keep one, (2/3 + 1) / 2, and pooled 3 of 4 succeed in simulation
    first = precision.iloc[0]
    assert first["n"] == 4 and first["precision"] == pytest.approx(5 / 6)
    assert first["precision_pooled"] == pytest.approx(3 / 4)


def test_protocol_rows_score_empty_views_zero_and_follow_the_rotation_distance():
    records = [_record("a", 0, [[0.1, 0, 0]], [HALF_TURN_Z], [0]),
               _record("a", 1, np.zeros((0, 3)), np.zeros((0, 4)), [])]
    for symmetric, expected in ((False, 0.0), (True, 1.0)):
        rows = pd.DataFrame(E.protocol_rows(records, _Data(), "v", symmetric=symmetric))
        assert _rows(rows, "a", 0, "rule_based_success")["k1"] == expected
        empty = _rows(rows, "a", 1, "simulation_success")
        assert empty["top10"] == 0.0 and empty["n_grasps"] == 0 and empty["protocol"] == "v"
    assert E.HEADLINE_SYMMETRIC is False        # GPNet's evaluator: the plain rotation distance


def test_timing_interleaves_the_runs_and_averages_the_rounds(monkeypatch):
    """Every view is timed for both runs in turn, A B then B A; a view's time is the mean
    of its rounds (a fake clock: run A takes 1 s in round 1 and 3 s in round 2, B 0.1 s)."""
    from pathlib import Path

    import l2g.train
    from l2g.config import load_params
    from l2g.study import Study
    params = load_params(Path(__file__).resolve().parents[1] / "params.yaml", "smoke")
    clock, calls = [0.0], []

    class Model:
        def __init__(self, name, n):
            self.name, self.n = name, n

        def eval(self):
            return self

        def predict(self, points):
            calls.append(self.name)
            if self.name == "gpnet_pointnet2":
                clock[0] += 1.0 if len(calls) <= 2 * n_views + 2 else 3.0
            else:
                clock[0] += 0.1
            return {"centers": np.full((self.n, 3), 0.05), "widths": np.full(self.n, 0.04),
                    "scores": np.full(self.n, 0.9), **({"n_proposals": 10} if self.n == 2 else {})}

    class Data:
        test_shapes = ["a", "b"]

        def cloud(self, shape, view):
            return np.random.default_rng(view).uniform(0, 0.05, (300, 3))

        def num_views(self, shape):
            return 2

    n_views = 2 * min(params.evaluate.views, 2)
    models = {"gpnet_pointnet2": Model("gpnet_pointnet2", 2), "l2g_deco": Model("l2g_deco", 3)}
    loaded = []
    monkeypatch.setattr(l2g.train, "load_model",
                        lambda path: (loaded.append(Path(path)) or models[Path(path).stem], {}))
    monkeypatch.setattr(E, "GPNetData", lambda root: Data())
    monkeypatch.setattr(E.time, "perf_counter", lambda: clock[0])
    timing, per_object = E.time_runs(params, ["gpnet_pointnet2", "l2g_deco"], Study("unused"), progress=False)
    a, b = "gpnet_pointnet2", "l2g_deco"
    assert loaded == [Path("release/unused/gpnet_pointnet2.pt"), Path("release/unused/l2g_deco.pt")]  # git's copies
    assert calls == [a, b] + [a, b] * n_views + [b, a] * n_views       # warm-ups, round 1, round 2
    t = timing.set_index("run")
    assert t.loc[a, "mean_s"] == pytest.approx(2.0) and t.loc[b, "mean_s"] == pytest.approx(0.1)
    assert t.loc[a, "method"] == "GPNet" and t.loc[a, "grasps_mean"] == 2 and t.loc[a, "proposals_mean"] == 10
    assert t.loc[b, "grasps_mean"] == 3 and np.isnan(t.loc[b, "proposals_mean"]) and t.loc[b, "rounds"] == 2
    assert sorted(per_object["shape"].unique()) == ["a", "b"] and len(per_object) == 4
    with pytest.raises(ValueError, match="rounds"):
        E.time_runs(params, [a, b], Study("unused"), progress=False, rounds=0)
    Data.test_shapes = []
    with pytest.raises(ValueError, match="no test view to time"):
        E.time_runs(params, [a, b], Study("unused"), progress=False)


def test_an_evaluation_writes_its_per_view_csv_last(tmp_path, monkeypatch):
    """The per-view CSV (committed; the learning curve and the report read it) is written
    after every other output, the digest of its grasps included, so an evaluation
    interrupted before its end leaves none, and nothing downstream reads it as finished."""
    import l2g.train
    from l2g.config import load_params
    from l2g.study import Study

    params = load_params(Path(__file__).resolve().parents[1] / "params.yaml", scale="smoke")
    study = Study(params.benchmark, tmp_path)

    class Data:
        test_shapes, shift_shapes, root = ["a"], ["a"], tmp_path

    per_view = pd.DataFrame({"shape": ["a"], "view": [0], "metric": ["simulation_success"], "top10": [1.0]})
    monkeypatch.setattr(E, "GPNetData", lambda root: Data())
    monkeypatch.setattr(l2g.train, "load_model", lambda path: (None, {}))
    record = {**_record("a", 0, [[0, 0, 0.05]], [IDENTITY], [0]), "contacts": np.zeros((1, 2, 3))}
    monkeypatch.setattr(E, "simulated_predictions", lambda *a, **k: ([record], []))
    monkeypatch.setattr(E, "score_records", lambda records, data: (per_view, pd.DataFrame({"threshold": [0.5]})))
    monkeypatch.setattr(E, "protocol_rows", lambda *a, **k: [])
    monkeypatch.setattr(E, "with_nms", lambda records: records)
    monkeypatch.setattr(E.metrics, "summarize", lambda frame: frame)
    digests = []

    def write_digest(pred, data, figure_objects, study, run, seed):
        digests.append((run, seed, figure_objects))
        for kind in E.digest.KINDS:
            study.evaluation_csv(run, seed, "test", kind).write_text("written\n")
    monkeypatch.setattr(E.digest, "write_digest", write_digest)

    def interrupted(records, path):
        raise KeyboardInterrupt
    monkeypatch.setattr(E, "save_records", interrupted)
    with pytest.raises(KeyboardInterrupt):
        E.evaluate_run(params, "l2g_deco", "test", study, progress=False)
    for kind in ("precision", "protocols", *E.digest.KINDS):           # written before it
        assert study.evaluation_csv("l2g_deco", params.seed, "test", kind).is_file(), kind
    assert digests == [("l2g_deco", params.seed, params.evaluate.figure_objects)]
    assert not study.evaluation_csv("l2g_deco", params.seed, "test").exists()

    def saved(records, path):
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_bytes(b"npz")
    monkeypatch.setattr(E, "save_records", saved)
    E.evaluate_run(params, "l2g_deco", "test", study, progress=False)
    assert study.evaluation_csv("l2g_deco", params.seed, "test").is_file()


def test_predict_summary_and_the_ranking_on_a_hand_built_case(load_script):
    """Three objects: `a` (views 1-of-3 failing, then empty), `b` (one failure, one success),
    `c` (no grasp on its one view).  The headline leaves empty views (and `c`) out; the
    user's columns count them as failures; the best model is the best by the latter."""
    empty = lambda shape, view: _record(shape, view, np.zeros((0, 3)), np.zeros((0, 4)), [])  # noqa: E731
    records = [_record("a", 0, [[0, 0, 0], [0.3, 0, 0], [0.1, 0, 0]], [IDENTITY] * 3, [0, 2, 0]), empty("a", 1),
               _record("b", 0, [[0.3, 0, 0]], [IDENTITY], [2]), _record("b", 1, [[0.3, 0, 0]], [IDENTITY], [0]),
               empty("c", 0)]
    records[2]["recentred"] = True
    row = E.predict_summary(records, _Data())
    assert row == pytest.approx({
        "objects": 3, "views": 5, "grasps": 1.0, "empty_views": 0.4, "empty_objects": 1, "recentred": 1,
        "sim10": (1 + 0.5) / 2, "sim100": (2 / 3 + 0.5) / 2,                 # a, b; c has no view with a grasp
        "user10": (0.5 + 0.5 + 0) / 3, "user100": (1 / 3 + 0.5 + 0) / 3})
    # a model that is better where it grasps but leaves more views empty loses to one that grasps more often
    rows = {"precise": {"sim10": 0.9, "user10": 0.3, "user100": 0.3},
            "steady": {"sim10": 0.6, "user10": 0.5, "user100": 0.2},
            "steadier": {"sim10": 0.5, "user10": 0.5, "user100": 0.4}}
    assert E.rank_models(rows) == ["steadier", "steady", "precise"]
    for r in rows.values():
        r.update(grasps=1.0, empty_views=0.0, empty_objects=0, objects=3, sim100=0.5)
    lines = load_script("benchmarks/predict_models.py").table(rows).splitlines()
    assert [line.split("|")[1].strip() for line in lines[2:]] == ["`steadier`", "`steady`", "`precise`"]


def test_predict_like_predict_returns_what_predict_returns_for_each_view():
    """Each record holds exactly `l2g predict`'s grasps for the view's cloud (its sampling,
    its recentring: the second view lies 10 cm off the z axis)."""
    import torch
    from l2g.data.views import camera_poses, render_view
    from l2g.inference import predict_cloud
    from l2g.models.l2g import L2G

    box = trimesh.creation.box((0.04, 0.06, 0.08))
    box.apply_translation([0, 0, 0.04])
    positions, quats = camera_poses(2, np.random.default_rng(0))
    clouds = [render_view(box, positions[0], quats[0]), render_view(box, positions[1], quats[1]) + [0.1, 0, 0]]

    class Views:
        def num_views(self, shape):
            return 2

        def cloud(self, shape, view):
            return clouds[view]

    torch.manual_seed(0)
    model = L2G(encoder="pointnet", n_samples=32, neighbourhood=16, score_threshold=0.0, init="torch").eval()
    extra = {"fingerprint": {"n_points": 256}}
    records = E.predict_like_predict(model, extra, Views(), ["box"], views=3, progress=False)
    assert [(r["shape"], r["view"], r["recentred"]) for r in records] == [("box", 0, False), ("box", 1, True)]
    for r, cloud in zip(records, clouds):
        expected = predict_cloud(cloud, model=model, extra=extra, warn=lambda line: None)
        assert len(expected["scores"]) > 0
        for key in ("centers", "quaternions", "widths", "contacts", "scores"):
            np.testing.assert_array_equal(r[key], expected[key], err_msg=key)
