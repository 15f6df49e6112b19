"""What git keeps of an evaluation's grasps: the small files the report reads in place of
the predictions' .npz.

Every predicted grasp and its verdict go to ``data/<benchmark>/eval/<key>_test.npz``, which
only DVC's cache holds (:func:`l2g.evaluate.save_records`).  The study is trained and
evaluated over several sessions on fresh machines, and a later one must finish the report
from git alone: so the test evaluation (:func:`l2g.evaluate.evaluate_run`) also writes,
beside its per-view CSV, ``reports/<benchmark>/eval/<key>_test_<kind>.csv``
(:meth:`l2g.study.Study.evaluation_csv`, ``cache: false``), one per kind of :data:`KINDS`:

* ``outcomes``: per object, how its grasps end in simulation and how far they sit from
  good annotated grasps (:func:`object_outcomes`): the run's rows of the report's
  ``outcomes_by_object.csv``;
* ``diagnostics``: the precision diagnostics' tidy table
  (:func:`l2g.diagnostics.summarize_errors`), the run's rows of ``diagnostics.csv``
  without its name (the report names it, as params.yaml's configurations do then);
* ``errors``: the matched grasps' errors counted in 0.1 mm bins per simulator status
  (:func:`l2g.diagnostics.error_histograms`), what ``figures/diagnostics.png`` draws;
* ``figure``: Figure 5.1's grasps, view :data:`FIGURE_VIEW` of the figure objects
  (:func:`figure_shapes`, ``evaluate.figure_objects`` of them), the best
  :data:`FIGURE_GRASPS` of each by score, with their verdicts (:func:`figure_grasps`).

Each is a function of the predictions and the benchmark's annotations (:func:`digest`),
written so that the report's files from it are those from the .npz, byte for byte
(:data:`FLOAT_FORMATS`): the diagnostics and histograms in the report's own ``%.5g``
(which a second ``%.5g`` leaves as it is); the outcomes at full precision, read back bit
for bit, since the report's table shows them unrounded where a run kept no grasp (pandas
then joins the runs' tables as objects, which its ``%.5g`` does not format); the figure's
grasps to six significant digits (1 um, 1e-6 of a quaternion), which no drawing shows.
Their sizes: docs/pipeline.md.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from l2g import atomic
from l2g.diagnostics import OUTCOMES, error_histograms, grasp_errors, object_errors, summarize_errors

KINDS = ("outcomes", "diagnostics", "errors", "figure")
#: An evaluation that kept no grasp, as :func:`l2g.evaluate.records_arrays` gives it.
NO_GRASPS = {"shapes": np.zeros(0, str), "views": np.zeros(0, np.int32), "centers": np.zeros((0, 3)),
             "quaternions": np.zeros((0, 4)), "widths": np.zeros(0), "scores": np.zeros(0),
             "status": np.zeros(0, np.int8)}
FIGURE_VIEW = 0             # the view Figure 5.1 draws of each object
FIGURE_GRASPS = 100         # the most grasps it keeps of a view (its best by score): L2G keeps ~40-80;
#                             the figure draws each method's best l2g.report.figures.FIGURE_K of them
#: Each kind's float format (None: full precision, every bit).
FLOAT_FORMATS = {"outcomes": None, "diagnostics": "%.5g", "errors": "%.5g", "figure": "%.6g"}
FIGURE_COLUMNS = ["shape", "view", "score", "status", "center_x", "center_y", "center_z",
                  "quat_w", "quat_x", "quat_y", "quat_z", "width"]


# --------------------------------------------------------------------------- outcomes by object
def object_outcomes(pred, grasps_of) -> pd.DataFrame:
    """Per object, pooled over its views' kept grasps: how the predictions end in simulation.

    ``pred``: an evaluation's arrays (:func:`l2g.evaluate.records_arrays`: ``shapes``, ``centers``,
    ``quaternions``, ``widths``, ``status``); ``grasps_of(shape)``: the object's annotated
    grasps (``GPNetData.grasps``).  Columns: shape, grasps, annotated_success (the share of
    the object's annotated grasps that succeed: how forgiving it is), rule_based_success
    (headline rule), one share per simulator outcome (:data:`OUTCOMES`), axis_offset_mm
    (median distance, along each grasp's closing axis, from its centre to the nearest
    positive annotated grasp within the rule's thresholds, :func:`l2g.diagnostics.object_errors`;
    NaN when none is), width_gap_mm (median |width - that positive's width|, the same
    grasps), and failure_share (the object's share of the run's failed grasps).
    """
    status = np.asarray(pred["status"])
    unknown = sorted(set(np.unique(status).tolist()) - set(OUTCOMES))
    if unknown:
        raise ValueError(f"unknown simulator status codes {unknown} (known: {sorted(OUTCOMES)})")
    shapes = np.asarray(pred["shapes"])
    rows = [_object_outcome(pred, shapes == shape, shape, grasps_of(shape))
            for shape in sorted(set(shapes.tolist()))]
    columns = ["shape", "grasps", "annotated_success", "rule_based_success", *OUTCOMES.values(),
               "axis_offset_mm", "width_gap_mm", "failed"]
    df = pd.DataFrame(rows, columns=columns)
    total = df["failed"].sum()
    df["failure_share"] = df["failed"] / total if total else 0.0
    return df.drop(columns="failed").sort_values(["success", "shape"], kind="stable").reset_index(drop=True)


def _object_outcome(pred, sel: np.ndarray, shape: str, grasps: dict) -> dict:
    """One object's row of :func:`object_outcomes`: its predicted grasps ``pred[sel]``
    against its annotated ``grasps`` (the headline rule: the rotation distance's default)."""
    centers, quats, widths, st = (np.asarray(pred[k])[sel] for k in ("centers", "quaternions", "widths", "status"))
    pos = np.asarray(grasps["success"], bool)
    err = object_errors(centers, quats, widths, grasps)
    matched = err["matched"]
    offset = width_gap = np.nan
    if matched.any():
        offset = float(np.median(err["axis_offset_abs_mm"][matched]))
        width_gap = float(np.median(np.abs(err["width_error_mm"][matched])))
    return {"shape": shape, "grasps": int(sel.sum()), "annotated_success": float(pos.mean()) if len(pos) else np.nan,
            "rule_based_success": float(matched.mean()),
            **{name: float(np.mean(st == code)) for code, name in OUTCOMES.items()},
            "axis_offset_mm": offset, "width_gap_mm": width_gap, "failed": int(np.sum(st != 0))}


# --------------------------------------------------------------------------- Figure 5.1
def figure_shapes(test_shapes: list[str], n: int) -> list[str]:
    """Figure 5.1's objects: the first ``n`` test objects, one per category first, so the
    figure shows the variety of the set."""
    from l2g.objects.catalog import category_from_name
    by_category = {}
    for shape in test_shapes:
        by_category.setdefault(category_from_name(shape), shape)
    return list(dict.fromkeys([*by_category.values(), *test_shapes]))[:n]


def figure_grasps(pred, shapes: list[str], k: int = FIGURE_GRASPS) -> pd.DataFrame:
    """The grasps Figure 5.1 draws: of each of ``shapes`` (in that order), view
    :data:`FIGURE_VIEW`'s best ``k`` by score (ties: the evaluation's order), one row each
    (:data:`FIGURE_COLUMNS`: centres and quaternions (w, x, y, z) in the world frame,
    metres, the simulator's status)."""
    shapes_of, views = np.asarray(pred["shapes"]), np.asarray(pred["views"])
    scores = np.asarray(pred["scores"])
    picked = []
    for shape in shapes:
        sel = np.flatnonzero((shapes_of == shape) & (views == FIGURE_VIEW))
        picked.append(sel[np.argsort(-scores[sel], kind="stable")[:k]])
    idx = np.concatenate([np.zeros(0, np.int64), *picked])
    centers, quats = np.asarray(pred["centers"])[idx], np.asarray(pred["quaternions"])[idx]
    columns = {"shape": shapes_of[idx], "view": views[idx], "score": scores[idx],
               "status": np.asarray(pred["status"])[idx].astype(np.int64),
               **{f"center_{a}": centers[:, i] for i, a in enumerate("xyz")},
               **{f"quat_{a}": quats[:, i] for i, a in enumerate("wxyz")},
               "width": np.asarray(pred["widths"])[idx]}
    return pd.DataFrame(columns, columns=FIGURE_COLUMNS)


def figure_items(rows: pd.DataFrame, shape: str) -> dict:
    """One object's grasps of :func:`figure_grasps` rows as arrays: centers (G, 3),
    quats (G, 4), widths (G,), status (G,); none where its view kept none."""
    r = rows[rows["shape"] == shape]
    return {"centers": r[[f"center_{a}" for a in "xyz"]].to_numpy(float),
            "quats": r[[f"quat_{a}" for a in "wxyz"]].to_numpy(float),
            "widths": r["width"].to_numpy(float), "status": r["status"].to_numpy(np.int64)}


# --------------------------------------------------------------------------- the files
def digest(pred, data, figure_objects: int) -> dict[str, pd.DataFrame]:
    """The digest of one test evaluation, {kind: table} (:data:`KINDS`): ``pred`` its
    arrays, ``data`` its benchmark (:class:`l2g.data.layout.GPNetData`), ``figure_objects``
    the objects Figure 5.1 draws."""
    errors = grasp_errors(pred, data)
    return {"outcomes": object_outcomes(pred, data.grasps),
            "diagnostics": summarize_errors(errors).drop(columns="run"),
            "errors": error_histograms(errors),
            "figure": figure_grasps(pred, figure_shapes(data.test_shapes, figure_objects))}


def write_digest(pred, data, figure_objects: int, study, run: str, seed: int) -> dict[str, Path]:
    """:func:`digest` written to the run's ``reports/<benchmark>/eval/<key>_test_<kind>.csv``
    (each atomically); returns {kind: path}."""
    paths = {}
    for kind, table in digest(pred, data, figure_objects).items():
        paths[kind] = atomic.write_csv(table, study.evaluation_csv(run, seed, "test", kind),
                                       float_format=FLOAT_FORMATS[kind])
    return paths


def read_digest(study, run: str, seed: int, kind: str) -> pd.DataFrame:
    """One kind of a run's digest (:data:`KINDS`), as its writer gave it (object names as
    text, floats bit for bit; the outcomes of a run that kept no grasp are the table
    :func:`object_outcomes` gives for no grasp); a missing file is an error naming the stage
    that writes it."""
    if kind not in KINDS:
        raise ValueError(f"unknown digest kind {kind!r} (known: {', '.join(KINDS)})")
    path = study.evaluation_csv(run, seed, "test", kind)
    if not path.is_file():
        raise ValueError(f"{path}: missing; the test evaluation of {run}, seed {seed} writes it "
                         "(dvc repro evaluate_<method>@<run>-<seed>)")
    table = pd.read_csv(path, dtype={"shape": str})   # pandas 3 reads floats back bit for bit
    if kind == "outcomes" and table.empty:
        return object_outcomes(NO_GRASPS, None)
    return table
