"""How many of GPNet's negative proposals a denser annotation calls positive.

    python benchmarks/proposal_labels.py --data data/gpnet/benchmark --dense DENSE_DATA [--views 5]

GPNet labels a proposal (a training contact, an anchor) positive when an annotated grasp on
that contact has its centre within ``gpnet.positive_radius`` of the anchor, and every other
pair of a training contact and an anchor negative (``l2g.models.gpnet.proposal_labels``).
A sparse annotation leaves antipodal grasps unannotated, so some of those negatives are
grasps the denser annotation has.  L2G's classifier trains only on annotated grasps, so it
gets no such labels.

``DENSE_DATA`` is a copy of ``--data`` whose training objects carry more annotated pairs on
top of the same ones (``benchmarks/annotation_density.py`` writes it under ``--out``/data).
For each training object that has more grasps there, and each of its first ``--views``
views (sampled to ``train.n_points`` points as training does), this labels the same
proposals (the anchors in the box of the cloud and the default annotation's contacts, no
random outside cells) with either annotation and prints, pooled over the views:
the default's negatives that the dense annotation labels positive (with a successful grasp
there, too), and the dense positives on the default's training contacts that the default
labels positive.  Reads only; seconds per object.
"""
from __future__ import annotations

import argparse
import sys

import numpy as np
import pandas as pd

from l2g import geometry
from l2g.config import load_params
from l2g.data.layout import GPNetData
from l2g.data.views import CONTACT_TOLERANCE, sample_points, visible_grasps
from l2g.models.gpnet import make_anchors, proposal_labels


def view_labels(pts: np.ndarray, grasps: dict, anchors: np.ndarray, radius: float) -> dict:
    """GPNet's proposal labels of one sampled view under one annotation."""
    a1, a2, _ = geometry.grasp_to_contacts(grasps["centers"], grasps["quats"], grasps["widths"])
    idx, _, _, point = visible_grasps(pts, np.stack([a1, a2], 1), CONTACT_TOLERANCE, details=True)
    return proposal_labels(point, grasps["centers"][idx], grasps["success"][idx], anchors, radius)


def compare_view(pts: np.ndarray, default: dict, dense: dict, gpnet) -> dict:
    """Counts of one view: the default annotation's labels against the dense one's."""
    a1, a2, _ = geometry.grasp_to_contacts(default["centers"], default["quats"], default["widths"])
    anchors = make_anchors(pts, gpnet.grid_size, gpnet.grid_pitch,
                           box_points=np.concatenate([pts, a1, a2])).numpy().astype(np.float64)
    sparse = view_labels(pts, default, anchors, gpnet.positive_radius)
    full = view_labels(pts, dense, anchors, gpnet.positive_radius)
    n_anchor = max(len(anchors), 1)
    full_on_contacts = full["positive"][np.isin(full["positive"] // n_anchor, sparse["contacts"])]
    full_ok = full["positive"][full["positive_ok"]]
    return {"negatives": len(sparse["negative"]),
            "negatives_dense_positive": int(np.isin(sparse["negative"], full["positive"]).sum()),
            "negatives_dense_successful": int(np.isin(sparse["negative"], full_ok).sum()),
            "positives": len(sparse["positive"]),
            "dense_positives_on_contacts": len(full_on_contacts),
            "dense_positives_labelled_positive": int(np.isin(full_on_contacts, sparse["positive"]).sum())}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="data/gpnet/benchmark")
    ap.add_argument("--dense", required=True, help="the same benchmark with denser training annotations")
    ap.add_argument("--views", type=int, default=5, help="views per object (the first ones)")
    ap.add_argument("--seed", type=int, default=0, help="for the point sampling")
    args = ap.parse_args(argv)
    params = load_params()
    data, dense = GPNetData(args.data), GPNetData(args.dense)
    if not data.train_shapes:
        raise SystemExit(f"{args.data} has no training object")
    rows = []
    for shape in data.train_shapes:
        default, full = data.grasps(shape), dense.grasps(shape)
        if len(full["success"]) <= len(default["success"]):
            continue                           # not densified (yet)
        if not np.array_equal(full["centers"][:len(default["centers"])], default["centers"]):
            raise SystemExit(f"{shape}: the dense annotation does not start with the default one")
        for v in range(min(args.views, data.num_views(shape))):
            cloud = data.cloud(shape, v)
            if len(cloud) < 16:
                continue
            pts = sample_points(cloud, params.train.n_points, np.random.default_rng([args.seed, v]))
            rows.append({"shape": shape, "view": v, **compare_view(pts, default, full, params.gpnet)})
    if not rows:
        raise SystemExit(f"no training object of {args.dense} has more grasps than in {args.data}")
    table = pd.DataFrame(rows)
    total = table.sum(numeric_only=True)
    print(f"{table['shape'].nunique()} training objects, {len(table)} views, "
          f"{total['negatives']:.0f} negative and {total['positives']:.0f} positive proposals "
          "under the default annotation")
    print(f"default negatives the dense annotation labels positive: "
          f"{total['negatives_dense_positive'] / total['negatives']:.1%} "
          f"(with a successful grasp: {total['negatives_dense_successful'] / total['negatives']:.1%})")
    print(f"dense positives on the default's training contacts labelled positive by the default: "
          f"{total['dense_positives_labelled_positive'] / total['dense_positives_on_contacts']:.1%}")
    per_object = table.groupby("shape").sum(numeric_only=True)
    share = per_object["negatives_dense_positive"] / per_object["negatives"]
    print(f"per object, share of negatives positive when dense: median {share.median():.1%}, "
          f"10th-90th percentile {share.quantile(0.1):.1%}-{share.quantile(0.9):.1%}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
