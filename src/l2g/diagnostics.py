"""Precision diagnostics: how far predicted grasps sit from the good annotated grasp they match.

Rule-based success says a prediction lies near a good annotated grasp (within 25 mm and
30 deg); the simulator says whether it holds.  Between the two lies precision, measured
here per predicted grasp against its *nearest positive*: among the object's annotated
grasps that succeed in simulation and that the rule-based matcher accepts for it
(:func:`l2g.metrics.match_matrix`, the headline protocol of :mod:`l2g.evaluate`: plain
rotation distance, centres compared at the protocol poses), the one whose protocol pose
is nearest to the prediction's (the matcher's own centre distance).  A prediction that
matches no positive (a rule-based failure) has no nearest positive; its errors are NaN.

Per grasp (:func:`grasp_errors`), millimetres unless said otherwise:

* ``width_error_mm``: predicted width - the nearest positive's width (the contacts'
  separation); negative = narrower than the good grasp;
* ``axis_offset_mm``: the predicted centre minus the positive's centre, along the
  prediction's closing axis (gripper x, :mod:`l2g.geometry`; positive towards its
  second contact ``centre + width/2 * x``); ``axis_offset_abs_mm`` its size;
* ``perp_offset_mm``: the rest of that centre offset, perpendicular to the closing axis;
* ``angle_deg``: the rotation between the two (the matcher's distance, under 30 deg).

Centres are contact midpoints, in the world frame of the object's annotation, as
:class:`l2g.data.layout.GPNetData` returns them and the evaluation saves predictions.
Note: the simulator opens the gripper fully (85 mm) whatever a grasp's width
(:mod:`l2g.sim.protocol`), so a width error cannot itself cause a collision; it shows a
grasp that is not the one the width belongs to.  An offset along the closing axis moves
one finger towards the object.

:func:`summarize_errors` gives the tidy table: one row per (object, group) and per
("all", group), ``group`` one of :data:`GROUPS` (all grasps, each simulator outcome,
collisions together).  ``docs/diagnostics.md`` explains every column.
:func:`error_histograms` counts the errors the figure draws in 0.1 mm bins, per simulator
status: each test evaluation writes both tables (:mod:`l2g.digest`), which the report
reads where a clone has no predictions' .npz.

Command line::

    python -m l2g.diagnostics --data data/procedural/benchmark \\
        --eval data/procedural/eval/l2g_deco_seed0_test.npz [--eval ...] --out DIR

writes ``DIR/<run>_seed<k>_<split>.csv`` per evaluation file and ``DIR/diagnostics.png``.
"""
from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm.auto import tqdm

from l2g import atomic
from l2g.geometry import protocol_pose, quat_to_matrix, rotation_angle
from l2g.metrics import match_matrix
from l2g.sim.protocol import Status

#: Simulator status code -> outcome name (success, collide_ground, collide_object, untouched, fallen, timeout).
OUTCOMES = {int(s): s.name.lower() for s in Status}
#: Groups of predictions the summary splits by: group name -> status codes (None: every grasp).
GROUPS = {
    "all": None,
    "success": (int(Status.SUCCESS),),
    "collided": (int(Status.COLLIDE_OBJECT), int(Status.COLLIDE_GROUND)),
    "collide_object": (int(Status.COLLIDE_OBJECT),),
    "collide_ground": (int(Status.COLLIDE_GROUND),),
    "other_failure": (int(Status.UNTOUCHED), int(Status.FALLEN), int(Status.TIMEOUT)),
}
ALL = "all"                 # the shape column's value of the rows pooled over objects
REQUIRED = {"centers": (3,), "quaternions": (4,), "widths": (), "status": (), "shapes": ()}
EVAL_NAME = re.compile(r"^(?P<run>.+)_seed(?P<seed>\d+)_(?P<split>[A-Za-z0-9]+)$")
MAX_PAIRS = 1_000_000       # (prediction, positive) pairs compared at once
PERCENTILES = (10, 50, 90)
ERROR_COLUMNS = ("width_error_mm", "axis_offset_mm", "axis_offset_abs_mm", "perp_offset_mm")


def _headline_symmetric() -> bool:
    from l2g.evaluate import HEADLINE_SYMMETRIC   # (l2g.evaluate imports torch: only when needed)
    return HEADLINE_SYMMETRIC


# --------------------------------------------------------------------------- input
def check_predictions(pred, where: str = "predictions") -> dict:
    """The arrays of an evaluation file as a dict, checked: ``centers`` (G, 3),
    ``quaternions`` (G, 4) w,x,y,z, ``widths`` (G,), ``status`` (G,) known simulator codes,
    ``shapes`` (G,) object names; ``views`` and ``scores`` (G,) kept when present.
    ValueError naming ``where`` and the problem otherwise."""
    keys = set(pred.files) if hasattr(pred, "files") else set(pred)
    missing = [k for k in REQUIRED if k not in keys]
    if missing:
        raise ValueError(f"{where}: lacks {', '.join(missing)} (an evaluation file holds "
                         f"{', '.join(REQUIRED)}, views, scores)")
    out = {k: np.asarray(pred[k]) for k in (*REQUIRED, "views", "scores") if k in keys}
    n = len(out["centers"])
    for k, a in out.items():
        tail = REQUIRED.get(k, ())
        if a.shape != (n, *tail):
            raise ValueError(f"{where}: {k} must have shape {(n, *tail)} (one row per grasp), got {a.shape}")
    for k in ("centers", "quaternions", "widths"):
        out[k] = out[k].astype(np.float64)
        if not np.all(np.isfinite(out[k])):
            raise ValueError(f"{where}: {k} has NaN or infinite values")
    if n and np.abs(np.linalg.norm(out["quaternions"], axis=1) - 1).max() > 1e-3:
        raise ValueError(f"{where}: quaternions must be unit (w, x, y, z)")
    if not np.issubdtype(out["status"].dtype, np.integer):
        raise ValueError(f"{where}: status must be integer simulator codes, got {out['status'].dtype}")
    unknown = sorted(set(np.unique(out["status"]).tolist()) - set(OUTCOMES))
    if unknown:
        raise ValueError(f"{where}: unknown simulator status codes {unknown} (known: {sorted(OUTCOMES)})")
    out["shapes"] = out["shapes"].astype(str)
    return out


def load_predictions(path) -> dict:
    """:func:`check_predictions` of an evaluation ``.npz`` (``data/<benchmark>/eval/<run>_seed<k>_<split>.npz``)."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"missing evaluation file: {path}")
    try:
        f = np.load(path, allow_pickle=False)
        if not hasattr(f, "files"):
            raise ValueError("one array, not an .npz archive")
        with f:
            arrays = {k: f[k] for k in f.files}
    except (OSError, EOFError, ValueError) as exc:
        raise ValueError(f"{path}: not a readable .npz ({' '.join(str(exc).split())})") from None
    return check_predictions(arrays, str(path))


def _data(data):
    from l2g.data.layout import GPNetData
    return data if isinstance(data, GPNetData) else GPNetData(data)


# --------------------------------------------------------------------------- the nearest positive
def nearest_positives(centers, quats, gt_centers, gt_quats, symmetric: bool | None = None,
                      max_pairs: int = MAX_PAIRS) -> np.ndarray:
    """(P,) index into ``gt_*`` of each prediction's nearest positive, -1 where none matches.

    The candidates are the ground-truth grasps :func:`l2g.metrics.match_matrix` accepts for
    the prediction (``symmetric``: its rotation distance, default the headline's); of those,
    the one whose protocol pose (:func:`l2g.geometry.protocol_pose`) is nearest to the
    prediction's, as the matcher measures centre distance (ties: the first).  Predictions
    are compared in chunks of at most ``max_pairs`` pairs.
    """
    symmetric = _headline_symmetric() if symmetric is None else bool(symmetric)
    centers, quats = np.asarray(centers, np.float64).reshape(-1, 3), np.asarray(quats, np.float64).reshape(-1, 4)
    gt_centers = np.asarray(gt_centers, np.float64).reshape(-1, 3)
    gt_quats = np.asarray(gt_quats, np.float64).reshape(-1, 4)
    out = np.full(len(centers), -1, np.int64)
    if len(centers) == 0 or len(gt_centers) == 0:
        return out
    pose, gt_pose = protocol_pose(centers, quats), protocol_pose(gt_centers, gt_quats)
    step = max(1, int(max_pairs) // len(gt_centers))
    for s in range(0, len(centers), step):
        sl = slice(s, s + step)
        ok = match_matrix(centers[sl], quats[sl], gt_centers, gt_quats, symmetric=symmetric)
        dist = np.where(ok, np.linalg.norm(pose[sl, None] - gt_pose[None], axis=-1), np.inf)
        out[sl] = np.where(ok.any(axis=1), dist.argmin(axis=1), -1)
    return out


def object_errors(centers, quats, widths, gt: dict, symmetric: bool | None = None) -> dict:
    """Per-prediction errors against the nearest positive of one object's annotated grasps
    ``gt`` (:meth:`GPNetData.grasps`: centers, quats, widths, success): dict of (P,) arrays
    ``nearest`` (index into the object's annotated grasps, -1: none), ``matched``,
    ``width_mm``, ``positive_width_mm``, ``width_error_mm``, ``axis_offset_mm``,
    ``axis_offset_abs_mm``, ``perp_offset_mm``, ``angle_deg`` (NaN where unmatched)."""
    symmetric = _headline_symmetric() if symmetric is None else bool(symmetric)
    centers = np.asarray(centers, np.float64).reshape(-1, 3)
    quats = np.asarray(quats, np.float64).reshape(-1, 4)
    widths = np.asarray(widths, np.float64).reshape(-1)
    pos = np.flatnonzero(np.asarray(gt["success"], bool))
    gt_c, gt_q, gt_w = (np.asarray(gt[k], np.float64)[pos] for k in ("centers", "quats", "widths"))
    k = nearest_positives(centers, quats, gt_c, gt_q, symmetric=symmetric)
    matched = k >= 0
    n = len(centers)
    nearest = np.full(len(centers), -1, np.int64)
    nearest[matched] = pos[k[matched]]
    out = {"nearest": nearest, "matched": matched, "width_mm": 1000.0 * widths}
    for name in ("positive_width_mm", "width_error_mm", "axis_offset_mm", "axis_offset_abs_mm",
                 "perp_offset_mm", "angle_deg"):
        out[name] = np.full(n, np.nan)
    if matched.any():
        i, j = np.flatnonzero(matched), k[matched]
        closing = quat_to_matrix(quats[i])[:, :, 0]
        delta = centers[i] - gt_c[j]
        along = np.sum(delta * closing, axis=1)
        out["positive_width_mm"][i] = 1000.0 * gt_w[j]
        out["width_error_mm"][i] = 1000.0 * (widths[i] - gt_w[j])
        out["axis_offset_mm"][i] = 1000.0 * along
        out["axis_offset_abs_mm"][i] = 1000.0 * np.abs(along)
        out["perp_offset_mm"][i] = 1000.0 * np.linalg.norm(delta - along[:, None] * closing, axis=1)
        out["angle_deg"][i] = np.rad2deg(rotation_angle(quats[i], gt_q[j], symmetric=symmetric))
    return out


def grasp_errors(pred, data, symmetric: bool | None = None, progress: bool = False,
                 desc: str = "objects") -> pd.DataFrame:
    """One row per predicted grasp of an evaluation (``pred``: its arrays, see
    :func:`check_predictions`) against the annotations of the benchmark folder ``data``
    (a path or a :class:`GPNetData`): shape, view, score (when the file has them), status,
    outcome (:data:`OUTCOMES`), positives (the object's annotated positives), then the
    columns of :func:`object_errors`.  Rows keep the file's order."""
    pred = check_predictions(pred)
    data = _data(data)
    symmetric = _headline_symmetric() if symmetric is None else bool(symmetric)
    n = len(pred["centers"])
    cols = {"shape": pred["shapes"]}
    for k in ("views", "scores"):
        if k in pred:
            cols[k[:-1]] = pred[k]
    cols["status"] = pred["status"].astype(np.int16)
    cols["outcome"] = np.array([OUTCOMES[int(s)] for s in pred["status"]], dtype=object)
    fields = {"positives": np.zeros(n, np.int64), "nearest": np.full(n, -1, np.int64),
              "matched": np.zeros(n, bool), "width_mm": 1000.0 * pred["widths"]}
    for name in ("positive_width_mm", "width_error_mm", "axis_offset_mm", "axis_offset_abs_mm",
                 "perp_offset_mm", "angle_deg"):
        fields[name] = np.full(n, np.nan)
    shapes = sorted(set(pred["shapes"].tolist()))
    for shape in tqdm(shapes, desc=desc, disable=not progress, delay=2, leave=False):
        sel = np.flatnonzero(pred["shapes"] == shape)
        gt = data.grasps(shape)
        fields["positives"][sel] = int(np.asarray(gt["success"], bool).sum())
        e = object_errors(pred["centers"][sel], pred["quaternions"][sel], pred["widths"][sel], gt, symmetric)
        for name, values in e.items():
            fields[name][sel] = values
    return pd.DataFrame({**cols, **fields})


# --------------------------------------------------------------------------- the tidy table
def _stats(rows: pd.DataFrame) -> dict:
    m = rows[rows["matched"]]
    q = lambda col, p: float(np.percentile(m[col], p)) if len(m) else np.nan  # noqa: E731
    out = {}
    for col in ("width_error_mm", "axis_offset_mm"):
        out.update({f"{col}_p{p}" if p != 50 else f"{col}_median": q(col, p) for p in PERCENTILES})
    out.update({
        "width_error_abs_mm_median": float(np.median(np.abs(m["width_error_mm"]))) if len(m) else np.nan,
        "axis_offset_abs_mm_median": q("axis_offset_abs_mm", 50),
        "axis_offset_abs_mm_p90": q("axis_offset_abs_mm", 90),
        "perp_offset_mm_median": q("perp_offset_mm", 50),
        "perp_offset_mm_p90": q("perp_offset_mm", 90),
        "angle_deg_median": q("angle_deg", 50),
        "width_mm_median": q("width_mm", 50),
        "positive_width_mm_median": q("positive_width_mm", 50),
    })
    return out


SUMMARY_COLUMNS = ["run", "shape", "group", "grasps", "share_of_object", "positives", *OUTCOMES.values(),
                   "matched", "width_error_mm_p10", "width_error_mm_median", "width_error_mm_p90",
                   "width_error_abs_mm_median", "axis_offset_mm_p10", "axis_offset_mm_median",
                   "axis_offset_mm_p90", "axis_offset_abs_mm_median", "axis_offset_abs_mm_p90",
                   "perp_offset_mm_median", "perp_offset_mm_p90", "angle_deg_median", "width_mm_median",
                   "positive_width_mm_median"]


def summarize_errors(errors: pd.DataFrame, run: str = "") -> pd.DataFrame:
    """The tidy table of :func:`grasp_errors` rows: per object (sorted by name), then pooled
    over all objects (``shape`` = ``"all"``, every grasp counted alike), one row per group
    of :data:`GROUPS`.  Columns :data:`SUMMARY_COLUMNS`: ``grasps`` in the row,
    ``share_of_object`` (of the object's grasps), ``positives`` (annotated positives of the
    object; summed for "all"), one share per simulator outcome (of the row's grasps, they
    sum to 1), ``matched`` (the share with a nearest positive: pooled rule-based success),
    then percentiles over the matched grasps (NaN when none)."""
    missing = {"shape", "status", "matched", "positives", *ERROR_COLUMNS, "angle_deg", "width_mm",
               "positive_width_mm"} - set(errors.columns)
    if missing:
        raise ValueError(f"errors lack columns {sorted(missing)} (expected grasp_errors() rows)")
    rows = []
    shapes = sorted(set(errors["shape"].tolist()))
    positives = errors.groupby("shape")["positives"].first()
    for shape in [*shapes, ALL]:
        obj = errors if shape == ALL else errors[errors["shape"] == shape]
        for group, codes in GROUPS.items():
            g = obj if codes is None else obj[obj["status"].isin(codes)]
            n = len(g)
            shares = {name: (float((g["status"] == code).mean()) if n else np.nan)
                      for code, name in OUTCOMES.items()}
            rows.append({"run": run, "shape": shape, "group": group, "grasps": n,
                         "share_of_object": n / len(obj) if len(obj) else np.nan,
                         "positives": int(positives.sum() if shape == ALL else positives[shape]),
                         **shares, "matched": float(g["matched"].mean()) if n else np.nan, **_stats(g)})
    return pd.DataFrame(rows, columns=SUMMARY_COLUMNS)


def diagnose(data, eval_path, run: str | None = None, symmetric: bool | None = None,
             progress: bool = False) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(per-grasp errors, tidy summary) of one evaluation file against the benchmark folder
    ``data``; ``run`` labels the summary (default: the file's run id)."""
    pred = load_predictions(eval_path)
    errors = grasp_errors(pred, data, symmetric=symmetric, progress=progress)
    return errors, summarize_errors(errors, run if run is not None else parse_eval_name(eval_path)[0])


# --------------------------------------------------------------------------- names, figure
def parse_eval_name(path) -> tuple[str, int | None, str | None]:
    """(run id, seed, split) of ``<run>_seed<k>_<split>.npz``; (stem, None, None) otherwise."""
    stem = Path(path).name.removesuffix(".npz")
    m = EVAL_NAME.match(stem)
    return (m["run"], int(m["seed"]), m["split"]) if m else (stem, None, None)


def display_name(eval_path, configurations: dict | None = None) -> str:
    """The run's display name (:func:`l2g.config.run_name`) when ``configurations``
    (``params.train.configurations``) holds its id, else the id; with seed and split."""
    from l2g.config import run_name

    run, seed, split = parse_eval_name(eval_path)
    name = run_name(configurations[run]) if configurations and run in configurations else run
    return name if seed is None else f"{name} (seed {seed}, {split})"


def eval_labels(eval_paths: list[Path], configurations: dict | None = None) -> list[tuple[str, str]]:
    """(display name, output stem) per evaluation file.  A learning-curve variant's file
    (``.../variants/<name>/eval/<key>_<split>.npz``, l2g.study) carries its variant's name
    in both, so it sits beside the pipeline's run of the same key; two files that would
    still share an output raise ``ValueError``."""
    labels = []
    for path in map(Path, eval_paths):
        name, stem = display_name(path, configurations), path.name.removesuffix(".npz")
        if path.parent.name == "eval" and path.parent.parent.parent.name == "variants":
            variant = path.parent.parent.name
            name, stem = f"{name}, variant {variant}", f"{variant}_{stem}"
        labels.append((name, stem))
    stems = [stem for _, stem in labels]
    repeated = sorted({s for s in stems if stems.count(s) > 1})
    if repeated:
        raise ValueError(f"two evaluation files would both write {repeated[0]}.csv; give one file another name")
    return labels


# --------------------------------------------------------------------------- histograms
HISTOGRAM_DECIMALS = 1      # the histograms' bins: values rounded to 0.1 mm


def error_histograms(errors: pd.DataFrame) -> pd.DataFrame:
    """The errors :func:`plot_diagnostics` draws (:data:`PANELS`' columns of
    :func:`grasp_errors` rows), counted per simulator status and value rounded to 0.1 mm:
    columns ``status``, ``mm`` (the bin's value; empty for the grasps without a nearest
    positive; -0 is 0) and one count per column, sorted by status, then ``mm`` (empty last).  A
    matched grasp has every error, so within a status each column counts the same grasps;
    every column's counts sum to the grasps of ``errors``."""
    columns = [col for col, _ in PANELS]
    missing = {"status", *columns} - set(errors.columns)
    if missing:
        raise ValueError(f"errors lack columns {sorted(missing)} (expected grasp_errors() rows)")
    status = errors["status"].to_numpy().astype(np.int64)
    counts = [pd.DataFrame({"status": status, "mm": np.round(errors[col].to_numpy(float), HISTOGRAM_DECIMALS) + 0.0})
              .groupby(["status", "mm"], dropna=False).size().rename(col) for col in columns]
    table = pd.concat(counts, axis=1).fillna(0).astype(np.int64).reset_index()
    table = table.sort_values(["status", "mm"], na_position="last", kind="stable").reset_index(drop=True)
    return table[["status", "mm", *columns]]


def matched_values(histograms: pd.DataFrame, column: str, codes=None) -> np.ndarray:
    """The matched grasps' values of ``column`` in :func:`error_histograms` rows (each
    bin's value repeated by its count, in bin order), of the statuses ``codes`` (None: all)."""
    rows = histograms[histograms["mm"].notna()]
    if codes is not None:
        rows = rows[rows["status"].isin(codes)]
    return np.repeat(rows["mm"].to_numpy(float), rows[column].to_numpy(np.int64))


PANELS = (("width_error_mm", "predicted width - nearest positive's width (mm)"),
          ("axis_offset_mm", "centre offset along the closing axis (mm)"),
          ("perp_offset_mm", "centre offset perpendicular to the closing axis (mm)"))


def plot_diagnostics(histograms_by_run: dict, path=None, bins: int = 40):
    """Histograms of each run's matched grasps (one row per run, ``histograms_by_run``:
    display name -> :func:`error_histograms` rows): width error, closing-axis offset and
    perpendicular offset, stacked by simulator outcome (one colour each, the colours of
    every figure: :data:`l2g.viz.OUTCOME_COLOURS`).  Each column shares its range
    (1st-99th percentile of all runs' values; values outside are counted in the edge
    bins).  The values are the histograms' (0.1 mm bins), so a figure drawn from the
    digest a clone keeps is the figure drawn from the predictions.  Returns the figure;
    saved to ``path`` when given."""
    import matplotlib.pyplot as plt

    from l2g.viz import OUTCOME_COLOURS
    if not histograms_by_run:
        raise ValueError("no run to plot")
    codes = [{name: code for code, name in OUTCOMES.items()}[name] for name in OUTCOME_COLOURS]
    fig, axes = plt.subplots(len(histograms_by_run), len(PANELS),
                             figsize=(4.2 * len(PANELS), 2.9 * len(histograms_by_run)), squeeze=False)
    pooled = {col: np.concatenate([matched_values(h, col) for h in histograms_by_run.values()]) for col, _ in PANELS}
    for r, (name, h) in enumerate(histograms_by_run.items()):
        grasps, matched = int(h[PANELS[0][0]].sum()), len(matched_values(h, PANELS[0][0]))
        for c, (col, label) in enumerate(PANELS):
            ax = axes[r, c]
            values = pooled[col]
            lo, hi = (np.percentile(values, [1, 99]) if len(values) else (-1.0, 1.0))
            if col != "perp_offset_mm":
                lo, hi = min(lo, -hi, -1.0), max(hi, -lo, 1.0)     # symmetric about 0
            else:
                lo, hi = 0.0, max(hi, 1.0)
            edges = np.linspace(lo, hi, bins + 1)
            data = [np.clip(matched_values(h, col, [code]), lo, hi) for code in codes]
            ax.hist(data, bins=edges, stacked=True, color=list(OUTCOME_COLOURS.values()),
                    label=[f"{name.replace('_', ' ')} ({len(d)})" for name, d in zip(OUTCOME_COLOURS, data)])
            mine = matched_values(h, col)
            if len(mine):
                ax.axvline(float(np.median(mine)), color="k", linewidth=0.8, linestyle="--")
            ax.set_xlabel(label, fontsize=8)
            ax.set_ylabel("matched grasps")
            ax.set_title(f"{name}: median {np.median(mine) if len(mine) else np.nan:+.1f} mm", fontsize=8)
        axes[r, 0].legend(fontsize=6, title=f"{matched} of {grasps} matched", title_fontsize=6)
    fig.suptitle("Predicted grasps against the nearest good annotated grasp (dashed: median)", fontsize=10)
    fig.tight_layout()
    if path is not None:
        atomic.save_figure(fig, path, dpi=110)
    return fig


# --------------------------------------------------------------------------- command line
def summary_line(name: str, summary: pd.DataFrame) -> str:
    """One line of a run's overall numbers (the summary's "all" / "all" row)."""
    row = summary[(summary["shape"] == ALL) & (summary["group"] == "all")].iloc[0]
    pct = lambda v: "n/a" if np.isnan(v) else f"{100 * v:.1f} %"  # noqa: E731
    mm = lambda v, sign="+": "n/a" if np.isnan(v) else f"{v:{sign}.1f}"  # noqa: E731
    return (f"{name}: {row['grasps']} grasps, {pct(row['matched'])} matched; width error median "
            f"{mm(row['width_error_mm_median'])} mm (p10 {mm(row['width_error_mm_p10'])}, "
            f"p90 {mm(row['width_error_mm_p90'])}); |closing-axis offset| median "
            f"{mm(row['axis_offset_abs_mm_median'], '')} mm, perpendicular {mm(row['perp_offset_mm_median'], '')} mm; "
            f"success {pct(row['success'])}, collide object {pct(row['collide_object'])}, "
            f"collide ground {pct(row['collide_ground'])}, fallen {pct(row['fallen'])}")


def _configurations(params) -> dict | None:
    from l2g.config import load_params
    path = Path(params) if params else Path("params.yaml")
    if not path.is_file():
        if params:
            raise ValueError(f"missing parameter file: {path}")
        return None
    return load_params(path).train.configurations


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m l2g.diagnostics",
                                     description="Precision diagnostics of evaluated grasps against the nearest "
                                                 "good annotated grasp (docs/diagnostics.md).")
    parser.add_argument("--data", required=True, type=Path, help="benchmark folder (GPNet layout)")
    parser.add_argument("--eval", required=True, type=Path, action="append", dest="evals",
                        help="an evaluation file <run>_seed<k>_<split>.npz (repeat for several)")
    parser.add_argument("--out", required=True, type=Path, help="output folder (one CSV per run, diagnostics.png)")
    parser.add_argument("--params", default=None, help="params.yaml for the runs' display names (default: "
                                                       "./params.yaml when there is one)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    try:
        for p in args.evals:
            if not p.is_file():
                raise ValueError(f"missing evaluation file: {p}")
        data = _data(args.data)
        configurations = _configurations(args.params)
        histograms_by_run = {}
        args.out.mkdir(parents=True, exist_ok=True)
        for path, (name, stem) in zip(args.evals, eval_labels(args.evals, configurations)):
            errors = grasp_errors(load_predictions(path), data, progress=not args.no_progress, desc=name)
            summary = summarize_errors(errors, name)
            csv = args.out / f"{stem}.csv"
            atomic.write_csv(summary, csv, float_format="%.5g")
            histograms_by_run[name] = error_histograms(errors)
            print(f"{summary_line(name, summary)} -> {csv}")
        png = args.out / "diagnostics.png"
        import matplotlib.pyplot as plt
        plt.close(plot_diagnostics(histograms_by_run, png))
        print(f"figure: {png}")
    except (ValueError, OSError) as exc:
        print("error: " + " ".join(str(exc).split()), file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
