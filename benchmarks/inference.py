"""Per-object inference time of L2G and GPNet, side by side in one process.

    python benchmarks/inference.py [--data data/procedural/benchmark] [--views 5] [--points 2048] [--threads 2]

Cloud in, grasp list out (GPNet: candidate generation and NMS included), over the test
views; min / max / mean per object, proposals per object (GPNet) and peak memory (max
RSS growth of the process during each model's run).  Uses models/procedural/<run>_seed0.pt when it
exists, else an untrained model of the same architecture (stated in the table).
"""
from __future__ import annotations

import argparse
import resource
import time
from pathlib import Path

import numpy as np
import torch

from l2g.config import load_params
from l2g.data.layout import GPNetData
from l2g.data.views import sample_points
from l2g.train import build_model, load_model


def rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="data/procedural/benchmark")
    ap.add_argument("--views", type=int, default=5)
    ap.add_argument("--points", type=int, default=2048)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--runs", default="l2g_deco,gpnet_pointnet2")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    params = load_params()
    data = GPNetData(args.data)
    clouds = [(s, sample_points(data.cloud(s, v), args.points, np.random.default_rng(v)))
              for s in data.test_shapes for v in range(min(args.views, data.num_views(s)))]
    rows = []
    for run in args.runs.split(","):
        path = Path("models") / "procedural" / f"{run}_seed0.pt"
        if path.is_file():
            model, _ = load_model(path)
            source = "trained"
        else:
            conf = dict(params.train.configurations[run], pretrained=False)
            model, source = build_model(conf, params), "untrained"
        model.eval()
        with torch.no_grad():
            model.predict(clouds[0][1])  # warm-up
            before = rss_mb()
            per_object, proposals, grasps = {}, [], []
            for shape, pts in clouds:
                t0 = time.perf_counter()
                out = model.predict(pts)
                per_object.setdefault(shape, []).append(time.perf_counter() - t0)
                proposals.append(out.get("n_proposals", 0))
                grasps.append(len(out["scores"]))
        t = np.array([np.mean(v) for v in per_object.values()])
        rows.append((run, source, t.min(), t.max(), t.mean(), np.mean(grasps), np.mean(proposals),
                     rss_mb() - before))
    print(f"{len(clouds)} views of {len(data.test_shapes)} test objects, {args.points} points, "
          f"{args.threads} threads")
    print(f"{'run':18s} {'weights':9s} {'min s':>8s} {'max s':>8s} {'mean s':>8s} {'grasps':>7s} "
          f"{'proposals':>10s} {'+RSS MB':>8s}")
    for r in rows:
        print(f"{r[0]:18s} {r[1]:9s} {r[2]:8.4f} {r[3]:8.4f} {r[4]:8.4f} {r[5]:7.1f} {r[6]:10.0f} {r[7]:8.1f}")
    if len(rows) == 2:
        print(f"ratio of means {rows[1][0]} / {rows[0][0]}: {rows[1][4] / rows[0][4]:.1f}x")


if __name__ == "__main__":
    main()
