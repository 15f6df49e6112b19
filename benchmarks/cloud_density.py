"""Ablation: L2G-DeCo trained and evaluated on 1024-point clouds vs denser ones.

    python benchmarks/cloud_density.py [--arms 1024:100,2048:100] [--epochs 12]
                                       [--data data/benchmark] [--out /tmp/l2g_density]

The original L2G feeds the whole back-projected view (up to 20k points) to the network
with a neighbourhood of 100 points; the default scale feeds 1024 points (a departure,
README).  Each arm ``points:neighbourhood`` trains L2G-DeCo from the pretrained DeCo
encoder (``models/deco_pretrained.pt``) for ``--epochs`` x ``train.views_per_epoch``
steps, the learning rate halved every quarter of the run, everything else as
params.yaml, and is evaluated on the **validation objects** (held-out training
objects, never the test or shift objects: this is a design choice, not a result),
their first ``evaluate.views`` views, at the arm's own point count, in simulation.

Prints one row per arm: minutes of training, the last epoch's validation BCE and
recall, grasps per view, simulation success and coverage at top 10 % and 100 %
(GPNet's headline protocol), and the view prediction time.  Checkpoints go to
``--out`` (an interrupted arm resumes there).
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
from l2g.evaluate import predict_views, score_records, simulate_records
from l2g.train import load_model, run_configuration, split_validation


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arms", default="1024:100,2048:100", help="points:neighbourhood,...")
    ap.add_argument("--epochs", type=int, default=12)
    ap.add_argument("--data", default="data/benchmark")
    ap.add_argument("--encoder", default="models/deco_pretrained.pt")
    ap.add_argument("--out", default="/tmp/l2g_density")
    ap.add_argument("--run", default="l2g_deco")
    args = ap.parse_args()
    base = load_params()
    data = GPNetData(args.data)
    _, val_shapes = split_validation(data.train_shapes, base.train.val_objects, base.seed)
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
        records = predict_views(model, data, val_shapes, base.evaluate.views, n_points, base.seed,
                                desc=f"{arm} predicting")
        simulate_records(records, Path(args.data) / "objects", workers=base.evaluate.workers)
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
