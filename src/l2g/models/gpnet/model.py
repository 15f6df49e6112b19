"""GPNet, the model users build, train (:meth:`GPNet.loss`) and call (:meth:`GPNet.predict`),
and its checkpoints.

The layers and forward pieces are :class:`.network.GPNetNetwork`'s; the training targets
come from :mod:`.targets`, the loss terms from :mod:`.losses` and the test-time pipeline
from :mod:`.inference`.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn as nn

from l2g.data.views import CONTACT_TOLERANCE
from l2g.models import checkpoint
from l2g.models.gpnet import losses
from l2g.models.gpnet.inference import predict_grasps
from l2g.models.gpnet.network import Cloud, GPNetNetwork
from l2g.models.gpnet.targets import view_targets

CHECKPOINT_KIND = "gpnet"


class GPNet(GPNetNetwork):
    """GPNet: grid-anchor grasp proposals, regression and classification (:mod:`l2g.models.gpnet`).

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
        cfg = {k: (v.item() if isinstance(v, np.generic) else v)   # plain types for checkpoints
               for k, v in locals().items() if k not in ("self", "encoder_module", "__class__")}
        cfg["encoder"] = str(encoder)
        # The encoder's own settings travel with the checkpoint (e.g. DeCo's graph mode).
        if encoder_kwargs is None and encoder_module is not None:
            encoder_kwargs = getattr(encoder_module, "config", None)
        cfg["encoder_kwargs"] = dict(encoder_kwargs) if encoder_kwargs else None
        self._check_config(cfg)
        from l2g.models.encoders import build_encoder, recorded_encoder_kwargs
        if encoder_module is None:
            encoder_module = build_encoder(cfg["encoder"], **(cfg["encoder_kwargs"] or {}))
        # defaults included, so that a config without a key predates it (encoders.LEGACY_DEFAULTS)
        cfg["encoder_kwargs"] = recorded_encoder_kwargs(encoder_module, cfg["encoder_kwargs"])
        super().__init__(encoder_module, cfg)
        self._rng = np.random.default_rng(int(cfg["seed"]))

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
        """The loss terms of one view: its targets, then each head on its own targets."""
        pts, batch = _one_view(batch, self.device)
        t = self._targets(pts.detach().cpu().numpy().astype(np.float64), batch)
        cloud = self.encode(pts)
        zero = cloud.feats.sum() * 0.0      # a term without samples, still in the graph
        anchors = torch.as_tensor(t["anchors"], dtype=torch.float32, device=pts.device)
        prop_loss, prop_acc = self._proposal_term(cloud, anchors, t, zero)
        off_loss, ang_loss = self._regression_term(cloud, anchors, t, zero)
        grasp_loss, grasp_acc = self._grasp_term(cloud, t, zero)
        total = losses.total_loss(prop_loss, grasp_loss, ang_loss, off_loss,
                                  self.config["w_angle"])
        return {"total": total, "proposal": prop_loss, "grasp": grasp_loss,
                "angle": ang_loss, "offset": off_loss,
                "proposal_accuracy": prop_acc.detach(), "grasp_accuracy": grasp_acc.detach()}

    def _targets(self, pts: np.ndarray, batch: dict) -> dict[str, np.ndarray]:
        """The training targets of one view, drawn from the model's generator
        (:func:`l2g.models.gpnet.targets.view_targets`)."""
        return view_targets(pts, batch, self.config, self._rng)

    def _proposal_term(self, cloud: Cloud, anchors: torch.Tensor, t: dict, zero: torch.Tensor
                       ) -> tuple[torch.Tensor, torch.Tensor]:
        """Proposal classifier loss and accuracy on the sampled proposals."""
        if not t["prop_contact"].size:
            return zero, zero.detach()
        dev = anchors.device
        cidx = torch.as_tensor(t["prop_contact"], device=dev)
        aidx = torch.as_tensor(t["prop_anchor"], device=dev)
        labels = torch.as_tensor(t["prop_label"], dtype=torch.float32, device=dev)
        return losses.proposal_loss(self.proposal_logits(cloud, cidx, anchors[aidx]), labels)

    def _regression_term(self, cloud: Cloud, anchors: torch.Tensor, t: dict, zero: torch.Tensor
                         ) -> tuple[torch.Tensor, torch.Tensor]:
        """Offset and multi-angle losses on the proposals with a successful grasp."""
        if not t["reg_contact"].size:
            return zero, zero
        dev = anchors.device
        cidx = torch.as_tensor(t["reg_contact"], device=dev)
        aidx = torch.as_tensor(t["reg_anchor"], device=dev)
        off, cos = self.regress(cloud, cidx, anchors[aidx])
        off_t = torch.as_tensor(t["reg_offset"], dtype=torch.float32, device=dev)
        off_loss = losses.offset_loss(off, off_t)
        row = torch.as_tensor(t["ang_row"], device=dev)
        target = torch.as_tensor(t["ang_cos"], dtype=torch.float32, device=dev)
        return off_loss, losses.angle_loss(cos, row, target, float(self.config["angle_eps"]))

    def _grasp_term(self, cloud: Cloud, t: dict, zero: torch.Tensor
                    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Grasp classifier loss and accuracy on the ground-truth grasps."""
        if not t["cls_c1"].size:
            return zero, zero.detach()
        dev = cloud.pts.device
        c1 = torch.as_tensor(t["cls_c1"], dtype=torch.float32, device=dev)
        ctr = torch.as_tensor(t["cls_centre"], dtype=torch.float32, device=dev)
        cos = torch.as_tensor(t["cls_cos"], dtype=torch.float32, device=dev)
        labels = torch.as_tensor(t["cls_label"], dtype=torch.float32, device=dev)
        logits = self.grasp_logits(cloud, self.candidates(c1, cloud.pts), c1, ctr, cos)
        return losses.grasp_loss(logits, labels)

    def get_rng_state(self) -> dict:
        """State of the generator the training targets are drawn from (saved by a resume file)."""
        return self._rng.bit_generator.state

    def set_rng_state(self, state: dict) -> None:
        self._rng.bit_generator.state = state

    # ------------------------------------------------------------------ inference
    @torch.no_grad()
    def predict(self, points_world, top_k: int | None = None, progress: bool = False,
                nms: bool = True) -> dict[str, Any]:
        """Grasps for one view cloud (P, 3) in world metres; see CONTRACTS.md.

        Returns numpy ``centers, quaternions, widths, contacts, scores`` sorted by score
        after the test-time filters and NMS (:func:`l2g.models.gpnet.grasp_nms`;
        ``nms=False`` skips it), plus ``n_proposals`` (pairs within the gate) and
        ``n_before_nms`` (:func:`l2g.models.gpnet.inference.predict_grasps`).
        """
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
            return predict_grasps(self, pts_in, top_k, progress, nms)
        finally:
            self.train(was_training)


def _one_view(batch: dict, device: torch.device) -> tuple[torch.Tensor, dict]:
    """The (N, 3) cloud of one view's batch on ``device``, and the batch without a leading
    batch dimension of 1."""
    for key in ("points", "gt_centers", "gt_quats", "gt_widths", "gt_labels"):
        if key not in batch:
            raise ValueError(f"GPNet.loss: batch has no {key!r}")
    pts = torch.as_tensor(batch["points"], dtype=torch.float32, device=device)
    if pts.ndim == 3 and pts.shape[0] == 1:
        batch = {k: (v[0] if torch.is_tensor(v) and v.ndim > 0 and v.shape[0] == 1 else v)
                 for k, v in batch.items()}
        pts = pts[0]
    if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] == 0:
        raise ValueError(f"GPNet.loss: points must be (N, 3), got {tuple(pts.shape)}")
    return pts, batch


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
