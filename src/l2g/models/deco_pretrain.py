"""DeCo self-supervised pretraining: denoising (local branch) + contrast (global branch).

DeCo (Alberti et al.) pretrains its two encoder branches with two pretext tasks,
both computed at every step on the same batch of shapes:

* **Denoising** (local branch + ``denoise_head``): Gaussian noise of standard
  deviation ``sigma = 0.02`` is added to shapes normalised to the unit sphere; the
  network predicts the clean points (noisy + predicted displacement); the loss is the
  mean squared error to the clean points (mean over points and coordinates).
* **Contrast** (DGCNN global branch + ``projector`` 1024 -> 512 -> 128): two
  augmented views of every shape (:func:`augment_contrastive`: remove the 512 points
  nearest a random centroid, rotation about the vertical z axis, scale U[0.8, 1.25]
  with probability 0.5, jitter N(0, 0.01^2) clipped at 0.05), SimCLR's NT-Xent loss
  at temperature 0.5, or SupCon when labels are given.

Optimiser Adam, lr 1e-3.  Everything random is drawn from the ``seed`` (a numpy
Generator for sampling and augmentation, a torch Generator for the noise), so a run
is deterministic on CPU for a given seed and starting weights.

Also here: checkpoints of any encoder (:func:`save_encoder`, :func:`load_encoder`)
and a linear-probe evaluation of frozen global features
(:func:`extract_global_features`, :func:`linear_probe`).
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import torch
import torch.nn.functional as F

from . import checkpoint
from .encoders import ENCODERS, DeCoEncoder, PointEncoder, legacy_encoder_kwargs

__all__ = [
    "normalize_unit_sphere",
    "sample_points",
    "augment_contrastive",
    "denoising_loss",
    "nt_xent",
    "contrastive_loss",
    "pretrain",
    "save_encoder",
    "load_encoder",
    "extract_global_features",
    "linear_probe",
]

CHECKPOINT_KIND = "encoder"


# ------------------------------------------------------------------------ data helpers


def _check_cloud(points, name: str = "points", min_points: int = 1) -> np.ndarray:
    p = np.asarray(points)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3), got {p.shape}")
    if len(p) < min_points:
        raise ValueError(f"{name} needs at least {min_points} points, got {len(p)}")
    if not np.isfinite(p).all():
        raise ValueError(f"{name} contains NaN or inf")
    return p.astype(np.float32, copy=False)


def normalize_unit_sphere(points: np.ndarray) -> np.ndarray:
    """Centre on the centroid and scale so the farthest point is at distance 1."""
    p = _check_cloud(points)
    p = p - p.mean(0)
    r = float(np.sqrt((p * p).sum(1).max()))
    return (p / r if r > 0 else p).astype(np.float32)


def sample_points(points: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` points of the cloud: without replacement when it has enough, else with."""
    p = _check_cloud(points)
    idx = rng.choice(len(p), n, replace=len(p) < n)
    return p[idx]


def augment_contrastive(points: np.ndarray, rng: np.random.Generator, n_remove: int = 512,
                        rotate: bool = True, scale_range: tuple[float, float] = (0.8, 1.25),
                        scale_p: float = 0.5, jitter_sigma: float = 0.01,
                        jitter_clip: float = 0.05) -> np.ndarray:
    """One DeCo contrastive view of ``points (N, 3)`` -> ``(N - r, 3)`` float32.

    1. Remove the ``r = min(n_remove, N // 4)`` points nearest a centroid chosen
       uniformly among the points (the others keep their order).
    2. Rotate about the vertical z axis by an angle U[0, 2 pi) (``rotate``).
    3. With probability ``scale_p``, scale isotropically by U(``scale_range``).
    4. Add Gaussian jitter of std ``jitter_sigma`` clipped to +/- ``jitter_clip``.
    """
    p = _check_cloud(points, min_points=2)
    n = len(p)
    r = min(int(n_remove), n // 4)
    if r > 0:
        centre = p[rng.integers(n)]
        d2 = ((p - centre) ** 2).sum(1)
        keep = np.ones(n, dtype=bool)
        keep[np.argpartition(d2, r - 1)[:r]] = False
        p = p[keep]
    if rotate:
        a = rng.uniform(0.0, 2.0 * np.pi)
        c, s = np.cos(a), np.sin(a)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], dtype=np.float32)
        p = p @ rot.T
    if rng.random() < scale_p:
        p = p * np.float32(rng.uniform(*scale_range))
    if jitter_sigma > 0:
        p = p + np.clip(rng.normal(0.0, jitter_sigma, p.shape), -jitter_clip, jitter_clip)
    return p.astype(np.float32)


# ------------------------------------------------------------------------------ losses


def _require_deco(encoder) -> DeCoEncoder:
    if not isinstance(encoder, DeCoEncoder):
        raise ValueError(f"DeCo pretraining needs a DeCoEncoder, got {type(encoder).__name__}")
    return encoder


def denoising_loss(encoder: DeCoEncoder, clean: torch.Tensor, sigma: float = 0.02,
                   generator: torch.Generator | None = None) -> torch.Tensor:
    """MSE between ``encoder.denoise(clean + N(0, sigma^2))`` and ``clean (B, N, 3)``.

    ``clean`` should already be normalised to the unit sphere (``pretrain`` does it).
    The noise is drawn on the CPU from ``generator`` (then moved to the device), so
    it is reproducible everywhere.
    """
    enc = _require_deco(encoder)
    clean = enc.validate(clean)
    noise = torch.randn(clean.shape, generator=generator, dtype=clean.dtype)
    noisy = clean + sigma * noise.to(clean.device)
    return F.mse_loss(enc.denoise(noisy), clean)


def nt_xent(z1: torch.Tensor, z2: torch.Tensor, temperature: float = 0.5,
            labels: torch.Tensor | None = None) -> torch.Tensor:
    """SimCLR NT-Xent on embeddings ``z1, z2 (B, D)`` (row i of both = one shape).

    The 2B embeddings are L2-normalised; for each one, the other view of the same
    shape is the positive and the remaining 2B - 2 are negatives.  With ``labels
    (B,)`` it is SupCon (Khosla et al., "L_out"): every other embedding of the same
    label is a positive, and the loss averages -log p over the positives.
    """
    if z1.shape != z2.shape or z1.dim() != 2:
        raise ValueError(f"nt_xent: need two (B, D) embeddings, got {tuple(z1.shape)}, {tuple(z2.shape)}")
    B = z1.shape[0]
    if B < 2:
        raise ValueError(f"contrastive loss needs at least 2 shapes per batch, got {B}")
    z = F.normalize(torch.cat([z1, z2], 0), dim=1)
    logits = z @ z.t() / temperature
    eye = torch.eye(2 * B, dtype=torch.bool, device=z.device)
    logits = logits.masked_fill(eye, float("-inf"))
    log_prob = logits.log_softmax(dim=1)
    if labels is None:
        target = torch.arange(2 * B, device=z.device).roll(B)
        return F.nll_loss(log_prob, target)
    labels = torch.as_tensor(labels, device=z.device).reshape(-1)
    if labels.numel() != B:
        raise ValueError(f"nt_xent: {labels.numel()} labels for {B} shapes")
    lab = torch.cat([labels, labels])
    pos = (lab.unsqueeze(0) == lab.unsqueeze(1)) & ~eye
    per_anchor = -(log_prob.masked_fill(~pos, 0.0)).sum(1) / pos.sum(1)
    return per_anchor.mean()


def contrastive_loss(encoder: DeCoEncoder, view1: torch.Tensor, view2: torch.Tensor,
                     temperature: float = 0.5, labels: torch.Tensor | None = None) -> torch.Tensor:
    """NT-Xent (SupCon with ``labels``) on ``encoder.project`` of two views ``(B, N, 3)``.

    Both views go through the encoder in one batch when they have the same size.
    """
    enc = _require_deco(encoder)
    if view1.shape[0] != view2.shape[0]:
        raise ValueError(f"contrastive_loss: views have {view1.shape[0]} and {view2.shape[0]} shapes")
    if view1.shape == view2.shape:
        z = enc.project(torch.cat([view1, view2], 0))
        z1, z2 = z.chunk(2, 0)
    else:
        z1, z2 = enc.project(view1), enc.project(view2)
    return nt_xent(z1, z2, temperature, labels)


# ---------------------------------------------------------------------------- training


def _batches(n: int, batch_size: int, rng: np.random.Generator) -> list[np.ndarray]:
    """Shuffled batches of at least 2 shapes (a last batch of 1 joins the previous)."""
    order = rng.permutation(n)
    batches = [order[s:s + batch_size] for s in range(0, n, batch_size)]
    if len(batches) > 1 and len(batches[-1]) < 2:
        last = batches.pop()
        batches[-1] = np.concatenate([batches[-1], last])
    return batches


def pretrain(encoder: DeCoEncoder, shapes: Sequence[np.ndarray], epochs: int,
             batch_size: int = 8, lr: float = 1e-3, seed: int = 0, n_points: int = 2048,
             progress: bool = True, log_callback: Callable[[int, dict], None] | None = None,
             sigma: float = 0.02, temperature: float = 0.5, n_remove: int = 512,
             labels: Sequence[int] | None = None, unit_sphere: bool = True) -> dict:
    """Pretrain a :class:`DeCoEncoder` in place with both pretext tasks.

    Args:
        shapes: point clouds ``(N_i, 3)`` (complete surface samples or partial
            views), at least 2; each step samples ``n_points`` of each (with
            replacement when a shape has fewer) and normalises them to the unit
            sphere (``unit_sphere``).
        epochs: passes over ``shapes`` in shuffled batches of ``batch_size``
            (at least 2 shapes per batch: the contrastive loss needs negatives).
        labels: optional class label per shape: SupCon instead of SimCLR.
        log_callback: called as ``log_callback(epoch, record)`` after every epoch,
            ``record = {"epoch", "denoise", "contrastive"}`` (epoch means).
    Returns:
        ``{"denoise": [...], "contrastive": [...]}`` (epoch means) plus
        ``"denoise_steps"`` and ``"contrastive_steps"`` (every step).  The encoder is
        left in eval mode.
    """
    enc = _require_deco(encoder)
    if epochs < 0 or batch_size < 2 or n_points < 2:
        raise ValueError(f"pretrain: need epochs >= 0, batch_size >= 2, n_points >= 2; got "
                         f"{epochs}, {batch_size}, {n_points}")
    shapes = [_check_cloud(s, f"shapes[{i}]", min_points=1) for i, s in enumerate(shapes)]
    if len(shapes) < 2:
        raise ValueError(f"pretrain needs at least 2 shapes, got {len(shapes)}")
    if labels is not None:
        labels = np.asarray(labels)
        if labels.shape != (len(shapes),):
            raise ValueError(f"pretrain: {labels.shape} labels for {len(shapes)} shapes")

    rng = np.random.default_rng(seed)
    gen = torch.Generator().manual_seed(int(seed))
    device = next(enc.parameters()).device
    opt = torch.optim.Adam(enc.parameters(), lr=lr)
    history = {"denoise": [], "contrastive": [], "denoise_steps": [], "contrastive_steps": []}
    enc.train()

    bar = range(epochs)
    if progress:
        from tqdm.auto import tqdm
        bar = tqdm(bar, desc="DeCo pretraining", unit="epoch")
    for epoch in bar:
        d_sum = c_sum = 0.0
        batches = _batches(len(shapes), batch_size, rng)
        for batch in batches:
            clean = [sample_points(shapes[i], n_points, rng) for i in batch]
            if unit_sphere:
                clean = [normalize_unit_sphere(c) for c in clean]
            v1 = [augment_contrastive(c, rng, n_remove=n_remove) for c in clean]
            v2 = [augment_contrastive(c, rng, n_remove=n_remove) for c in clean]
            to_t = lambda a: torch.from_numpy(np.stack(a)).to(device)  # noqa: E731
            lab = None if labels is None else torch.as_tensor(labels[batch])
            opt.zero_grad(set_to_none=True)
            ld = denoising_loss(enc, to_t(clean), sigma=sigma, generator=gen)
            lc = contrastive_loss(enc, to_t(v1), to_t(v2), temperature, lab)
            (ld + lc).backward()
            opt.step()
            checkpoint.flush_tiny_(enc)
            ld, lc = ld.item(), lc.item()
            history["denoise_steps"].append(ld)
            history["contrastive_steps"].append(lc)
            d_sum += ld
            c_sum += lc
        record = {"epoch": epoch, "denoise": d_sum / len(batches),
                  "contrastive": c_sum / len(batches)}
        history["denoise"].append(record["denoise"])
        history["contrastive"].append(record["contrastive"])
        if progress:
            bar.set_postfix(denoise=f"{record['denoise']:.4g}", contrast=f"{record['contrastive']:.4g}")
        if log_callback is not None:
            log_callback(epoch, record)
    enc.eval()
    return history


# ------------------------------------------------------------------------- checkpoints


def save_encoder(encoder: PointEncoder, path) -> Path:
    """Write the encoder (config, weights; its name in ``extra``) with ``l2g.models.checkpoint``."""
    if not isinstance(encoder, PointEncoder) or encoder.name not in ENCODERS:
        raise ValueError(f"save_encoder: not an l2g encoder: {type(encoder).__name__}")
    return checkpoint.save(encoder, path, CHECKPOINT_KIND, extra={"name": encoder.name})


def load_encoder(path, map_location="cpu") -> PointEncoder:
    """Rebuild an encoder saved by :func:`save_encoder` (eval mode).

    Raises ``FileNotFoundError`` when the file is missing and ``ValueError`` when it
    is not a compatible l2g encoder checkpoint.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"encoder checkpoint not found: {path}")
    payload = checkpoint.read(path, map_location)
    name = (payload.get("extra") or {}).get("name")
    if name not in ENCODERS:
        raise ValueError(f"{path} is not an l2g encoder checkpoint (encoder name {name!r})")
    build = lambda config: ENCODERS[name](**legacy_encoder_kwargs(name, config))  # noqa: E731
    encoder, _ = checkpoint.from_payload(payload, path, CHECKPOINT_KIND, build, map_location)
    return encoder.eval()


# ------------------------------------------------------------------------ linear probe


@torch.no_grad()
def extract_global_features(encoder: PointEncoder, clouds, unit_sphere: bool = False,
                            n_points: int | None = None, seed: int = 0) -> np.ndarray:
    """Frozen global features ``(n, 1152)`` of clouds ``(N_i, 3)`` (any sizes).

    One cloud per forward pass, in eval mode (the encoder's mode is restored).
    ``unit_sphere`` normalises each cloud first (as in pretraining); ``n_points``
    subsamples larger clouds (seeded).
    """
    rng = np.random.default_rng(seed)
    device = next(encoder.parameters()).device
    was_training = encoder.training
    encoder.eval()
    feats = []
    try:
        for i, c in enumerate(clouds):
            c = _check_cloud(c, f"clouds[{i}]")
            if n_points is not None and len(c) > n_points:
                c = sample_points(c, n_points, rng)
            if unit_sphere:
                c = normalize_unit_sphere(c)
            _, g = encoder(torch.from_numpy(np.ascontiguousarray(c))[None].to(device))
            feats.append(g[0].float().cpu().numpy())
    finally:
        encoder.train(was_training)
    if not feats:
        return np.zeros((0, encoder.global_dim), dtype=np.float32)
    return np.stack(feats)


def linear_probe(features_train, labels_train, features_test, labels_test,
                 epochs: int = 300, lr: float = 0.05, weight_decay: float = 1e-4,
                 seed: int = 0) -> float:
    """Balanced accuracy of a logistic-regression classifier trained on frozen features.

    Features are standardised with the training mean / std; the classifier is one
    linear layer trained full-batch with Adam on cross-entropy, each class weighted by
    the inverse of its training frequency (deterministic for a seed).  The score is the
    mean over the test labels of each label's recall, so answering one category always
    scores 1 / (number of test labels) however unbalanced the categories (GPNet's
    objects are 20 boxes, 20 cylinders and 186 ShapeNetSem shapes: plain accuracy
    there rewards always saying "shapenetsem").  Labels can be any hashable values; a
    test label never seen in training counts as an error.
    """
    xtr = np.asarray(features_train, dtype=np.float32)
    xte = np.asarray(features_test, dtype=np.float32)
    ytr, yte = np.asarray(labels_train), np.asarray(labels_test)
    if xtr.ndim != 2 or xte.ndim != 2 or xtr.shape[1] != xte.shape[1]:
        raise ValueError(f"linear_probe: features must be (n, D) with equal D, got {xtr.shape}, {xte.shape}")
    if len(xtr) != len(ytr) or len(xte) != len(yte) or len(xtr) == 0 or len(xte) == 0:
        raise ValueError("linear_probe: need matching, non-empty features and labels")
    classes = np.unique(ytr)
    lookup = {c: i for i, c in enumerate(classes.tolist())}
    mean, std = xtr.mean(0), xtr.std(0) + 1e-6
    g = torch.Generator().manual_seed(int(seed))
    Xtr = torch.from_numpy((xtr - mean) / std)
    Xte = torch.from_numpy((xte - mean) / std)
    Ytr = torch.tensor([lookup[c] for c in ytr.tolist()])
    weight = len(Ytr) / (len(classes) * torch.bincount(Ytr, minlength=len(classes)).float())
    W = (torch.randn(xtr.shape[1], len(classes), generator=g) * 0.01).requires_grad_()
    b = torch.zeros(len(classes), requires_grad=True)
    opt = torch.optim.Adam([W, b], lr=lr, weight_decay=weight_decay)
    for _ in range(epochs):
        opt.zero_grad()
        F.cross_entropy(Xtr @ W + b, Ytr, weight=weight).backward()
        opt.step()
    with torch.no_grad():
        pred = (Xte @ W + b).argmax(1).numpy()
    return balanced_accuracy(classes[pred], yte)


def balanced_accuracy(predicted, truth) -> float:
    """Mean over the labels present in ``truth`` of the share predicted right."""
    predicted, truth = np.asarray(predicted), np.asarray(truth)
    return float(np.mean([np.mean(predicted[truth == c] == c) for c in np.unique(truth)]))
