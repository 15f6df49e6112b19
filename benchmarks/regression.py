"""What L2G's regression learns: does the regressed width follow the object, is the pitch learned?

    python benchmarks/regression.py NAME=CHECKPOINT [NAME=CHECKPOINT ...] [--benchmark gpnet]
                                    [--views 24] [--seed 0]

docs/findings.md, "The regression and the width gap".  Two tables for the L2G checkpoints
given (``NAME`` labels the rows, e.g. ``3x=models/gpnet/variants/x3/l2g_deco_seed0.pt``):

* **pitch**: the annotated grasps of the training and test objects by pitch-cosine band
  and their simulated success (data only); the spread of the ground-truth pitch cosine
  of the positives of ``--views`` training views (the first of the objects the
  validation leaves for training, drawn as training draws them); and for each checkpoint
  the pitch cosine its regressor head predicts on the same views (train mode, as the
  loss sees it): 10th / 50th / 90th percentile and standard deviation.  A near-constant
  prediction against a spread-out truth: the pitch is not learned.
* **width**: the slope of the predicted width against the width of the nearest good
  annotated grasp (the rule-based match of :func:`l2g.diagnostics.object_errors`), per
  object (medians) and per grasp, on training (every 4th object the model trained on),
  validation and test views (views 0-1, ``evaluate.n_points`` points, ``--seed``).  A
  slope near 1 on training views and lower on test views says generalisation; lower on
  both, underfitting.

Needs the benchmark prepared (``data/<benchmark>/benchmark``) and trained checkpoints
(``release/gpnet/l2g_deco.pt`` ships; other budgets from the learning curve,
``models/<benchmark>/variants/x<m>/``).  Predicts only, no simulation: a few minutes per
checkpoint.
"""
from __future__ import annotations

import argparse
import sys

import numpy as np
import pandas as pd
import torch

from l2g.config import load_params
from l2g.data.dataset import ViewDataset
from l2g.data.layout import GPNetData
from l2g.diagnostics import object_errors
from l2g.evaluate import predict_views
from l2g.study import Study
from l2g.train import load_model, split_validation

BANDS = ((-1.0, -0.75), (-0.75, -0.25), (-0.25, 0.25), (0.25, 0.75), (0.75, 1.0))
#: a positive annotated grasp at least this wide (mm) is "wide" in the width table
WIDE_MM = 68


def pitch_bands(data: GPNetData) -> pd.DataFrame:
    """The annotated grasps of the training and test objects by pitch-cosine band: count, simulated success."""
    annotated = [data.grasps(shape) for shape in data.train_shapes + data.test_shapes]
    cos = np.concatenate([g["cos"] for g in annotated])
    success = np.concatenate([g["success"] for g in annotated])
    rows = []
    for low, high in BANDS:
        band = (cos >= low) & ((cos < high) if high < 1 else (cos <= high))
        rows.append({"pitch cosine": f"[{low:+.2f}, {high:+.2f}]", "grasps": int(band.sum()),
                     "simulated success %": 100 * success[band].mean()})
    return pd.DataFrame(rows)


def _spread(name: str, values: np.ndarray) -> dict:
    p10, p50, p90 = np.percentile(values, [10, 50, 90])
    return {"pitch cosine of": name, "p10": p10, "median": p50, "p90": p90, "sd": values.std()}


def predicted_cosines(model, views: list[dict]) -> np.ndarray:
    """The pitch cosine the regressor head outputs on `views` (train mode, through the loss)."""
    model.train()
    out = []
    hook = model.reg_cos.register_forward_hook(lambda m, i, o: out.append(o.detach()))
    try:
        with torch.no_grad():
            for v in views:
                model.loss(v)
    finally:
        hook.remove()
    return torch.tanh(torch.cat([c.ravel() for c in out])).numpy()


def width_rows(label: str, model, data: GPNetData, splits: dict, n_points: int, seed: int) -> list[dict]:
    """The width table's rows of one checkpoint: one per split."""
    rows = []
    for split, shapes in splits.items():
        frames = []
        for r in predict_views(model, data, shapes, 2, n_points, seed, progress=False):
            if len(r["centers"]) == 0:
                continue
            e = object_errors(r["centers"], r["quaternions"], r["widths"], data.grasps(r["shape"]))
            m = e["matched"]
            frames.append(pd.DataFrame({"shape": r["shape"], "w": e["width_mm"][m], "wpos": e["positive_width_mm"][m]}))
        g = pd.concat(frames)
        per = g.groupby("shape")[["w", "wpos"]].median()
        error = g.w - g.wpos
        rows.append({"model": label, "split": split, "objects": len(per), "grasps": len(g),
                     "slope per object": np.polyfit(per["wpos"], per["w"], 1)[0],
                     "slope per grasp": np.polyfit(g["wpos"], g["w"], 1)[0],
                     "median error mm": error.median(), f"median error, >= {WIDE_MM} mm": error[g.wpos >= WIDE_MM].median()})
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoints", nargs="+", metavar="NAME=CHECKPOINT", help="L2G checkpoints, each labelled")
    ap.add_argument("--benchmark", default="gpnet")
    ap.add_argument("--views", type=int, default=24, help="training views for the pitch table")
    ap.add_argument("--seed", type=int, default=0, help="the validation hold-out, the views drawn and sampled")
    args = ap.parse_args(argv)
    named = [a.partition("=")[::2] for a in args.checkpoints]
    if any(not name or not path for name, path in named):
        raise SystemExit("give each checkpoint as NAME=PATH, e.g. 3x=models/gpnet/variants/x3/l2g_deco_seed0.pt")
    torch.set_num_threads(1)
    params = load_params("params.yaml", scale="default", seed=args.seed, overrides={"benchmark": args.benchmark})
    t = params.train
    data = GPNetData(Study(args.benchmark).data_root)
    trained_on, held_out = split_validation(data.train_shapes, t.val_objects, args.seed)
    ds = ViewDataset(data, trained_on[:max(1, args.views // 2)], n_points=t.n_points, cls_grasps=t.cls_grasps,
                     cls_positive_ratio=t.cls_positive_ratio, progress=False)
    views = [ds.example(i, np.random.default_rng([args.seed, i])) for i in range(min(len(ds), args.views))]
    truth = np.concatenate([v["pos_cos"].numpy().ravel() for v in views])
    models = {name: load_model(path)[0] for name, path in named}
    spreads = [_spread(f"positives ({len(views)} training views)", truth)]
    spreads += [_spread(name, predicted_cosines(model, views)) for name, model in models.items()]
    splits = {"train": trained_on[::4], "validation": held_out, "test": data.test_shapes}
    widths = [row for name, model in models.items()
              for row in width_rows(name, model, data, splits, params.evaluate.n_points, args.seed)]
    print(f"{args.benchmark}: annotated grasps by pitch band\n{pitch_bands(data).to_string(index=False, float_format='%.1f')}")
    print(f"\npitch cosine, ground truth against predicted\n{pd.DataFrame(spreads).to_string(index=False, float_format='%.3f')}")
    print(f"\nregressed width against the matched good grasp's (views 0-1)\n"
          f"{pd.DataFrame(widths).to_string(index=False, float_format='%.2f')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
