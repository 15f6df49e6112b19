"""Evaluation protocol: predict on test views, simulate the predictions, score them.

Both methods go through the same path: ``model.predict(cloud)`` returns a sorted grasp
list in the world frame (GPNet's NMS included), every predicted grasp is simulated
with the GPNet protocol, and :mod:`l2g.metrics` scores each view against the shape's
positive ground truth.  Timing is the wall time of ``predict`` (cloud in, grasp list
out, candidate generation and NMS included).

Headline protocol (GPNet's evaluation): plain rotation distance, views without a grasp
left out.  Beside it, for the test split, ``reports/<benchmark>/eval/<run>_seed<k>_test_protocols.csv`` holds
per-view rows of every evaluation protocol (column ``protocol``; empty views there score
0, with ``n_grasps`` to leave them out):

* ``headline`` / ``symmetric_rotation``: the two rotation distances;
* ``midpoint_vs_pose`` (L2G): rule-based success and coverage as the original L2G
  evaluation computed them, L2G's contact midpoints against the annotations' protocol
  poses (its ``test_l2g.py`` saves midpoints; GPNet's ``_c.npy`` centres are poses);
* ``with_gpnet_nms`` (L2G): L2G's grasps after GPNet's NMS, a subset of the simulated
  grasps (statuses reused, nothing resimulated);
* ``without_nms_top100`` (GPNet): GPNet's grasps before NMS, cut to the best
  ``NO_NMS_CAP`` per view and simulated (grasps already simulated are reused).

GPNet's network runs once per view: ``predict(nms=False)`` gives the grasps before NMS
(sorted by score), and its NMS (:func:`nms_records`, the thresholds in its checkpoint)
is applied to them after, the same grasps ``predict()`` returns; the NMS time is added
to the view's ``seconds``.

The shipped models as a user runs them (benchmarks/predict_models.py, which picks
``l2g predict``'s default): :func:`predict_like_predict` predicts through
:func:`l2g.inference.predict_cloud` itself, and :func:`predict_summary` and
:func:`rank_models` score and rank the simulated records.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from tqdm.auto import tqdm

from l2g import atomic, digest, metrics
from l2g.data.layout import GPNetData
from l2g.data.views import sample_points


NO_NMS_CAP = 100          # GPNet without NMS: best grasps per view that are simulated
HEADLINE_SYMMETRIC = False  # GPNet's plain rotation distance


def view_inputs(data: GPNetData, shapes: list[str], views: int, n_points: int, seed: int) -> list[tuple]:
    """(shape, view, sampled cloud) of views 0..views-1 of each shape, all loaded up front:
    open3d's worker threads (outlier removal) keep spinning for a while after each call
    and would steal the cores from the timed network calls."""
    return [(shape, v, sample_points(data.cloud(shape, v), n_points, np.random.default_rng([seed, v])))
            for shape in shapes for v in range(min(views, data.num_views(shape)))]


def predict_views(model, data: GPNetData, shapes: list[str], views: int, n_points: int, seed: int,
                  progress: bool = True, desc: str = "predicting", **predict_kwargs) -> list[dict]:
    """Predictions for views 0..views-1 of each shape: one record per view."""
    records = []
    model.eval()
    for shape, v, points in tqdm(view_inputs(data, shapes, views, n_points, seed), desc=desc,
                                 disable=not progress):
        t0 = time.perf_counter()
        with torch.no_grad():
            grasps = model.predict(points, **predict_kwargs)
        seconds = time.perf_counter() - t0
        # The protocol's filters, whatever thresholds a checkpoint carries (not timed:
        # both models already apply them inside predict).
        grasps = metrics.filter_predictions(grasps)
        records.append({"shape": shape, "view": v, "seconds": seconds, **grasps})
    return records


def simulate_records(records: list[dict], object_dir: str | Path, workers: int = 1,
                     progress: bool = True, simulation=None) -> None:
    """Simulate every predicted grasp of every record (adds `status` and `sim_success`):
    contact-midpoint centres, simulated at GPNet's protocol pose (+15 mm along gripper
    z) on each object's convex decomposition (its URDF's collision parts).
    ``simulation``: where (``params.simulation``, :mod:`l2g.sim.backend`; None: local)."""
    from l2g.objects.decompose import simulation_parts
    from l2g.objects.loader import load_object, load_object_folder, object_mass
    from l2g.sim import simulate_shapes

    files = load_object_folder(object_dir)
    shapes_needed = sorted({r["shape"] for r in records if len(r["centers"])})
    meshes = {s: load_object(files[s]) for s in shapes_needed}
    masses = {s: object_mass(files[s]) for s in shapes_needed}
    parts = {s: simulation_parts(files[s]) for s in shapes_needed}
    counts = [len(r["centers"]) for r in records]
    if sum(counts):
        shapes = np.concatenate([[r["shape"]] * n for r, n in zip(records, counts)])
        centers = np.concatenate([r["centers"] for r in records])
        quats = np.concatenate([r["quaternions"] for r in records])
        widths = np.concatenate([r["widths"] for r in records])
        status = simulate_shapes(meshes, shapes, centers, quats, widths, masses=masses,
                                 workers=workers, progress=progress, parts=parts,
                                 backend=simulation.backend if simulation else "local",
                                 ray_address=simulation.ray_address if simulation else None)
    else:
        status = np.zeros(0, np.int8)
    for r, chunk in zip(records, np.split(status, np.cumsum(counts)[:-1])):
        r["status"] = chunk
        r["sim_success"] = chunk == 0


def _positives(data: GPNetData, shape: str, cache: dict):
    if shape not in cache:
        g = data.grasps(shape)
        cache[shape] = (g["centers"][g["success"]], g["quats"][g["success"]])
    return cache[shape]


def score_records(records: list[dict], data: GPNetData, symmetric: bool = HEADLINE_SYMMETRIC,
                  pred_offset: float | None = None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(per-view metric rows, precision-coverage table) of simulated records, headline
    protocol: views without a grasp are NaN (left out of the averages).  ``data``: anything
    with GPNetData's ``grasps(shape)``; ``pred_offset``: see :func:`l2g.metrics.match_matrix`."""
    rows, pc_views, positives = [], [], {}
    for r in records:
        gt_c, gt_q = _positives(data, r["shape"], positives)
        matches = metrics.match_matrix(r["centers"], r["quaternions"], gt_c, gt_q, symmetric=symmetric,
                                       pred_offset=pred_offset)
        m = metrics.view_metrics(r["centers"], r["quaternions"], r["sim_success"], gt_c, gt_q,
                                 empty_as_zero=False, matches=matches)
        rows += metrics.view_rows(r["shape"], r["view"], m)
        pc_views.append({"scores": r["scores"], "sim_success": r["sim_success"], "matches": matches,
                         "shape": r["shape"]})
    return pd.DataFrame(rows), metrics.precision_coverage(pc_views)


def protocol_rows(records: list[dict], data: GPNetData, protocol: str, symmetric: bool = HEADLINE_SYMMETRIC,
                  pred_offset: float | None = None) -> list[dict]:
    """Per-view rows (top k % and first k grasps) of one evaluation protocol; empty views
    score 0.  ``pred_offset``: see :func:`l2g.metrics.match_matrix`."""
    rows, positives = [], {}
    for r in records:
        gt_c, gt_q = _positives(data, r["shape"], positives)
        matches = metrics.match_matrix(r["centers"], r["quaternions"], gt_c, gt_q, symmetric=symmetric,
                                       pred_offset=pred_offset)
        m = metrics.view_metrics(r["centers"], r["quaternions"], r["sim_success"], gt_c, gt_q, matches=matches)
        rows += metrics.view_rows(r["shape"], r["view"], m, counts=True, protocol=protocol,
                                  n_grasps=len(r["centers"]))
    return rows


def _subset(record: dict, idx: np.ndarray) -> dict:
    n = len(record["centers"])
    return {k: (v[idx] if isinstance(v, np.ndarray) and v.ndim and len(v) == n else v) for k, v in record.items()}


def nms_records(records: list[dict], timed: bool = False, **thresholds) -> list[dict]:
    """Records (sorted by score) after GPNet's NMS (:func:`l2g.models.gpnet.grasp_nms`;
    ``thresholds``: its ``dist`` / ``angle``, GPNet's by default), in score order; every
    per-grasp field (statuses too) is cut alike.  ``timed`` adds the NMS time to each
    record's ``seconds``."""
    from l2g.models.gpnet import grasp_nms
    out = []
    for r in records:
        t0 = time.perf_counter()
        kept = grasp_nms(r["centers"], r["quaternions"], r["scores"], **thresholds)
        sub = _subset(r, np.sort(kept))      # the records are sorted by score: keep that order
        if timed:
            sub["seconds"] = r["seconds"] + time.perf_counter() - t0
        out.append(sub)
    return out


def with_nms(records: list[dict]) -> list[dict]:
    """L2G's simulated records after GPNet's NMS (GPNet's thresholds); statuses are reused."""
    return nms_records(records)


def predict_gpnet_views(model, data: GPNetData, shapes: list[str], views: int, n_points: int, seed: int,
                        progress: bool = True) -> tuple[list[dict], list[dict]]:
    """(records after NMS, records before NMS) of a GPNet model, one network pass per view:
    the NMS records are the grasps ``model.predict()`` returns, timed with their NMS."""
    before = predict_views(model, data, shapes, views, n_points, seed, progress, nms=False)
    cfg = model.config
    return nms_records(before, timed=True, dist=cfg["nms_dist"], angle=cfg["nms_angle"]), before


def _grasp_key(record: dict, center, quat) -> tuple:
    return (record["shape"], record["view"], np.asarray(center, np.float64).tobytes(),
            np.asarray(quat, np.float64).tobytes())


def without_nms(before: list[dict], simulated: list[dict], object_dir, workers: int = 1,
                progress: bool = True, cap: int = NO_NMS_CAP, simulation=None) -> list[dict]:
    """GPNet's grasps before NMS (`before`, sorted by score), the best `cap` per view,
    simulated; grasps already simulated in `simulated` (the NMS run on the same views)
    keep their status."""
    known = {_grasp_key(r, c, q): st for r in simulated
             for c, q, st in zip(r["centers"], r["quaternions"], r["status"])}
    records = [_subset(r, np.arange(min(cap, len(r["centers"])))) for r in before]
    new = []
    for r in records:
        status = np.array([known.get(_grasp_key(r, c, q), -1) for c, q in zip(r["centers"], r["quaternions"])],
                          dtype=np.int16)
        r["status"] = status
        todo = np.flatnonzero(status < 0)
        new.append(_subset(r, todo))
        r["_todo"] = todo
    simulate_records(new, object_dir, workers=workers, progress=progress, simulation=simulation)
    for r, n in zip(records, new):
        r["status"][r.pop("_todo")] = n["status"]
        r["sim_success"] = r["status"] == 0
    return records


def per_object_timing(records: list[dict]) -> dict:
    """Per-object inference time: mean over an object's views, then min / max / mean over objects."""
    per_object = pd.DataFrame(records)[["shape", "seconds"]].groupby("shape")["seconds"].mean()
    return {"min_s": float(per_object.min()), "max_s": float(per_object.max()),
            "mean_s": float(per_object.mean())}


def records_arrays(records: list[dict]) -> dict:
    """An evaluation's records as one set of arrays (concatenated, with shape / view
    columns; ``seconds`` per record): what its .npz holds and its digest is made of."""
    keys = ["centers", "quaternions", "widths", "contacts", "scores", "status"]
    counts = [len(r["centers"]) for r in records]
    out = {k: np.concatenate([np.asarray(r[k]).reshape((n,) + np.shape(r[k])[1:]) for r, n in zip(records, counts)])
           for k in keys}
    out["shapes"] = np.concatenate([[r["shape"]] * n for r, n in zip(records, counts)]).astype(str)
    out["views"] = np.concatenate([[r["view"]] * n for r, n in zip(records, counts)]).astype(np.int32)
    out["seconds"] = np.array([r["seconds"] for r in records])
    return out


def save_records(records: list[dict], path: str | Path) -> None:
    """All predictions of an evaluation in one .npz (:func:`records_arrays`)."""
    out = records_arrays(records)
    with atomic.atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, **out)


def simulated_predictions(model, gpnet: bool, data: GPNetData, shapes: list[str], views: int, n_points: int,
                          seed: int, workers: int = 1, progress: bool = True, desc: str = "predicting",
                          simulation=None) -> tuple[list[dict], list[dict] | None]:
    """The evaluation's core: a model's grasps on views 0..views-1 of ``shapes``, simulated.

    Returns (records, GPNet's records before NMS or None): GPNet's records are after its
    NMS (:func:`predict_gpnet_views`), as Table 5.1 scores them."""
    if gpnet:
        records, before_nms = predict_gpnet_views(model, data, shapes, views, n_points, seed, progress)
    else:
        records, before_nms = predict_views(model, data, shapes, views, n_points, seed, progress, desc), None
    simulate_records(records, data.root / "objects", workers=workers, progress=progress, simulation=simulation)
    return records, before_nms


def evaluate_run(params, run: str, split: str, study, progress: bool = True):
    """Evaluate one trained configuration, its model of seed ``params.seed``, on a split
    ("test" or "shift") of the benchmark ``study`` (:class:`l2g.study.Study`); writes the
    precision and protocol CSVs and the digest of its grasps (test split, :mod:`l2g.digest`:
    what the report reads where a clone has no .npz), the predictions' .npz and, last, the
    per-view CSV (``study.evaluation_csv``, ``study.predictions``): a committed file that says
    the evaluation finished, where the .npz stays in DVC's cache.  Returns (summary, per-view
    rows, precision-coverage)."""
    from l2g.train import load_model

    torch.set_num_threads(params.train.threads)
    data_root = study.data_root
    data = GPNetData(data_root)
    shapes = {"test": data.test_shapes, "shift": data.shift_shapes}.get(split)
    if shapes is None:
        raise ValueError(f"unknown split {split!r} (test or shift)")
    model, _ = load_model(study.model(run, params.seed))
    e = params.evaluate
    object_dir = Path(data_root) / "objects"
    gpnet = params.train.configurations[run]["method"] == "gpnet"
    records, before_nms = simulated_predictions(model, gpnet, data, shapes, e.views, e.n_points, params.seed,
                                                e.workers, progress, simulation=params.simulation)
    per_view, precision = score_records(records, data)
    csv = lambda kind=None: study.evaluation_csv(run, params.seed, split, kind)  # noqa: E731
    if split == "test":
        atomic.write_csv(precision, csv("precision"), float_format="%.5g")
        rows = protocol_rows(records, data, "headline") + protocol_rows(records, data, "symmetric_rotation", True)
        if gpnet:
            rows += protocol_rows(without_nms(before_nms, records, object_dir, e.workers, progress,
                                              simulation=params.simulation),
                                  data, f"without_nms_top{NO_NMS_CAP}")
        else:
            rows += protocol_rows(with_nms(records), data, "with_gpnet_nms")
            rows += protocol_rows(records, data, "midpoint_vs_pose", pred_offset=0.0)
        atomic.write_csv(pd.DataFrame(rows), csv("protocols"), float_format="%.5g")
        digest.write_digest(records_arrays(records), data, e.figure_objects, study, run, params.seed)
    save_records(records, study.predictions(run, params.seed, split))
    atomic.write_csv(per_view, csv(), float_format="%.5g")     # last: where the per-view CSV is, the evaluation finished
    return metrics.summarize(per_view), per_view, precision


def summary_line(run: str, split: str, per_view: pd.DataFrame, precision: pd.DataFrame) -> str:
    """An evaluation's `summary:` line (l2g.pipeline repeats it with the stage time): views,
    grasps per view, empty views, headline figures."""
    sim = per_view[per_view["metric"] == "simulation_success"]
    views, empty = len(sim), int(sim["top100"].isna().sum())
    s = metrics.summarize(per_view)
    grasps = precision["n"].iloc[0] / views if views else 0.0
    pct = lambda v: "n/a" if np.isnan(v) else f"{v:.1%}"  # noqa: E731
    return (f"summary: {run} ({split}): {views} views, {grasps:.1f} grasps per view, {empty} views without a grasp; "
            f"simulation success top 10 % {pct(s.loc['simulation_success', 'top10'])}, coverage top 100 % "
            f"{pct(s.loc['coverage', 'top100'])}")


def timing_line(timing: pd.DataFrame) -> str:
    """The timing stage's `summary:` line: mean time per object of each method and the ratio."""
    t = timing.set_index("method")["mean_s"]
    ratio = f", GPNet / L2G = {t['GPNet'] / t['L2G']:.0f}x" if {"GPNet", "L2G"} <= set(t.index) else ""
    return "summary: timing: " + ", ".join(f"{m} {v:.3f} s" for m, v in t.items()) + f" per object{ratio}"


def time_runs(params, runs: list[str], study, progress: bool = True, rounds: int = 2
              ) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Table 5.3 (ours): per-object inference time of each run, same process, same
    machine: its release in the benchmark ``study`` (``release/<benchmark>/<run>.pt``, its
    first seed's model, git-tracked: a clone times it with no ``models/``), on the test
    views drawn with ``params.seed``.

    The test views are timed interleaved: on each view every run predicts in turn, in the
    reverse order on alternate rounds (A B, then B A), so that a change in the shared
    machine's load during the stage falls on every run alike and no run always goes
    first.  A view's time is its mean over the ``rounds``, an object's the mean over its
    views.  Returns (one summary row per run, per-object rows: method, run, shape, seconds).
    """
    from l2g.config import METHOD_NAMES
    from l2g.machine import machine_description
    from l2g.train import load_model

    if rounds < 1:
        raise ValueError(f"rounds must be at least 1, got {rounds}")
    torch.set_num_threads(params.train.threads)
    data_root = study.data_root
    data = GPNetData(data_root)
    e = params.evaluate
    inputs = view_inputs(data, data.test_shapes, e.views, e.n_points, params.seed)
    if not inputs:
        raise ValueError(f"no test view to time under {data_root} ({len(data.test_shapes)} test "
                         "objects, none with a view): run the prepare stage first")
    models = {run: load_model(study.release(run))[0].eval() for run in runs}
    seconds = {run: np.zeros(len(inputs)) for run in runs}
    counts = {run: [] for run in runs}
    with torch.no_grad():
        for model in models.values():       # one warm-up call: lazy initialisation is not timed
            model.predict(inputs[0][2])
        for k in range(rounds):
            order = runs if k % 2 == 0 else runs[::-1]
            bar = tqdm(inputs, desc=f"timing, round {k + 1}/{rounds}", disable=not progress)
            for i, (_, _, points) in enumerate(bar):
                for run in order:
                    t0 = time.perf_counter()
                    grasps = models[run].predict(points)
                    seconds[run][i] += (time.perf_counter() - t0) / rounds
                    if k == 0:
                        counts[run].append((len(metrics.filter_predictions(grasps)["centers"]),
                                            grasps.get("n_proposals", np.nan)))
    rows, per_object = [], []
    for run in runs:
        method = METHOD_NAMES[params.train.configurations[run]["method"]]
        records = [{"shape": shape, "seconds": t} for (shape, _, _), t in zip(inputs, seconds[run])]
        grasps, proposals = np.array(counts[run], float).T
        rows.append({"method": method, "run": run, **per_object_timing(records),
                     "grasps_mean": float(grasps.mean()), "proposals_mean": float(proposals.mean()),
                     "rounds": rounds, "machine": machine_description()})
        mean = pd.DataFrame(records).groupby("shape", sort=True)["seconds"].mean()
        per_object += [{"method": method, "run": run, "shape": k, "seconds": v} for k, v in mean.items()]
    return pd.DataFrame(rows), pd.DataFrame(per_object)


# --------------------------------------------------------------------------- the models as `l2g predict` runs them
def predict_like_predict(model, extra: dict | None, data: GPNetData, shapes: list[str], views: int,
                         progress: bool = True, desc: str = "predicting") -> list[dict]:
    """What `l2g predict` returns on views 0..views-1 of each shape: one record per view.

    Each view's cleaned cloud (``data.cloud``: the table dropped, as ``--remove-table`` and a
    user's segmentation would) goes through :func:`l2g.inference.predict_cloud` with the
    checkpoint's ``extra``: its point count, its sampling seed and its recentring, so the
    grasps are exactly a user's.  ``recentred`` says whether the view was recentred."""
    from l2g.inference import predict_cloud

    records = []
    inputs = [(shape, v) for shape in shapes for v in range(min(views, data.num_views(shape)))]
    for shape, v in tqdm(inputs, desc=desc, disable=not progress):
        points, lines = data.cloud(shape, v), []
        t0 = time.perf_counter()
        grasps = predict_cloud(points, model=model, extra=extra, warn=lines.append)
        records.append({"shape": shape, "view": v, "seconds": time.perf_counter() - t0,
                        "recentred": bool(lines), **grasps})
    return records


def predict_summary(records: list[dict], data) -> dict:
    """One model's row of the `l2g predict` benchmark (benchmarks/predict_models.py) from its
    simulated records: ``sim10`` / ``sim100``, simulation success at top 10 / 100 % by the
    headline protocol (a view without a grasp left out; mean over objects of the mean over
    views); ``user10`` / ``user100``, the same with such a view counted as a failure (what a
    user gets, and what :func:`rank_models` ranks by); ``grasps``, grasps per view;
    ``empty_views``, the share of views without a grasp; ``empty_objects``, the objects
    without a grasp on any view.  ``data``: anything with GPNetData's ``grasps(shape)``."""
    per_view, _ = score_records(records, data)
    user = pd.DataFrame(protocol_rows(records, data, "user"))
    headline, users = metrics.summarize(per_view), metrics.summarize(user)
    counts = pd.DataFrame({"shape": [r["shape"] for r in records], "n": [len(r["centers"]) for r in records]})
    return {"objects": counts["shape"].nunique(), "views": len(records),
            "grasps": float(counts["n"].mean()), "empty_views": float((counts["n"] == 0).mean()),
            "empty_objects": int((counts.groupby("shape")["n"].sum() == 0).sum()),
            "recentred": sum(bool(r.get("recentred")) for r in records),
            **{f"{name}{p}": float(table.loc["simulation_success", f"top{p}"])
               for name, table in (("sim", headline), ("user", users)) for p in (10, 100)}}


def rank_models(rows: dict[str, dict]) -> list[str]:
    """The models (keys of ``rows``, :func:`predict_summary` rows), the one that grasps best for
    a user first: by simulation success at top 10 % with views without a grasp counted as
    failures (``user10``), ties broken by ``user100``."""
    return sorted(rows, key=lambda name: (-rows[name]["user10"], -rows[name]["user100"]))
