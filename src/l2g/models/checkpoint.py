"""Checkpoint files of every model (L2G, GPNet), written and read in one place.

A checkpoint is ``{"kind", "version", "config", "state_dict", "extra"}`` saved with
``torch.save`` (atomically, :mod:`l2g.atomic`: a temporary file in the same folder, then a rename) and read
back with ``torch.load(weights_only=True)``: ``extra`` must hold plain Python values,
numpy-free containers and tensors.  The model class is rebuilt from ``config``.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Callable

import torch
from torch import nn

from l2g import atomic

VERSION = 1


#: Parameters smaller than this in magnitude are set to zero (see :func:`flush_tiny_`).
TINY_WEIGHT = 1e-30


@torch.no_grad()
def flush_tiny_(model: nn.Module, below: float = TINY_WEIGHT) -> nn.Module:
    """Set the float32 / float64 parameters with ``|w| < below`` (1e-30) to zero.

    Adam with weight decay drives the weights of unused units towards zero, and x86 CPUs
    compute with subnormal numbers (below ~1.2e-38 in float32) up to 100x slower.
    Flushing only the subnormal weights is not enough: a weight of 1e-35 is normal, but
    its products with the layer's inputs are subnormal.  Measured on the state of a
    144-epoch L2G-DeCo run at epoch 109 (1.2 M of the 1.6 M weights of its regressor's
    neighbourhood kernel below 1e-20; ``benchmarks/training.py --state``): a training
    step took 0.92 s with the subnormal weights flushed after every step, 0.29 s with
    this after every step.  A
    weight below 1e-30 moves an output by at most fan-in x |input| x 1e-30, far under
    float32's rounding of any output above 1e-20.  Half precisions are left alone: their
    smallest normal (6e-5 in float16) is not negligible.  Called on every loaded model and
    after every optimizer step (~7 ms of a ~230 ms L2G step).
    """
    for p in model.parameters():
        if p.dtype in (torch.float32, torch.float64):
            p.masked_fill_(p.abs() < below, 0.0)
    return model


def save(model: nn.Module, path: str | os.PathLike, kind: str, extra: dict | None = None) -> Path:
    """Write ``model`` (its ``config`` and weights) and ``extra`` to ``path`` atomically."""
    path = Path(path)
    payload = {"kind": kind, "version": VERSION, "config": dict(model.config),
               "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
               "extra": dict(extra or {})}
    with atomic.atomic_path(path) as tmp:
        torch.save(payload, tmp)
    return path


def read(path: str | os.PathLike, map_location="cpu") -> dict:
    """The payload of a checkpoint file; ValueError when it is missing or unreadable."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"checkpoint not found: {path}")
    try:
        payload = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unreadable file is a bad checkpoint
        first = str(exc).splitlines()[0] if str(exc) else ""
        raise ValueError(f"cannot read checkpoint {path}: {type(exc).__name__}: {first}") from None
    if not isinstance(payload, dict) or "kind" not in payload:
        raise ValueError(f"{path} is not an l2g checkpoint")
    return payload


def load(path: str | os.PathLike, kind: str, build: Callable[[dict], nn.Module],
         map_location="cpu", expected_config: dict | None = None,
         payload: dict | None = None) -> tuple[nn.Module, dict]:
    """Rebuild a ``kind`` model with ``build(config)`` and load its weights -> (model, extra).

    ``payload``: the file's content when the caller has already :func:`read` it.
    ValueError when the file is not a ``kind`` checkpoint, its config differs from
    ``expected_config`` on a key given there, or the weights do not fit.
    """
    payload = read(path, map_location) if payload is None else payload
    return from_payload(payload, path, kind, build, map_location, expected_config)


def from_payload(payload: dict, path: str | os.PathLike, kind: str, build: Callable[[dict], nn.Module],
                 map_location="cpu", expected_config: dict | None = None) -> tuple[nn.Module, dict]:
    """:func:`load` on a payload already :func:`read` from ``path`` (named in errors)."""
    if payload["kind"] != kind:
        raise ValueError(f"{path} is not a {kind} checkpoint (kind={payload['kind']!r})")
    config = payload.get("config")
    if not isinstance(config, dict) or "state_dict" not in payload:
        raise ValueError(f"{path}: {kind} checkpoint without config or state_dict")
    for key, want in (expected_config or {}).items():
        if config.get(key) != want:
            raise ValueError(f"{path}: checkpoint config {key}={config.get(key)!r}, expected {want!r}")
    try:
        model = build(dict(config))
    except (TypeError, ValueError, KeyError) as exc:
        raise ValueError(f"{path}: invalid {kind} config: {exc}") from None
    try:
        model.load_state_dict(payload["state_dict"])
    except RuntimeError as exc:
        first = str(exc).splitlines()[0]
        raise ValueError(f"{path}: weights do not match the {kind} config "
                         f"(encoder={config.get('encoder')!r}): {first}") from None
    flush_tiny_(model)
    if isinstance(map_location, (str, torch.device)):
        model.to(map_location)
    return model, dict(payload.get("extra") or {})
