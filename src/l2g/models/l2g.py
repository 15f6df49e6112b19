"""The L2G model: encoder -> learned contact sampler -> grasp regressor -> grasp classifier.

Pipeline (DESIGN.md section 3), for one view cloud at a time:

1. The encoder (``l2g.models.encoders``) maps the normalised cloud (world frame divided
   by :data:`NORMALIZER`) to per-point features (N, 128) and a global feature (1152).
2. The contact sampler (SampleNet) generates M points from the global feature and
   projects them onto the cloud: during training softly (a softmax over the k nearest
   input points, temperature ``sigma = max(t^2, 0.01)`` with ``t`` learned), at test
   time hard (nearest input point, duplicates removed).  These are the first contacts c1.
3. For every contact, the features of its 100 nearest input points (ranked by
   distance) are aggregated by the original's ``w_avg``: a learned Conv2d
   128 -> 128 with kernel 1 x 100 followed by ReLU (:class:`NeighbourhoodConv`), one
   for the regressor, one for the classifier.
4. The regressor (128 -> 128, then 128 -> 256 -> 3 for c2 and 128 -> 256 -> 1 for the
   pitch cosine, both tanh) predicts the second contact c2 (absolute, normalised
   frame) and the pitch cosine; the grasp follows from ``geometry.contacts_to_grasp``.
5. The classifier scores a grasp from the c1 neighbourhood features plus an MLP
   (4 -> 64 -> 128, ReLU at its output) of (c2, cos) -- or of (c1, c2, cos) in the
   ``classifier_variant`` (thesis Table 5.4) -- then 128 -> 512 -> 256 -> 1.  As in
   the original, the grasp embedding is added to each of the 100 neighbour features
   before the classifier's pooling convolution and its ReLU (``classifier_fusion=
   "before_pool"``); ``"after_pool"`` adds it to the pooled feature instead.
6. ``init="kaiming"``: the regressor's and classifier's layers start kaiming-normal
   (fan in, ReLU gain) with zero bias, as the original's convolution wrappers do;
   ``"torch"`` keeps PyTorch's default.  The sampler keeps PyTorch's default in both.

Loss choices worth knowing (documented here, not in DESIGN.md):

* The sampler's targets (simplification loss) are the unique cloud points within
  3.5 mm of either end of each visible positive grasp (:func:`sampler_targets`).
* Contacts are matched to ground truth in world metres (:func:`match_targets`): the
  target of a contact is the positive grasp with its nearest end (either end).  The
  grasps are shuffled at every step (torch's generator, seeded per epoch by the
  training loop, so a resumed run is the same run), so the pitches of one contact pair,
  which share both ends, win the tie at random as in the original.  A grasp does not
  depend on the order of its contacts (``contacts_to_grasp`` canonicalises the closing
  axis), so matching the c2 end only changes which end the regressor must predict,
  not the target centre or orientation.
* ``L_centre`` is the mean Euclidean distance between predicted and target centres
  measured in the *normalised* frame (world metres divided by (0.11, 0.11, 0.22)),
  the frame the network works in; it is then of the same order as ``L_quat`` and the
  thesis weighting ``L_centre + 0.1 L_quat`` keeps both terms alive.
* ``L_quat`` is ``acos |<q, q*>|`` (half the rotation angle), the larger dot product of
  q* and its half-turn twin (the gripper is symmetric), clamped below 1 for finite
  gradients.
* The classifier is trained on the batch's ground-truth grasps (``cls_*``) with
  ``BCEWithLogits`` (the sigmoid is applied at prediction time).
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from l2g import geometry
from l2g.config import CLASSIFIER_FUSIONS, INITS
from l2g.data.views import CONTACT_TOLERANCE, NORMALIZER
from l2g.models import checkpoint

CHECKPOINT_KIND = "l2g"

_EPS = 1e-9
TIE_TOLERANCE = 1e-6   # metres: grasp ends this close to the nearest one tie in match_targets


# --------------------------------------------------------------------------- torch geometry
def _normalize_t(v: torch.Tensor, eps: float = 1e-12) -> torch.Tensor:
    """Unit vectors along the last axis (differentiable everywhere, zero stays ~zero)."""
    return v / torch.sqrt((v * v).sum(-1, keepdim=True) + eps)


def quat_multiply_torch(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Hamilton product of (..., 4) w,x,y,z quaternions (torch twin of geometry's)."""
    aw, ax, ay, az = a.unbind(-1)
    bw, bx, by, bz = b.unbind(-1)
    return torch.stack([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ], dim=-1)


def matrix_to_quat_torch(m: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotation matrices -> (..., 4) unit quaternions w,x,y,z with w >= 0.

    Shepperd's method like ``geometry.matrix_to_quat``: the best-conditioned of the
    four formulas is selected per matrix, gradients flow through the selected one.
    """
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    t = torch.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22,
                     1 - m00 + m11 - m22, 1 - m00 - m11 + m22], dim=-1)
    k = t.argmax(dim=-1, keepdim=True)
    s = torch.sqrt(torch.clamp(torch.gather(t, -1, k)[..., 0], min=_EPS)) * 2
    cands = torch.stack([
        torch.stack([s / 4, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s], -1),
        torch.stack([(m21 - m12) / s, s / 4, (m01 + m10) / s, (m02 + m20) / s], -1),
        torch.stack([(m02 - m20) / s, (m01 + m10) / s, s / 4, (m12 + m21) / s], -1),
        torch.stack([(m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, s / 4], -1),
    ], dim=-2)                                              # (..., 4 formulas, 4)
    q = torch.gather(cands, -2, k[..., None].expand(*k.shape[:-1], 1, 4))[..., 0, :]
    q = _normalize_t(q)
    return torch.where(q[..., :1] < 0, -q, q)


def contacts_to_grasp_torch(c1: torch.Tensor, c2: torch.Tensor, cos_pitch: torch.Tensor
                            ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Differentiable ``geometry.contacts_to_grasp``: (c1, c2, cos) -> (centres, quats, widths).

    Same conventions (GPNet pitch, canonical closing axis with X_z >= 0, palm above
    the contacts); world metres in, world metres out.
    """
    cos = torch.clamp(cos_pitch, -1.0, 1.0)
    centres = (c1 + c2) / 2
    diff = c2 - c1
    widths = torch.sqrt((diff * diff).sum(-1) + 1e-12)
    x = _normalize_t(diff)
    # Same canonical flip as geometry._pitch_tangents: X_z >= 0, a horizontal axis towards +x, then +y.
    horizontal = x[..., 2:3].abs() <= 1e-9
    tie = torch.where(x[..., 0:1].abs() > 1e-9, x[..., 0:1], x[..., 1:2])
    x = torch.where(torch.where(horizontal, tie < 0, x[..., 2:3] < 0), -x, x)
    up = torch.zeros_like(x)
    up[..., 2] = 1.0
    ty = torch.cross(up, x, dim=-1)
    vertical = (ty * ty).sum(-1, keepdim=True) < 1e-16
    ty = torch.where(vertical, torch.tensor([0.0, 1.0, 0.0], dtype=x.dtype, device=x.device), ty)
    ty = _normalize_t(ty)
    tz = _normalize_t(torch.cross(x, ty, dim=-1))
    sin = torch.sqrt(torch.clamp(1 - cos * cos, min=0.0) + 1e-12)
    z = _normalize_t(cos[..., None] * ty + sin[..., None] * tz)
    y = _normalize_t(torch.cross(z, x, dim=-1))
    rot = torch.stack([x, y, z], dim=-1)
    return centres, matrix_to_quat_torch(rot), widths


def quat_loss_torch(q: torch.Tensor, q_target: torch.Tensor) -> torch.Tensor:
    """Per-grasp ``acos |<q, q*>|`` with the gripper's half-turn symmetry (smaller angle)."""
    q = _normalize_t(q)
    qt = _normalize_t(q_target)
    half_turn = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=qt.dtype, device=qt.device)
    qt_flip = quat_multiply_torch(qt, half_turn.expand_as(qt))
    dot = torch.maximum((q * qt).sum(-1).abs(), (q * qt_flip).sum(-1).abs())
    return torch.acos(torch.clamp(dot, 0.0, 1.0 - 1e-6))


# --------------------------------------------------------------------------- sampler pieces
def _ops():
    from l2g.models import ops  # lazy: written by another module owner
    return ops


def soft_projection(query: torch.Tensor, points: torch.Tensor, k: int, sigma: torch.Tensor | float
                    ) -> torch.Tensor:
    """SampleNet soft projection of (B, M, 3) queries onto (B, N, 3) points.

    Each query becomes the average of its k nearest points weighted by
    ``softmax(-d^2 / sigma)``: the nearest point as sigma -> 0, their plain mean as
    sigma -> inf.  Differentiable in ``query`` and ``sigma``.
    """
    ops = _ops()
    k = min(int(k), points.shape[1])
    _, idx = ops.knn(query.detach(), points.detach(), k, exact=False)
    nbrs = ops.gather(points, idx)                                  # (B, M, k, 3)
    d2 = ((nbrs - query.unsqueeze(2)) ** 2).sum(-1)                 # (B, M, k)
    w = torch.softmax(-d2 / sigma, dim=-1)
    return (w.unsqueeze(-1) * nbrs).sum(dim=2)


def simplification_loss(generated: torch.Tensor, target: torch.Tensor,
                        gamma: float = 1.0, delta: float = 0.0) -> torch.Tensor:
    """SampleNet simplification loss of (M, 3) generated points against (P, 3) targets.

    ``mean_g min_t |g - t|^2 + max_g min_t |g - t|^2 + (gamma + delta M) mean_t min_g |t - g|^2``.
    """
    d2 = ((generated[:, None, :] - target[None, :, :]) ** 2).sum(-1)  # (M, P)
    g2t = d2.min(dim=1).values
    t2g = d2.min(dim=0).values
    return g2t.mean() + g2t.max() + (gamma + delta * generated.shape[0]) * t2g.mean()


def _mlp(sizes: list[int], last_act: bool = False) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2 or last_act:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class NeighbourhoodConv(nn.Module):
    """L2G's ``w_avg``: Conv2d(128, 128, kernel 1 x K) over the K distance-ranked neighbours + ReLU.

    Each output channel is a learned combination of every channel of every neighbour
    rank.  Computed as one matrix product of the flattened (K * C) neighbourhood with
    the kernel (the same numbers as the convolution).  Fewer than K neighbours (a cloud
    smaller than K points) repeat the farthest one.
    """

    def __init__(self, n_neighbours: int, channels: int = 128):
        super().__init__()
        self.conv = nn.Conv2d(channels, channels, kernel_size=(1, n_neighbours))
        self._kernel_cache: tuple[torch.Tensor, int, torch.Tensor] | None = None

    def kernel(self) -> torch.Tensor:
        """The conv weight as a (C_out, K * C_in) matrix, in the flattened neighbourhood's order.

        Without gradients the rearranged copy is kept while the weight is unchanged:
        the same tensor at the same in-place version (optimiser steps, ``copy_`` and
        ``load_state_dict`` bump it).  Edits through ``weight.data`` do not, and are
        not seen.  At inference the copy is so made once, not at every call.
        """
        w = self.conv.weight
        if (torch.is_grad_enabled() and w.requires_grad) or torch.is_inference_mode_enabled():
            return self._rearrange(w)
        cached = self._kernel_cache
        if cached is None or cached[0] is not w or cached[1] != w._version:
            # holding w keeps its storage alive, so a new weight cannot reuse the address
            self._kernel_cache = cached = (w, w._version, self._rearrange(w.detach()))
        return cached[2]

    @staticmethod
    def _rearrange(w: torch.Tensor) -> torch.Tensor:
        c_out, c_in, _, k = w.shape
        return w[:, :, 0, :].permute(0, 2, 1).reshape(c_out, k * c_in)

    def forward(self, nbr_feats: torch.Tensor, added: torch.Tensor | None = None,
                rows: torch.Tensor | None = None) -> torch.Tensor:
        """(..., K, C) features of the K nearest points, nearest first -> (..., C).

        ``added`` (..., C), optional: a feature added to every neighbour before the
        convolution (the original classifier's grasp embedding).  The convolution is
        linear before its ReLU, so it enters as one product with the kernel summed over
        the K ranks, the same numbers as adding it to each of the K rows.
        ``rows`` (R,), optional: output row r is neighbourhood ``rows[r]`` (grasps that
        share a first contact share its neighbourhood: convolved once, then repeated).
        """
        c_out, c_in, _, k = self.conv.weight.shape
        if nbr_feats.shape[-2] < k:
            pad = nbr_feats[..., -1:, :].expand(*nbr_feats.shape[:-2], k - nbr_feats.shape[-2], c_in)
            nbr_feats = torch.cat([nbr_feats, pad], dim=-2)
        flat = nbr_feats.reshape(*nbr_feats.shape[:-2], k * c_in)
        pre = F.linear(flat, self.kernel(), self.conv.bias)
        if rows is not None:
            pre = pre[..., rows, :]
        if added is not None:
            pre = pre + F.linear(added, self.conv.weight[:, :, 0, :].sum(-1))
        return F.relu(pre)


def sampler_targets(points: torch.Tensor, pos_contacts: torch.Tensor, tol: float = CONTACT_TOLERANCE
                    ) -> torch.Tensor:
    """The sampler's targets: the unique cloud points within ``tol`` of either end of a grasp.

    ``points`` (N, 3) and ``pos_contacts`` (P, 2, 3) in metres (the view's positive
    grasps).  When no point is that close (a sparse subsample), the nearest point of
    each visible first contact is used instead.
    """
    ends = pos_contacts.reshape(-1, 3)
    d = torch.cdist(points, ends)                                   # (N, 2P)
    near = (d <= tol).any(dim=1)
    if near.any():
        return points[near]
    return points[torch.unique(torch.cdist(pos_contacts[:, 0], points).argmin(dim=1))]


def match_targets(c1: torch.Tensor, pos_contacts: torch.Tensor,
                  generator: torch.Generator | None = None) -> torch.Tensor:
    """Index of the target grasp of each contact: the grasp with the nearest end (either one).

    ``c1`` (M, 3), ``pos_contacts`` (P, 2, 3), metres.  The grasps are shuffled first,
    so a tie (the pitches of one contact pair share both ends) is broken at random.
    """
    perm = torch.randperm(pos_contacts.shape[0], generator=generator, device=pos_contacts.device)
    ends = pos_contacts[perm].reshape(-1, 3)                        # (2P, 3): c1, c2, c1, ...
    d = torch.cdist(c1.detach(), ends)
    # Ends within TIE_TOLERANCE of the nearest count as tied (stored contacts of one pair
    # may differ in the last bits): the first of them in the shuffled order wins.
    tied = d <= d.min(dim=1, keepdim=True).values + TIE_TOLERANCE
    nearest = tied.to(torch.uint8).argmax(dim=1)                    # first True
    return perm[nearest // 2]                                       # the grasp of that end


# --------------------------------------------------------------------------- model
# classifier_fusion and init take the values of l2g.config.CLASSIFIER_FUSIONS / INITS
# (the parameters' choices, defined there once).  Checkpoints without these keys were
# built as after_pool / torch.
LEGACY_CONFIG = {"classifier_fusion": "after_pool", "init": "torch"}


class L2G(nn.Module):
    """Learning2Grasp: end-to-end contact sampling, grasp regression and classification.

    See the module docstring for the architecture and the loss.  ``encoder`` names an
    encoder for ``l2g.models.encoders.build_encoder``; pass a (pretrained) module as
    ``encoder_module`` to use it instead (``encoder`` should then name its
    architecture, so that checkpoints can rebuild it).
    """

    def __init__(self, encoder: str = "deco", n_samples: int = 500, project_k: int = 10,
                 neighbourhood: int = 100, classifier_variant: bool = False,
                 w_simp: float = 10.0, w_proj: float = 1.0, w_reg: float = 1.0,
                 w_quat: float = 0.1, w_cls: float = 1.0, max_width: float = 0.085,
                 score_threshold: float = 0.5, simp_gamma: float = 1.0, simp_delta: float = 0.0,
                 classifier_fusion: str = "before_pool", init: str = "kaiming",
                 encoder_kwargs: dict | None = None, encoder_module: nn.Module | None = None):
        super().__init__()
        if not isinstance(encoder, str):
            raise ValueError("encoder must be an encoder name; pass a module as encoder_module=")
        if n_samples < 1 or project_k < 1 or neighbourhood < 1:
            raise ValueError("n_samples, project_k and neighbourhood must be >= 1")
        self.config: dict[str, Any] = dict(
            encoder=encoder, n_samples=int(n_samples), project_k=int(project_k),
            neighbourhood=int(neighbourhood), classifier_variant=bool(classifier_variant),
            w_simp=float(w_simp), w_proj=float(w_proj), w_reg=float(w_reg),
            w_quat=float(w_quat), w_cls=float(w_cls), max_width=float(max_width),
            score_threshold=float(score_threshold), simp_gamma=float(simp_gamma),
            simp_delta=float(simp_delta), classifier_fusion=str(classifier_fusion),
            init=str(init))
        if classifier_fusion not in CLASSIFIER_FUSIONS:
            raise ValueError(f"classifier_fusion must be one of {CLASSIFIER_FUSIONS}, got {classifier_fusion!r}")
        if init not in INITS:
            raise ValueError(f"init must be one of {INITS}, got {init!r}")
        from l2g.models.encoders import build_encoder, recorded_encoder_kwargs
        if encoder_module is None:
            encoder_module = build_encoder(encoder, **(encoder_kwargs or {}))
        # The encoder's own settings travel with the checkpoint (e.g. DeCo's graph mode
        # and local convolution), defaults included: see encoders.LEGACY_DEFAULTS.
        self.config["encoder_kwargs"] = recorded_encoder_kwargs(encoder_module, encoder_kwargs)
        self.encoder = encoder_module
        feat = 128
        # Contact sampler (SampleNet).
        self.sampler = _mlp([1152, 256, 256, 256, 3 * n_samples])
        self.temperature = nn.Parameter(torch.tensor(1.0))          # t, sigma = max(t^2, 0.01)
        # Regressor.
        self.reg_pool = NeighbourhoodConv(neighbourhood, feat)
        self.reg_shared = _mlp([feat, feat], last_act=True)
        self.reg_c2 = _mlp([feat, 256, 3])
        self.reg_cos = _mlp([feat, 256, 1])
        # Classifier.
        self.cls_pool = NeighbourhoodConv(neighbourhood, feat)
        self.cls_grasp_mlp = _mlp([7 if classifier_variant else 4, 64, feat], last_act=True)
        self.cls_head = _mlp([feat, 512, 256, 1])
        self.register_buffer("normalizer", torch.tensor(NORMALIZER, dtype=torch.float32),
                             persistent=False)
        if init == "kaiming":
            # The original's regressor and classifier layers (its Conv1d / Conv2d wrappers):
            # kaiming_normal_ (fan in, ReLU gain) and zero bias.  The sampler keeps
            # PyTorch's default, as in the original's SampleNet.
            for head in (self.reg_pool, self.reg_shared, self.reg_c2, self.reg_cos,
                         self.cls_pool, self.cls_grasp_mlp, self.cls_head):
                for m in head.modules():
                    if isinstance(m, (nn.Linear, nn.Conv2d)):
                        nn.init.kaiming_normal_(m.weight)
                        nn.init.zeros_(m.bias)

    # ----------------------------------------------------------------- building blocks
    @property
    def sigma(self) -> torch.Tensor:
        return torch.clamp(self.temperature ** 2, min=0.01)

    def _device(self) -> torch.device:
        return self.normalizer.device

    def _encode(self, xyz: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(N, 3) normalised cloud -> point features (1, N, 128), global feature (1, 1152)."""
        return self.encoder(xyz[None])

    def _generate(self, global_feat: torch.Tensor) -> torch.Tensor:
        """Global feature (1, 1152) -> (1, M, 3) generated points (normalised frame)."""
        return self.sampler(global_feat).view(1, self.config["n_samples"], 3)

    def _neighbour_feats(self, contacts: torch.Tensor, xyz: torch.Tensor,
                         point_feats: torch.Tensor) -> torch.Tensor:
        """Features (1, C, K, 128) of the K nearest cloud points of (C, 3) contacts."""
        ops = _ops()
        k = min(self.config["neighbourhood"], xyz.shape[0])
        _, idx = ops.knn(contacts[None].detach(), xyz[None].detach(), k, exact=False)
        return ops.gather(point_feats, idx)

    def _regress(self, nbr: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Neighbour features (1, C, K, 128) -> c2 (C, 3) normalised, cos (C,)."""
        h = self.reg_shared(self.reg_pool(nbr))[0]
        return torch.tanh(self.reg_c2(h)), torch.tanh(self.reg_cos(h))[:, 0]

    def _classify(self, nbr: torch.Tensor, c1: torch.Tensor, c2: torch.Tensor,
                  cos: torch.Tensor, rows: torch.Tensor | None = None) -> torch.Tensor:
        """Logits (C,) of grasps given as normalised contacts and pitch cosines; ``nbr``
        holds the neighbourhood of each grasp's c1, or (with ``rows``, (C,)) of each
        distinct c1, grasp i reading ``nbr[:, rows[i]]``."""
        grasp = [c2, cos[:, None]]
        if self.config["classifier_variant"]:
            grasp.insert(0, c1)
        emb = self.cls_grasp_mlp(torch.cat(grasp, dim=-1))
        if self.config["classifier_fusion"] == "before_pool":
            h = self.cls_pool(nbr, added=emb[None], rows=rows)[0]
        else:
            h = self.cls_pool(nbr, rows=rows)[0] + emb
        return self.cls_head(h)[:, 0]

    def _classify_contacts(self, c1: torch.Tensor, c2: torch.Tensor, cos: torch.Tensor,
                           xyz: torch.Tensor, point_feats: torch.Tensor) -> torch.Tensor:
        """Logits (C,) of grasps on a cloud: the pitches of one contact pair share c1, so
        each distinct c1's neighbourhood is gathered and convolved once (ground-truth sets
        hold ~2.5 grasps per first contact; the same numbers as one per grasp)."""
        distinct, rows = torch.unique(c1.detach(), dim=0, return_inverse=True)
        return self._classify(self._neighbour_feats(distinct, xyz, point_feats), c1, c2, cos, rows=rows)

    # ----------------------------------------------------------------- training
    def loss(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Losses of one view (CONTRACTS.md training batch, no batch dimension)."""
        dev = self._device()
        b = {k: v.to(dev, torch.float32) for k, v in batch.items() if torch.is_tensor(v)}
        norm = self.normalizer
        points = b["points"]
        if points.ndim != 2 or points.shape[0] < 1:
            raise ValueError(f"batch['points'] must be (N, 3) with N >= 1, got {tuple(points.shape)}")
        xyz = points / norm
        point_feats, global_feat = self._encode(xyz)
        generated = self._generate(global_feat)                      # (1, M, 3)
        sigma = self.sigma
        projected = soft_projection(generated, xyz[None], self.config["project_k"], sigma)[0]
        zero = projected.sum() * 0.0

        pos_contacts = b["pos_contacts"].reshape(-1, 2, 3)
        n_pos = pos_contacts.shape[0]
        if not (b["pos_cos"].numel() == b["pos_centers"].numel() // 3
                == b["pos_quats"].numel() // 4 == n_pos):
            raise ValueError("batch: pos_contacts, pos_cos, pos_centers and pos_quats differ in length")
        if n_pos > 0:
            l_simp = simplification_loss(generated[0], sampler_targets(points, pos_contacts) / norm,
                                         self.config["simp_gamma"], self.config["simp_delta"])
            # Each soft contact regresses to the grasp with its nearest end (see match_targets).
            c1_world = projected * norm
            pair = match_targets(c1_world, pos_contacts)
            t_centres = b["pos_centers"].reshape(-1, 3)[pair]
            t_quats = b["pos_quats"].reshape(-1, 4)[pair]
            c2_n, cos = self._regress(self._neighbour_feats(projected, xyz, point_feats))
            centres, quats, _ = contacts_to_grasp_torch(c1_world, c2_n * norm, cos)
            l_centre = torch.sqrt((((centres - t_centres) / norm) ** 2).sum(-1) + 1e-12).mean()
            l_quat = quat_loss_torch(quats, t_quats).mean()
        else:
            l_simp = l_centre = l_quat = zero

        cls_contacts = b.get("cls_contacts", torch.zeros(0, 2, 3, device=dev)).reshape(-1, 2, 3)
        if cls_contacts.shape[0] > 0:
            labels = b["cls_labels"].reshape(-1)
            if not (labels.shape[0] == b["cls_cos"].numel() == cls_contacts.shape[0]):
                raise ValueError("batch: cls_contacts, cls_cos and cls_labels differ in length")
            cc1, cc2 = cls_contacts[:, 0] / norm, cls_contacts[:, 1] / norm
            logits = self._classify_contacts(cc1, cc2, b["cls_cos"].reshape(-1), xyz, point_feats)
            bce = F.binary_cross_entropy_with_logits(logits, labels)
            with torch.no_grad():
                pred = (logits >= 0).float()
                acc = (pred == labels).float().mean()
                n_true = labels.sum()
                recall = (pred * labels).sum() / n_true if n_true > 0 else torch.tensor(float("nan"))
        else:
            bce = zero
            acc = recall = torch.tensor(float("nan"))

        c = self.config
        total = (c["w_simp"] * l_simp + c["w_proj"] * sigma
                 + c["w_reg"] * (l_centre + c["w_quat"] * l_quat) + c["w_cls"] * bce)
        return {"total": total, "simplification": l_simp, "projection": sigma,
                "centre": l_centre, "quat": l_quat, "bce": bce,
                "sigma": sigma.detach(), "cls_accuracy": acc.detach().to(dev),
                "cls_recall": recall.detach().to(dev)}

    # ----------------------------------------------------------------- inference
    @torch.no_grad()
    def score_grasps(self, points_world, contacts, cos) -> np.ndarray:
        """Classifier scores (C,) in [0, 1] of given grasps on one (P, 3) world-frame cloud.

        ``contacts`` (C, 2, 3) world frame, c1 first (the contact whose neighbourhood the
        classifier reads); ``cos`` (C,) their pitch cosines (:mod:`l2g.geometry`).  These
        are the scores :meth:`predict` gives its own grasps, here for grasps from elsewhere
        (annotations, another planner).
        """
        pts = _world_points(points_world)
        contacts = np.asarray(contacts, dtype=np.float64)
        cos = np.asarray(cos, dtype=np.float64).reshape(-1)
        if pts.shape[0] == 0:
            raise ValueError("points_world must hold at least one point")
        if contacts.ndim != 3 or contacts.shape[1:] != (2, 3) or len(cos) != len(contacts):
            raise ValueError(f"contacts must be (C, 2, 3) and cos (C,), got {contacts.shape} and {cos.shape}")
        if len(contacts) == 0:
            return np.zeros(0)
        was_training = self.training
        self.eval()
        try:
            dev = self._device()
            f = lambda a: torch.as_tensor(a, dtype=torch.float32, device=dev)  # noqa: E731
            xyz = f(pts) / self.normalizer
            c1, c2 = f(contacts[:, 0]) / self.normalizer, f(contacts[:, 1]) / self.normalizer
            point_feats, _ = self._encode(xyz)
            logits = self._classify_contacts(c1, c2, f(cos), xyz, point_feats)
        finally:
            self.train(was_training)
        return torch.sigmoid(logits).double().cpu().numpy()

    @torch.no_grad()
    def predict(self, points_world, top_k: int | None = None) -> dict[str, np.ndarray]:
        """Grasps for one (P, 3) world-frame cloud (numpy or tensor), CONTRACTS.md format.

        Hard-matched sampled contacts (duplicates removed) -> regressed grasps ->
        classifier scores; keeps score >= threshold, width < max_width, centre z > 0,
        sorted by score (descending), at most ``top_k``.  No NMS.
        """
        pts = _world_points(points_world)
        if pts.shape[0] == 0:
            return _empty_prediction()
        was_training = self.training
        self.eval()
        try:
            dev = self._device()
            xyz = torch.as_tensor(pts, dtype=torch.float32, device=dev) / self.normalizer
            point_feats, global_feat = self._encode(xyz)
            generated = self._generate(global_feat)
            _, nn_idx = _ops().knn(generated, xyz[None], 1, exact=False)
            idx = torch.unique(nn_idx.reshape(-1))                    # duplicates removed
            c1_n = xyz[idx]
            nbr = self._neighbour_feats(c1_n, xyz, point_feats)
            c2_n, cos = self._regress(nbr)
            scores = torch.sigmoid(self._classify(nbr, c1_n, c2_n, cos))
        finally:
            self.train(was_training)
        c1 = pts[idx.cpu().numpy()]
        c2 = c2_n.double().cpu().numpy() * np.asarray(NORMALIZER)
        cos_np = cos.double().cpu().numpy()
        scores_np = scores.double().cpu().numpy()
        centres, quats, widths = geometry.contacts_to_grasp(c1, c2, cos_np)
        keep = ((scores_np >= self.config["score_threshold"])
                & (widths < self.config["max_width"]) & (centres[:, 2] > 0))
        order = np.flatnonzero(keep)[np.argsort(-scores_np[keep], kind="stable")]
        if top_k is not None:
            order = order[:max(int(top_k), 0)]
        return {"centers": centres[order], "quaternions": quats[order], "widths": widths[order],
                "contacts": np.stack([c1[order], c2[order]], axis=1).reshape(-1, 2, 3),
                "scores": scores_np[order]}


def _world_points(points_world) -> np.ndarray:
    """A (P, 3) world-frame cloud (numpy or tensor) as float64 numpy; ValueError otherwise."""
    pts = np.asarray(points_world.detach().cpu() if torch.is_tensor(points_world)
                     else points_world, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points_world must be (P, 3), got {pts.shape}")
    return pts


def _empty_prediction() -> dict[str, np.ndarray]:
    return {"centers": np.zeros((0, 3)), "quaternions": np.zeros((0, 4)), "widths": np.zeros(0),
            "contacts": np.zeros((0, 2, 3)), "scores": np.zeros(0)}


# --------------------------------------------------------------------------- checkpoints
def save_checkpoint(model: L2G, path: str | os.PathLike, extra: dict | None = None) -> Path:
    """Write ``{"kind": "l2g", config, state_dict, extra}`` atomically (``l2g.models.checkpoint``)."""
    if not isinstance(model, L2G):
        raise ValueError(f"save_checkpoint expects an L2G model, got {type(model).__name__}")
    return checkpoint.save(model, path, CHECKPOINT_KIND, extra)


def load_checkpoint(path: str | os.PathLike, map_location="cpu",
                    expected_config: dict | None = None, payload: dict | None = None) -> tuple[L2G, dict]:
    """Rebuild an L2G model from :func:`save_checkpoint`'s file -> (model, extra).

    ``payload``: the file already read (:func:`l2g.models.checkpoint.read`).  Raises
    ``ValueError`` when the file is missing or unreadable, is not an L2G checkpoint,
    its config differs from ``expected_config`` on any key given there, or its weights
    do not fit the architecture its config describes.
    """
    return checkpoint.load(path, CHECKPOINT_KIND, lambda config: L2G(**_upgrade_config(config)),
                           map_location, expected_config, payload)


def _upgrade_config(config: dict) -> dict:
    """A saved config with the options it predates set as they were then: the
    classifier's fusion and init (:data:`LEGACY_CONFIG`) and the encoder's options."""
    from l2g.models.encoders import legacy_encoder_kwargs
    config = {**LEGACY_CONFIG, **config}
    config["encoder_kwargs"] = legacy_encoder_kwargs(config.get("encoder", "deco"),
                                                     config.get("encoder_kwargs"))
    return config
