"""Each test view's best L2G score before the 0.5 cut: does the classifier reject every grasp on some views?

    python benchmarks/score_cut.py CHECKPOINT [CHECKPOINT ...] [--benchmark gpnet]

L2G keeps the grasps its classifier scores 0.5 or more, as the original does, and leaves
a view without any when none reaches it (docs/findings.md, "Views without a grasp").
For each L2G checkpoint this predicts the benchmark's test views with the cut lowered to
0 (the views sampled with the checkpoint's own training seed, its fingerprint's, as its
evaluation samples them; params.yaml's ``evaluate.views`` and ``evaluate.n_points``) and
prints one row per checkpoint: the views, the median and 10th percentile of each view's
best score, and the views with no score of 0.5 or more.  Needs the benchmark prepared
(``data/<benchmark>/benchmark``); ``release/gpnet/l2g_deco.pt`` (seed 0) ships with the
repository, other seeds' checkpoints come from ``dvc repro`` (``models/<benchmark>/``).
Predicts only, no simulation: about a minute per checkpoint.
"""
from __future__ import annotations

import argparse
import sys

import numpy as np
import pandas as pd
import torch

from l2g.config import load_params
from l2g.data.layout import GPNetData
from l2g.evaluate import view_inputs
from l2g.study import Study
from l2g.train import load_model

CUT = 0.5


def best_scores(model, inputs: list[tuple]) -> tuple[np.ndarray, np.ndarray]:
    """(best score, grasps scored >= CUT) of each view, every grasp kept (NaN: no grasp at all)."""
    model.config["score_threshold"] = 0.0          # keep every grasp; the cut is counted here
    best, kept = [], []
    with torch.no_grad():
        for _, _, points in inputs:
            scores = model.predict(points)["scores"]
            best.append(scores.max() if len(scores) else np.nan)
            kept.append(int((scores >= CUT).sum()))
    return np.array(best, float), np.array(kept)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoints", nargs="+", help="L2G checkpoints, e.g. release/gpnet/l2g_deco.pt")
    ap.add_argument("--benchmark", default="gpnet")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    evaluation = load_params("params.yaml", overrides={"benchmark": args.benchmark}).evaluate
    data = GPNetData(Study(args.benchmark).data_root)
    inputs, rows = {}, []
    for path in args.checkpoints:
        model, extra = load_model(path)
        if not hasattr(model, "score_grasps"):
            raise SystemExit(f"{path}: not an L2G checkpoint (only L2G scores with a 0.5 cut)")
        seed = int((extra.get("fingerprint") or {}).get("seed", 0))
        if seed not in inputs:
            inputs[seed] = view_inputs(data, data.test_shapes, evaluation.views, evaluation.n_points, seed)
        best, kept = best_scores(model, inputs[seed])
        rows.append({"checkpoint": path, "seed": seed, "views": len(best),
                     "best score median": np.nanmedian(best), "10th percentile": np.nanpercentile(best, 10),
                     f"views with no score >= {CUT}": int((kept == 0).sum())})
    print(f"{args.benchmark}: {len(data.test_shapes)} test objects x {evaluation.views} views, "
          f"{evaluation.n_points} points, every grasp scored")
    print(pd.DataFrame(rows).to_string(index=False, float_format="%.3f"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
