"""Evaluation metrics, as the GPNet and L2G evaluators compute them.

For one view of one shape, predictions are filtered (score >= 0.5, width < 0.085 m,
centre z > 0), sorted by score, and cut to the top k % (k in 10, 30, 50, 100: the first
``max(1, floor(k * N / 100))`` grasps) or, fair to both output sizes, to the first k
grasps (k in 1, 5, 10: columns ``k1, k5, k10``; fewer when the view has fewer).  Then:

* rule-based success: the fraction of the top k within 2.5 cm (centre) and 30 deg
  (rotation) of some positive ground-truth grasp (centres compared at GPNet's protocol
  pose, 15 mm back along the gripper z, as its evaluator compares them);
* coverage: the fraction of positive ground-truth grasps matched, with the same
  thresholds, by at least one grasp of the top k;
* simulation success: the fraction of the top k that the simulator scores 0.

Two protocol choices (see :func:`view_metrics`):

* rotation distance: GPNet's plain ``2 acos |q.q'|`` (``symmetric=False``, the
  headline) or the half-turn-symmetric one (``symmetric=True``: a gripper turned by
  180 deg about its approach axis is the same grasp);
* a view without a single prediction: GPNet leaves it out of the average
  (``empty_as_zero=False``: NaN, the headline); the alternative scores it 0 on every
  metric (it found no grasp).

A shape without a single positive ground-truth grasp (e.g. a cone steeper than the
friction cone) has no rule-based success or coverage (NaN, left out of the averages);
its simulation success still counts.  Values are averaged over the views of a shape,
then over shapes (NaN left out): one seed's number; over several seeds, the mean of the
seeds' numbers (:func:`summarize`, the one place every table and claim takes it from).
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from l2g.geometry import PROTOCOL_OFFSET, grasp_distance, protocol_pose

RULE_DISTANCE = 0.025           # metres
RULE_ANGLE = np.deg2rad(30.0)   # radians
TOP_PERCENTS = (10, 30, 50, 100)
TOP_COUNTS = (1, 5, 10)            # absolute number of grasps per view
PERCENT_COLUMNS = tuple(f"top{p}" for p in TOP_PERCENTS)
COUNT_COLUMNS = tuple(f"k{k}" for k in TOP_COUNTS)
METRICS = ("rule_based_success", "coverage", "simulation_success")


def top_count(n: int, percent: int) -> int:
    """How many of n sorted grasps make the top `percent` % (integer arithmetic, no round-off)."""
    if n <= 0:
        return 0
    return max(1, (n * int(percent)) // 100)


def filter_predictions(grasps: dict, score_threshold: float = 0.5, max_width: float = 0.085) -> dict:
    """The test-time filters of section 4, then sort by score (descending)."""
    keep = ((grasps["scores"] >= score_threshold) & (grasps["widths"] < max_width)
            & (grasps["centers"][:, 2] > 0))
    order = np.argsort(-grasps["scores"][keep], kind="stable")
    return {k: (v[keep][order] if isinstance(v, np.ndarray) and v.ndim and len(v) == len(keep) else v)
            for k, v in grasps.items()}


def match_matrix(pred_centers, pred_quats, gt_centers, gt_quats, symmetric: bool = True,
                 offset: float = PROTOCOL_OFFSET, pred_offset: float | None = None) -> np.ndarray:
    """(P, G) bool: prediction p is within the rule thresholds of ground truth g
    (``symmetric``: the rotation distance allows the gripper's half turn).

    Centres are contact midpoints; the distance is taken between the grasps' protocol
    poses (midpoint + ``offset`` along each gripper's z; GPNet's 15 mm by default), as GPNet's
    evaluator does: its ``test.py`` saves predictions moved so, and its annotation
    centres are those poses.  Two grasps of different approach directions are that much
    nearer or farther apart than their midpoints.  ``pred_offset`` moves the predictions
    by another amount: 0 compares their contact midpoints with the annotations' protocol
    poses, as the original L2G evaluation did (its ``test_l2g.py`` saves midpoints).
    """
    if len(pred_centers) == 0 or len(gt_centers) == 0:
        return np.zeros((len(pred_centers), len(gt_centers)), dtype=bool)
    pred_offset = offset if pred_offset is None else pred_offset
    dist, ang = grasp_distance(protocol_pose(pred_centers, pred_quats, pred_offset), pred_quats,
                               protocol_pose(gt_centers, gt_quats, offset), gt_quats, symmetric=symmetric)
    return (dist < RULE_DISTANCE) & (ang < RULE_ANGLE)


def _top_metrics(matches: np.ndarray, sim, top: int, has_gt: bool) -> dict:
    m = matches[:top]
    return {"rule_based_success": float(m.any(axis=1).mean()) if has_gt else np.nan,
            "coverage": float(m.any(axis=0).mean()) if has_gt else np.nan,
            "simulation_success": float(np.asarray(sim[:top], bool).mean()) if sim is not None else np.nan}


def view_metrics(pred_centers, pred_quats, pred_sim_success, gt_centers, gt_quats,
                 symmetric: bool = True, empty_as_zero: bool = True, matches: np.ndarray | None = None) -> dict:
    """Metrics of one view: {(metric, percent): value} for the top 10/30/50/100 % and
    {(metric, "k1"|"k5"|"k10"): value} for the first 1/5/10 grasps, of sorted predictions.

    `gt_*` are the positive ground-truth grasps of the shape; `pred_sim_success` (P,) bool
    is the simulator's verdict on each prediction (None skips simulation success).
    `symmetric` picks the rotation distance; a view without predictions scores 0
    (`empty_as_zero`) or NaN (left out of the averages, GPNet's protocol).  `matches`
    (P, G) may be passed when already computed.
    """
    if matches is None:
        matches = match_matrix(pred_centers, pred_quats, gt_centers, gt_quats, symmetric=symmetric)
    n, has_gt = len(pred_centers), len(gt_centers) > 0
    keys = [*TOP_PERCENTS, *COUNT_COLUMNS]
    if n == 0:
        value = 0.0 if empty_as_zero else np.nan
        out = {(m, k): value for m in METRICS for k in keys}
        if not has_gt:
            out.update({(m, k): np.nan for m in ("rule_based_success", "coverage") for k in keys})
        return out
    out = {}
    tops = [(p, top_count(n, p)) for p in TOP_PERCENTS] + [(c, min(k, n)) for c, k in zip(COUNT_COLUMNS, TOP_COUNTS)]
    for key, top in tops:
        out.update({(m, key): v for m, v in _top_metrics(matches, pred_sim_success, top, has_gt).items()})
    return out


# --------------------------------------------------------------------------- averages
# A run's number is made in three steps, here and nowhere else (the report's tables, the
# claims, ``l2g compare``, the README and the learning curve all call these):
#   1. an object's value: the mean over its views (:func:`object_means`; NaN left out: a
#      view without a grasp under GPNet's protocol, an object without positives);
#   2. a seed's value, as a single-seed run's: the mean over the objects (:func:`seed_summaries`);
#   3. the run's value over several seeds: the mean of its seeds' values (:func:`seed_mean`).
# The seeds' views are never pooled: a seed that leaves more views empty weighs as much as
# any other.


def _seeded(per_view: pd.DataFrame) -> pd.DataFrame:
    return per_view if "seed" in per_view else per_view.assign(seed=0)


def object_means(per_view: pd.DataFrame, columns=PERCENT_COLUMNS) -> pd.DataFrame:
    """Each object's value per seed and metric: the mean over its views (NaN left out; an
    object whose views are all NaN is NaN).  ``per_view``: rows shape, view, metric,
    columns [, seed]; index (seed, metric, shape), seed 0 where there is no seed column."""
    return _seeded(per_view).groupby(["seed", "metric", "shape"], sort=True)[list(columns)].mean()


def seed_summaries(per_view: pd.DataFrame, columns=PERCENT_COLUMNS) -> pd.DataFrame:
    """Each seed's numbers, exactly as a single-seed run's: the mean over the objects of
    :func:`object_means` (NaN left out).  Index (seed, metric), every metric of METRICS."""
    per_seed = object_means(per_view, columns).groupby(["seed", "metric"], sort=True).mean()
    seeds = per_seed.index.get_level_values("seed").unique()
    return per_seed.reindex(pd.MultiIndex.from_product([seeds, list(METRICS)], names=["seed", "metric"]))


def seed_mean(per_seed: pd.Series | pd.DataFrame, by=None):
    """A run's number over several seeds: the mean of its seeds' numbers (a seed without
    one, NaN, left out).  ``per_seed``: one value per seed (a Series or a DataFrame's rows,
    the seeds along the index); ``by``: the index levels or columns to keep apart (e.g.
    ``"metric"``, ``"train_views"``), None for one mean over every row."""
    return per_seed.mean() if by is None else per_seed.groupby(by, sort=True).mean()


def summarize(per_view: pd.DataFrame, columns=PERCENT_COLUMNS) -> pd.DataFrame:
    """A run's numbers from its per-view rows (columns shape, view, metric, top10..top100
    and, for several seeds, seed): :func:`seed_mean` of :func:`seed_summaries`, so one
    seed's is the mean over shapes of each shape's mean over its views.

    Returns one row per metric with the given columns (default top10, top30, top50, top100).
    """
    return seed_mean(seed_summaries(per_view, columns), "metric").reindex(list(METRICS))


def empty_views(per_view: pd.DataFrame) -> pd.Series:
    """Per view (index seed, shape, view): True where it holds no grasp (``n_grasps`` 0 where
    the rows have that column, else a NaN simulation success at the top 100 %, as GPNet's
    protocol leaves such a view)."""
    rows = _seeded(per_view)
    rows = rows[rows["metric"] == "simulation_success"]
    empty = rows["n_grasps"] == 0 if "n_grasps" in rows else rows["top100"].isna()
    return empty.set_axis(pd.MultiIndex.from_frame(rows[["seed", "shape", "view"]])).groupby(
        level=["seed", "shape", "view"], sort=True).any()


def empty_shares(per_view: pd.DataFrame) -> pd.Series:
    """Each seed's share of views without a grasp (:func:`empty_views`), indexed by seed;
    the run's share over its seeds is :func:`seed_mean` of it."""
    return empty_views(per_view).groupby(level="seed", sort=True).mean().astype(float)


def view_rows(shape: str, view: int, metrics: dict, counts: bool = False, **labels) -> list[dict]:
    """Long-format rows (one per metric) of a view_metrics() result: columns shape, view,
    [labels...], metric, top10..top100 [, k1, k5, k10 with `counts`]."""
    return [{"shape": shape, "view": view, **labels, "metric": m,
             **{f"top{p}": metrics[(m, p)] for p in TOP_PERCENTS},
             **({c: metrics[(m, c)] for c in COUNT_COLUMNS} if counts else {})} for m in METRICS]


PC_THRESHOLDS = np.linspace(0.5, 1.0, 21)   # the original evaluator's score steps


def precision_coverage(views: list[dict], thresholds=None) -> pd.DataFrame:
    """Precision (simulation success) against coverage over score thresholds, as the
    original evaluator computes it (mrudorfer/grasp-evaluator, ``precision_coverage_curve``).

    `views`: one dict per evaluated (view, shape) with `scores` (P,), `sim_success` (P,)
    bool and `matches` (P, G) bool against the shape's G positive ground-truth grasps.
    For each threshold t (default: 0.5 to 1.0 in steps of 0.025, the original's 21), the
    grasps scoring at least t are kept, and:

    * ``coverage``: the mean over (view, shape) of the share of its positive ground
      truth matched by a kept grasp (0 where none is kept; a shape without positives
      is left out);
    * ``precision``: the mean over the (view, shape) pairs that keep a grasp of their
      kept grasps' success rate (the original's average);
    * ``on_curve`` / ``precision_max``: the curve the original draws.  Going down from the
      highest threshold, a point joins the curve only where coverage grows; its precision
      is then the running maximum of precision at that coverage or above (as for
      interpolated precision-recall curves), so it never rises with coverage;
    * ``precision_pooled``: every kept grasp counted alike (objects with many kept grasps
      weigh more): a labelled extra, not the original's;
    * ``n``: kept grasps; ``views_kept``: (view, shape) pairs that keep one.
    """
    thresholds = np.sort(PC_THRESHOLDS if thresholds is None else np.asarray(thresholds, float))
    rows = []
    for t in thresholds:
        kept = [v["scores"] >= t for v in views]
        n = np.array([int(k.sum()) for k in kept])
        hits = np.array([int(v["sim_success"][k].sum()) for v, k in zip(views, kept)])
        cov = [v["matches"][k].any(axis=0).mean() if k.any() else 0.0
               for v, k in zip(views, kept) if v["matches"].shape[1]]
        rates = hits[n > 0] / n[n > 0]
        rows.append({"threshold": float(t), "n": int(n.sum()), "views_kept": int((n > 0).sum()),
                     "coverage": float(np.mean(cov)) if cov else np.nan,
                     "precision": float(rates.mean()) if len(rates) else np.nan,
                     "precision_pooled": hits.sum() / n.sum() if n.sum() else np.nan})
    df = pd.DataFrame(rows)
    # The original's curve: from the highest threshold down, keep points where coverage grows.
    on_curve = np.zeros(len(df), bool)
    last = -np.inf
    for i in range(len(df) - 1, -1, -1):
        c = df["coverage"].iloc[i]
        if df["views_kept"].iloc[i] and c > last:
            on_curve[i], last = True, c
    df["on_curve"] = on_curve
    # The running maximum over the curve's points of higher coverage (lower thresholds).
    precision_max = np.full(len(df), np.nan)
    running = -np.inf
    for i in np.flatnonzero(on_curve):          # ascending threshold: highest coverage first
        running = max(running, df["precision"].iloc[i])
        precision_max[i] = running
    df["precision_max"] = precision_max
    return df
