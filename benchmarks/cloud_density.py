"""Ablation: L2G-DeCo trained and evaluated on 1024-point clouds vs denser ones.

    python benchmarks/cloud_density.py [--arms 1024:100,2048:100] [--epochs 12]
                                       [--data data/procedural/benchmark] [--out /tmp/l2g_density]
    python benchmarks/cloud_density.py --visibility [--arms 1024:100,2048:100]

The original L2G feeds the whole back-projected view (up to 20k points) to the network
with a neighbourhood of 100 points; the default scale feeds 1024 points (a departure,
README).  Each arm ``points:neighbourhood`` trains L2G-DeCo from the pretrained DeCo
encoder (``models/procedural/deco_pretrained.pt``) for ``--epochs`` x ``train.views_per_epoch``
steps, the learning rate halved every quarter of the run, everything else as
params.yaml, and is evaluated on the **validation objects** (held-out training
objects, never the test or shift objects: this is a design choice, not a result),
their first ``evaluate.views`` views, at the arm's own point count, in simulation.

Prints one row per arm: minutes of training, the last epoch's validation BCE and
recall, grasps per view, simulation success and coverage at top 10 % and 100 %
(GPNet's headline protocol), and the view prediction time.  Checkpoints go to
``--out`` (an interrupted arm resumes there).

``--visibility`` trains nothing: it prints, for each arm's point count, the share of
the grasps visible in the whole view (a contact within 3.5 mm of a view point) that
stay visible on the subsampled cloud, over the training views.  L2G takes its targets
on the whole view; GPNet's contacts are cloud points, so its targets are the grasps
visible on the subsample it is fed.
"""
from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np
import torch

from l2g import metrics
from l2g.config import load_params
from l2g.data.layout import GPNetData
from l2g.data.views import sample_points, visible_grasps
from l2g.evaluate import score_records, simulated_predictions
from l2g.train import load_model, run_configuration, split_validation


def visibility_kept(data: GPNetData, shapes: list[str], n_points: int, seed: int) -> dict:
    """Grasps (and positive grasps) visible on the whole views of ``shapes``, and the
    share of them visible on ``n_points``-point subsamples (one seeded draw per view)."""
    full = kept = full_pos = kept_pos = 0
    sizes = []
    for i, shape in enumerate(shapes):
        g = data.grasps(shape)
        for v in range(data.num_views(shape)):
            cloud = data.cloud(shape, v)
            sizes.append(len(cloud))
            sub = sample_points(cloud, n_points, np.random.default_rng([seed, i, v]))
            a, b = visible_grasps(cloud, g["contacts"])[0], visible_grasps(sub, g["contacts"])[0]
            full, kept = full + len(a), kept + len(b)
            full_pos, kept_pos = full_pos + int(g["success"][a].sum()), kept_pos + int(g["success"][b].sum())
    return {"views": len(sizes), "median_points": float(np.median(sizes)), "visible": full,
            "kept": kept / max(full, 1), "positives": full_pos, "kept_positives": kept_pos / max(full_pos, 1)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arms", default="1024:100,2048:100", help="points:neighbourhood,...")
    ap.add_argument("--epochs", type=int, default=12)
    ap.add_argument("--data", default="data/procedural/benchmark")
    ap.add_argument("--encoder", default="models/procedural/deco_pretrained.pt")
    ap.add_argument("--out", default="/tmp/l2g_density")
    ap.add_argument("--run", default="l2g_deco")
    ap.add_argument("--visibility", action="store_true", help="only the visible-grasp shares; no training")
    args = ap.parse_args()
    base = load_params()
    data = GPNetData(args.data)
    trained_on, val_shapes = split_validation(data.train_shapes, base.train.val_objects, base.seed)
    if args.visibility:
        print(f"{'points':>6} {'views':>6} {'median view points':>19} {'visible grasps':>15} {'kept':>6} "
              f"{'visible positives':>18} {'kept':>6}")
        for arm in args.arms.split(","):
            n_points = int(arm.split(":")[0])
            r = visibility_kept(data, trained_on, n_points, base.seed)
            print(f"{n_points:6d} {r['views']:6d} {r['median_points']:19.0f} {r['visible']:15d} {r['kept']:6.1%} "
                  f"{r['positives']:18d} {r['kept_positives']:6.1%}")
        return
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for arm in args.arms.split(","):
        n_points, k = (int(v) for v in arm.split(":"))
        params = dataclasses.replace(
            base,
            train=dataclasses.replace(base.train, n_points=n_points, epochs=args.epochs,
                                      lr_halve_every=max(1, args.epochs // 4)),
            l2g=dataclasses.replace(base.l2g, neighbourhood=k, epochs_factor=1))
        checkpoint = out / f"{args.run}_{n_points}_{k}_{args.epochs}.pt"
        t0 = time.perf_counter()
        if not checkpoint.is_file():
            run_configuration(params, args.run, args.data, args.encoder, checkpoint)
        minutes = (time.perf_counter() - t0) / 60
        model, extra = load_model(checkpoint)
        torch.set_num_threads(params.train.threads)
        records, _ = simulated_predictions(model, False, data, val_shapes, base.evaluate.views, n_points,
                                           base.seed, base.evaluate.workers, desc=f"{arm} predicting")
        summary = metrics.summarize(score_records(records, data)[0])
        last = extra["history"][-1]
        rows.append({"arm": arm, "train_min": minutes, "val_bce": last.get("val_bce", np.nan),
                     "val_recall": last.get("val_cls_recall", np.nan),
                     "grasps": float(np.mean([len(r["centers"]) for r in records])),
                     "sim@10": summary.loc["simulation_success", "top10"],
                     "sim@100": summary.loc["simulation_success", "top100"],
                     "cov@10": summary.loc["coverage", "top10"],
                     "cov@100": summary.loc["coverage", "top100"],
                     "ms_per_view": 1000 * float(np.mean([r["seconds"] for r in records]))})
    print(f"\nL2G-DeCo, {args.epochs} epochs x {base.train.views_per_epoch} views per arm; "
          f"{len(val_shapes)} validation objects x {base.evaluate.views} views (train minutes ~0: a checkpoint reused)")
    print(f"{'arm':<10} {'train min':>9} {'val BCE':>8} {'val rec':>8} {'grasps':>7} {'sim@10':>7} "
          f"{'sim@100':>8} {'cov@10':>7} {'cov@100':>8} {'ms/view':>8}")
    for r in rows:
        print(f"{r['arm']:<10} {r['train_min']:9.1f} {r['val_bce']:8.3f} {r['val_recall']:8.3f} "
              f"{r['grasps']:7.1f} {r['sim@10']:7.1%} {r['sim@100']:8.1%} {r['cov@10']:7.1%} "
              f"{r['cov@100']:8.1%} {r['ms_per_view']:8.1f}")


if __name__ == "__main__":
    main()
