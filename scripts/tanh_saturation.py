"""Pre-tanh outputs of L2G's regressor heads, the centre loss and the encoder's feature size on
24 training views of GPNet's objects (docs/findings.md, "Is it our regression?"):
a fresh model (seed 0, as run_configuration builds it) against trained checkpoints.

    python scripts/tanh_saturation.py models/gpnet/l2g_deco_seed0.pt models/gpnet/l2g_deco_seed2.pt
"""
import sys

import numpy as np
import torch

from l2g.config import load_params
from l2g.data.dataset import ViewDataset
from l2g.data.layout import GPNetData
from l2g.train import build_model, load_model, split_validation

torch.set_num_threads(1)
params = load_params("params.yaml", scale="default", seed=0, overrides={"benchmark": "gpnet"})
t = params.train
data = GPNetData("data/gpnet/benchmark")
train_shapes, _ = split_validation(data.train_shapes, t.val_objects, 0)
ds = ViewDataset(data, train_shapes[:12], n_points=t.n_points, cls_grasps=t.cls_grasps,
                 cls_positive_ratio=t.cls_positive_ratio, progress=False)
torch.manual_seed(0)
fresh = build_model(t.configurations["l2g_deco"], params, "models/gpnet/deco_pretrained.pt")
models = {"fresh (kaiming, seed 0)": fresh}
for path in sys.argv[1:]:
    models[path] = load_model(path)[0]
for name, model in models.items():
    model.train()
    pre = {}
    hooks = [model.reg_c2.register_forward_hook(lambda m, i, o: pre.__setitem__("c2", o.detach())),
             model.reg_cos.register_forward_hook(lambda m, i, o: pre.__setitem__("cos", o.detach()))]
    sat_c2, sat_cos, centre, feat = [], [], [], []
    enc = model.encoder.register_forward_hook(lambda m, i, o: feat.append(o[0].detach().abs().mean().item()))
    for i in range(min(len(ds), 24)):
        with torch.no_grad():
            out = model.loss(ds.example(i, np.random.default_rng([0, i])))
        sat_c2.append((pre["c2"].abs() > 2).float().mean().item())
        sat_cos.append((pre["cos"].abs() > 2).float().mean().item())
        centre.append(float(out["centre"]))
    for h in hooks + [enc]:
        h.remove()
    print(f"{name}: |pre-tanh| > 2: c2 {100*np.mean(sat_c2):.1f} %, cos {100*np.mean(sat_cos):.1f} %; "
          f"centre loss {np.mean(centre):.3f}; mean |point feature| {np.mean(feat):.3f}")
