"""Metrics against hand-computed cases."""
import numpy as np
import pandas as pd
import pytest

from l2g import metrics as M
from l2g.geometry import quat_multiply

IDENTITY = np.array([1.0, 0, 0, 0])
HALF_TURN_Z = np.array([0.0, 0, 0, 1])


def quat_about_z(deg):
    a = np.deg2rad(deg) / 2
    return np.array([np.cos(a), 0, 0, np.sin(a)])


@pytest.mark.parametrize("n,pct,expected", [(0, 10, 0), (1, 10, 1), (9, 10, 1), (10, 10, 1), (19, 10, 1),
                                            (20, 10, 2), (10, 30, 3), (7, 30, 2), (3, 50, 1), (7, 100, 7),
                                            (100, 30, 30), (70, 10, 7)])
def test_top_count_rounding(n, pct, expected):
    assert M.top_count(n, pct) == expected


def test_match_thresholds_and_gripper_symmetry():
    gt_c, gt_q = np.zeros((1, 3)), IDENTITY[None]
    pred_c = np.array([[0.024, 0, 0], [0.026, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0]])
    pred_q = np.stack([IDENTITY, IDENTITY, quat_about_z(29), quat_about_z(31),
                       quat_multiply(quat_about_z(10), HALF_TURN_Z)])
    m = M.match_matrix(pred_c, pred_q, gt_c, gt_q)[:, 0]
    # 2.4 cm in, 2.6 cm out, 29 deg in, 31 deg out, the flipped twin (190 deg) is 10 deg away: in.
    assert m.tolist() == [True, False, True, False, True]


def quat_about_y(deg):
    a = np.deg2rad(deg) / 2
    return np.array([np.cos(a), 0, np.sin(a), 0])


def test_match_compares_the_protocol_poses_as_gpnets_evaluator():
    """Midpoints 3 cm apart, grippers tilted +-12 deg about y towards each other (24 deg
    apart): their poses 15 mm back along z are 3 - 3 sin 12 deg = 2.38 cm apart, a match."""
    gt_c, gt_q = np.zeros((1, 3)), quat_about_y(12)[None]
    pred_c, pred_q = np.array([[0.03, 0, 0]]), quat_about_y(-12)[None]
    assert M.match_matrix(pred_c, pred_q, gt_c, gt_q)[0, 0]
    assert not M.match_matrix(pred_c, pred_q, gt_c, gt_q, offset=0.0)[0, 0]       # the midpoints: 3 cm
    # tilted apart instead, the poses are 3 + 3 sin 12 deg apart: no match either way
    assert not M.match_matrix(pred_c, quat_about_y(12)[None], gt_c, quat_about_y(-12)[None])[0, 0]


def test_identical_grasps_match_at_any_common_offset_and_no_grasps_give_an_empty_bool_matrix():
    """Both sides move by the same ``offset`` (GPNet's 15 mm unless another is given): a grasp
    matches itself at 5 cm too.  With no predictions or no ground truth the matrix is empty,
    (P, G) and bool like any other."""
    c, q = np.array([[0.01, 0.02, 0.03]]), quat_about_y(40)[None]
    for offset in (0.0, 0.015, 0.05):
        assert M.match_matrix(c, q, c, q, offset=offset)[0, 0]
    # a prediction 5 cm back along its approach matches only when the evaluation moves it too
    back = c - 0.05 * np.array([[np.sin(np.radians(40)), 0, np.cos(np.radians(40))]])
    assert M.match_matrix(back, q, c, q, offset=0.0, pred_offset=0.05)[0, 0]
    assert not M.match_matrix(back, q, c, q, offset=0.05)[0, 0]
    for p, g in [(0, 3), (2, 0), (0, 0)]:
        m = M.match_matrix(np.zeros((p, 3)), np.tile(IDENTITY, (p, 1)), np.zeros((g, 3)), np.tile(IDENTITY, (g, 1)))
        assert m.shape == (p, g) and m.dtype == bool


def test_view_metrics_hand_case():
    # Ten sorted predictions: the first three match ground truth 0, the fifth matches gt 1.
    gt_c = np.array([[0, 0, 0], [0.1, 0, 0], [0.2, 0, 0]])
    gt_q = np.tile(IDENTITY, (3, 1))
    pred_c = np.tile([0.5, 0.5, 0.5], (10, 1))
    pred_c[:3] = 0.0
    pred_c[4] = [0.1, 0, 0]
    pred_q = np.tile(IDENTITY, (10, 1))
    sim = np.array([1, 0, 1, 1, 0, 0, 0, 0, 0, 1], bool)
    out = M.view_metrics(pred_c, pred_q, sim, gt_c, gt_q)
    assert out[("rule_based_success", 10)] == 1.0           # top 1: a match
    assert out[("rule_based_success", 30)] == 1.0           # top 3 all match
    assert out[("rule_based_success", 50)] == pytest.approx(0.8)  # 0, 1, 2 and 4 of the top 5
    assert out[("rule_based_success", 100)] == pytest.approx(0.4)
    assert out[("coverage", 30)] == pytest.approx(1 / 3)
    assert out[("coverage", 100)] == pytest.approx(2 / 3)
    assert out[("simulation_success", 10)] == 1.0
    assert out[("simulation_success", 30)] == pytest.approx(2 / 3)
    assert out[("simulation_success", 100)] == pytest.approx(0.4)


def test_no_prediction_scores_zero():
    out = M.view_metrics(np.zeros((0, 3)), np.zeros((0, 4)), np.zeros(0, bool),
                         np.zeros((2, 3)), np.tile(IDENTITY, (2, 1)))
    assert all(v == 0.0 for v in out.values())


def test_filter_predictions_drops_and_sorts():
    g = {"scores": np.array([0.4, 0.9, 0.6, 0.7, 0.8]),
         "widths": np.array([0.05, 0.05, 0.09, 0.05, 0.05]),
         "centers": np.array([[0, 0, .02], [0, 0, .02], [0, 0, .02], [0, 0, -.01], [0, 0, .03]]),
         "quaternions": np.tile(IDENTITY, (5, 1))}
    f = M.filter_predictions(g)
    assert f["scores"].tolist() == [0.9, 0.8]


def test_filter_predictions_reorders_every_field_with_its_score_and_keeps_exactly_half():
    g = {"scores": np.array([0.5, 0.7, 0.4999, 0.9]), "widths": np.full(4, 0.05),
         "centers": np.array([[0.0, 0, 0.01], [0.1, 0, 0.01], [0.2, 0, 0.01], [0.3, 0, 0.01]]),
         "quaternions": np.stack([IDENTITY, quat_about_z(10), quat_about_z(20), quat_about_z(30)])}
    f = M.filter_predictions(g)
    assert f["scores"].tolist() == [0.9, 0.7, 0.5]           # 0.5 is kept, 0.4999 is not
    np.testing.assert_array_equal(f["centers"][:, 0], [0.3, 0.1, 0.0])
    np.testing.assert_array_equal(f["quaternions"], g["quaternions"][[3, 1, 0]])



def test_filter_predictions_bounds_are_strict_ties_keep_their_order_and_other_fields_pass_through():
    """A width of exactly 8.5 cm and a centre at z = 0 are dropped; equal scores keep the
    predictions' order (stable sort: enough grasps that numpy's default sort would not);
    a scalar, a 0-d array and an array of another length are returned as they are."""
    n = 60
    scores = np.repeat([0.6, 0.8, 0.7], n // 3)
    g = {"scores": scores, "widths": np.full(n, 0.05), "centers": np.tile([0.0, 0, 0.01], (n, 1)),
         "index": np.arange(n), "n_points": 1024, "seconds": np.array(0.25), "anchors": np.zeros((7, 3))}
    g["widths"][0], g["centers"][1, 2] = 0.085, 0.0
    f = M.filter_predictions(g)
    assert f["index"].tolist() == [*range(20, 40), *range(40, 60), *range(2, 20)]
    assert f["n_points"] == 1024 and f["seconds"] == 0.25 and f["anchors"].shape == (7, 3)

def test_summarize_averages_views_then_shapes():
    rows = []
    for shape, values in (("a", [1.0, 0.0]), ("b", [1.0])):   # shape a: 0.5; shape b: 1.0
        for view, v in enumerate(values):
            rows += M.view_rows(shape, view, {(m, p): v for m in M.METRICS for p in M.TOP_PERCENTS})
    table = M.summarize(pd.DataFrame(rows))
    assert table.loc["coverage", "top50"] == pytest.approx(0.75)
    assert list(table.index) == list(M.METRICS)


def test_seed_summaries_list_every_seed_sorted_and_every_metric_with_the_columns_asked():
    """Each seed's numbers, seeds in order whatever order the rows come in, every metric of
    METRICS (NaN where the rows have none), only the columns asked for; the seed mean keeps
    the groups it is asked to keep apart, sorted; a run without a seed column is seed 0."""
    def rows(seed, value, metrics=("simulation_success", "coverage")):
        return pd.DataFrame([{"seed": seed, "shape": "a", "view": 0, "metric": m, "top10": value,
                              "top100": value / 2, "k10": 1.0} for m in metrics])
    per_view = pd.concat([rows(1, 0.8), rows(0, 0.4)], ignore_index=True)
    per_seed = M.seed_summaries(per_view, columns=["top10"])
    assert per_seed.index.names == ["seed", "metric"] and list(per_seed.columns) == ["top10"]
    assert per_seed.index.tolist() == [(s, m) for s in (0, 1) for m in M.METRICS]
    assert per_seed.loc[(1, "simulation_success"), "top10"] == 0.8
    assert per_seed.loc[(0, "rule_based_success")].isna().all()            # no rows of that metric
    table = M.summarize(per_view, columns=["top100"])
    assert list(table.columns) == ["top100"] and table.loc["coverage", "top100"] == pytest.approx(0.3)
    alone = M.seed_summaries(rows(0, 0.4).drop(columns="seed"), columns=["top10"])
    assert alone.index.get_level_values("seed").unique().tolist() == [0]
    budgets = pd.DataFrame({"train_views": [9600, 1200, 9600, 1200], "sim": [0.9, 0.5, 0.7, np.nan]})
    means = M.seed_mean(budgets, "train_views")
    assert means.index.tolist() == [1200, 9600] and means["sim"].tolist() == [0.5, pytest.approx(0.8)]


def test_empty_views_are_those_without_a_grasp_per_seed_shape_and_view():
    """A view is empty where it kept no grasp: ``n_grasps`` 0 where the rows have that column,
    else a NaN simulation success at the top 100 %; only the simulation rows are read, one
    entry per (seed, shape, view), sorted; without a seed column it is seed 0.  A seed's share
    is the mean over its views."""
    rows = pd.DataFrame({"shape": ["b", "a", "a", "b", "a"], "view": [0, 1, 0, 0, 0],
                         "metric": ["simulation_success"] * 3 + ["coverage"] * 2,
                         "top100": [np.nan, 0.5, 1.0, np.nan, np.nan]})
    empty = M.empty_views(rows)
    assert empty.index.names == ["seed", "shape", "view"]
    assert empty.index.tolist() == [(0, "a", 0), (0, "a", 1), (0, "b", 0)]
    assert empty.tolist() == [False, False, True]
    counted = rows.assign(n_grasps=[3, 0, 2, 0, 0], top100=0.5)      # the count decides, not NaN
    assert M.empty_views(counted).tolist() == [False, True, False]
    two = pd.concat([rows.assign(seed=1), counted.drop(columns="n_grasps").assign(seed=0)], ignore_index=True)
    assert M.empty_views(two).index.get_level_values("seed").tolist() == [0, 0, 0, 1, 1, 1]
    shares = M.empty_shares(two)
    assert shares.index.tolist() == [0, 1] and shares.tolist() == [0.0, pytest.approx(1 / 3)]
    assert shares.dtype == float


def test_precision_coverage_thresholds():
    views = [{"scores": np.array([0.9, 0.6]), "sim_success": np.array([True, False]),
              "matches": np.array([[True, False], [False, True]])}]
    pc = M.precision_coverage(views, thresholds=[0.5, 0.8])
    assert pc["precision"].tolist() == [0.5, 1.0]
    assert pc["coverage"].tolist() == [1.0, 0.5]
    # the curve's columns, as a plot selects them: a bool mask, and floats NaN off the curve
    pc = M.precision_coverage(views, thresholds=[0.5, 0.8, 0.95])
    assert pc["on_curve"].dtype == bool and pc["on_curve"].tolist() == [True, True, False]
    assert pc["precision_max"].dtype == float
    assert pc["precision_max"].tolist()[:2] == [0.5, 1.0] and np.isnan(pc["precision_max"].iloc[2])



def test_precision_coverage_defaults_to_the_original_evaluator_s_21_thresholds():
    views = [{"scores": np.array([0.9, 0.6]), "sim_success": np.array([True, False]),
              "matches": np.array([[True, False], [False, True]])}]
    pc = M.precision_coverage(views)
    np.testing.assert_allclose(pc["threshold"], np.linspace(0.5, 1.0, 21))
    assert pc["n"].tolist() == [2] * 5 + [1] * 12 + [0] * 4

def test_precision_is_the_mean_over_views_and_objects_as_the_original_evaluator_averages():
    """Object a: 3 kept grasps, all failing; object b (two views): 1 succeeding each.  The
    original averages each (view, shape)'s success rate: (0 + 1 + 1) / 3; pooled over the
    grasps it is 2 / 5.  At 0.85 only a's 0.9 is kept; at 0.95 nothing."""
    no_gt = np.zeros((1, 0), bool)
    views = [{"shape": "a", "scores": np.array([0.9, 0.8, 0.8]), "sim_success": np.zeros(3, bool),
              "matches": np.zeros((3, 0), bool)},
             {"shape": "b", "scores": np.array([0.7]), "sim_success": np.array([True]), "matches": no_gt},
             {"shape": "b", "scores": np.array([0.6]), "sim_success": np.array([True]), "matches": no_gt}]
    pc = M.precision_coverage(views, thresholds=[0.5, 0.85, 0.95]).set_index("threshold")
    assert pc.loc[0.5, "precision"] == pytest.approx(2 / 3)
    assert pc.loc[0.5, "precision_pooled"] == pytest.approx(2 / 5)
    assert pc["views_kept"].tolist() == [3, 1, 0]
    assert pc.loc[0.85, "precision"] == 0.0
    assert np.isnan(pc.loc[0.95, "precision"]) and np.isnan(pc.loc[0.95, "precision_pooled"])


def test_the_original_curve_keeps_growing_coverage_and_the_running_maximum_of_precision():
    """One view, four grasps by score 0.9 (fails, matches g0), 0.8 (succeeds, matches g0
    again), 0.7 (succeeds, matches g1), 0.6 (fails, matches g1 again).  Going down from the
    highest threshold: 0.9 -> coverage 1/2, precision 0; 0.8 -> coverage 1/2 (no growth: off
    the curve); 0.7 -> coverage 1, precision 2/3; 0.6 -> coverage 1 (off).  The drawn
    precision is the best at that coverage or above: 2/3 at both points, so it never
    rises with coverage, where the raw precision at 0.9 (0) would."""
    views = [{"scores": np.array([0.9, 0.8, 0.7, 0.6]), "sim_success": np.array([False, True, True, False]),
              "matches": np.array([[True, False], [True, False], [False, True], [False, True]])}]
    pc = M.precision_coverage(views, thresholds=[0.6, 0.7, 0.8, 0.9]).set_index("threshold")
    assert pc["on_curve"].tolist() == [False, True, False, True]
    assert pc.loc[0.9, "precision"] == 0.0 and pc.loc[0.7, "precision"] == pytest.approx(2 / 3)
    assert pc.loc[0.9, "precision_max"] == pytest.approx(2 / 3)
    assert pc.loc[0.7, "precision_max"] == pytest.approx(2 / 3)
    assert pc["precision_max"].isna().tolist() == [True, False, True, False]
    assert list(M.PC_THRESHOLDS[[0, 1, -1]]) == [0.5, 0.525, 1.0] and len(M.PC_THRESHOLDS) == 21


def test_a_view_that_keeps_nothing_covers_nothing():
    """Above 0.8 view 2 keeps no grasp: its coverage counts as 0 (the original's), its
    precision is not averaged in."""
    views = [{"scores": np.array([0.9]), "sim_success": np.array([True]), "matches": np.array([[True]])},
             {"scores": np.array([0.6]), "sim_success": np.array([False]), "matches": np.array([[True]])}]
    pc = M.precision_coverage(views, thresholds=[0.5, 0.8]).set_index("threshold")
    assert pc.loc[0.8, "coverage"] == 0.5 and pc.loc[0.5, "coverage"] == 1.0
    assert pc.loc[0.8, "precision"] == 1.0 and pc.loc[0.5, "precision"] == 0.5


def test_midpoints_against_poses_move_the_match_by_the_protocol_offset():
    """A prediction whose contact midpoint sits 15 mm back along z from a ground-truth
    midpoint: pose vs pose they are 15 mm apart (a match within 25 mm); the prediction's
    midpoint against the ground truth's pose is 30 mm away (no match)."""
    gt_c, q = np.zeros((1, 3)), IDENTITY[None]
    z = np.array([0.0, 0.0, 1.0])            # the gripper z of the identity rotation
    pred = -0.015 * z[None]
    assert M.match_matrix(pred, q, gt_c, q, symmetric=False).all()
    assert not M.match_matrix(pred, q, gt_c, q, symmetric=False, pred_offset=0.0).any()
    # The same prediction moved 15 mm forward: its midpoint is the ground truth's pose.
    assert M.match_matrix(pred + 0.03 * z[None], q, gt_c, q, symmetric=False, pred_offset=0.0).all()


ALL_KEYS = (*M.TOP_PERCENTS, *M.COUNT_COLUMNS)


def test_shape_without_ground_truth_has_no_rule_metrics_but_simulation_counts():
    out = M.view_metrics(np.zeros((2, 3)), np.tile(IDENTITY, (2, 1)), np.array([True, False]),
                         np.zeros((0, 3)), np.zeros((0, 4)))
    # NaN, not 0, at every cut: no ground truth to match is no evidence of a miss
    for metric in ("rule_based_success", "coverage"):
        for key in ALL_KEYS:
            assert np.isnan(out[(metric, key)]), (metric, key, out[(metric, key)])
    assert out[("simulation_success", 100)] == 0.5
    assert out[("simulation_success", "k1")] == 1.0
    rows = M.view_rows("cone", 0, out) + M.view_rows("box", 0, {(m, p): 1.0 for m in M.METRICS
                                                                for p in M.TOP_PERCENTS})
    table = M.summarize(pd.DataFrame(rows))
    assert table.loc["coverage", "top100"] == 1.0            # the cone is left out
    assert table.loc["simulation_success", "top100"] == 0.75  # the cone counts


@pytest.mark.parametrize("empty_as_zero", [True, False])
def test_no_prediction_and_no_ground_truth_has_no_rule_metrics(empty_as_zero):
    """An empty view of a shape without positives: rule-based success and coverage stay
    NaN even when empty views score 0; simulation success follows empty_as_zero."""
    out = M.view_metrics(np.zeros((0, 3)), np.zeros((0, 4)), np.zeros(0, bool),
                         np.zeros((0, 3)), np.zeros((0, 4)), empty_as_zero=empty_as_zero)
    for key in ALL_KEYS:
        assert np.isnan(out[("rule_based_success", key)]), key
        assert np.isnan(out[("coverage", key)]), key
        sim = out[("simulation_success", key)]
        assert (sim == 0.0) if empty_as_zero else np.isnan(sim), (key, sim)


def test_precision_coverage_leaves_views_without_ground_truth_out_of_coverage():
    """View 1 has two positives, one matched above 0.8; view 2's shape has none.  The
    coverage is view 1's alone (1.0 at 0.5, 0.5 at 0.8), not averaged with a 0 or a NaN;
    view 2's grasps still count in the precision (the mean of 0.5 and 1.0 at 0.5)."""
    views = [{"scores": np.array([0.9, 0.6]), "sim_success": np.array([True, False]),
              "matches": np.array([[True, False], [False, True]]), "shape": "box"},
             {"scores": np.array([0.95, 0.7]), "sim_success": np.array([True, True]),
              "matches": np.zeros((2, 0), bool), "shape": "cone"}]
    pc = M.precision_coverage(views, thresholds=[0.5, 0.8])
    assert pc["coverage"].tolist() == [1.0, 0.5]
    assert pc["precision"].tolist() == [0.75, 1.0]


def test_first_k_grasps_are_absolute_counts():
    # 20 sorted predictions: only the first matches and succeeds; top 10 % = 2 grasps.
    gt_c, gt_q = np.zeros((1, 3)), IDENTITY[None]
    pred_c = np.tile([0.5, 0.5, 0.5], (20, 1))
    pred_c[0] = 0.0
    sim = np.zeros(20, bool)
    sim[0] = True
    out = M.view_metrics(pred_c, np.tile(IDENTITY, (20, 1)), sim, gt_c, gt_q)
    assert out[("simulation_success", "k1")] == 1.0
    assert out[("simulation_success", "k5")] == pytest.approx(0.2)
    assert out[("simulation_success", "k10")] == pytest.approx(0.1)
    assert out[("simulation_success", 10)] == pytest.approx(0.5)
    assert out[("coverage", "k1")] == 1.0
    # A view with 3 grasps: k5 and k10 use all 3.
    out3 = M.view_metrics(pred_c[:3], np.tile(IDENTITY, (3, 1)), sim[:3], gt_c, gt_q)
    assert out3[("rule_based_success", "k5")] == out3[("rule_based_success", "k10")] == pytest.approx(1 / 3)
    rows = M.view_rows("a", 0, out3, counts=True, protocol="x")
    assert set(rows[0]) == {"shape", "view", "protocol", "metric", *M.PERCENT_COLUMNS, *M.COUNT_COLUMNS}


def test_empty_view_left_out_under_gpnet_protocol():
    empty = M.view_metrics(np.zeros((0, 3)), np.zeros((0, 4)), np.zeros(0, bool),
                           np.zeros((1, 3)), IDENTITY[None], empty_as_zero=False)
    assert all(np.isnan(v) for v in empty.values())
    full = {(m, p): 1.0 for m in M.METRICS for p in M.TOP_PERCENTS}
    table = M.summarize(pd.DataFrame(M.view_rows("a", 0, empty) + M.view_rows("a", 1, full)))
    assert table.loc["simulation_success", "top10"] == 1.0      # the empty view is not averaged in


def test_plain_rotation_distance_does_not_match_the_flipped_gripper():
    flipped = quat_multiply(quat_about_z(10), HALF_TURN_Z)[None]
    args = (np.zeros((1, 3)), flipped, np.zeros((1, 3)), IDENTITY[None])
    assert M.match_matrix(*args, symmetric=True)[0, 0]
    assert not M.match_matrix(*args, symmetric=False)[0, 0]


def test_view_metrics_follow_the_rotation_distance_they_are_given():
    """The only prediction is the ground truth's half-turned twin: a match with the
    symmetric distance only (the variant tables pass symmetric=False for the headline)."""
    flipped = quat_multiply(quat_about_z(10), HALF_TURN_Z)[None]
    args = (np.zeros((1, 3)), flipped, np.array([True]), np.zeros((1, 3)), IDENTITY[None])
    for symmetric, expected in ((True, 1.0), (False, 0.0)):
        out = M.view_metrics(*args, symmetric=symmetric)
        assert out[("rule_based_success", 100)] == expected and out[("coverage", "k1")] == expected
    assert M.view_metrics(*args)[("rule_based_success", 100)] == 1.0          # symmetric by default


def test_view_metrics_without_simulator_verdicts_leave_simulation_success_out():
    out = M.view_metrics(np.zeros((2, 3)), np.tile(IDENTITY, (2, 1)), None, np.zeros((1, 3)), IDENTITY[None])
    assert np.isnan(out[("simulation_success", 100)]) and out[("rule_based_success", 100)] == 1.0
