"""GPNet's network: point features, neighbourhoods, slot pools and the three heads.

Proposal features
    A proposal (contact, anchor) is described by the encoder's point features of a
    neighbourhood of its contact (``local_k`` = 100 points whose distance to the contact,
    inflated by ``1 + |cos|`` of the angle to the anchor-to-contact direction, is below
    ``local_radius`` = 11 mm; missing slots repeat the contact) plus an MLP embedding of
    the anchor added to every neighbour, reduced by a learned weighting of the
    neighbourhood slots (GPNet's ``Conv2d(128, 128, (1, 100))``).  GPNet fills the slots
    in storage order; we rank them by that distance so that each learned slot weight has
    a fixed meaning (deviation).  The anchor embedding sees the anchor position
    (normalised, as GPNet) and its offset from the contact.

Heads (no BatchNorm)
    proposal classifier: own neighbourhood weighting -> 512 -> 256 -> 1;
    regressor: own weighting -> 512 -> (256 -> 3 offset, 256 -> 1 pitch cosine), both
    tanh; the grasp centre is ``anchor + positive_radius * offset``;
    grasp classifier: neighbourhood of the contact along the contact-to-centre
    direction + MLP embedding of (centre, centre - contact, cos) -> 512 -> 256 -> 1.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch
import torch.nn as nn
import torch.nn.functional as F

from l2g.data.views import NORMALIZER
from l2g.models import ops


# --------------------------------------------------------------------------- neighbourhoods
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


# --------------------------------------------------------------------------- layers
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


# --------------------------------------------------------------------------- the network
@dataclass
class Cloud:
    """One cloud's tensors that the heads read (:meth:`GPNetNetwork.encode`)."""

    pts: torch.Tensor            # (N, 3) metres
    feats: torch.Tensor          # (N, 128) point features
    cand: torch.Tensor           # (N, 2 local_k) candidates of each point's neighbourhood
    cache: dict = field(default_factory=dict)   # each pool's per-point table, once per cloud


class GPNetNetwork(nn.Module):
    """The encoder and GPNet's heads, with the forward pieces training and inference share.

    ``config`` needs ``local_k``, ``local_radius``, ``head_width``, ``gate`` and
    ``max_width`` (:class:`l2g.models.gpnet.GPNet`'s config has them); the encoder maps a
    (1, N, 3) cloud to (1, N, 128) point features.
    """

    def __init__(self, encoder: nn.Module, config: dict):
        super().__init__()
        self.config = config
        self.encoder = encoder
        c, k = 128, int(config["local_k"])
        h0, h1, h2 = (max(1, round(v * float(config["head_width"]))) for v in (64, 512, 256))
        self.anchor_embed = _mlp(6, h0, c)                 # GPNet's GridFeat (shared)
        self.grasp_embed = _mlp(7, h0, c)                  # GPNet's gridAngleFeat
        self.prop_pool, self.reg_pool, self.cls_pool = (_SlotPool(k, c, c) for _ in range(3))
        self.prop_head = nn.Sequential(_mlp(c, h1), _mlp(h1, h2, 1, last_relu=False))
        self.reg_trunk = _mlp(c, h1)
        self.offset_head = _mlp(h1, h2, 3, last_relu=False)
        self.cos_head = _mlp(h1, h2, 1, last_relu=False)
        self.cls_head = nn.Sequential(_mlp(c, h1), _mlp(h1, h2, 1, last_relu=False))
        self.register_buffer("_normalizer", torch.tensor(NORMALIZER, dtype=torch.float32),
                             persistent=False)

    @property
    def device(self) -> torch.device:
        return next(self.parameters()).device

    def point_features(self, pts: torch.Tensor) -> torch.Tensor:
        """(N, 3) cloud in metres -> (N, 128) encoder features."""
        feats, _ = self.encoder((pts / self._normalizer)[None])
        if feats.ndim != 3 or feats.shape[1] != pts.shape[0] or feats.shape[2] != 128:
            raise ValueError(f"GPNet: encoder returned point features {tuple(feats.shape)}, "
                             f"expected (1, {pts.shape[0]}, 128)")
        return feats[0]

    def candidates(self, queries: torch.Tensor, pts: torch.Tensor) -> torch.Tensor:
        """(Q, 2 local_k) nearest cloud points of each query, the pool of its neighbourhood."""
        return _knn(queries, pts, 2 * int(self.config["local_k"]))

    def encode(self, pts: torch.Tensor) -> Cloud:
        """The :class:`Cloud` of (N, 3) points: their features, then their candidates."""
        feats = self.point_features(pts)
        return Cloud(pts, feats, self.candidates(pts, pts))

    def proposal_logits(self, cloud: Cloud, cidx: torch.Tensor, anchors: torch.Tensor
                        ) -> torch.Tensor:
        """(P,) proposal classifier logits of contacts ``cloud.pts[cidx]`` with ``anchors``."""
        c = cloud.pts[cidx]
        idx = self._local(cloud.pts, c, anchors, cloud.cand[cidx])
        emb = self._anchor_embedding(c, anchors)
        h = self._pool(self.prop_pool, cloud, idx, emb, "prop")
        return self.prop_head(h)[:, 0]

    def regress(self, cloud: Cloud, cidx: torch.Tensor, anchors: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor]:
        """Offsets (P, 3; in units of ``positive_radius``) and pitch cosines (P,) of the
        proposals (contact ``cloud.pts[cidx]``, anchor)."""
        c = cloud.pts[cidx]
        idx = self._local(cloud.pts, c, anchors, cloud.cand[cidx])
        emb = self._anchor_embedding(c, anchors)
        h = self.reg_trunk(self._pool(self.reg_pool, cloud, idx, emb, "reg"))
        return torch.tanh(self.offset_head(h)), torch.tanh(self.cos_head(h))[:, 0]

    def grasp_logits(self, cloud: Cloud, cand: torch.Tensor, c1: torch.Tensor,
                     centres: torch.Tensor, cos: torch.Tensor) -> torch.Tensor:
        """(G,) grasp classifier logits of grasps (contact ``c1``, centre, pitch cosine);
        ``cand``: the :meth:`candidates` of each ``c1``."""
        idx = self._local(cloud.pts, c1, centres, cand)
        emb = self._grasp_embedding(c1, centres, cos)
        h = self._pool(self.cls_pool, cloud, idx, emb, "cls")
        return self.cls_head(h)[:, 0]

    def _local(self, pts, contacts, toward, cand) -> torch.Tensor:
        return _neighbourhood(pts, contacts, toward, cand, self.config["local_k"],
                              self.config["local_radius"])

    def _anchor_embedding(self, contacts: torch.Tensor, anchors: torch.Tensor) -> torch.Tensor:
        x = torch.cat([anchors / self._normalizer,
                       (anchors - contacts) / self.config["gate"]], -1)
        return self.anchor_embed(x)

    def _grasp_embedding(self, c1: torch.Tensor, centres: torch.Tensor, cos: torch.Tensor
                         ) -> torch.Tensor:
        x = torch.cat([centres / self._normalizer,
                       (centres - c1) / (self.config["max_width"] / 2), cos[:, None]], -1)
        return self.grasp_embed(x)

    def _pool(self, pool: _SlotPool, cloud: Cloud, idx, emb, name: str) -> torch.Tensor:
        table = None
        if pool.use_table(cloud.feats.shape[0], idx.shape[0]):
            if name not in cloud.cache:
                cloud.cache[name] = pool.table(cloud.feats)
            table = cloud.cache[name]
        return pool(cloud.feats, idx, emb, table=table)
