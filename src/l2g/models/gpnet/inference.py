"""GPNet's test time: grasps of one cloud from a network, and greedy grasp NMS.

Proposal score > ``score_threshold``, regression, width < ``max_width`` and centre z > 0,
grasp score >= ``score_threshold``, sort, greedy NMS (:func:`grasp_nms`, a plain
function, also applied to other methods' grasps; ``nms=False`` skips it).  The grasp is
c1 = the contact, c2 = 2 centre - c1 and the pitch cosine, converted with
:func:`l2g.geometry.contacts_to_grasp`.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch

from l2g import geometry
from l2g.models.gpnet.network import Cloud, GPNetNetwork
from l2g.models.gpnet.proposals import make_anchors, make_proposals


def predict_grasps(net: GPNetNetwork, pts_np: np.ndarray, top_k: int | None = None,
                   progress: bool = False, nms: bool = True) -> dict[str, Any]:
    """Grasps of one (P, 3) float64 cloud, as :meth:`GPNet.predict` returns them.

    ``net`` runs as it is (the caller sets eval mode and no_grad); its ``config`` gives
    the grid, gate, thresholds, chunk size and NMS settings.
    """
    cfg = net.config
    if len(pts_np) == 0:
        return _empty_result(0)
    pts = torch.as_tensor(pts_np, dtype=torch.float32, device=net.device)
    anchors = make_anchors(pts, cfg["grid_size"], cfg["grid_pitch"], cfg["max_anchors"])
    cidx, aidx = make_proposals(pts, anchors, cfg["gate"])
    n_prop = int(cidx.shape[0])
    if n_prop == 0:
        return _empty_result(0)
    cloud = net.encode(pts)
    chunk = int(cfg["chunk_size"])
    bar = _progress(progress, 3 * ((n_prop + chunk - 1) // chunk))
    cidx, aidx = _score_proposals(net, cloud, cidx, aidx, anchors, chunk, bar)
    regressed = _regress_grasps(net, cloud, cidx, anchors[aidx], chunk, bar)
    if regressed is None:
        bar.close()
        return _empty_result(n_prop)
    cidx, c1, ctr, cos = regressed
    score = _score_grasps(net, cloud, cidx, c1, ctr, cos, chunk, bar)
    bar.close()
    if score is None:
        return _empty_result(n_prop)
    grasps = _decode(c1, ctr, cos, score, float(cfg["score_threshold"]), cfg["max_width"])
    return _select(grasps, n_prop, top_k, cfg["nms_dist"], cfg["nms_angle"], nms)


def _score_proposals(net, cloud: Cloud, cidx, aidx, anchors, chunk: int, bar):
    """Stage 1: the proposals whose score is above the threshold (contact, anchor index)."""
    thr = float(net.config["score_threshold"])
    keep = []
    for s in range(0, len(cidx), chunk):
        lg = net.proposal_logits(cloud, cidx[s:s + chunk], anchors[aidx[s:s + chunk]])
        keep.append(torch.nonzero(torch.sigmoid(lg) > thr)[:, 0] + s)
        bar.update()
    keep = torch.cat(keep)
    cloud.cache.clear()
    return cidx[keep], aidx[keep]


def _regress_grasps(net, cloud: Cloud, cidx, anchors, chunk: int, bar):
    """Stage 2: centre and pitch of each proposal (contact index, anchor ``anchors``), kept
    when the width is below ``max_width`` and the centre above z = 0: (contact index, c1,
    centre, cos), or None when no chunk ran."""
    cfg = net.config
    parts = []
    for s in range(0, len(cidx), chunk):
        ci, an = cidx[s:s + chunk], anchors[s:s + chunk]
        off, cos = net.regress(cloud, ci, an)
        ctr = an + off * cfg["positive_radius"]
        c1 = cloud.pts[ci]
        ok = (2 * (ctr - c1).norm(dim=-1) < cfg["max_width"]) & (ctr[:, 2] > 0)
        parts.append((ci[ok], c1[ok], ctr[ok], cos[ok]))
        bar.update()
    cloud.cache.clear()
    if not parts:
        return None
    return tuple(torch.cat(x) for x in zip(*parts))


def _score_grasps(net, cloud: Cloud, cidx, c1, ctr, cos, chunk: int, bar):
    """Stage 3: grasp classifier scores (sigmoid) of the regressed grasps; None when none."""
    scores = []
    for s in range(0, len(c1), chunk):
        sl = slice(s, s + chunk)
        lg = net.grasp_logits(cloud, cloud.cand[cidx[sl]], c1[sl], ctr[sl], cos[sl])
        scores.append(torch.sigmoid(lg))
        bar.update()
    return torch.cat(scores) if scores else None


def _decode(c1, ctr, cos, score, thr: float, max_width: float) -> dict[str, np.ndarray]:
    """Grasps (float64 numpy) of the scores >= ``thr``, width < ``max_width``, centre z > 0."""
    ok = score >= thr
    c1 = c1[ok].double().cpu().numpy()
    ctr = ctr[ok].double().cpu().numpy()
    cos = cos[ok].double().cpu().numpy()
    score = score[ok].double().cpu().numpy()
    c2 = 2 * ctr - c1
    centres, quats, widths = geometry.contacts_to_grasp(c1, c2, cos)
    valid = (widths < max_width) & (centres[:, 2] > 0) & (score >= thr)
    return {"centers": centres[valid], "quaternions": quats[valid], "widths": widths[valid],
            "c1": c1[valid], "c2": c2[valid], "scores": score[valid]}


def _select(grasps: dict, n_prop: int, top_k, nms_dist: float, nms_angle: float, nms: bool
            ) -> dict[str, Any]:
    """The result: ``grasps`` after NMS (or sorted by score), cut to ``top_k``."""
    score = grasps["scores"]
    kept = (grasp_nms(grasps["centers"], grasps["quaternions"], score, nms_dist, nms_angle)
            if nms else np.argsort(-score, kind="stable"))
    if top_k is not None:
        kept = kept[:int(top_k)]
    return {"centers": grasps["centers"][kept], "quaternions": grasps["quaternions"][kept],
            "widths": grasps["widths"][kept],
            "contacts": np.stack([grasps["c1"][kept], grasps["c2"][kept]], 1).reshape(-1, 2, 3),
            "scores": score[kept], "n_proposals": n_prop, "n_before_nms": len(score)}


# --------------------------------------------------------------------------- NMS
def grasp_nms(centers, quats, scores, dist: float = 0.04, angle: float = math.pi / 3,
              offset: float = geometry.PROTOCOL_OFFSET) -> np.ndarray:
    """Greedy NMS: indices of the kept grasps, best score first.

    Grasps are visited by decreasing score (ties keep the input order); a grasp is
    suppressed when some kept grasp has centre distance <= ``dist`` AND rotation angle
    (:func:`l2g.geometry.rotation_angle`, symmetric) <= ``angle``.  ``centers`` are
    contact midpoints; distances are taken between the protocol poses (midpoint +
    ``offset`` along each gripper's z; GPNet's 15 mm by default), as GPNet's ``test.py`` moves
    its predictions before its NMS.  Each kept grasp
    tests all remaining candidates within ``dist`` at once (a k-d tree finds them), so
    the cost is the number of kept grasps times their neighbourhoods, not n^2.
    """
    from scipy.spatial import cKDTree

    centers = np.asarray(centers, dtype=np.float64).reshape(-1, 3)
    quats = np.asarray(quats, dtype=np.float64).reshape(-1, 4)
    scores = np.asarray(scores, dtype=np.float64).reshape(-1)
    n = len(scores)
    if not (len(centers) == len(quats) == n):
        raise ValueError("grasp_nms: centers, quats and scores differ in length")
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    centers = geometry.protocol_pose(centers, quats, offset)
    order = np.argsort(-scores, kind="stable")
    c, q = centers[order], quats[order]
    tree = cKDTree(c)
    alive = np.ones(n, bool)
    kept: list[int] = []
    reach = dist * (1 + 1e-9) + 1e-12          # the exact test below decides the boundary
    for i in range(n):
        if not alive[i]:
            continue
        kept.append(i)
        nb = np.asarray(tree.query_ball_point(c[i], reach), dtype=np.int64)
        nb = nb[(nb > i) & alive[nb]]
        if len(nb) == 0:
            continue
        nb = nb[np.linalg.norm(c[nb] - c[i], axis=-1) <= dist]
        hit = geometry.rotation_angle(q[nb], q[i][None]) <= angle
        alive[nb[hit]] = False
    return order[np.asarray(kept, dtype=np.int64)]


# --------------------------------------------------------------------------- small helpers
def _empty_result(n_proposals: int) -> dict[str, Any]:
    return {"centers": np.zeros((0, 3)), "quaternions": np.zeros((0, 4)),
            "widths": np.zeros(0), "contacts": np.zeros((0, 2, 3)), "scores": np.zeros(0),
            "n_proposals": int(n_proposals), "n_before_nms": 0}


class _NoBar:
    def update(self, n: int = 1) -> None:
        pass

    def close(self) -> None:
        pass


def _progress(enabled: bool, total: int):
    if not enabled:
        return _NoBar()
    from tqdm.auto import tqdm
    return tqdm(total=total, desc="GPNet proposals", leave=False)
