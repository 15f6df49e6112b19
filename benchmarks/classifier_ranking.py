"""Does L2G's classifier rank the grasps it is trained on better than the grasps it scores?

    python benchmarks/classifier_ranking.py [--run l2g_deco] [--objects test|validation|train]
                                            [--model PATH] [--data data/procedural/benchmark]

L2G's classifier learns from annotated grasps (exact contacts and pitch, 3 : 7 positive
to negative); at test time it scores the model's own regressed grasps.  This prints the
area under the ROC curve (the chance that a random success outscores a random failure;
0.5 = no ranking) of the trained classifier on both:

* annotated grasps: the views' visible annotated grasps at 3 : 7 (drawn as in
  training), labelled by their simulated annotation;
* own predictions: the model's grasps on the same views (predicted and simulated as
  the evaluation stage does; on the test objects they are ``data/procedural/eval/<run>_seed0_test.npz``'s).

``--objects``: the test objects (their test views 0-4, default), the validation objects
held out of training (unseen, never test), or as many training objects (views the model
trained on).  If the gap shows on training views too, it is not a failure to generalise
to new objects.  Each AUC is pooled over the objects, and the median over objects of
the AUC within one object (objects whose grasps all succeed or all fail are left out).
Then the own predictions by score threshold: how many, and how they end in simulation
(which failures the highest scores go to).
"""
from __future__ import annotations

import argparse

import numpy as np
import torch
from scipy.stats import mannwhitneyu

from l2g.config import load_params
from l2g.data.dataset import ViewDataset
from l2g.data.layout import GPNetData
from l2g.evaluate import simulated_predictions
from l2g.sim.protocol import Status
from l2g.train import load_model, split_validation


def auc(success: np.ndarray, scores: np.ndarray) -> float:
    """ROC AUC via the Mann-Whitney U statistic (ties count half); NaN without both classes."""
    success = np.asarray(success, bool)
    if success.all() or not success.any():
        return float("nan")
    u = mannwhitneyu(scores[success], scores[~success]).statistic
    return float(u / (success.sum() * (~success).sum()))


def per_object(success: np.ndarray, scores: np.ndarray, shapes: np.ndarray) -> np.ndarray:
    values = np.array([auc(success[shapes == s], scores[shapes == s]) for s in np.unique(shapes)])
    return values[~np.isnan(values)]


def annotated_scores(model, data: GPNetData, shapes: list[str], views: int, n_points: int, seed: int):
    """(labels, scores, shapes) of the classifier on the annotated grasps of views 0..views-1 of `shapes`."""
    dataset = ViewDataset(data, shapes, n_points=n_points, views=list(range(views)), progress=False)
    rng = np.random.default_rng(seed)
    labels, scores, names = [], [], []
    for i in range(len(dataset)):
        batch = dataset.example(i, rng)
        labels.append(batch["cls_labels"].numpy() > 0.5)
        scores.append(model.score_grasps(batch["points"], batch["cls_contacts"], batch["cls_cos"]))
        names += [dataset.views[i].shape] * len(labels[-1])
    return np.concatenate(labels), np.concatenate(scores), np.array(names)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", default="l2g_deco")
    ap.add_argument("--objects", default="test", choices=["test", "validation", "train"])
    ap.add_argument("--model", default=None,
                    help="a checkpoint of that run trained elsewhere (default: models/procedural/<run>_seed0.pt), "
                         "e.g. a learning-curve point's models/procedural/variants/x2/<run>_seed0.pt")
    ap.add_argument("--data", default="data/procedural/benchmark")
    args = ap.parse_args()
    params = load_params()
    if params.train.configurations.get(args.run, {}).get("method") != "l2g":
        raise SystemExit(f"{args.run} is not an L2G run of params.yaml")
    torch.set_num_threads(params.train.threads)
    data = GPNetData(args.data)
    e = params.evaluate
    trained_on, held_out = split_validation(data.train_shapes, params.train.val_objects, params.seed)
    shapes = {"test": data.test_shapes, "validation": held_out,
              "train": trained_on[:len(data.test_shapes)]}[args.objects]
    model, _ = load_model(args.model or f"models/procedural/{args.run}_seed0.pt")
    model.eval()
    rows = [("annotated grasps", *annotated_scores(model, data, shapes, e.views, e.n_points, params.seed))]
    records, _ = simulated_predictions(model, False, data, shapes, e.views, e.n_points, params.seed, e.workers)
    own_scores = np.concatenate([r["scores"] for r in records])
    rows.append(("own predictions", np.concatenate([r["sim_success"] for r in records]), own_scores,
                 np.concatenate([[r["shape"]] * len(r["scores"]) for r in records])))
    print(f"{args.model or args.run}, {len(shapes)} {args.objects} objects x {e.views} views")
    print(f"{'grasps scored':<18} {'grasps':>7} {'success':>8} {'AUC pooled':>11} {'AUC per object (median, IQR)':>30}")
    for name, success, scores, names in rows:
        within = per_object(success, scores, names)
        q1, med, q3 = np.percentile(within, [25, 50, 75])
        print(f"{name:<18} {len(scores):7d} {success.mean():8.1%} {auc(success, scores):11.3f} "
              f"{med:>14.3f} ({q1:.3f}-{q3:.3f}, {len(within)} objects)")
    print_outcomes(np.concatenate([r["status"] for r in records]), own_scores)


def print_outcomes(status: np.ndarray, scores: np.ndarray, thresholds=(0.5, 0.6, 0.7, 0.8, 0.9)) -> None:
    """Share of each simulated outcome among the predictions scoring at least each threshold."""
    outcomes = [s for s in Status if (status == s).any()]
    print("\nown predictions by score")
    print(f"{'score >=':<9} {'grasps':>7} " + " ".join(f"{s.name.lower():>14}" for s in outcomes))
    for t in thresholds:
        chosen = status[scores >= t]
        if len(chosen):
            print(f"{t:<9} {len(chosen):7d} " + " ".join(f"{(chosen == s).mean():14.1%}" for s in outcomes))


if __name__ == "__main__":
    main()
