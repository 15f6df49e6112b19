"""The digest of an evaluation's grasps (l2g.digest), which git keeps where the predictions'
.npz stays in DVC's cache: on a small hand-built evaluation, the report's outcomes by
object, diagnostics and Figure 5.1's grasps from it equal those from the full .npz."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from l2g import digest as G
from l2g import evaluate as E
from l2g import report as R
from l2g.config import load_params, run_name
from l2g.data import layout as L
from l2g.diagnostics import PANELS, diagnose, error_histograms, grasp_errors, matched_values, summarize_errors
from l2g.geometry import grasp_to_contacts
from l2g.study import Study

ROOT = Path(__file__).resolve().parents[1]
SHAPES = ["bowl_000", "mug_001", "bowl_002"]       # two categories: Figure 5.1 draws bowl_000, mug_001 first
STATUSES = np.array([0, 0, 0, 1, 2, 2, 3, 5, 6])


def _unit(q):
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _near_identity(rng, n, spread=0.05):
    return _unit(np.array([1.0, 0, 0, 0]) + rng.normal(0, spread, (n, 4)))


@pytest.fixture()
def evaluated(tmp_path):
    """A benchmark of three test objects (30 annotated grasps each, some successful) and,
    per Table 5.1 run, its records on views 0 and 1: grasps a few millimetres from the
    annotations, every simulator verdict, odd widths (the shares and medians need the
    float format), view 0 of bowl_000 with more grasps than Figure 5.1 draws; GPNet-DeCo
    keeps no grasp at all.  Each run's .npz is written as the evaluation writes it."""
    params = load_params(ROOT / "params.yaml", "smoke")
    study = Study(params.benchmark, tmp_path)
    rng = np.random.default_rng(7)
    annotated = {}
    for shape in SHAPES:
        centers = rng.uniform(-0.02, 0.02, (30, 3)) + [0, 0, 0.05]
        quats, widths = _near_identity(rng, 30), rng.uniform(0.02, 0.08, 30)
        c1, c2, cos = grasp_to_contacts(centers, quats, widths)
        annotated[shape] = {"centers": centers, "quats": quats, "widths": widths, "cos": cos,
                            "contacts": np.stack([c1, c2], axis=1), "success": rng.random(30) < 0.5}
        L.write_annotations(study.data_root, shape, annotated[shape])
    L.write_splits(study.data_root, [], SHAPES)
    records = {}
    for run in R.study_runs(params).table_5_1:
        records[run] = []
        for shape in SHAPES:
            for view in (0, 1):
                n = 0 if run == "gpnet_deco" else (G.FIGURE_GRASPS + 5 if (shape, view) == (SHAPES[0], 0) else 9)
                near = annotated[shape]["centers"][rng.integers(0, 30, n)]
                centers = near + rng.normal(0, 0.004, (n, 3))
                quats = _near_identity(rng, n, 0.1)
                widths = rng.uniform(0.02, 0.08, n)
                c1, c2, _ = grasp_to_contacts(centers, quats, widths)
                status = STATUSES[rng.integers(0, len(STATUSES), n)].astype(np.int8)
                records[run].append({"shape": shape, "view": view, "seconds": 0.01, "centers": centers,
                                     "quaternions": quats, "widths": widths, "contacts": np.stack([c1, c2], axis=1),
                                     "scores": np.sort(rng.uniform(0.5, 1.0, n))[::-1], "status": status,
                                     "sim_success": status == 0})
        E.save_records(records[run], study.predictions(run, params.seeds[0], "test"))
    return params, study, records


def _write_digests(params, study, records):
    data = L.GPNetData(study.data_root)
    for run, recs in records.items():
        G.write_digest(E.records_arrays(recs), data, params.evaluate.figure_objects, study, run, params.seeds[0])


def _name(params, run):
    return run_name(params.train.configurations[run])


@pytest.mark.parametrize("runs", ["every run keeps grasps", "GPNet-DeCo keeps none"])
def test_the_report_from_the_digest_is_the_report_from_the_npz(evaluated, tmp_path, runs):
    """outcomes_by_object.csv and diagnostics.csv byte for byte, as the report made them
    from the .npz before the digest (a run without grasps included: the table then joins
    as objects, its floats unrounded); the diagnostics figure's histograms those of the
    .npz's errors."""
    params, study, records = evaluated
    nonempty = {r: v for r, v in records.items() if r != "gpnet_deco" or runs == "GPNet-DeCo keeps none"}
    _write_digests(params, study, nonempty)
    data = L.GPNetData(study.data_root)

    # before: each run's .npz and the annotations
    old = tmp_path / "from_npz"
    frames = [G.object_outcomes(np.load(study.predictions(run, 0, "test")), data.grasps).assign(run=_name(params, run))
              for run in nonempty]
    df = pd.concat(frames, ignore_index=True)
    R.write_csv(df[["run", *[c for c in df.columns if c != "run"]]], old / "outcomes_by_object.csv",
                float_format="%.5g")
    diagnosed = {_name(params, run): diagnose(data, study.predictions(run, 0, "test"), run=_name(params, run))
                 for run in R.HEADLINE}
    R.write_csv(pd.concat([s for _, s in diagnosed.values()], ignore_index=True), old / "diagnostics.csv",
                float_format="%.5g")

    # now: the digests alone (no .npz, no annotations)
    for run in records:
        study.predictions(run, 0, "test").unlink()
    for shape in SHAPES:
        for path in (study.data_root / "annotations").rglob(f"{shape}*"):
            path.unlink()
    new = tmp_path / "from_digest"
    R.outcomes_by_object(params, study, runs=list(nonempty), out_dir=new)
    summary, histograms = R.precision_diagnostics(params, study, out_dir=new)
    for name in ("outcomes_by_object.csv", "diagnostics.csv"):
        assert (new / name).read_bytes() == (old / name).read_bytes(), name
    assert (new / "figures" / "diagnostics.png").stat().st_size > 10_000
    for name, (errors, _) in diagnosed.items():
        pd.testing.assert_frame_equal(histograms[name], error_histograms(errors), check_dtype=False)
        for col, _ in PANELS:
            for status, rows in errors[errors["matched"]].groupby("status"):
                np.testing.assert_allclose(matched_values(histograms[name], col, [status]),
                                           np.sort(rows[col].to_numpy()), atol=0.05 + 1e-9)


def test_figure_5_1_s_grasps_are_the_best_of_view_0_of_its_objects(evaluated):
    params, study, records = evaluated
    _write_digests(params, study, records)
    shapes = G.figure_shapes(SHAPES, params.evaluate.figure_objects)
    assert shapes == ["bowl_000", "mug_001"]            # one per category first
    for run in R.HEADLINE:
        pred = np.load(study.predictions(run, 0, "test"))
        rows = G.read_digest(study, run, 0, "figure")
        assert list(dict.fromkeys(rows["shape"])) == shapes and set(rows["view"]) == {G.FIGURE_VIEW}
        for shape in shapes:
            sel = np.flatnonzero((pred["shapes"] == shape) & (pred["views"] == G.FIGURE_VIEW))
            best = sel[np.argsort(-pred["scores"][sel], kind="stable")[:G.FIGURE_GRASPS]]
            got = G.figure_items(rows, shape)
            assert len(got["status"]) == min(len(sel), G.FIGURE_GRASPS)
            np.testing.assert_array_equal(got["status"], pred["status"][best])
            for key, npz_key in (("centers", "centers"), ("quats", "quaternions"), ("widths", "widths")):
                np.testing.assert_allclose(got[key], pred[npz_key][best], rtol=1e-5, atol=1e-9)
    assert len(G.figure_items(G.read_digest(study, "l2g_deco", 0, "figure"), "bowl_000")["status"]) == G.FIGURE_GRASPS
    # a run that kept no grasp: an empty figure table, drawn as views without a grasp
    empty = G.read_digest(study, "gpnet_deco", 0, "figure")
    assert empty.empty and list(empty.columns) == G.FIGURE_COLUMNS
    assert G.figure_items(empty, "bowl_000")["centers"].shape == (0, 3)


def test_a_run_without_grasps_has_empty_tables_and_adds_no_rows(evaluated, tmp_path):
    params, study, records = evaluated
    _write_digests(params, study, records)
    df = R.outcomes_by_object(params, study, out_dir=tmp_path)
    assert "GPNet-DeCo" not in set(df["run"]) and len(df) == 2 * len(SHAPES)
    outcomes = G.read_digest(study, "gpnet_deco", 0, "outcomes")
    pd.testing.assert_frame_equal(outcomes, G.object_outcomes(np.load(study.predictions("gpnet_deco", 0, "test")), None))
    for kind in ("errors", "figure"):
        assert G.read_digest(study, "gpnet_deco", 0, kind).empty, kind


def test_the_digest_is_small_and_complete(evaluated):
    params, study, records = evaluated
    _write_digests(params, study, records)
    for kind in G.KINDS:
        path = study.evaluation_csv("l2g_deco", 0, "test", kind)
        assert 0 < path.stat().st_size < 40_000, (kind, path.stat().st_size)
    errors = G.read_digest(study, "l2g_deco", 0, "errors")
    n = sum(len(r["centers"]) for r in records["l2g_deco"])
    assert (errors[[c for c, _ in PANELS]].sum() == n).all()


def test_a_missing_digest_names_the_stage_that_writes_it(tmp_path):
    study = Study("procedural", tmp_path)
    with pytest.raises(ValueError, match=r"l2g_deco_seed0_test_figure.csv: missing; the test evaluation of "
                                         r"l2g_deco, seed 0 writes it \(dvc repro evaluate_"):
        G.read_digest(study, "l2g_deco", 0, "figure")
    with pytest.raises(ValueError, match="unknown digest kind 'npz'"):
        G.read_digest(study, "l2g_deco", 0, "npz")


def test_the_outcomes_count_every_grasp_once(evaluated):
    params, study, records = evaluated
    data = L.GPNetData(study.data_root)
    pred = E.records_arrays(records["l2g_deco"])
    tables = G.digest(pred, data, 2)
    assert tables["outcomes"]["grasps"].sum() == len(pred["status"])
    outcomes = tables["outcomes"]
    assert (outcomes["grasps"] * outcomes["success"]).sum() == pytest.approx(np.sum(pred["status"] == 0))
    assert tables["diagnostics"].equals(summarize_errors(grasp_errors(pred, data)).drop(columns="run"))
