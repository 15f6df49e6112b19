"""GPNet baseline (Wu et al., *Grasp Proposal Networks*, NeurIPS 2020).

The pipeline follows the published method; every place where this file departs from
it is said so below ("deviation").

Anchors
    Cell centres of a ``grid_size``^3 grid of pitch ``grid_pitch`` over
    [-0.11, 0.11]^2 x [0, 0.22] m (10 x 10 x 10, 2.2 cm), kept when they lie inside the
    cloud's axis-aligned bounding box; an axis whose extent is below one pitch is widened
    by one pitch on each side (as GPNet does).  When more than ``max_anchors`` (400)
    remain, GPNet draws 400 at random; we keep the 400 nearest to the cloud
    (deterministic; deviation).  In training GPNet crops with the *object's* box; we use
    the box of the view cloud together with all annotated contacts of the shape, which
    spread over the whole surface.

Proposals
    Every observed point is a contact; each (contact, anchor) pair whose distance is
    below ``gate`` (0.075 m) is a proposal.  A proposal is described by the encoder's
    point features of a neighbourhood of its contact (``local_k`` = 100 points whose
    distance to the contact, inflated by ``1 + |cos|`` of the angle to the
    anchor-to-contact direction, is below ``local_radius`` = 11 mm; missing slots
    repeat the contact) plus an MLP embedding of the anchor added to every neighbour,
    reduced by a learned weighting of the neighbourhood slots (GPNet's
    ``Conv2d(128, 128, (1, 100))``).  GPNet fills the slots in storage order; we rank
    them by that distance so that each learned slot weight has a fixed meaning
    (deviation).  The anchor embedding sees the anchor position (normalised, as GPNet)
    and its offset from the contact.

Heads (no BatchNorm)
    proposal classifier: own neighbourhood weighting -> 512 -> 256 -> 1;
    regressor: own weighting -> 512 -> (256 -> 3 offset, 256 -> 1 pitch cosine), both
    tanh; the grasp centre is ``anchor + positive_radius * offset``;
    grasp classifier: neighbourhood of the contact along the contact-to-centre
    direction + MLP embedding of (centre, centre - contact, cos) -> 512 -> 256 -> 1.
    The grasp is c1 = the contact, c2 = 2 centre - c1 and the pitch cosine, converted
    with :func:`l2g.geometry.contacts_to_grasp`.

Training targets (GPNet's ``getContactCenter`` / ``getProposals``)
    The annotated grasps of the shape (at most ``max_gt_grasps``, half positive, half
    negative when there are more, as GPNet's loader) with a contact within
    ``contact_threshold`` (3.5 mm) of a view point are visible
    (:func:`l2g.data.views.visible_grasps`, the project's one visibility test, in place
    of GPNet's own KD-tree); the point nearest to that contact is their contact.
    Training contacts are the points that are the contact of a visible grasp.  A
    proposal (contact, anchor) is *positive* when the anchor lies within
    ``positive_radius`` (0.038 m = pitch * sqrt 3) of the centre of an annotated grasp
    on that contact, successful or not (GPNet's proposal stage recognises antipodal
    candidates; ``proposal_label="success"`` counts only successful ones).  Negatives
    are all other pairs of a training contact and an anchor: the anchors in the
    object's box plus ``outside_anchors`` (50) random grid cells outside it, as GPNet.
    Each step samples ``max_proposals_train`` proposals (GPNet: 4000 = 1000 with a
    successful grasp, 1000 with a failed one, 2000 negatives; ``params.yaml`` may scale
    the count, keeping the proportions): half positive (of which
    ``grasp_positive_fraction`` with a successful grasp), half negative, with
    replacement when short (as GPNet's ``selectProposal``).  The draws come from the
    model's own generator; the training loop saves its state with the resume state
    (:meth:`GPNet.get_rng_state`), so a resumed run is the same run.  The offset and
    pitch are regressed on the positives with a successful grasp: target = the nearest
    successful centre, and GPNet's multi-angle loss over the pitch cosines of all
    successful grasps with that centre.  The grasp classifier is trained on
    ground-truth grasps (``cls_*`` of the batch, 1000 at 3:7, as GPNet; drawn from the
    visible annotated grasps when the batch has none).

Loss = BCE(proposal) + BCE(grasp) + w_angle * angle + offset, the offset term being the
squared error summed over x, y, z (in units of ``positive_radius``), averaged.

Test time: proposal score > ``score_threshold``, regression, width < ``max_width`` and
centre z > 0, grasp score >= ``score_threshold``, sort, greedy NMS (:func:`grasp_nms`, a
plain function, also applied to other methods' grasps; ``predict(nms=False)`` skips it).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from l2g import geometry
from l2g.data.dataset import draw
from l2g.data.views import CONTACT_TOLERANCE, NORMALIZER, visible_grasps
from l2g.models import checkpoint, ops

CHECKPOINT_KIND = "gpnet"

__all__ = ["GPNet", "grasp_nms", "make_anchors", "make_proposals", "save_checkpoint",
           "load_checkpoint"]


# --------------------------------------------------------------------------- geometry helpers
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
    out = [torch.cdist(queries, points[s:s + chunk],
                       compute_mode="donot_use_mm_for_euclid_dist").min(1).values
           for s in range(0, points.shape[0], chunk)]
    return torch.stack(out, 1).min(1).values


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


def _knn(queries: torch.Tensor, points: torch.Tensor, k: int) -> torch.Tensor:
    """(Q, k) indices of the k nearest points of each query, nearest first."""
    k = min(k, points.shape[0])
    if queries.shape[0] == 0:
        return torch.zeros(0, k, dtype=torch.long, device=points.device)
    return ops.knn(queries[None], points[None], k, exact=False)[1][0]


def _neighbourhood(points: torch.Tensor, contacts: torch.Tensor, toward: torch.Tensor,
                   candidates: torch.Tensor, k: int, radius: float) -> torch.Tensor:
    """GPNet's local points: (P, k) indices ranked by |p - c| (1 + |cos(p - c, c - toward)|).

    ``candidates`` (P, kc): nearest points of each contact, nearest first.  Slots whose
    inflated distance reaches ``radius`` repeat the best point (the contact itself when
    it is an observed point).
    """
    v = points[candidates] - contacts[:, None, :]                      # (P, kc, 3)
    d = v.norm(dim=-1)
    u = F.normalize(contacts - toward, dim=-1, eps=1e-12)
    cos = (v * u[:, None, :]).sum(-1).abs() / d.clamp_min(1e-12)
    wd = d * (1.0 + cos)
    wd = wd.masked_fill(wd >= radius, float("inf"))
    kk = min(k, candidates.shape[1])
    val, pos = wd.topk(kk, dim=1, largest=False, sorted=True)
    idx = candidates.gather(1, pos)
    best = torch.where(torch.isinf(val[:, :1]), candidates[:, :1], idx[:, :1])
    idx = torch.where(torch.isinf(val), best, idx)
    if kk < k:
        idx = torch.cat([idx, best.expand(-1, k - kk)], 1)
    return idx


# --------------------------------------------------------------------------- network pieces
class _SlotPool(nn.Module):
    """Learned weighting of K ranked neighbours: GPNet's Conv2d(C, D, kernel (1, K)) + ReLU.

    ``out = relu(sum_k W_k (f[idx_k] + e) + b)`` for per-proposal embedding ``e``; the
    embedding term is ``(sum_k W_k) e``.  With many proposals the per-point products
    ``f W_k`` are tabulated once and summed by ``embedding_bag``.
    """

    def __init__(self, k: int, c_in: int, c_out: int, table_limit: int = 1 << 25):
        super().__init__()
        self.k, self.c_in, self.c_out = k, c_in, c_out
        self.table_limit = table_limit
        bound = 1.0 / math.sqrt(c_in * k)
        self.weight = nn.Parameter(torch.empty(k, c_in, c_out).uniform_(-bound, bound))
        self.bias = nn.Parameter(torch.empty(c_out).uniform_(-bound, bound))

    def use_table(self, n_points: int, n_rows: int) -> bool:
        return n_rows > n_points and n_points * self.k * self.c_out <= self.table_limit

    def table(self, feats: torch.Tensor) -> torch.Tensor:
        """(N, C) point features -> (N * K, D) products with each slot's weights."""
        w = self.weight.permute(1, 0, 2).reshape(self.c_in, self.k * self.c_out)
        return (feats @ w).reshape(-1, self.c_out)

    def forward(self, feats: torch.Tensor, idx: torch.Tensor, emb: torch.Tensor,
                table: torch.Tensor | None = None, chunk: int = 1024) -> torch.Tensor:
        if table is not None:
            flat = idx * self.k + torch.arange(self.k, device=idx.device)
            out = F.embedding_bag(flat, table, mode="sum")
        else:
            w = self.weight.reshape(self.k * self.c_in, self.c_out)
            parts = [F.embedding(idx[s:s + chunk], feats).reshape(-1, self.k * self.c_in) @ w
                     for s in range(0, idx.shape[0], chunk)]
            out = torch.cat(parts) if parts else feats.new_zeros(0, self.c_out)
        return F.relu(out + emb @ self.weight.sum(0) + self.bias)


def _mlp(*dims: int, last_relu: bool = True) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(dims[:-1], dims[1:])):
        layers.append(nn.Linear(a, b))
        if last_relu or i < len(dims) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


# --------------------------------------------------------------------------- the model
class GPNet(nn.Module):
    """GPNet: grid-anchor grasp proposals, regression and classification (see module doc).

    ``encoder`` names an :func:`l2g.models.encoders.build_encoder` backbone (built with
    ``encoder_kwargs``); pass a ready module (e.g. pretrained DeCo) as
    ``encoder_module``, ``encoder`` then naming its kind for checkpoints.
    ``head_width`` scales the hidden layers of the heads (1.0 = GPNet's 64 / 512 / 256).
    ``model.config`` holds every keyword but ``encoder_module``.
    """

    def __init__(self, encoder: str = "pointnet2", encoder_module: nn.Module | None = None, *,
                 encoder_kwargs: dict | None = None,
                 grid_size: int = 10, grid_pitch: float = 0.022, max_anchors: int = 400,
                 gate: float = 0.075, positive_radius: float = 0.038,
                 contact_threshold: float = CONTACT_TOLERANCE, local_k: int = 100,
                 local_radius: float = 0.011, proposal_label: str = "candidate",
                 max_proposals_train: int = 4000, grasp_positive_fraction: float = 0.5,
                 outside_anchors: int = 50,
                 max_gt_grasps: int = 10000, cls_grasps: int = 1000,
                 cls_positive_fraction: float = 0.3, w_angle: float = 0.01,
                 angle_eps: float = 0.01, score_threshold: float = 0.5,
                 max_width: float = 0.085, nms_dist: float = 0.04,
                 nms_angle: float = math.pi / 3, chunk_size: int = 8192,
                 head_width: float = 1.0, seed: int = 0):
        super().__init__()
        cfg = {k: (v.item() if isinstance(v, np.generic) else v)   # plain types for checkpoints
               for k, v in locals().items() if k not in ("self", "encoder_module", "__class__")}
        cfg["encoder"] = str(encoder)
        # The encoder's own settings travel with the checkpoint (e.g. DeCo's graph mode).
        if encoder_kwargs is None and encoder_module is not None:
            encoder_kwargs = getattr(encoder_module, "config", None)
        cfg["encoder_kwargs"] = dict(encoder_kwargs) if encoder_kwargs else None
        self._check_config(cfg)
        self.config = cfg
        from l2g.models.encoders import build_encoder, recorded_encoder_kwargs
        if encoder_module is None:
            encoder_module = build_encoder(cfg["encoder"], **(cfg["encoder_kwargs"] or {}))
        # defaults included, so that a config without a key predates it (encoders.LEGACY_DEFAULTS)
        cfg["encoder_kwargs"] = recorded_encoder_kwargs(encoder_module, cfg["encoder_kwargs"])
        self.encoder = encoder_module
        c, k = 128, int(cfg["local_k"])
        h0, h1, h2 = (max(1, round(v * float(cfg["head_width"]))) for v in (64, 512, 256))
        self.anchor_embed = _mlp(6, h0, c)                 # GPNet's GridFeat (shared)
        self.grasp_embed = _mlp(7, h0, c)                  # GPNet's gridAngleFeat
        self.prop_pool, self.reg_pool, self.cls_pool = (_SlotPool(k, c, c) for _ in range(3))
        self.prop_head = nn.Sequential(_mlp(c, h1), _mlp(h1, h2, 1, last_relu=False))
        self.reg_trunk = _mlp(c, h1)
        self.offset_head = _mlp(h1, h2, 3, last_relu=False)
        self.cos_head = _mlp(h1, h2, 1, last_relu=False)
        self.cls_head = nn.Sequential(_mlp(c, h1), _mlp(h1, h2, 1, last_relu=False))
        self._rng = np.random.default_rng(int(cfg["seed"]))
        self.register_buffer("_normalizer", torch.tensor(NORMALIZER, dtype=torch.float32),
                             persistent=False)

    # ------------------------------------------------------------------ config
    @staticmethod
    def _check_config(cfg: dict) -> None:
        positive = ["grid_size", "grid_pitch", "max_anchors", "gate", "positive_radius",
                    "contact_threshold", "local_k", "local_radius", "max_proposals_train",
                    "max_gt_grasps", "cls_grasps", "max_width", "chunk_size", "head_width"]
        for key in positive:
            if not float(cfg[key]) > 0:
                raise ValueError(f"GPNet: {key} must be > 0, got {cfg[key]!r}")
        for key in ["grasp_positive_fraction", "cls_positive_fraction", "score_threshold"]:
            if not 0.0 <= float(cfg[key]) <= 1.0:
                raise ValueError(f"GPNet: {key} must be in [0, 1], got {cfg[key]!r}")
        if cfg["proposal_label"] not in ("candidate", "success"):
            raise ValueError("GPNet: proposal_label must be 'candidate' or 'success'")
        if int(cfg["max_proposals_train"]) < 2:
            raise ValueError("GPNet: max_proposals_train must be >= 2")

    @property
    def device(self) -> torch.device:
        return next(self.parameters()).device

    # ------------------------------------------------------------------ shared pieces
    def _point_features(self, pts: torch.Tensor) -> torch.Tensor:
        feats, _ = self.encoder((pts / self._normalizer)[None])
        if feats.ndim != 3 or feats.shape[1] != pts.shape[0] or feats.shape[2] != 128:
            raise ValueError(f"GPNet: encoder returned point features {tuple(feats.shape)}, "
                             f"expected (1, {pts.shape[0]}, 128)")
        return feats[0]

    def _anchor_embedding(self, contacts: torch.Tensor, anchors: torch.Tensor) -> torch.Tensor:
        x = torch.cat([anchors / self._normalizer,
                       (anchors - contacts) / self.config["gate"]], -1)
        return self.anchor_embed(x)

    def _grasp_embedding(self, c1: torch.Tensor, centres: torch.Tensor, cos: torch.Tensor
                         ) -> torch.Tensor:
        x = torch.cat([centres / self._normalizer,
                       (centres - c1) / (self.config["max_width"] / 2), cos[:, None]], -1)
        return self.grasp_embed(x)

    def _pool(self, pool: _SlotPool, feats, idx, emb, cache: dict, name: str):
        table = None
        if pool.use_table(feats.shape[0], idx.shape[0]):
            if name not in cache:
                cache[name] = pool.table(feats)
            table = cache[name]
        return pool(feats, idx, emb, table=table)

    def _proposal_logits(self, pts, feats, cand, cidx, anchors, cache):
        c = pts[cidx]
        idx = _neighbourhood(pts, c, anchors, cand[cidx], self.config["local_k"],
                             self.config["local_radius"])
        emb = self._anchor_embedding(c, anchors)
        h = self._pool(self.prop_pool, feats, idx, emb, cache, "prop")
        return self.prop_head(h)[:, 0]

    def _regress(self, pts, feats, cand, cidx, anchors, cache):
        c = pts[cidx]
        idx = _neighbourhood(pts, c, anchors, cand[cidx], self.config["local_k"],
                             self.config["local_radius"])
        emb = self._anchor_embedding(c, anchors)
        h = self.reg_trunk(self._pool(self.reg_pool, feats, idx, emb, cache, "reg"))
        return torch.tanh(self.offset_head(h)), torch.tanh(self.cos_head(h))[:, 0]

    def _grasp_logits(self, pts, feats, cand, c1, centres, cos, cache):
        idx = _neighbourhood(pts, c1, centres, cand, self.config["local_k"],
                             self.config["local_radius"])
        emb = self._grasp_embedding(c1, centres, cos)
        h = self._pool(self.cls_pool, feats, idx, emb, cache, "cls")
        return self.cls_head(h)[:, 0]

    def _n_candidates(self) -> int:
        return 2 * int(self.config["local_k"])

    # ------------------------------------------------------------------ training
    def loss(self, batch) -> dict[str, torch.Tensor]:
        """Training loss of one view (dict of CONTRACTS.md) or the mean over a list of them."""
        if isinstance(batch, (list, tuple)):
            if not batch:
                raise ValueError("GPNet.loss: empty list of batches")
            outs = [self._view_loss(b) for b in batch]
            return {k: torch.stack([o[k] for o in outs]).mean() for k in outs[0]}
        return self._view_loss(batch)

    def _view_loss(self, batch: dict) -> dict[str, torch.Tensor]:
        for key in ("points", "gt_centers", "gt_quats", "gt_widths", "gt_labels"):
            if key not in batch:
                raise ValueError(f"GPNet.loss: batch has no {key!r}")
        dev = self.device
        pts = torch.as_tensor(batch["points"], dtype=torch.float32, device=dev)
        if pts.ndim == 3 and pts.shape[0] == 1:
            batch = {k: (v[0] if torch.is_tensor(v) and v.ndim > 0 and v.shape[0] == 1 else v)
                     for k, v in batch.items()}
            pts = pts[0]
        if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] == 0:
            raise ValueError(f"GPNet.loss: points must be (N, 3), got {tuple(pts.shape)}")
        t = self._targets(pts.detach().cpu().numpy().astype(np.float64), batch)

        feats = self._point_features(pts)
        cand = _knn(pts, pts, self._n_candidates())
        cache: dict = {}
        zero = feats.sum() * 0.0
        anchors = torch.as_tensor(t["anchors"], dtype=torch.float32, device=dev)

        # proposal classifier
        if t["prop_contact"].size:
            cidx = torch.as_tensor(t["prop_contact"], device=dev)
            aidx = torch.as_tensor(t["prop_anchor"], device=dev)
            labels = torch.as_tensor(t["prop_label"], dtype=torch.float32, device=dev)
            logits = self._proposal_logits(pts, feats, cand, cidx, anchors[aidx], cache)
            prop_loss = F.binary_cross_entropy_with_logits(logits, labels)
            prop_acc = ((logits > 0) == (labels > 0.5)).float().mean()
        else:
            prop_loss, prop_acc = zero, zero.detach()

        # regression of offset and pitch on proposals with a successful grasp
        if t["reg_contact"].size:
            cidx = torch.as_tensor(t["reg_contact"], device=dev)
            aidx = torch.as_tensor(t["reg_anchor"], device=dev)
            off, cos = self._regress(pts, feats, cand, cidx, anchors[aidx], cache)
            off_t = torch.as_tensor(t["reg_offset"], dtype=torch.float32, device=dev)
            off_loss = ((off - off_t) ** 2).sum(-1).mean()
            ang_loss = self._angle_loss(cos, torch.as_tensor(t["ang_row"], device=dev),
                                        torch.as_tensor(t["ang_cos"], dtype=torch.float32,
                                                        device=dev))
        else:
            off_loss, ang_loss = zero, zero

        # grasp classifier on ground-truth grasps
        if t["cls_c1"].size:
            c1 = torch.as_tensor(t["cls_c1"], dtype=torch.float32, device=dev)
            ctr = torch.as_tensor(t["cls_centre"], dtype=torch.float32, device=dev)
            ccos = torch.as_tensor(t["cls_cos"], dtype=torch.float32, device=dev)
            lab = torch.as_tensor(t["cls_label"], dtype=torch.float32, device=dev)
            gl = self._grasp_logits(pts, feats, _knn(c1, pts, self._n_candidates()),
                                    c1, ctr, ccos, cache)
            grasp_loss = F.binary_cross_entropy_with_logits(gl, lab)
            grasp_acc = ((gl >= 0) == (lab > 0.5)).float().mean()
        else:
            grasp_loss, grasp_acc = zero, zero.detach()

        total = prop_loss + grasp_loss + self.config["w_angle"] * ang_loss + off_loss
        return {"total": total, "proposal": prop_loss, "grasp": grasp_loss,
                "angle": ang_loss, "offset": off_loss,
                "proposal_accuracy": prop_acc.detach(), "grasp_accuracy": grasp_acc.detach()}

    def _angle_loss(self, pred: torch.Tensor, row: torch.Tensor, target: torch.Tensor
                    ) -> torch.Tensor:
        """GPNet's multi-angle loss: per row, (1 - eps (M+1)/M) min_j d_j + eps/M sum_j d_j."""
        eps = float(self.config["angle_eps"])
        n = pred.shape[0]
        d = (pred[row] - target) ** 2
        m = torch.bincount(row, minlength=n).clamp_min(1).to(pred.dtype)
        dmin = torch.full((n,), float("inf"), dtype=pred.dtype, device=pred.device)
        dmin = dmin.scatter_reduce(0, row, d, reduce="amin", include_self=True)
        dsum = torch.zeros(n, dtype=pred.dtype, device=pred.device).index_add(0, row, d)
        dmin = torch.where(torch.isinf(dmin), torch.zeros_like(dmin), dmin)
        return ((1 - eps * (m + 1) / m) * dmin + eps / m * dsum).mean()

    def get_rng_state(self) -> dict:
        """State of the generator the training targets are drawn from (saved by a resume file)."""
        return self._rng.bit_generator.state

    def set_rng_state(self, state: dict) -> None:
        self._rng.bit_generator.state = state

    def _targets(self, pts: np.ndarray, batch: dict) -> dict[str, np.ndarray]:
        """Sampled proposals, regression targets and classifier grasps (numpy)."""
        cfg, rng = self.config, self._rng
        g_c = _np(batch["gt_centers"]).reshape(-1, 3)
        g_q = _np(batch["gt_quats"]).reshape(-1, 4)
        g_w = _np(batch["gt_widths"]).reshape(-1)
        g_l = _np(batch["gt_labels"]).reshape(-1) > 0.5
        if not (len(g_c) == len(g_q) == len(g_w) == len(g_l)):
            raise ValueError("GPNet.loss: gt_centers, gt_quats, gt_widths, gt_labels differ "
                             "in length")
        if len(g_c) > cfg["max_gt_grasps"]:                      # GPNet's 5000 + 5000 draw
            half = int(cfg["max_gt_grasps"]) // 2
            pos, neg = np.flatnonzero(g_l), np.flatnonzero(~g_l)
            sel = np.concatenate([draw(rng, pos, half), draw(rng, neg, half)])
            g_c, g_q, g_w, g_l = g_c[sel], g_q[sel], g_w[sel], g_l[sel]
        a1, a2, g_cos = geometry.grasp_to_contacts(g_c, g_q, g_w)

        box = np.concatenate([pts, a1, a2]) if len(g_c) else pts
        anchors = make_anchors(pts, cfg["grid_size"], cfg["grid_pitch"], cfg["max_anchors"],
                               box_points=box).numpy().astype(np.float64)
        # GPNet adds random grid cells outside the object's box as extra negatives.
        grid = _grid(cfg["grid_size"], cfg["grid_pitch"])
        outside = grid[~_in_box(grid, torch.as_tensor(box, dtype=torch.float32),
                                cfg["grid_pitch"])].numpy().astype(np.float64)
        n_out = min(int(cfg["outside_anchors"]), len(outside))
        anchors = np.concatenate([anchors, outside[np.sort(rng.choice(len(outside), n_out,
                                                                       replace=False))]])
        n_anchor = len(anchors)

        # visible grasps (l2g.data.views.visible_grasps) and their contact points
        idx, swap, _, v_pt = visible_grasps(pts, np.stack([a1, a2], 1),
                                            cfg["contact_threshold"], details=True)
        v_contact = np.where(swap[:, None], a2[idx], a1[idx])
        v_centre, v_cos, v_ok = g_c[idx], g_cos[idx], g_l[idx]

        out: dict[str, np.ndarray] = {"anchors": anchors}
        labels = proposal_labels(v_pt, v_centre, v_ok, anchors, cfg["positive_radius"],
                                 cfg["proposal_label"])
        pg, pd, ukeys, inv = labels["pair_grasp"], labels["pair_dist"], labels["keys"], labels["pair_key"]
        pos_keys, pos_ok, nkeys = labels["positive"], labels["positive_ok"], labels["negative"]

        m = int(cfg["max_proposals_train"])
        succ, fail = np.flatnonzero(pos_ok), np.flatnonzero(~pos_ok)
        n_pos = m // 2 if len(nkeys) else m
        n_pos = n_pos if len(pos_keys) else 0
        n_succ = int(round(n_pos * cfg["grasp_positive_fraction"])) if len(fail) else n_pos
        n_succ = n_succ if len(succ) else 0
        take_s = draw(rng, succ, n_succ)
        take_f = draw(rng, fail, n_pos - n_succ)
        take_n = draw(rng, np.arange(len(nkeys)), m - n_pos)
        sampled = np.concatenate([pos_keys[take_s], pos_keys[take_f], nkeys[take_n]])
        out["prop_contact"] = sampled // max(n_anchor, 1)
        out["prop_anchor"] = sampled % max(n_anchor, 1)
        out["prop_label"] = np.concatenate([np.ones(len(take_s) + len(take_f)),
                                            np.zeros(len(take_n))])

        # regression targets: nearest successful centre, its successful pitch variants
        ok_pairs = np.flatnonzero(v_ok[pg])
        ok_inv = inv[ok_pairs]
        order = ok_pairs[np.lexsort((pd[ok_pairs], ok_inv))]
        first_of = np.unique(inv[order], return_index=True)
        best_pair = np.full(len(ukeys), -1)
        best_pair[first_of[0]] = order[first_of[1]]
        rows_u = np.searchsorted(ukeys, pos_keys[take_s])          # unique-key index per row
        bp = best_pair[rows_u]
        out["reg_contact"] = out["prop_contact"][:len(take_s)]
        out["reg_anchor"] = out["prop_anchor"][:len(take_s)]
        best_centre = v_centre[pg[bp]] if len(bp) else np.zeros((0, 3))
        out["reg_offset"] = (best_centre - anchors[out["reg_anchor"]]) / cfg["positive_radius"]
        # angle sets: successful pairs of the same key whose centre is the chosen one
        same = np.linalg.norm(v_centre[pg[ok_pairs]] - v_centre[pg[best_pair[ok_inv]]],
                              axis=-1) < 1e-5 if len(ok_pairs) else np.zeros(0, bool)
        a_pairs = ok_pairs[same]
        a_key = inv[a_pairs]
        srt = np.argsort(a_key, kind="stable")
        a_key, a_cos = a_key[srt], v_cos[pg[a_pairs[srt]]]
        start = np.searchsorted(a_key, rows_u, side="left")
        count = np.searchsorted(a_key, rows_u, side="right") - start
        out["ang_row"] = np.repeat(np.arange(len(rows_u)), count)
        within = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
        out["ang_cos"] = a_cos[np.repeat(start, count) + within]

        # grasp classifier samples
        if "cls_contacts" in batch and "cls_labels" in batch and "cls_cos" in batch:
            cc = _np(batch["cls_contacts"]).reshape(-1, 2, 3)
            out["cls_c1"], out["cls_centre"] = cc[:, 0], cc.mean(1)
            out["cls_cos"] = _np(batch["cls_cos"]).reshape(-1)
            out["cls_label"] = (_np(batch["cls_labels"]).reshape(-1) > 0.5).astype(float)
        else:
            k = int(cfg["cls_grasps"])
            pos, neg = np.flatnonzero(v_ok), np.flatnonzero(~v_ok)
            n_p = int(round(k * cfg["cls_positive_fraction"])) if len(neg) else k
            n_p = n_p if len(pos) else 0
            sel = np.concatenate([draw(rng, pos, n_p), draw(rng, neg, k - n_p)])
            sel = sel if len(v_ok) else np.zeros(0, int)
            out["cls_c1"], out["cls_centre"] = v_contact[sel], v_centre[sel]
            out["cls_cos"], out["cls_label"] = v_cos[sel], v_ok[sel].astype(float)
        return out

    # ------------------------------------------------------------------ inference
    @torch.no_grad()
    def predict(self, points_world, top_k: int | None = None, progress: bool = False,
                nms: bool = True) -> dict[str, Any]:
        """Grasps for one view cloud (P, 3) in world metres; see CONTRACTS.md.

        Returns numpy ``centers, quaternions, widths, contacts, scores`` sorted by score
        after the test-time filters and NMS (:func:`grasp_nms`; ``nms=False`` skips it), plus ``n_proposals`` (pairs within the gate)
        and ``n_before_nms``.
        """
        cfg = self.config
        pts_in = points_world.detach().cpu().numpy() if torch.is_tensor(points_world) \
            else np.asarray(points_world)
        pts_in = np.asarray(pts_in, dtype=np.float64)
        if pts_in.ndim != 2 or pts_in.shape[-1] != 3:
            raise ValueError(f"GPNet.predict: points must be (P, 3), got {pts_in.shape}")
        if not np.isfinite(pts_in).all():
            raise ValueError("GPNet.predict: points contain NaN or inf")
        was_training = self.training
        self.eval()
        try:
            return self._predict(pts_in, top_k, progress, nms)
        finally:
            self.train(was_training)

    def _predict(self, pts_np: np.ndarray, top_k, progress: bool, nms: bool = True
                 ) -> dict[str, Any]:
        cfg, dev = self.config, self.device
        if len(pts_np) == 0:
            return _empty_result(0)
        pts = torch.as_tensor(pts_np, dtype=torch.float32, device=dev)
        anchors = make_anchors(pts, cfg["grid_size"], cfg["grid_pitch"], cfg["max_anchors"])
        cidx, aidx = make_proposals(pts, anchors, cfg["gate"])
        n_prop = int(cidx.shape[0])
        if n_prop == 0:
            return _empty_result(0)
        feats = self._point_features(pts)
        cand = _knn(pts, pts, self._n_candidates())
        chunk = int(cfg["chunk_size"])
        thr = float(cfg["score_threshold"])

        bar = _progress(progress, 3 * ((n_prop + chunk - 1) // chunk))
        # stage 1: proposal scores
        cache: dict = {}
        keep = []
        for s in range(0, n_prop, chunk):
            lg = self._proposal_logits(pts, feats, cand, cidx[s:s + chunk],
                                       anchors[aidx[s:s + chunk]], cache)
            keep.append(torch.nonzero(torch.sigmoid(lg) > thr)[:, 0] + s)
            bar.update()
        keep = torch.cat(keep)
        cidx, aidx = cidx[keep], aidx[keep]
        cache.clear()
        # stage 2: offset and pitch, width and height filters
        parts = []
        for s in range(0, len(cidx), chunk):
            ci, an = cidx[s:s + chunk], anchors[aidx[s:s + chunk]]
            off, cos = self._regress(pts, feats, cand, ci, an, cache)
            ctr = an + off * cfg["positive_radius"]
            c1 = pts[ci]
            ok = (2 * (ctr - c1).norm(dim=-1) < cfg["max_width"]) & (ctr[:, 2] > 0)
            parts.append((ci[ok], c1[ok], ctr[ok], cos[ok]))
            bar.update()
        cache.clear()
        if not parts:
            bar.close()
            return _empty_result(n_prop)
        cidx, c1, ctr, cos = (torch.cat(x) for x in zip(*parts))
        # stage 3: grasp classifier
        scores = []
        for s in range(0, len(c1), chunk):
            sl = slice(s, s + chunk)
            lg = self._grasp_logits(pts, feats, cand[cidx[sl]], c1[sl], ctr[sl], cos[sl], cache)
            scores.append(torch.sigmoid(lg))
            bar.update()
        bar.close()
        if not scores:
            return _empty_result(n_prop)
        score = torch.cat(scores)
        ok = score >= thr
        c1 = c1[ok].double().cpu().numpy()
        ctr = ctr[ok].double().cpu().numpy()
        cos = cos[ok].double().cpu().numpy()
        score = score[ok].double().cpu().numpy()
        c2 = 2 * ctr - c1
        centres, quats, widths = geometry.contacts_to_grasp(c1, c2, cos)
        valid = (widths < cfg["max_width"]) & (centres[:, 2] > 0) & (score >= thr)
        centres, quats, widths, score = centres[valid], quats[valid], widths[valid], score[valid]
        c1, c2 = c1[valid], c2[valid]
        n_before = len(score)
        kept = (grasp_nms(centres, quats, score, cfg["nms_dist"], cfg["nms_angle"]) if nms
                else np.argsort(-score, kind="stable"))
        if top_k is not None:
            kept = kept[:int(top_k)]
        return {"centers": centres[kept], "quaternions": quats[kept], "widths": widths[kept],
                "contacts": np.stack([c1[kept], c2[kept]], 1).reshape(-1, 2, 3),
                "scores": score[kept], "n_proposals": n_prop, "n_before_nms": n_before}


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



# --------------------------------------------------------------------------- checkpoints
def save_checkpoint(model: GPNet, path, extra: dict | None = None) -> Path:
    """Write ``{"kind": "gpnet", "config", "state_dict", "extra"}`` atomically."""
    if not isinstance(model, GPNet):
        raise ValueError(f"save_checkpoint: expected a GPNet, got {type(model).__name__}")
    return checkpoint.save(model, path, CHECKPOINT_KIND, extra)


def load_checkpoint(path, encoder_module: nn.Module | None = None,
                    map_location="cpu", payload: dict | None = None) -> tuple[GPNet, dict]:
    """(model, extra) from :func:`save_checkpoint`; ValueError on a bad file.

    ``encoder_module`` replaces the encoder that ``config["encoder"]`` would build
    (its weights still come from the checkpoint); ``payload``: the file already read
    (:func:`l2g.models.checkpoint.read`).
    """
    from l2g.models.encoders import legacy_encoder_kwargs

    def build(config):
        config = dict(config)
        config["encoder_kwargs"] = legacy_encoder_kwargs(config.get("encoder", "pointnet2"),
                                                         config.get("encoder_kwargs"))
        return GPNet(encoder_module=encoder_module, **config)

    return checkpoint.load(path, CHECKPOINT_KIND, build, map_location, payload=payload)


# --------------------------------------------------------------------------- small helpers
def _np(x) -> np.ndarray:
    if torch.is_tensor(x):
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=np.float64)


def proposal_labels(v_pt: np.ndarray, v_centre: np.ndarray, v_ok: np.ndarray,
                    anchors: np.ndarray, radius: float, label: str = "candidate") -> dict:
    """GPNet's proposal labels of one view (see the module's "Training targets").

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
