"""Does L2G's regressed width follow the object?  Slope of the predicted width against the
width of the nearest good annotated grasp (the rule-based match of l2g.diagnostics), per
object (medians) and per grasp, on training, validation and test views.  A slope near 1
on training views and lower on test views says generalisation; lower on both, underfitting.

    python scripts/width_fit.py NAME=models/gpnet/l2g_deco_seed0.pt [NAME=...]

Run from a checkout with the gpnet benchmark prepared (data/gpnet/benchmark); every 4th
training object and every validation and test object, views 0-1, 1024 points, seed 0.
"""
import sys, numpy as np, pandas as pd, torch
from l2g.data.layout import GPNetData
from l2g.evaluate import predict_views
from l2g.diagnostics import object_errors
from l2g.train import load_model, split_validation
torch.set_num_threads(1)
data = GPNetData("data/gpnet/benchmark")
if len(sys.argv) < 2:
    sys.exit(__doc__)
out = []
for label, path in [(a.split("=")[0], a.split("=")[1]) for a in sys.argv[1:]]:
    model, _ = load_model(path)
    train_shapes, val_shapes = split_validation(data.train_shapes, 16, 0)
    sets = {"train": (train_shapes[::4], 2), "val": (val_shapes, 2), "test": (data.test_shapes, 2)}
    for split, (shapes, views) in sets.items():
        recs = predict_views(model, data, shapes, views, 1024, 0, progress=False)
        for r in recs:
            if len(r["centers"]) == 0: continue
            e = object_errors(r["centers"], r["quaternions"], r["widths"], data.grasps(r["shape"]))
            m = e["matched"]
            out.append(pd.DataFrame({"model": label, "split": split, "shape": r["shape"],
                                     "w": e["width_mm"][m], "wpos": e["positive_width_mm"][m]}))
d = pd.concat(out)
rows = []
for (model, split), g in d.groupby(["model", "split"]):
    per = g.groupby("shape")[["w", "wpos"]].median()
    slope = np.polyfit(per["wpos"], per["w"], 1)[0]
    slope_all = np.polyfit(g["wpos"], g["w"], 1)[0]
    rows.append({"model": model, "split": split, "objects": len(per), "grasps": len(g),
                 "slope_per_object": round(slope, 3), "slope_grasps": round(slope_all, 3),
                 "median_error_mm": round(float((g.w - g.wpos).median()), 2),
                 "median_error_wide_mm": round(float((g.w - g.wpos)[g.wpos >= 68].median()), 2)})
print(pd.DataFrame(rows).to_string(index=False))
