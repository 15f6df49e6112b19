"""What L2G's regressor heads output on 24 training views of GPNet's objects
(docs/findings.md, "The regression and the width gap"): the largest pre-tanh value of the c2 and
pitch-cosine heads (saturation), the spread of the predicted pitch cosine against the
ground-truth positives', the centre loss and the encoder's feature size; for a fresh model
(seed 0, as run_configuration builds it) and for trained checkpoints.  First, the simulated
success of all annotated grasps of the training and test objects by pitch-cosine band.

    python scripts/regressor_outputs.py models/gpnet/l2g_deco_seed0.pt models/gpnet/l2g_deco_seed2.pt
"""
import sys

import numpy as np
import torch

from l2g.config import load_params
from l2g.data.dataset import ViewDataset
from l2g.data.layout import GPNetData
from l2g.study import Study
from l2g.train import build_model, load_model, split_validation

torch.set_num_threads(1)
params = load_params("params.yaml", scale="default", seed=0, overrides={"benchmark": "gpnet"})
t = params.train
study = Study("gpnet")
data = GPNetData(study.data_root)
train_shapes, _ = split_validation(data.train_shapes, t.val_objects, 0)
ds = ViewDataset(data, train_shapes[:12], n_points=t.n_points, cls_grasps=t.cls_grasps,
                 cls_positive_ratio=t.cls_positive_ratio, progress=False)
annotated = [data.grasps(shape) for shape in data.train_shapes + data.test_shapes]
all_cos = np.concatenate([g["cos"] for g in annotated])
all_success = np.concatenate([g["success"] for g in annotated])
for low, high in ((-1.0, -0.75), (-0.75, -0.25), (-0.25, 0.25), (0.25, 0.75), (0.75, 1.0)):
    band = (all_cos >= low) & ((all_cos < high) if high < 1 else (all_cos <= high))
    print(f"annotated grasps with pitch cosine in [{low:+.2f}, {high:+.2f}]: {band.sum()}, "
          f"simulated success {100 * all_success[band].mean():.1f} %")
views = [ds.example(i, np.random.default_rng([0, i])) for i in range(min(len(ds), 24))]
truth = np.concatenate([v["pos_cos"].numpy().ravel() for v in views])
print(f"ground-truth pitch cosine of the positives: 10th / 50th / 90th percentile "
      f"{' / '.join(f'{q:.2f}' for q in np.percentile(truth, [10, 50, 90]))}, sd {truth.std():.2f}")
torch.manual_seed(0)
models = {f"fresh ({params.l2g.init} init, seed 0)": build_model(t.configurations["l2g_deco"], params,
                                                                 study.encoder)}
for path in sys.argv[1:]:
    models[path] = load_model(path)[0]
for name, model in models.items():
    model.train()
    out = {"c2": [], "cos": [], "feat": []}
    hooks = [model.reg_c2.register_forward_hook(lambda m, i, o: out["c2"].append(o.detach())),
             model.reg_cos.register_forward_hook(lambda m, i, o: out["cos"].append(o.detach())),
             # the encoder returns (point features, global feature): the first is what the heads read
             model.encoder.register_forward_hook(lambda m, i, o: out["feat"].append(o[0].detach().abs().mean()))]
    with torch.no_grad():
        centre = np.mean([float(model.loss(v)["centre"]) for v in views])
    for h in hooks:
        h.remove()
    cos = torch.tanh(torch.cat([c.ravel() for c in out["cos"]])).numpy()
    print(f"{name}: largest |pre-tanh| c2 {max(c.abs().max() for c in out['c2']):.2f}, "
          f"cos {max(c.abs().max() for c in out['cos']):.2f}; predicted cosine "
          f"{' / '.join(f'{q:.2f}' for q in np.percentile(cos, [10, 50, 90]))}, sd {cos.std():.3f}; "
          f"centre loss {centre:.3f}; mean |point feature| {np.mean(out['feat']):.3f}")
