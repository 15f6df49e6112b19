"""Each test view's best L2G score before the 0.5 cut, for a few checkpoints on GPNet's objects
(docs/findings.md, "Views without a grasp").  Each checkpoint's
views are sampled with its own training seed (its fingerprint's), as its evaluation samples
them.

    python scripts/score_cut.py release/gpnet/l2g_deco.pt models/gpnet/l2g_deco_seed1.pt
"""
import sys

import numpy as np
import torch

from l2g.config import load_params
from l2g.data.layout import GPNetData
from l2g.evaluate import view_inputs
from l2g.study import Study
from l2g.train import load_model

torch.set_num_threads(1)
evaluation = load_params("params.yaml", overrides={"benchmark": "gpnet"}).evaluate
data = GPNetData(Study("gpnet").data_root)
inputs = {}
for path in sys.argv[1:]:
    model, extra = load_model(path)
    seed = int((extra.get("fingerprint") or {}).get("seed", 0))
    if seed not in inputs:
        inputs[seed] = view_inputs(data, data.test_shapes, evaluation.views, evaluation.n_points, seed)
    model.config["score_threshold"] = 0.0          # keep every grasp; the cut is counted below
    best, kept = [], []
    for _, _, points in inputs[seed]:
        scores = model.predict(points)["scores"]
        best.append(scores.max() if len(scores) else np.nan)
        kept.append(int((scores >= 0.5).sum()))
    best, kept = np.array(best), np.array(kept)
    print(f"{path} (views of seed {seed}): best score per view median {np.nanmedian(best):.3f}, 10th "
          f"percentile {np.nanpercentile(best, 10):.3f}; views with no score >= 0.5: {(kept == 0).sum()} of {len(kept)}")
