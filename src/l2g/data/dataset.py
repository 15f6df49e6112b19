"""Training examples: one view of one shape as the batch of docs/CONTRACTS.md.

A :class:`ViewDataset` reads a GPNet-layout folder once (clouds of every view, the
annotations of every shape), keeps them in memory, and builds each example on demand
with a seeded generator: the view's cloud subsampled to ``n_points``, its visible
positive grasps (the visible contact first; both orientations (c1, c2) and (c2, c1)
when both contacts are visible, as the original L2G) for the sampler and regressor,
1000 visible grasps at 3 : 7 for the classifier, and all of the shape's grasps for GPNet.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from tqdm.auto import tqdm

from l2g.data.layout import GPNetData
from l2g.data.views import sample_points, visible_grasps


@dataclass
class _View:
    shape: str
    view: int
    cloud: np.ndarray          # (P, 3) world frame
    visible: np.ndarray        # (K,) indices into the shape's grasps (a grasp twice when both ends show)
    swap: np.ndarray           # (K,) True where contact 1 plays c1


def draw(rng: np.random.Generator, pool: np.ndarray, n: int) -> np.ndarray:
    """n items of `pool`: without replacement when there are enough, else all plus random
    repeats (the training examples of L2G and GPNet alike)."""
    pool = np.asarray(pool)
    if n <= 0 or len(pool) == 0:
        return pool[:0].astype(np.int64)
    if len(pool) >= n:
        return rng.choice(pool, n, replace=False)
    return np.concatenate([pool, rng.choice(pool, n - len(pool), replace=True)])


class ViewDataset:
    """The (shape, view) examples of some shapes of a GPNet-layout folder."""

    def __init__(self, data: GPNetData, shapes: list[str], n_points: int, cls_grasps: int = 1000,
                 cls_positive_ratio: float = 0.3, views: list[int] | None = None, progress: bool = True,
                 allow_empty: bool = False):
        if not shapes:
            raise ValueError("ViewDataset: no shapes given")
        self.n_points, self.cls_grasps, self.cls_positive_ratio = n_points, cls_grasps, cls_positive_ratio
        self.grasps = {s: data.grasps(s) for s in shapes}
        self.views: list[_View] = []
        for shape in tqdm(shapes, desc="loading views", disable=not progress, leave=False):
            g = self.grasps[shape]
            for v in (views if views is not None else range(data.num_views(shape))):
                cloud = data.cloud(shape, v)
                if len(cloud) < 16:
                    continue
                idx, swap, both, _ = visible_grasps(cloud, g["contacts"], details=True)
                # Both contacts visible: the grasp is an example in either orientation.
                idx, swap = np.concatenate([idx, idx[both]]), np.concatenate([swap, ~swap[both]])
                # The sampler needs targets: skip views with no visible positive grasp.
                if g["success"][idx].any():
                    self.views.append(_View(shape, v, cloud, idx, swap))
        if not self.views and not allow_empty:
            raise ValueError("ViewDataset: no view has a visible positive grasp")

    def __len__(self) -> int:
        return len(self.views)

    def example(self, i: int, rng: np.random.Generator) -> dict[str, torch.Tensor]:
        view = self.views[i]
        g = self.grasps[view.shape]
        contacts = g["contacts"][view.visible].copy()
        contacts[view.swap] = contacts[view.swap][:, ::-1]
        # Swapping c1 and c2 keeps the grasp; its pitch cosine is unchanged (canonical axis).
        success = g["success"][view.visible]
        cos = g["cos"][view.visible]
        pos = np.flatnonzero(success)
        neg = np.flatnonzero(~success)
        # Exactly cls_positive_ratio positives (repeating some when the view has too few), so
        # the classifier sees the thesis' 3 : 7 whatever the object's positive rate.
        n_pos = int(round(self.cls_grasps * self.cls_positive_ratio)) if len(neg) else self.cls_grasps
        n_pos = n_pos if len(pos) else 0
        cls = np.concatenate([draw(rng, pos, n_pos), draw(rng, neg, self.cls_grasps - n_pos)])
        f = lambda a: torch.as_tensor(np.ascontiguousarray(a), dtype=torch.float32)  # noqa: E731
        visible_pos = view.visible[pos]
        return {
            "points": f(sample_points(view.cloud, self.n_points, rng)),
            "pos_contacts": f(contacts[pos]), "pos_cos": f(cos[pos]),
            "pos_centers": f(g["centers"][visible_pos]), "pos_quats": f(g["quats"][visible_pos]),
            "cls_contacts": f(contacts[cls]), "cls_cos": f(cos[cls]), "cls_labels": f(success[cls]),
            "gt_centers": f(g["centers"]), "gt_quats": f(g["quats"]), "gt_widths": f(g["widths"]),
            "gt_labels": f(g["success"]),
        }
