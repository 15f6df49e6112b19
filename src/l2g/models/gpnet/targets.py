"""GPNet's training targets of one view (GPNet's ``getContactCenter`` / ``getProposals``).

The annotated grasps of the shape (at most ``max_gt_grasps``, half positive, half
negative when there are more, as GPNet's loader) with a contact within
``contact_threshold`` (3.5 mm) of a view point are visible
(:func:`l2g.data.views.visible_grasps`, the project's one visibility test, in place of
GPNet's own KD-tree); the point nearest to that contact is their contact.  Training
contacts are the points that are the contact of a visible grasp; their proposals are
labelled by :func:`l2g.models.gpnet.proposals.proposal_labels` against the anchors of
:func:`l2g.models.gpnet.proposals.training_anchors`.

Each step samples ``max_proposals_train`` proposals (GPNet: 4000 = 1000 with a
successful grasp, 1000 with a failed one, 2000 negatives; ``params.yaml`` may scale the
count, keeping the proportions): half positive (of which ``grasp_positive_fraction`` with
a successful grasp), half negative, with replacement when short (as GPNet's
``selectProposal``).  The draws come from the model's own generator; the training loop
saves its state with the resume state (:meth:`GPNet.get_rng_state`), so a resumed run is
the same run.  The offset and pitch are regressed on the positives with a successful
grasp: target = the nearest successful centre, and GPNet's multi-angle loss over the
pitch cosines of all successful grasps with that centre.  The grasp classifier is
trained on ground-truth grasps (``cls_*`` of the batch, 1000 at 3:7, as GPNet; drawn
from the visible annotated grasps when the batch has none).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from l2g import geometry
from l2g.data.dataset import draw
from l2g.data.views import visible_grasps
from l2g.models.gpnet.proposals import proposal_labels, training_anchors


@dataclass
class VisibleGrasps:
    """The annotated grasps of a view with a contact on the cloud (K of them)."""

    point: np.ndarray      # (K,) the cloud point nearest to the visible contact
    contact: np.ndarray    # (K, 3) the visible contact
    centre: np.ndarray     # (K, 3)
    cos: np.ndarray        # (K,) pitch cosine
    ok: np.ndarray         # (K,) success


def view_targets(pts: np.ndarray, batch: dict, cfg: dict, rng: np.random.Generator
                 ) -> dict[str, np.ndarray]:
    """Sampled proposals, regression targets and classifier grasps of one view (numpy).

    ``pts`` (N, 3) float64 cloud, ``batch`` its ``gt_*`` (and optional ``cls_*``) entries,
    ``cfg`` a GPNet config.  ``rng`` draws, in this order, the annotated grasps (when
    over ``max_gt_grasps``), the outside anchors, the proposals and the classifier grasps.
    Returns ``anchors``, ``prop_*`` (contact, anchor, label), ``reg_*`` (contact, anchor,
    offset), ``ang_row`` / ``ang_cos`` (each regressed row's acceptable pitch cosines) and
    ``cls_*`` (c1, centre, cos, label).
    """
    g_c, g_q, g_w, g_l = annotated_grasps(batch, cfg["max_gt_grasps"], rng)
    a1, a2, g_cos = geometry.grasp_to_contacts(g_c, g_q, g_w)
    box = np.concatenate([pts, a1, a2]) if len(g_c) else pts
    anchors = training_anchors(pts, box, cfg["grid_size"], cfg["grid_pitch"],
                               cfg["max_anchors"], cfg["outside_anchors"], rng)
    vis = visible_view_grasps(pts, a1, a2, g_c, g_cos, g_l, cfg["contact_threshold"])
    labels = proposal_labels(vis.point, vis.centre, vis.ok, anchors, cfg["positive_radius"],
                             cfg["proposal_label"])
    proposals, succ_keys = sample_proposals(labels, len(anchors),
                                            int(cfg["max_proposals_train"]),
                                            cfg["grasp_positive_fraction"], rng)
    return {"anchors": anchors, **proposals,
            **regression_targets(labels, vis, anchors, succ_keys, cfg["positive_radius"]),
            **classifier_grasps(batch, vis, int(cfg["cls_grasps"]),
                                cfg["cls_positive_fraction"], rng)}


# --------------------------------------------------------------------------- annotation
def annotated_grasps(batch: dict, max_grasps: int, rng: np.random.Generator
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The batch's annotated grasps (centres, quaternions, widths, success), float64.

    When there are more than ``max_grasps``, ``max_grasps // 2`` successful and as many
    failed ones are drawn (GPNet's 5000 + 5000).
    """
    g_c = _np(batch["gt_centers"]).reshape(-1, 3)
    g_q = _np(batch["gt_quats"]).reshape(-1, 4)
    g_w = _np(batch["gt_widths"]).reshape(-1)
    g_l = _np(batch["gt_labels"]).reshape(-1) > 0.5
    if not (len(g_c) == len(g_q) == len(g_w) == len(g_l)):
        raise ValueError("GPNet.loss: gt_centers, gt_quats, gt_widths, gt_labels differ "
                         "in length")
    if len(g_c) > max_grasps:
        half = int(max_grasps) // 2
        pos, neg = np.flatnonzero(g_l), np.flatnonzero(~g_l)
        sel = np.concatenate([draw(rng, pos, half), draw(rng, neg, half)])
        g_c, g_q, g_w, g_l = g_c[sel], g_q[sel], g_w[sel], g_l[sel]
    return g_c, g_q, g_w, g_l


def visible_view_grasps(pts: np.ndarray, a1: np.ndarray, a2: np.ndarray, centres: np.ndarray,
                        cos: np.ndarray, ok: np.ndarray, threshold: float) -> VisibleGrasps:
    """The grasps (contacts ``a1``, ``a2``) with a contact within ``threshold`` of the cloud
    (:func:`l2g.data.views.visible_grasps`; contact 0 when both are)."""
    idx, swap, _, point = visible_grasps(pts, np.stack([a1, a2], 1), threshold, details=True)
    return VisibleGrasps(point=point, contact=np.where(swap[:, None], a2[idx], a1[idx]),
                         centre=centres[idx], cos=cos[idx], ok=ok[idx])


# --------------------------------------------------------------------------- proposals
def sample_counts(m: int, n_succ_keys: int, n_fail_keys: int, n_neg_keys: int,
                  grasp_fraction: float) -> tuple[int, int, int]:
    """How many of ``m`` proposals to draw from the successful positives, the failed
    positives and the negatives: half positive, ``grasp_fraction`` of those successful;
    a kind that has no key gives its share to the other."""
    n_pos = m // 2 if n_neg_keys else m
    n_pos = n_pos if n_succ_keys + n_fail_keys else 0
    n_succ = int(round(n_pos * grasp_fraction)) if n_fail_keys else n_pos
    n_succ = n_succ if n_succ_keys else 0
    return n_succ, n_pos - n_succ, m - n_pos


def sample_proposals(labels: dict, n_anchor: int, m: int, grasp_fraction: float,
                     rng: np.random.Generator) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """``m`` proposals drawn from :func:`proposal_labels`' keys (:func:`sample_counts`).

    Returns ``prop_contact``, ``prop_anchor``, ``prop_label`` (successful positives
    first, then failed ones, then negatives) and the keys of the successful positives.
    """
    pos_keys, nkeys = labels["positive"], labels["negative"]
    succ, fail = np.flatnonzero(labels["positive_ok"]), np.flatnonzero(~labels["positive_ok"])
    n_succ, n_fail, n_neg = sample_counts(m, len(succ), len(fail), len(nkeys), grasp_fraction)
    take_s = draw(rng, succ, n_succ)
    take_f = draw(rng, fail, n_fail)
    take_n = draw(rng, np.arange(len(nkeys)), n_neg)
    sampled = np.concatenate([pos_keys[take_s], pos_keys[take_f], nkeys[take_n]])
    n = max(n_anchor, 1)
    label = np.concatenate([np.ones(len(take_s) + len(take_f)), np.zeros(len(take_n))])
    return ({"prop_contact": sampled // n, "prop_anchor": sampled % n, "prop_label": label},
            pos_keys[take_s])


# --------------------------------------------------------------------------- regression
def regression_targets(labels: dict, vis: VisibleGrasps, anchors: np.ndarray,
                       keys: np.ndarray, radius: float) -> dict[str, np.ndarray]:
    """Targets of the proposals ``keys`` (each with a successful grasp): ``reg_contact``,
    ``reg_anchor``, ``reg_offset`` = (nearest successful centre - anchor) / ``radius``,
    and the acceptable pitch cosines of each row (``ang_row``, ``ang_cos``)."""
    n = max(len(anchors), 1)
    best = _nearest_successful_pair(labels, vis.ok)
    rows = np.searchsorted(labels["keys"], keys)                   # unique-key index per row
    bp = best[rows]
    anchor = keys % n
    best_centre = vis.centre[labels["pair_grasp"][bp]] if len(bp) else np.zeros((0, 3))
    ang_row, ang_cos = _angle_sets(labels, vis, best, rows)
    return {"reg_contact": keys // n, "reg_anchor": anchor,
            "reg_offset": (best_centre - anchors[anchor]) / radius,
            "ang_row": ang_row, "ang_cos": ang_cos}


def _nearest_successful_pair(labels: dict, ok: np.ndarray) -> np.ndarray:
    """Per unique key of ``labels``: its (grasp, anchor) pair of the successful grasp
    nearest to the anchor (the first in pair order on a tie), -1 when it has none."""
    pg, pd, inv = labels["pair_grasp"], labels["pair_dist"], labels["pair_key"]
    ok_pairs = np.flatnonzero(ok[pg])
    order = ok_pairs[np.lexsort((pd[ok_pairs], inv[ok_pairs]))]
    first_of = np.unique(inv[order], return_index=True)
    best = np.full(len(labels["keys"]), -1)
    best[first_of[0]] = order[first_of[1]]
    return best


def _angle_sets(labels: dict, vis: VisibleGrasps, best: np.ndarray, rows: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """(row, cosine) of the successful grasps of each row's key whose centre is that
    key's chosen one (``best``), rows in order, each row's in pair order."""
    pg, inv = labels["pair_grasp"], labels["pair_key"]
    ok_pairs = np.flatnonzero(vis.ok[pg])
    same = np.linalg.norm(vis.centre[pg[ok_pairs]] - vis.centre[pg[best[inv[ok_pairs]]]],
                          axis=-1) < 1e-5 if len(ok_pairs) else np.zeros(0, bool)
    a_pairs = ok_pairs[same]
    a_key = inv[a_pairs]
    srt = np.argsort(a_key, kind="stable")
    return _gather_rows(a_key[srt], vis.cos[pg[a_pairs[srt]]], rows)


def _gather_rows(sorted_keys: np.ndarray, values: np.ndarray, rows: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """For each r, the ``values`` whose key is ``rows[r]``: (r repeated, those values)."""
    start = np.searchsorted(sorted_keys, rows, side="left")
    count = np.searchsorted(sorted_keys, rows, side="right") - start
    row = np.repeat(np.arange(len(rows)), count)
    within = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
    return row, values[np.repeat(start, count) + within]


# --------------------------------------------------------------------------- classifier
def classifier_grasps(batch: dict, vis: VisibleGrasps, k: int, positive_fraction: float,
                      rng: np.random.Generator) -> dict[str, np.ndarray]:
    """The grasp classifier's samples: the batch's ``cls_*`` grasps when it has them, else
    ``k`` visible grasps drawn, ``positive_fraction`` of them successful."""
    if "cls_contacts" in batch and "cls_labels" in batch and "cls_cos" in batch:
        cc = _np(batch["cls_contacts"]).reshape(-1, 2, 3)
        return {"cls_c1": cc[:, 0], "cls_centre": cc.mean(1),
                "cls_cos": _np(batch["cls_cos"]).reshape(-1),
                "cls_label": (_np(batch["cls_labels"]).reshape(-1) > 0.5).astype(float)}
    pos, neg = np.flatnonzero(vis.ok), np.flatnonzero(~vis.ok)
    n_p = int(round(k * positive_fraction)) if len(neg) else k
    n_p = n_p if len(pos) else 0
    sel = np.concatenate([draw(rng, pos, n_p), draw(rng, neg, k - n_p)])
    sel = sel if len(vis.ok) else np.zeros(0, int)
    return {"cls_c1": vis.contact[sel], "cls_centre": vis.centre[sel],
            "cls_cos": vis.cos[sel], "cls_label": vis.ok[sel].astype(float)}


def _np(x) -> np.ndarray:
    """A tensor or array-like as a float64 array."""
    if torch.is_tensor(x):
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=np.float64)
