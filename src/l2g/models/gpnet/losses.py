"""GPNet's loss terms, on network outputs and the targets of :mod:`.targets`.

Loss = BCE(proposal) + BCE(grasp) + w_angle * angle + offset, the offset term being the
squared error summed over x, y, z (in units of ``positive_radius``), averaged; the angle
term is GPNet's multi-angle loss (:func:`angle_loss`).
"""
from __future__ import annotations

import torch
import torch.nn.functional as F


def proposal_loss(logits: torch.Tensor, labels: torch.Tensor
                  ) -> tuple[torch.Tensor, torch.Tensor]:
    """BCE of the proposal classifier and its accuracy (a logit of 0 reads as negative,
    as inference keeps a proposal only when its score is above the threshold)."""
    loss = F.binary_cross_entropy_with_logits(logits, labels)
    return loss, ((logits > 0) == (labels > 0.5)).float().mean()


def grasp_loss(logits: torch.Tensor, labels: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """BCE of the grasp classifier and its accuracy (a logit of 0 reads as positive, as
    inference keeps a grasp whose score reaches the threshold)."""
    loss = F.binary_cross_entropy_with_logits(logits, labels)
    return loss, ((logits >= 0) == (labels > 0.5)).float().mean()


def offset_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Squared error of (P, 3) offsets summed over x, y, z, averaged over proposals."""
    return ((pred - target) ** 2).sum(-1).mean()


def angle_loss(pred: torch.Tensor, row: torch.Tensor, target: torch.Tensor, eps: float
               ) -> torch.Tensor:
    """GPNet's multi-angle loss: per row, (1 - eps (M+1)/M) min_j d_j + eps/M sum_j d_j.

    ``pred`` (P,) pitch cosines; ``target[j]`` is one acceptable cosine of row ``row[j]``
    (M of them for a row, d_j their squared errors); a row without one adds 0.
    """
    n = pred.shape[0]
    d = (pred[row] - target) ** 2
    m = torch.bincount(row, minlength=n).clamp_min(1).to(pred.dtype)
    dmin = torch.full((n,), float("inf"), dtype=pred.dtype, device=pred.device)
    dmin = dmin.scatter_reduce(0, row, d, reduce="amin", include_self=True)
    dsum = torch.zeros(n, dtype=pred.dtype, device=pred.device).index_add(0, row, d)
    dmin = torch.where(torch.isinf(dmin), torch.zeros_like(dmin), dmin)
    return ((1 - eps * (m + 1) / m) * dmin + eps / m * dsum).mean()


def total_loss(proposal: torch.Tensor, grasp: torch.Tensor, angle: torch.Tensor,
               offset: torch.Tensor, w_angle: float) -> torch.Tensor:
    """The training loss: proposal + grasp + w_angle * angle + offset."""
    return proposal + grasp + w_angle * angle + offset
