"""The report: the thesis' numbers, tables in the thesis' shape, claims, metrics.json."""
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from l2g import report as R
from l2g.config import load_params
from l2g.metrics import METRICS
from l2g.metrics import COUNT_COLUMNS as COUNTS
from l2g.metrics import PERCENT_COLUMNS as TOPS

COUNT_COLUMNS, PERCENT_COLUMNS = list(COUNTS), list(TOPS)

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "published" / "thesis_tables.csv"


@pytest.mark.skipif(not SHARED.is_file(), reason=f"{SHARED} not available")
def test_project_copy_equals_the_published_numbers():
    assert R.THESIS_CSV.read_bytes() == SHARED.read_bytes()


def test_every_thesis_cell_is_filled():
    thesis = R.load_thesis()
    confs = load_params(ROOT / "params.yaml").train.configurations
    summary = pd.DataFrame(0.5, index=list(METRICS), columns=PERCENT_COLUMNS)
    for table, runs in (("5.1", R.TABLE_5_1_RUNS), ("5.2", R.TABLE_5_2_RUNS)):
        df = R.method_table({r: summary for r in runs}, confs, thesis[table])
        assert not df[df["source"] == "thesis"][PERCENT_COLUMNS].isna().any().any()
    t54 = R.variant_table(summary, summary, thesis["5.4"])
    assert not t54[t54["source"] == "thesis"][PERCENT_COLUMNS].isna().any().any()
    # Spot check against the thesis: L2G-DeCo simulation success, top 10 %.
    assert thesis["5.1"][("simulation_success", "L2G", "DeCo")][0] == pytest.approx(0.9095)


def test_bad_thesis_file_is_a_value_error(tmp_path):
    with pytest.raises(ValueError, match="missing"):
        R.load_thesis(tmp_path / "none.csv")


def test_shaped_markdown_one_table_per_metric():
    rows = []
    for m in METRICS:
        for method, fe, v in (("GPNet", "DeCo", 0.5), ("L2G", "DeCo", 0.8)):
            rows.append({"metric": m, "method": method, "feature_extractor": fe, "source": "ours",
                         **dict.fromkeys(PERCENT_COLUMNS, v)})
            rows.append({"metric": m, "method": method, "feature_extractor": fe, "source": "thesis",
                         **dict.fromkeys(PERCENT_COLUMNS, 0.7534)})
    md = R.shaped_markdown(pd.DataFrame(rows), ["method", "feature_extractor"], "T")
    tables = [t for t in md.split("**")[1::2] if t in R.METRIC_NAMES.values()]
    assert tables == list(R.METRIC_NAMES.values())
    assert "| L2G | DeCo | 80.0 | 80.0 | 80.0 | 80.0 | 75.3 | 75.3 | 75.3 | 75.3 | +4.7 | +4.7 | +4.7 | +4.7 |" in md
    assert "| GPNet | DeCo | 50.0 |" in md and "-25.3" in md
    assert md.count("| method | feature extractor | ours 10 |") == 3


# --------------------------------------------------------------------------- the report stage
SHAPES = [f"obj_{i}" for i in range(6)]


def _per_view(level: float, empty_view: bool = False, counts: bool = False) -> pd.DataFrame:
    rows = []
    for i, s in enumerate(SHAPES):
        for v in range(2):
            empty = empty_view and i == 0 and v == 0
            for m in METRICS:
                val = np.nan if empty else level + 0.02 * i
                row = {"shape": s, "view": v, "metric": m, **dict.fromkeys(PERCENT_COLUMNS, val)}
                if counts:
                    row = {"shape": s, "view": v, "variant": "headline", "n_grasps": 0 if empty else 10,
                           "metric": m, **dict.fromkeys(PERCENT_COLUMNS, 0.0 if empty else val),
                           **dict.fromkeys(COUNT_COLUMNS, 0.0 if empty else val)}
                rows.append(row)
    return pd.DataFrame(rows)


@pytest.fixture()
def evaluated(tmp_path, monkeypatch):
    """Synthetic evaluation outputs: L2G clearly better than GPNet, GPNet has one empty view."""
    monkeypatch.chdir(tmp_path)
    ev = tmp_path / "reports" / "eval"
    ev.mkdir(parents=True)
    levels = {"gpnet_pointnet2": 0.3, "gpnet_deco": 0.35, "l2g_deco": 0.7, "l2g_deco_variant": 0.72}
    for run, level in levels.items():
        gp = run.startswith("gpnet")
        for split in ("test", "shift"):
            _per_view(level, empty_view=gp).to_csv(ev / f"{run}_{split}.csv", index=False)
        v = _per_view(level, empty_view=gp, counts=True)
        sym = v.assign(variant="symmetric_rotation")
        nms = v.assign(variant="without_nms_top100" if gp else "with_gpnet_nms")
        pd.concat([v, sym, nms]).to_csv(ev / f"{run}_test_variants.csv", index=False)
    pd.DataFrame([{"method": "GPNet", "run": "gpnet_pointnet2", "min_s": 0.5, "max_s": 1.5, "mean_s": 1.0,
                   "machine": "test"}, {"method": "L2G", "run": "l2g_deco", "min_s": 0.01, "max_s": 0.03,
                                        "mean_s": 0.02, "machine": "test"}]).to_csv(ev / "timing.csv", index=False)
    pd.DataFrame([{"method": m, "run": r, "shape": s, "seconds": t * (1 + 0.1 * i)}
                  for m, r, t in (("GPNet", "gpnet_pointnet2", 1.0), ("L2G", "l2g_deco", 0.02))
                  for i, s in enumerate(SHAPES)]).to_csv(ev / "timing_per_object.csv", index=False)
    return tmp_path, levels


def test_build_report(evaluated):
    tmp_path, levels = evaluated
    params = load_params(ROOT / "params.yaml", "smoke")
    out = R.build_report(params, "data/benchmark", out_dir=tmp_path / "reports")
    rep = tmp_path / "reports"
    # The tables keep their columns, and ours rows are the per-view CSVs' averages.
    t51 = pd.read_csv(rep / "table_5_1.csv")
    assert list(t51.columns) == ["metric", "method", "feature_extractor", "source", *PERCENT_COLUMNS]
    assert list(pd.read_csv(rep / "table_5_4.csv").columns) == ["metric", "variant", "source", *PERCENT_COLUMNS]
    assert list(pd.read_csv(rep / "table_5_3.csv").columns) == ["method", "source", "min_s", "max_s", "mean_s",
                                                                "machine"]
    l2g = t51[(t51["method"] == "L2G") & (t51["source"] == "ours")]
    assert l2g["top10"].to_numpy() == pytest.approx([levels["l2g_deco"] + 0.05] * 3)
    for t in ("table_5_1", "table_5_2", "table_5_4"):
        df = pd.read_csv(rep / f"{t}.csv")
        assert not df[df["source"] == "thesis"].isna().any().any()
    # GPNet's empty view is left out (headline) and counted in the empty-view table.
    gp = t51[(t51["feature_extractor"] == "PointNet++") & (t51["source"] == "ours")]
    assert gp["top10"].to_numpy() == pytest.approx([0.35] * 3)
    proto = pd.read_csv(rep / "protocols.csv")
    zero = proto[(proto["run"] == "GPNet-PointNet++") & (proto["protocol"] == "empty views = 0")]
    assert zero["top10"].to_numpy() == pytest.approx([(0.15 + sum(0.3 + 0.02 * i for i in range(1, 6))) / 6] * 3)
    empty = pd.read_csv(rep / "empty_views.csv").set_index(["run", "split"])
    assert empty.loc[("GPNet-PointNet++", "test"), "empty_views"] == 1
    assert empty.loc[("L2G-DeCo", "test"), "empty_views"] == 0
    # Claims: L2G better everywhere; speed 50x; variant only 2 pp better with no spread -> holds.
    verdicts = {c.key: c.verdict for c in out["claims"]}
    assert verdicts["table_5_1"] == "holds" and verdicts["table_5_2"] == "holds"
    assert verdicts["speed"] == "holds" and verdicts["table_5_4"] == "holds"
    assert verdicts["stability"] == "inconclusive"        # synthetic: no drop from top 10 % to 100 %
    md = (rep / "tables.md").read_text()
    assert "## Claims" in md and "Decision rule" in md and "nan" not in md.lower()
    assert md.count("**rule-based success**") >= 3
    metrics = json.loads((rep / "metrics.json").read_text())
    assert metrics["claims"]["table_5_1"] == 1 and metrics["claims"]["stability"] == 0
    assert metrics["l2g-deco"]["simulation_success_k1"] == pytest.approx(0.75)
    assert "coverage_k1" not in metrics["l2g-deco"] and "rule_based_success_top50" not in metrics["l2g-deco"]
    assert metrics["gpnet-pointnetpp"]["empty_view_rate_test"] == pytest.approx(1 / 12, abs=1e-4)
    assert metrics["timing_mean_s"]["speedup_l2g_over_gpnet"] == 50.0


def test_claims_read_the_split_and_the_rule_each_claim_is_about():
    """Table 5.2's claim is about the shift objects and "most" quantities; Table 5.4's about
    the variant against the base model.  L2G wins every test quantity; on the shift
    objects it loses some metrics, and the variant loses to the base on two of three."""
    params = load_params(ROOT / "params.yaml", "smoke")
    levels = {"gpnet_pointnet2": 0.3, "gpnet_deco": 0.35, "l2g_deco": 0.7, "l2g_deco_variant": 0.72}

    def losing(df, metrics, by):
        df = df.copy()
        df.loc[df["metric"].isin(metrics), list(PERCENT_COLUMNS)] -= by
        return df

    timing = pd.DataFrame([{"method": m, "shape": s, "seconds": t * (1 + 0.1 * i)}
                           for m, t in (("GPNet", 1.0), ("L2G", 0.02)) for i, s in enumerate(SHAPES)])
    thesis = R.load_thesis()

    def verdicts(shift_losses, variant_losses):
        per_view = {(run, split): _per_view(level) for run, level in levels.items() for split in ("test", "shift")}
        per_view[("l2g_deco", "shift")] = losing(per_view[("l2g_deco", "shift")], shift_losses, 0.6)
        per_view[("l2g_deco_variant", "test")] = losing(per_view[("l2g_deco_variant", "test")],
                                                        variant_losses, 0.1)
        return {c.key: c.verdict for c in R.build_claims(params, per_view, timing, thesis)}

    v = verdicts(["rule_based_success", "coverage"], ["coverage", "simulation_success"])
    assert v["table_5_1"] == "holds" and v["speed"] == "holds"
    assert v["table_5_2"] == "does not hold"        # 8 of its 12 shift quantities below
    assert v["table_5_4"] == "does not hold"        # 8 of 12 below
    v = verdicts(["coverage"], ["simulation_success"])
    assert v["table_5_2"] == "holds" and v["table_5_4"] == "holds"     # "most": 8 of 12 above


def test_build_report_same_bytes_twice(evaluated):
    tmp_path, _ = evaluated
    params = load_params(ROOT / "params.yaml", "smoke")
    R.build_report(params, "data/benchmark", out_dir=tmp_path / "a")
    R.build_report(params, "data/benchmark", out_dir=tmp_path / "b")
    for name in ("tables.md", "claims.csv", "metrics.json", "count_fair.csv"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()


def test_missing_evaluation_is_a_value_error(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ValueError, match="run the evaluation stages first"):
        R.build_report(load_params(ROOT / "params.yaml", "smoke"), "data/benchmark", out_dir=tmp_path)


# --------------------------------------------------------------------------- the NMS control
def _record(centers, scores, status=None):
    n = len(centers)
    r = {"shape": "a", "view": 0, "seconds": 0.0, "centers": np.asarray(centers, float),
         "quaternions": np.tile([1.0, 0, 0, 0], (n, 1)), "widths": np.full(n, 0.05),
         "contacts": np.zeros((n, 2, 3)), "scores": np.asarray(scores, float)}
    if status is not None:
        r["status"] = np.asarray(status, np.int8)
        r["sim_success"] = r["status"] == 0
    return r


def test_l2g_with_gpnet_nms_reuses_statuses():
    from l2g.evaluate import with_nms
    r = _record([[0, 0, 0.02], [0.01, 0, 0.02], [0.2, 0, 0.02]], [0.9, 0.8, 0.7], status=[0, 1, 2])
    (out,) = with_nms([r])
    assert out["scores"].tolist() == [0.9, 0.7]          # the near duplicate is suppressed
    assert out["status"].tolist() == [0, 2] and out["sim_success"].tolist() == [True, False]


def test_gpnet_without_nms_simulates_only_new_grasps_up_to_the_cap(monkeypatch):
    import l2g.evaluate as E
    centers = [[0.01 * i, 0, 0.02] for i in range(150)]
    scores = np.linspace(0.99, 0.5, 150)
    nms_run = [_record(centers[:1], scores[:1], status=[0])]
    simulated = []

    def fake_simulate(records, object_dir, workers=1, progress=True):
        for r in records:
            simulated.append(len(r["centers"]))
            r["status"] = np.full(len(r["centers"]), 3, np.int8)
            r["sim_success"] = r["status"] == 0

    monkeypatch.setattr(E, "simulate_records", fake_simulate)
    (out,) = E.without_nms([_record(centers, scores)], nms_run, "objects", progress=False)
    assert len(out["centers"]) == E.NO_NMS_CAP and simulated == [E.NO_NMS_CAP - 1]
    assert out["status"][0] == 0 and (out["status"][1:] == 3).all()
    assert out["sim_success"].sum() == 1


def test_gpnet_evaluation_runs_the_network_once_and_its_nms_gives_predicts_grasps():
    """predict_gpnet_views: one predict(nms=False) per view, then the checkpoint's NMS;
    the result equals predict() with NMS, field for field, and the NMS time is counted."""
    import l2g.evaluate as E
    from test_gpnet_model import SMALL, cylinder_view, open_gates
    from l2g.data.views import sample_points
    from l2g.models.gpnet import GPNet

    torch.manual_seed(0)
    cloud, _ = cylinder_view(n=250)
    model = GPNet(**SMALL, nms_dist=0.02, nms_angle=0.5)     # not GPNet's defaults
    open_gates(model)
    calls = []
    original = model.predict
    model.predict = lambda *a, **k: calls.append(k) or original(*a, **k)

    class Data:
        def cloud(self, shape, view):
            return cloud

        def num_views(self, shape):
            return 2

    after, before = E.predict_gpnet_views(model, Data(), ["a", "b"], 2, 200, seed=3, progress=False)
    assert len(calls) == 4 and all(k == {"nms": False} for k in calls)
    assert len(after) == len(before) == 4
    for a, b in zip(after, before):
        points = sample_points(cloud, 200, np.random.default_rng([3, a["view"]]))
        expected = original(points)
        assert 0 < len(a["scores"]) < len(b["scores"]) == expected["n_before_nms"]
        for key in ("centers", "quaternions", "widths", "contacts", "scores"):
            np.testing.assert_array_equal(a[key], expected[key])
        assert a["seconds"] >= b["seconds"] > 0


# --------------------------------------------------------------------------- where success is lost
def test_object_outcomes_on_a_hand_built_case():
    identity = [1.0, 0.0, 0.0, 0.0]                  # closing axis = world x
    annotated = {
        # a negative at y = 30 mm (listed first), positives at x = 10 mm and x = 0
        "a": {"centers": np.array([[0.0, 0.03, 0.05], [0.010, 0, 0.05], [0.0, 0, 0.05]]),
              "quats": np.array([identity] * 3), "widths": np.array([0.02, 0.07, 0.05]),
              "success": np.array([False, True, True])},
        "b": {"centers": np.array([[0.0, 0, 0.05], [0.0, 0.03, 0.05]]),
              "quats": np.array([identity] * 2), "widths": np.array([0.05, 0.05]),
              "success": np.array([True, False])},
    }
    pred = {
        "shapes": np.array(["a", "a", "a", "b"]),
        # on the x = 0 positive; 2 mm beside it along the closing axis; 15 cm away; 15 cm away
        "centers": np.array([[0.0, 0, 0.05], [0.002, 0, 0.05], [0.0, 0.15, 0.05], [0.0, 0.15, 0.05]]),
        "quaternions": np.array([identity] * 4),
        # 4 mm and 10 mm narrower than the x = 0 positive (50 mm), the nearest to both
        "widths": np.array([0.046, 0.04, 0.05, 0.05]),
        "status": np.array([0, 2, 5, 1], np.int8),
    }
    df = R.object_outcomes(pred, annotated.__getitem__).set_index("shape")
    assert list(df.index) == ["b", "a"]               # lowest simulation success first
    a, b = df.loc["a"], df.loc["b"]
    assert a["grasps"] == 3 and b["grasps"] == 1
    assert a["annotated_success"] == pytest.approx(2 / 3) and b["annotated_success"] == pytest.approx(0.5)
    assert a["rule_based_success"] == pytest.approx(2 / 3) and b["rule_based_success"] == 0
    assert (a["success"], a["collide_object"], a["fallen"], a["collide_ground"]) == pytest.approx((1 / 3, 1 / 3, 1 / 3, 0))
    assert b["collide_ground"] == 1 and b["success"] == 0
    # median of 0 and 2 mm: each grasp is measured to its *nearest* matched positive
    assert a["axis_offset_mm"] == pytest.approx(1.0)
    assert np.isnan(b["axis_offset_mm"])              # nothing within the rule's thresholds
    assert a["width_gap_mm"] == pytest.approx(7.0) and np.isnan(b["width_gap_mm"])   # median of 4 and 10 mm
    assert (a["failure_share"], b["failure_share"]) == pytest.approx((2 / 3, 1 / 3))

    md = R.outcomes_markdown(df.reset_index().assign(run="L2G-DeCo"), worst=1)
    assert "the 1 object with the lowest simulation success holds 33.3 % of its failed grasps" in md
    assert "| b | 1 |" in md

    with pytest.raises(ValueError, match="unknown simulator status codes \\[4\\]"):
        R.object_outcomes({**pred, "status": np.array([0, 2, 4, 1], np.int8)}, annotated.__getitem__)
