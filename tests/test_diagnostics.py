"""Precision diagnostics on a hand-built benchmark whose errors are known by construction."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from l2g import diagnostics as D
from l2g.data import layout as L
from l2g.geometry import contacts_to_grasp, grasp_to_contacts, quat_multiply, quat_to_matrix

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])            # closing axis = world x
HALF_TURN_Z = np.array([0.0, 0.0, 0.0, 1.0])
# A tilted grasp: contacts along (1, 1, 0.5), pitch cos 0.3, around (0.1, 0, 0.05).
_c, TILTED, _w = contacts_to_grasp(np.array([[0.08, -0.02, 0.04]]), np.array([[0.12, 0.02, 0.06]]), np.array([0.3]))
TILTED = TILTED[0]


def _annotations(centers, quats, widths, success) -> dict:
    centers, quats, widths = (np.asarray(a, float) for a in (centers, quats, widths))
    c1, c2, cos = grasp_to_contacts(centers, quats, widths)
    return {"centers": centers, "quats": quats, "widths": widths, "contacts": np.stack([c1, c2], axis=1),
            "cos": cos, "success": np.asarray(success, bool)}


@pytest.fixture()
def bench(tmp_path):
    """Object "cyl": a negative (listed first, 1 mm from P0), positives P0 at the origin
    (70 mm wide), P1 100 mm away (30 mm), P2 tilted at x = 10 cm (50 mm), P3 12 mm from P0
    along x (40 mm).  Object "cone": one negative only."""
    root = tmp_path / "bench"
    cyl = _annotations([[0.001, 0, 0.05], [0, 0, 0.05], [0, 0.1, 0.05], [0.1, 0, 0.05], [0.012, 0, 0.05]],
                       [IDENTITY, IDENTITY, IDENTITY, TILTED, IDENTITY], [0.02, 0.07, 0.03, 0.05, 0.04],
                       [False, True, True, True, True])
    L.write_annotations(root, "cyl", cyl)
    L.write_annotations(root, "cone", _annotations([[0, 0, 0.05]], [IDENTITY], [0.05], [False]))
    L.write_splits(root, ["cyl", "cone"], [])
    return root, cyl


def _pred(rows) -> dict:
    """rows: (shape, centre, quaternion, width, status)."""
    shapes, centers, quats, widths, status = zip(*rows)
    return {"shapes": np.array(shapes), "centers": np.array(centers, float), "quaternions": np.array(quats, float),
            "widths": np.array(widths, float), "status": np.array(status, np.int8),
            "views": np.zeros(len(rows), np.int32), "scores": np.linspace(1, 0.5, len(rows))}


def _cases(cyl):
    x_tilted = quat_to_matrix(TILTED[None])[0, :, 0]
    y_tilted = quat_to_matrix(TILTED[None])[0, :, 1]
    c = cyl["centers"]
    return _pred([
        ("cyl", c[1], IDENTITY, 0.070, 0),                   # 0: a copy of P0
        ("cyl", c[2], IDENTITY, 0.030, 0),                   # 1: a copy of P1
        ("cyl", c[3], TILTED, 0.050, 0),                     # 2: a copy of P2
        ("cyl", c[1], IDENTITY, 0.075, 2),                   # 3: P0, 5 mm wider
        ("cyl", c[1] + [0.003, 0, 0], IDENTITY, 0.070, 2),   # 4: P0 moved 3 mm along its closing axis
        ("cyl", c[3] - 0.003 * x_tilted, TILTED, 0.050, 1),  # 5: P2 moved 3 mm back along its (tilted) closing axis
        ("cyl", c[3] + 0.004 * y_tilted, TILTED, 0.050, 5),  # 6: P2 moved 4 mm across its closing axis
        ("cyl", c[1] + [0.009, 0, 0], IDENTITY, 0.040, 0),   # 7: 3 mm short of P3 (9 mm from P0)
        ("cyl", [0.3, 0.3, 0.05], IDENTITY, 0.050, 3),       # 8: nothing within the rule
        ("cyl", c[1], quat_multiply(IDENTITY, HALF_TURN_Z), 0.070, 0),  # 9: P0 turned half about z
        ("cone", [0, 0, 0.05], IDENTITY, 0.050, 6),          # 10: an object without positives
    ])


def test_errors_of_copies_wider_and_shifted_grasps(bench):
    root, cyl = bench
    e = D.grasp_errors(_cases(cyl), root)
    assert list(e["nearest"]) == [1, 2, 3, 1, 1, 3, 3, 4, -1, -1, -1]   # indices into the annotated grasps
    assert list(e["matched"]) == [True] * 8 + [False] * 3
    assert list(e["positives"]) == [4] * 10 + [0]
    assert list(e["outcome"][:4]) == ["success", "success", "success", "collide_object"]
    np.testing.assert_allclose(e.loc[:2, ["width_error_mm", "axis_offset_mm", "perp_offset_mm"]], 0, atol=1e-9)
    np.testing.assert_allclose(e.loc[:2, "angle_deg"], 0, atol=1e-5)
    assert e.loc[3, "width_error_mm"] == pytest.approx(5.0)
    assert e.loc[3, "axis_offset_mm"] == pytest.approx(0, abs=1e-9)
    assert e.loc[3, ["width_mm", "positive_width_mm"]].tolist() == pytest.approx([75.0, 70.0])
    assert e.loc[4, ["axis_offset_mm", "axis_offset_abs_mm", "width_error_mm"]].tolist() == pytest.approx([3, 3, 0])
    assert e.loc[4, "perp_offset_mm"] == pytest.approx(0, abs=1e-9)
    # the closing axis is the prediction's gripper x, whatever its orientation
    assert e.loc[5, ["axis_offset_mm", "axis_offset_abs_mm"]].tolist() == pytest.approx([-3, 3])
    assert e.loc[5, "perp_offset_mm"] == pytest.approx(0, abs=1e-9)
    assert e.loc[6, ["axis_offset_mm", "perp_offset_mm"]].tolist() == pytest.approx([0, 4], abs=1e-9)
    # measured to the *nearest* positive the rule accepts (P3, 3 mm), not the first (P0, 9 mm)
    assert e.loc[7, ["axis_offset_mm", "width_error_mm"]].tolist() == pytest.approx([-3, 0])
    assert e.loc[8:, ["width_error_mm", "axis_offset_mm", "perp_offset_mm", "angle_deg"]].isna().all().all()


def test_the_match_is_the_headline_rule(bench):
    """The half-turned copy of P0 fails GPNet's plain rotation distance (the headline) and
    passes the symmetric one; then its closing axis is P0's reversed: offset sign flips."""
    root, cyl = bench
    pred = _cases(cyl)
    assert not D.grasp_errors(pred, root)["matched"][9]
    sym = D.grasp_errors(pred, root, symmetric=True)
    assert sym["matched"][9] and sym.loc[9, "width_error_mm"] == pytest.approx(0)
    assert sym.loc[9, "angle_deg"] == pytest.approx(0, abs=1e-5)


def test_nearest_positives_in_chunks_agrees(bench):
    _, cyl = bench
    pred = _cases(cyl)
    pos = cyl["success"]
    args = (pred["centers"], pred["quaternions"], cyl["centers"][pos], cyl["quats"][pos])
    whole = D.nearest_positives(*args, symmetric=False)
    np.testing.assert_array_equal(D.nearest_positives(*args, symmetric=False, max_pairs=1), whole)
    assert list(whole) == [0, 1, 2, 0, 0, 2, 2, 3, -1, -1, 0]
    assert len(D.nearest_positives(np.zeros((0, 3)), np.zeros((0, 4)), *args[2:], symmetric=False)) == 0
    assert list(D.nearest_positives(*args[:2], np.zeros((0, 3)), np.zeros((0, 4)), symmetric=False)) == [-1] * 11


def test_summary_rows_shares_and_percentiles(bench):
    root, cyl = bench
    e = D.grasp_errors(_cases(cyl), root)
    s = D.summarize_errors(e, "L2G-DeCo")
    assert list(s.columns) == D.SUMMARY_COLUMNS
    assert list(s["shape"].unique()) == ["cone", "cyl", "all"]
    assert len(s) == 3 * len(D.GROUPS) and set(s["run"]) == {"L2G-DeCo"}
    shares = s[list(D.OUTCOMES.values())]
    filled = s["grasps"] > 0
    np.testing.assert_allclose(shares[filled].sum(axis=1), 1.0)
    assert shares[~filled].isna().all().all()
    row = s.set_index(["shape", "group"])
    a = row.loc[("all", "all")]
    assert a["grasps"] == 11 and a["positives"] == 4
    assert (a["success"], a["collide_object"], a["collide_ground"], a["fallen"], a["untouched"], a["timeout"]) \
        == pytest.approx((5 / 11, 2 / 11, 1 / 11, 1 / 11, 1 / 11, 1 / 11))
    assert a["matched"] == pytest.approx(8 / 11)
    # matched width errors: 0, 0, 0, 5, 0, 0, 0, 0 -> median 0, p90 1.5 (linear interpolation)
    assert (a["width_error_mm_median"], a["width_error_mm_p90"]) == pytest.approx((0, 1.5))
    collided = row.loc[("cyl", "collided")]               # grasps 3, 4, 5
    assert collided["grasps"] == 3 and collided["share_of_object"] == pytest.approx(0.3)
    assert (collided["collide_object"], collided["collide_ground"]) == pytest.approx((2 / 3, 1 / 3))
    assert collided["axis_offset_abs_mm_median"] == pytest.approx(3)
    assert collided["width_error_mm_median"] == pytest.approx(0)
    assert row.loc[("cyl", "collide_object"), "width_error_mm_median"] == pytest.approx(2.5)
    assert row.loc[("cyl", "collide_ground"), "axis_offset_mm_median"] == pytest.approx(-3)
    cone = row.loc[("cone", "all")]
    assert cone["positives"] == 0 and cone["matched"] == 0 and np.isnan(cone["width_error_mm_median"])
    assert row.loc[("cone", "success"), "grasps"] == 0


def test_error_histograms_count_each_error_per_status_in_tenths_of_a_millimetre(bench):
    """The figure's errors, binned: every grasp counted once per column (the unmatched in
    the empty bin), the matched values back to within 0.05 mm, each status apart."""
    root, cyl = bench
    e = D.grasp_errors(_cases(cyl), root)
    e.loc[0, "width_error_mm"] = 1.26                # 1.3 after rounding
    e.loc[1, "axis_offset_mm"] = -0.04               # a 0, never a -0 beside it
    h = D.error_histograms(e)
    columns = ["width_error_mm", "axis_offset_mm", "perp_offset_mm"]
    assert list(h.columns) == ["status", "mm", *columns]
    assert (h[columns].sum() == len(e)).all()
    unmatched = h[h["mm"].isna()].set_index("status")   # grasps 8 (untouched), 9 (success), 10 (timeout)
    assert unmatched[columns].to_dict("list") == {c: [1, 1, 1] for c in columns}
    assert list(unmatched.index) == [0, 3, 6]
    assert list(h["status"]) == sorted(h["status"]) and not np.signbit(h["mm"].dropna()[h["mm"].dropna() == 0]).any()
    for col, _ in D.PANELS:
        for status, rows in e[e["matched"]].groupby("status"):
            np.testing.assert_allclose(D.matched_values(h, col, [status]), np.sort(rows[col].to_numpy()), atol=0.05)
    assert D.matched_values(h, "width_error_mm", [0]).tolist() == [0.0, 0.0, 0.0, 1.3]   # grasps 0, 1, 2, 7
    assert sorted(D.matched_values(h, "axis_offset_mm")) == [-3.0, -3.0, 0.0, 0.0, 0.0, 0.0, 0.0, 3.0]
    with pytest.raises(ValueError, match="expected grasp_errors"):
        D.error_histograms(pd.DataFrame({"status": [0]}))


def test_bad_input_is_a_value_error(bench, tmp_path):
    root, cyl = bench
    pred = _cases(cyl)
    with pytest.raises(ValueError, match="lacks status"):
        D.grasp_errors({k: v for k, v in pred.items() if k != "status"}, root)
    with pytest.raises(ValueError, match=r"widths must have shape \(11,\)"):
        D.grasp_errors({**pred, "widths": pred["widths"][:3]}, root)
    with pytest.raises(ValueError, match=r"unknown simulator status codes \[4\]"):
        D.grasp_errors({**pred, "status": np.full(11, 4, np.int8)}, root)
    with pytest.raises(ValueError, match="NaN"):
        D.grasp_errors({**pred, "centers": np.full((11, 3), np.nan)}, root)
    with pytest.raises(ValueError, match="unit"):
        D.grasp_errors({**pred, "quaternions": 2 * pred["quaternions"]}, root)
    with pytest.raises(ValueError, match="missing grasp annotation"):
        D.grasp_errors({**pred, "shapes": np.array(["nowhere"] * 11)}, root)
    with pytest.raises(ValueError, match="missing data root"):
        D.grasp_errors(pred, tmp_path / "nothing")
    with pytest.raises(ValueError, match="missing evaluation file"):
        D.load_predictions(tmp_path / "l2g_deco_seed0_test.npz")
    np.save(tmp_path / "one.npy", np.zeros(3))
    (tmp_path / "one.npy").rename(tmp_path / "one.npz")
    with pytest.raises(ValueError, match="not a readable .npz"):
        D.load_predictions(tmp_path / "one.npz")
    with pytest.raises(ValueError, match="expected grasp_errors"):
        D.summarize_errors(pd.DataFrame({"shape": ["a"]}))


def test_names_and_figure(bench):
    root, cyl = bench
    confs = {"l2g_deco": {"method": "l2g", "encoder": "deco", "pretrained": True, "classifier_variant": False}}
    assert D.parse_eval_name("data/x/eval/l2g_deco_seed3_test.npz") == ("l2g_deco", 3, "test")
    assert D.display_name("l2g_deco_seed0_test.npz", confs) == "L2G-DeCo (seed 0, test)"
    assert D.display_name("gpnet_deco_seed0_shift.npz", confs) == "gpnet_deco (seed 0, shift)"
    assert D.display_name("odd.npz") == "odd"
    e = D.grasp_errors(_cases(cyl), root)
    fig = D.plot_diagnostics({"L2G-DeCo (seed 0, test)": D.error_histograms(e),
                              "GPNet-PointNet++": D.error_histograms(e.iloc[:4])})
    axes = fig.axes
    assert len(axes) == 2 * len(D.PANELS)
    assert all("(mm)" in ax.get_xlabel() for ax in axes)
    assert axes[0].get_title() == "L2G-DeCo (seed 0, test): median +0.0 mm"
    assert axes[1].get_title() == "L2G-DeCo (seed 0, test): median +0.0 mm"   # offsets 0 0 0 0 3 -3 0 -3
    assert axes[3].get_title().startswith("GPNet-PointNet++")
    assert axes[0].get_legend().get_title().get_text() == "8 of 11 matched"
    assert axes[3].get_legend().get_title().get_text() == "4 of 4 matched"
    with pytest.raises(ValueError, match="no run"):
        D.plot_diagnostics({})


def test_command_line(bench, tmp_path, monkeypatch, capsys):
    root, cyl = bench
    monkeypatch.chdir(tmp_path)                      # no params.yaml here: runs keep their ids
    evals = tmp_path / "eval"
    evals.mkdir()
    np.savez(evals / "l2g_deco_seed0_test.npz", **_cases(cyl))
    out = tmp_path / "diag"
    assert D.main(["--data", str(root), "--eval", str(evals / "l2g_deco_seed0_test.npz"), "--out", str(out),
                   "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "l2g_deco (seed 0, test): 11 grasps, 72.7 % matched" in printed
    csv = pd.read_csv(out / "l2g_deco_seed0_test.csv")
    assert list(csv.columns) == D.SUMMARY_COLUMNS and (out / "diagnostics.png").stat().st_size > 0

    assert D.main(["--data", str(root), "--eval", str(evals / "missing_seed0_test.npz"), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: missing evaluation file:") and err.count("\n") == 1
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    assert D.main(["--data", str(root), "--eval", str(tmp_path / "bad.npz"), "--out", str(out)]) == 2
    assert "not a readable .npz" in capsys.readouterr().err


def test_a_variant_sits_beside_the_run_of_the_same_name_and_a_clash_is_refused(bench, tmp_path, monkeypatch,
                                                                               capsys):
    """A learning-curve variant's evaluation has the pipeline run's file name; both are
    written, each under its own name, and two files that would share a CSV are refused."""
    root, cyl = bench
    monkeypatch.chdir(tmp_path)
    own, variant = tmp_path / "eval", tmp_path / "variants" / "x3" / "eval"
    for folder in (own, variant):
        folder.mkdir(parents=True)
        np.savez(folder / "l2g_deco_seed0_test.npz", **_cases(cyl))
    out = tmp_path / "diag"
    assert D.main(["--data", str(root), "--eval", str(own / "l2g_deco_seed0_test.npz"),
                   "--eval", str(variant / "l2g_deco_seed0_test.npz"), "--out", str(out), "--no-progress"]) == 0
    assert "l2g_deco (seed 0, test), variant x3: 11 grasps" in capsys.readouterr().out
    assert (out / "l2g_deco_seed0_test.csv").is_file() and (out / "x3_l2g_deco_seed0_test.csv").is_file()
    other = tmp_path / "elsewhere"
    other.mkdir()
    np.savez(other / "l2g_deco_seed0_test.npz", **_cases(cyl))
    assert D.main(["--data", str(root), "--eval", str(own / "l2g_deco_seed0_test.npz"),
                   "--eval", str(other / "l2g_deco_seed0_test.npz"), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: two evaluation files would both write l2g_deco_seed0_test.csv") and err.count("\n") == 1


def test_the_figure_stacks_every_outcome_in_its_one_colour(bench):
    """The histograms stack the six simulator outcomes, each in the colour every figure
    gives it (l2g.viz.OUTCOME_COLOURS: collide ground brown, as in outcomes_by_object.png
    and Figure 5.1), each labelled with its count of matched grasps."""
    import matplotlib.pyplot as plt
    from matplotlib.colors import to_rgba

    from l2g.viz import OUTCOME_COLOURS
    root, cyl = bench
    e = D.grasp_errors(_cases(cyl), root)
    fig = D.plot_diagnostics({"L2G-DeCo": D.error_histograms(e)})
    legend = fig.axes[0].get_legend()
    matched = e[e["matched"]]
    codes = {name: code for code, name in D.OUTCOMES.items()}
    assert [t.get_text() for t in legend.get_texts()] == [
        f"{name.replace('_', ' ')} ({int((matched['status'] == codes[name]).sum())})" for name in OUTCOME_COLOURS]
    assert [h.get_facecolor() for h in legend.legend_handles] == [to_rgba(c) for c in OUTCOME_COLOURS.values()]
    for ax in fig.axes:
        stacks = [c for c in ax.containers]
        assert [{p.get_facecolor() for p in c} for c in stacks] == [{to_rgba(c)} for c in OUTCOME_COLOURS.values()]
    plt.close(fig)
