"""GPNet's anchors, proposals and proposal labels.

Anchors
    Cell centres of a ``grid_size``^3 grid of pitch ``grid_pitch`` over
    [-0.11, 0.11]^2 x [0, 0.22] m (10 x 10 x 10, 2.2 cm), kept when they lie inside the
    cloud's axis-aligned bounding box; an axis whose extent is below one pitch is widened
    by one pitch on each side (as GPNet does).  When more than ``max_anchors`` (400)
    remain, GPNet draws 400 at random; we keep the 400 nearest to the cloud
    (deterministic; deviation).  In training GPNet crops with the *object's* box; we use
    the box of the view cloud together with all annotated contacts of the shape, which
    spread over the whole surface, and add ``outside_anchors`` (50) random grid cells
    outside it (:func:`training_anchors`).

Proposals
    Every observed point is a contact; each (contact, anchor) pair whose distance is
    below ``gate`` (0.075 m) is a proposal (:func:`make_proposals`).

Labels (:func:`proposal_labels`, GPNet's ``getProposals``)
    A proposal (contact, anchor) of a training contact is *positive* when the anchor lies
    within ``positive_radius`` (0.038 m = pitch * sqrt 3) of the centre of an annotated
    grasp on that contact, successful or not (GPNet's proposal stage recognises antipodal
    candidates; ``label="success"`` counts only successful ones).  Negatives are all
    other pairs of a training contact and an anchor, as GPNet.
"""
from __future__ import annotations

import numpy as np
import torch


# --------------------------------------------------------------------------- anchors
def make_anchors(points, grid_size: int = 10, grid_pitch: float = 0.022,
                 max_anchors: int = 400, box_points=None) -> torch.Tensor:
    """Grid anchors (A, 3) in metres, cropped to the bounding box of ``box_points``.

    ``box_points`` defaults to ``points``; when more than ``max_anchors`` anchors lie in
    the box, the ``max_anchors`` nearest to ``points`` are kept (ties by grid order).
    """
    pts = torch.as_tensor(points, dtype=torch.float32)
    box = pts if box_points is None else torch.as_tensor(box_points, dtype=torch.float32)
    if pts.ndim != 2 or pts.shape[-1] != 3 or box.ndim != 2 or box.shape[-1] != 3:
        raise ValueError("make_anchors: points must be (N, 3)")
    grid = _grid(grid_size, grid_pitch).to(pts.device)
    if box.shape[0] == 0 or pts.shape[0] == 0:
        return grid[:0]
    anchors = grid[_in_box(grid, box, grid_pitch)]
    if anchors.shape[0] > max_anchors:
        d = _chunked_min_dist(anchors, pts)
        order = torch.sort(d, stable=True).indices[:max_anchors]
        anchors = anchors[torch.sort(order).values]
    return anchors


def training_anchors(points: np.ndarray, box_points: np.ndarray, grid_size: int,
                     grid_pitch: float, max_anchors: int, n_outside: int,
                     rng: np.random.Generator) -> np.ndarray:
    """Anchors of a training view (A, 3), float64: those of :func:`make_anchors` in the box
    of ``box_points``, then ``n_outside`` grid cells outside that box drawn from ``rng``
    (in grid order), GPNet's extra negatives."""
    anchors = make_anchors(points, grid_size, grid_pitch, max_anchors,
                           box_points=box_points).numpy().astype(np.float64)
    grid = _grid(grid_size, grid_pitch)
    outside = grid[~_in_box(grid, torch.as_tensor(box_points, dtype=torch.float32),
                            grid_pitch)].numpy().astype(np.float64)
    n_out = min(int(n_outside), len(outside))
    return np.concatenate([anchors, outside[np.sort(rng.choice(len(outside), n_out,
                                                               replace=False))]])


def _grid(grid_size: int, grid_pitch: float) -> torch.Tensor:
    """All (grid_size^3, 3) cell centres over [-s/2, s/2]^2 x [0, s], s = size * pitch."""
    half = grid_size * grid_pitch / 2
    axis = (torch.arange(grid_size, dtype=torch.float64) + 0.5) * grid_pitch
    gx, gy, gz = torch.meshgrid(axis - half, axis - half, axis, indexing="ij")
    return torch.stack([gx, gy, gz], -1).reshape(-1, 3).to(torch.float32)


def _in_box(grid: torch.Tensor, box: torch.Tensor, grid_pitch: float) -> torch.Tensor:
    """Cells inside the axis-aligned box of ``box``; a thin axis is widened by one pitch."""
    lo, hi = box.min(0).values, box.max(0).values
    small = (hi - lo) < grid_pitch
    lo = torch.where(small, lo - grid_pitch, lo)
    hi = torch.where(small, hi + grid_pitch, hi)
    return ((grid >= lo) & (grid <= hi)).all(1)


def _chunked_min_dist(queries: torch.Tensor, points: torch.Tensor, chunk: int = 2048
                      ) -> torch.Tensor:
    """(Q,) distance of each query to its nearest point."""
    out = [torch.cdist(queries, points[s:s + chunk],
                       compute_mode="donot_use_mm_for_euclid_dist").min(1).values
           for s in range(0, points.shape[0], chunk)]
    return torch.stack(out, 1).min(1).values


# --------------------------------------------------------------------------- proposals
def make_proposals(points, anchors, gate: float = 0.075, chunk: int = 4096
                   ) -> tuple[torch.Tensor, torch.Tensor]:
    """All (contact, anchor) pairs closer than ``gate``: (contact index (P,), anchor index (P,)).

    Ordered by contact, then anchor.
    """
    pts = torch.as_tensor(points, dtype=torch.float32)
    anc = torch.as_tensor(anchors, dtype=torch.float32).to(pts.device)
    ci, ai = [], []
    for s in range(0, pts.shape[0], chunk):
        d = torch.cdist(pts[s:s + chunk], anc, compute_mode="donot_use_mm_for_euclid_dist")
        c, a = torch.nonzero(d < gate, as_tuple=True)
        ci.append(c + s)
        ai.append(a)
    if not ci:
        empty = torch.zeros(0, dtype=torch.long, device=pts.device)
        return empty, empty.clone()
    return torch.cat(ci), torch.cat(ai)


# --------------------------------------------------------------------------- labels
def proposal_labels(v_pt: np.ndarray, v_centre: np.ndarray, v_ok: np.ndarray,
                    anchors: np.ndarray, radius: float, label: str = "candidate") -> dict:
    """GPNet's proposal labels of one view (see the module's "Labels").

    ``v_pt`` (K,) the cloud point that is each visible grasp's contact, ``v_centre``
    (K, 3) its centre, ``v_ok`` (K,) its success.  A proposal is a key ``point *
    len(anchors) + anchor``.  Returns ``positive`` (the keys of a contact and an anchor
    within ``radius`` of the centre of a grasp on that contact; with ``label="success"``
    only of a successful one) and ``positive_ok`` (whether each has a successful grasp),
    ``negative`` (every other pair of a training contact and an anchor), ``contacts``
    (the training contacts: points with a visible grasp), and for the
    regression targets the (grasp, anchor) pairs within ``radius``: ``pair_grasp``,
    ``pair_dist``, ``pair_key`` (index into ``keys``, the unique keys of those pairs).
    """
    n_anchor = max(len(anchors), 1)
    pg, pa, pd = _pairs_within(v_centre, anchors, radius)
    keys, inv = np.unique(v_pt[pg].astype(np.int64) * n_anchor + pa, return_inverse=True)
    key_ok = np.zeros(len(keys), bool)
    np.logical_or.at(key_ok, inv, v_ok[pg])
    if label == "success":     # failed-only keys become negatives
        positive, positive_ok = keys[key_ok], np.ones(int(key_ok.sum()), bool)
    else:
        positive, positive_ok = keys, key_ok
    # negatives: every pair of a training contact and an anchor (in the box or one of
    # the outside cells) that is not positive, as GPNet
    contacts = np.unique(v_pt)
    negative = (contacts[:, None].astype(np.int64) * n_anchor
                + np.arange(len(anchors))[None, :]).reshape(-1)
    negative = negative[~np.isin(negative, positive)]
    return {"positive": positive, "positive_ok": positive_ok, "negative": negative,
            "contacts": contacts, "keys": keys, "pair_grasp": pg, "pair_dist": pd, "pair_key": inv}


def _pairs_within(a: np.ndarray, b: np.ndarray, r: float, chunk: int = 4096
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Index pairs (i, j) with |a_i - b_j| < r, and their distances."""
    ii, jj, dd = [], [], []
    for s in range(0, len(a), chunk):
        d = np.linalg.norm(a[s:s + chunk, None, :] - b[None, :, :], axis=-1)
        i, j = np.nonzero(d < r)
        ii.append(i + s), jj.append(j), dd.append(d[i, j])
    if not ii:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
    return np.concatenate(ii), np.concatenate(jj), np.concatenate(dd)
