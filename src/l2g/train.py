"""One training loop for every configuration (L2G and GPNet, any encoder).

Adam (or, for GPNet as its original trains, SGD with momentum) with weight decay, one
view per step (the thesis trains with a batch of one shape), the learning rate set per
step by a schedule (:func:`lr_factor`): ``step`` halves it every ``lr_halve_every``
epochs (the thesis'); ``cosine`` raises it linearly over the first ``warmup`` share of
the steps, then decays it along a half cosine to ``lr_final`` at the last step.  L2G's sampler temperature
``t`` has its own clock: its own Adam rate ``temperature_lr``, never halved, so that
sigma = max(t^2, 0.01) reaches its floor early in a short run whatever the main
schedule (the original reaches it by epoch ~60 of 500).  Runs on ``device`` (``auto``:
CUDA when available, else the CPU).  A tqdm bar per epoch, one printed line per epoch
with the losses, a summary line at the end (time, final figures).  After every epoch the
whole state (model, optimizer, scheduler, history) is written atomically to a resume
file, so an interrupted run continues where it stopped; the final checkpoint is
written (atomically too) only when training ends, and the resume file is removed.
Each epoch draws its views from a generator seeded by (seed, epoch), and a model's own
target generator (GPNet's) is saved with the resume state, so a resumed run is the
same run.
"""
from __future__ import annotations

import importlib
import time
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd
import torch
from tqdm.auto import tqdm

from l2g.config import Params
from l2g.data.dataset import ViewDataset
from l2g.models import checkpoint as ckpt

_METHOD_MODULES = {"l2g": "l2g.models.l2g", "gpnet": "l2g.models.gpnet"}


def method_module(method: str):
    """The module of a method: it defines the model class, save_checkpoint, load_checkpoint."""
    if method not in _METHOD_MODULES:
        raise ValueError(f"unknown method {method!r} (known: {', '.join(_METHOD_MODULES)})")
    return importlib.import_module(_METHOD_MODULES[method])


def resolve_device(device: str) -> torch.device:
    """``auto`` -> cuda when available, else cpu; ``cpu`` / ``cuda`` as given (cuda must exist)."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if device not in ("cpu", "cuda"):
        raise ValueError(f"device must be auto, cpu or cuda, got {device!r}")
    if device == "cuda" and not torch.cuda.is_available():
        raise ValueError("device cuda asked for, but torch sees no CUDA device")
    return torch.device(device)


def build_model(configuration: dict, params: Params, encoder_path: str | Path | None = None) -> torch.nn.Module:
    """A fresh model for one entry of `train.configurations` (pretrained encoder loaded if asked)."""
    encoder_module = None
    if configuration["encoder"] == "deco" and not configuration["pretrained"]:
        from l2g.models.encoders import build_encoder
        encoder_module = build_encoder("deco", dynamic_graph=params.pretrain.deco_dynamic_graph,
                                       local_conv=params.pretrain.deco_local_conv)
    if configuration["pretrained"]:
        from l2g.models.deco_pretrain import load_encoder
        if encoder_path is None or not Path(encoder_path).is_file():
            raise ValueError(f"configuration needs a pretrained encoder, none at {encoder_path}")
        encoder_module = load_encoder(encoder_path)
    if configuration["method"] == "l2g":
        from l2g.models.l2g import L2G
        p = params.l2g
        return L2G(encoder=configuration["encoder"], encoder_module=encoder_module,
                   n_samples=p.n_samples, project_k=p.project_k, neighbourhood=p.neighbourhood,
                   classifier_variant=configuration["classifier_variant"], w_simp=p.w_simp,
                   w_proj=p.w_proj, w_reg=p.w_reg, w_quat=p.w_quat, w_cls=p.w_cls,
                   classifier_fusion=p.classifier_fusion, init=p.init)
    from l2g.models.gpnet import GPNet
    p = params.gpnet
    return GPNet(encoder=configuration["encoder"], encoder_module=encoder_module, grid_size=p.grid_size,
                 grid_pitch=p.grid_pitch, gate=p.gate, positive_radius=p.positive_radius,
                 max_proposals_train=p.max_proposals_train, w_angle=p.w_angle)


def load_model(path: str | Path, map_location: str = "cpu"):
    """Any l2g checkpoint (L2G or GPNet) -> (model, extra)."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such checkpoint")
    payload = ckpt.read(path, map_location)
    kind = payload["kind"]
    if kind not in _METHOD_MODULES:
        raise ValueError(f"{path}: not an l2g checkpoint (kind {kind!r})")
    return method_module(kind).load_checkpoint(path, map_location=map_location, payload=payload)


def _mean_terms(rows: list[dict]) -> dict:
    """Means of the logged terms; only recall may be undefined (NaN: no positives in a view)."""
    keys = rows[0].keys() if rows else []
    return {k: float(np.nanmean([r[k] for r in rows]) if "recall" in k else np.mean([r[k] for r in rows]))
            for k in keys}


def _as_floats(out: dict) -> dict:
    return {k: float(v.detach()) if torch.is_tensor(v) else float(v) for k, v in out.items()}


@torch.no_grad()
def validate(model, dataset: ViewDataset, seed: int) -> dict:
    """Mean losses over `dataset`, the same draws every epoch.

    A model with its own target generator (GPNet) validates from a fixed state of it,
    and its training state is restored after: validation neither consumes the training
    draws nor changes from one epoch to the next.
    """
    model.eval()
    rng = np.random.default_rng(seed)
    get_state = getattr(model, "get_rng_state", None)
    saved = get_state() if get_state else None
    if saved is not None:
        model.set_rng_state(np.random.default_rng([seed, 7]).bit_generator.state)
    try:
        rows = [_as_floats(model.loss(dataset.example(i, rng))) for i in range(len(dataset))]
    finally:
        if saved is not None:
            model.set_rng_state(saved)
        model.train()
    return _mean_terms(rows)


def _optimizer(model, lr: float, weight_decay: float, temperature_lr: float | None,
               kind: str = "adam", momentum: float = 0.9):
    """Adam or SGD with momentum; L2G's temperature (if any) in a group of its own,
    without weight decay."""
    make = {"adam": lambda groups: torch.optim.Adam(groups, lr=lr, weight_decay=weight_decay),
            "sgd": lambda groups: torch.optim.SGD(groups, lr=lr, momentum=momentum, weight_decay=weight_decay)}
    if kind not in make:
        raise ValueError(f"optimizer must be one of {', '.join(make)}, got {kind!r}")
    temp = getattr(model, "temperature", None)
    if temp is None or temperature_lr is None:
        return make[kind](model.parameters()), 1
    rest = [p for p in model.parameters() if p is not temp]
    return make[kind]([{"params": rest}, {"params": [temp], "lr": temperature_lr, "weight_decay": 0.0}]), 2


def lr_factor(step: int, steps_per_epoch: int, epochs: int, schedule: str = "step",
              lr_halve_every: int = 1, warmup: float = 0.0, final_ratio: float = 0.0) -> float:
    """The main rate's multiple of ``lr`` at training step `step` (0-based, one view each).

    ``step``: 0.5 ** (epoch // lr_halve_every).  ``cosine``: (step + 1) / warm-up steps
    over the first ``round(warmup x steps)`` steps, then 0.5 (1 + cos(pi q)) scaled to
    end at ``final_ratio`` (lr_final / lr), q going from 0 at the first step after the
    warm-up to 1 at the last step.
    """
    if schedule == "step":
        return 0.5 ** ((step // steps_per_epoch) // max(lr_halve_every, 1))
    if schedule != "cosine":
        raise ValueError(f"schedule must be step or cosine, got {schedule!r}")
    total = steps_per_epoch * epochs
    ramp = int(round(warmup * total))
    if step < ramp:
        return (step + 1) / ramp
    q = (step - ramp) / max(total - ramp - 1, 1)
    return float(final_ratio + (1.0 - final_ratio) * 0.5 * (1.0 + np.cos(np.pi * min(q, 1.0))))


def _non_finite(epoch: int, out: dict):
    raise FloatingPointError(f"non-finite loss at epoch {epoch + 1}: "
                             f"{ {k: float(v) for k, v in _as_floats(out).items()} }")


def epoch_line(record: dict) -> str:
    """One printed line per epoch: time, learning rate and the key losses (train, validation)."""
    keys = ["total", "bce", "cls_recall", "sigma", "centre", "simplification",   # L2G
            "proposal", "grasp", "offset", "angle", "grasp_accuracy"]           # GPNet
    parts = [f"{k}={record[f'train_{k}']:.4g}" for k in keys if f"train_{k}" in record]
    val = [f"val_{k}={record[f'val_{k}']:.4g}" for k in ("total", "bce", "cls_recall", "grasp")
           if f"val_{k}" in record]
    return (f"epoch {record['epoch']:>3}  {record['seconds']:5.1f} s  lr={record['lr']:.2g}  "
            + "  ".join(parts + val))


def train(model, method: str, train_set: ViewDataset, val_set: ViewDataset | None, *, epochs: int,
          views_per_epoch: int, lr: float, weight_decay: float, lr_halve_every: int, seed: int,
          checkpoint: str | Path, progress: bool = True, fingerprint: dict | None = None,
          on_epoch: Callable[[pd.DataFrame], None] | None = None,
          temperature_lr: float | None = None, device: str | torch.device = "cpu",
          val_every: int = 1, schedule: str = "step", warmup: float = 0.0, lr_final: float = 0.0,
          optimizer: str = "adam", momentum: float = 0.9, replicas=None) -> pd.DataFrame:
    """Train `model` and write its checkpoint; returns the per-epoch history.

    `fingerprint` (everything the run depends on) is stored with the resume state; a
    resume file with another fingerprint is discarded, so a changed run never continues
    an old one.  It also goes into the final checkpoint (e.g. the training point count).
    `temperature_lr` gives L2G's temperature its own, never scheduled, rate (None: the
    main rate and schedule).  `schedule`, `lr_halve_every`, `warmup` and `lr_final` set the
    main rate per step (:func:`lr_factor`; the history's ``lr`` is each epoch's first
    step's); `optimizer` is adam or sgd (with `momentum`).  `val_set` is validated after
    every `val_every`-th epoch and
    after the last (the history's ``val_`` columns are NaN in between); validation draws
    from its own generators, so it never changes what is trained.  `replicas`
    (:class:`l2g.parallel.Replicas`) trains data-parallel: each replica steps through its
    share of every epoch's views and the gradients are averaged; only the lead replica
    validates, logs and writes files.
    """
    rank, world = (replicas.rank, replicas.world) if replicas is not None else (0, 1)
    lead = rank == 0
    if views_per_epoch % world:
        raise ValueError(f"views_per_epoch ({views_per_epoch}) must be a multiple of the {world} training processes")
    steps_per_epoch = views_per_epoch // world
    fingerprint = dict(fingerprint or {}, epochs=epochs, views_per_epoch=views_per_epoch, lr=lr,
                       weight_decay=weight_decay, lr_halve_every=lr_halve_every, seed=seed,
                       temperature_lr=temperature_lr, schedule=schedule,
                       **({"warmup": warmup, "lr_final": lr_final} if schedule != "step" else {}),
                       optimizer=optimizer, **({"momentum": momentum} if optimizer == "sgd" else {}),
                       **({"processes": world} if world > 1 else {}))
    device = resolve_device(device) if isinstance(device, str) else device
    model.to(device)
    checkpoint = Path(checkpoint)
    resume = checkpoint.with_name(checkpoint.name + ".resume")
    module = method_module(method)
    opt, n_groups = _optimizer(model, lr, weight_decay, temperature_lr, optimizer, momentum)
    final_ratio = lr_final / lr if lr else 0.0

    def main_rate(step: int) -> float:
        return lr_factor(step, steps_per_epoch, epochs, schedule, lr_halve_every, warmup, final_ratio)

    # stepped once per training step (one view per replica), so a schedule can change within an epoch
    scheduler = torch.optim.lr_scheduler.LambdaLR(opt, [main_rate, lambda step: 1.0][:n_groups])
    history: list[dict] = []
    start = 0
    if resume.is_file():
        try:
            saved, extra = module.load_checkpoint(resume)
            if extra.get("fingerprint") != fingerprint:
                raise ValueError("it belongs to a run with other settings")
            model.load_state_dict(saved.state_dict())
            opt.load_state_dict(extra["optimizer"])
            scheduler.load_state_dict(extra["scheduler"])
            if extra.get("rng_state") is not None:
                model.set_rng_state(extra["rng_state"])
            history, start = extra["history"], extra["epoch"]
            if lead:
                print(f"resuming {checkpoint.name} after epoch {start}")
        except (ValueError, KeyError, RuntimeError) as exc:
            print(f"ignoring unusable resume file {resume} ({exc}); starting afresh")
            history, start = [], 0
    if replicas is not None:
        replicas.same_start(model)
    model.train()
    t_run = time.perf_counter()
    elapsed_before = history[-1].get("elapsed", 0.0) if history else 0.0    # a resumed run's earlier time
    progress = progress and lead
    for epoch in range(start, epochs):
        rng = np.random.default_rng([seed, epoch])
        torch.manual_seed(seed * 100003 + epoch)
        order = rng.choice(len(train_set), size=views_per_epoch, replace=views_per_epoch > len(train_set))
        if world > 1:       # this replica's share, with draws of its own (a function of seed, epoch, rank)
            order = order[rank::world]
            rng = np.random.default_rng([seed, epoch, rank])
            torch.manual_seed(seed * 100003 + epoch + 7919 * rank)
            if hasattr(model, "set_rng_state"):
                model.set_rng_state(np.random.default_rng([seed, epoch, rank, 5]).bit_generator.state)
        rows, rates, t0 = [], [], time.perf_counter()
        bar = tqdm(order, desc=f"epoch {epoch + 1}/{epochs}", disable=not progress, leave=False)
        for i in bar:
            out = model.loss(train_set.example(int(i), rng))
            if replicas is None and not torch.isfinite(out["total"]):
                _non_finite(epoch, out)
            opt.zero_grad(set_to_none=True)
            out["total"].backward()
            if replicas is not None and not np.isfinite(replicas.average(model, out["total"])):
                _non_finite(epoch, out)      # on every replica at the same step
            rates.append(opt.param_groups[0]["lr"])
            opt.step()
            scheduler.step()
            ckpt.flush_tiny_(model)
            rows.append(_as_floats(out))
            bar.set_postfix(loss=f"{rows[-1]['total']:.3f}")
        if replicas is not None:
            rows = replicas.gather(rows)
            if not lead:
                continue
        record = {"epoch": epoch + 1, "lr": rates[0],        # the rate of the epoch's first step
                  "seconds": time.perf_counter() - t0,
                  **{f"train_{k}": v for k, v in _mean_terms(rows).items()}}
        if val_set is not None and ((epoch + 1) % max(val_every, 1) == 0 or epoch + 1 == epochs):
            record.update({f"val_{k}": v for k, v in validate(model, val_set, seed).items()})
        # wall-clock since the run began, validation and the previous epochs' saving included
        record["elapsed"] = elapsed_before + time.perf_counter() - t_run
        history.append(record)
        if progress:
            tqdm.write(epoch_line(record))
        get_rng = getattr(model, "get_rng_state", None)
        module.save_checkpoint(model, resume, extra={
            "epoch": epoch + 1, "history": history, "optimizer": opt.state_dict(),
            "scheduler": scheduler.state_dict(), "fingerprint": fingerprint,
            "rng_state": get_rng() if get_rng else None})
        if on_epoch is not None:
            on_epoch(pd.DataFrame(history))
    model.to("cpu")
    if not lead:
        return pd.DataFrame(history)
    module.save_checkpoint(model, checkpoint, extra={"epoch": epochs, "history": history, "method": method,
                                                     "fingerprint": fingerprint})
    resume.unlink(missing_ok=True)
    frame = pd.DataFrame(history)
    if progress and len(frame):
        print(summary_line(frame, time.perf_counter() - t_run))
    return frame


# What each logged curve is, for the axis labels of `plot_history`.
CURVE_LABELS = {
    "total": "total loss", "simplification": "simplification loss (SampleNet)",
    "projection": "projection loss (SampleNet)", "centre": "second-contact regression loss",
    "quat": "pitch regression loss", "bce": "classifier BCE", "sigma": "sampler temperature",
    "cls_accuracy": "classifier accuracy (fraction)", "cls_recall": "classifier recall (fraction)",
    "proposal": "proposal BCE", "grasp": "grasp BCE", "angle": "pitch loss", "offset": "offset loss",
    "proposal_accuracy": "proposal accuracy (fraction)", "grasp_accuracy": "grasp accuracy (fraction)",
}


def plot_history(history: pd.DataFrame, title: str):
    """One panel per logged curve of a training history (a run's ``reports/train/<run>.csv``):
    training per epoch as a line, validation (every few epochs) as dots, epoch on x."""
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    terms = [c.split("_", 1)[1] for c in history.columns if c.startswith("train_")]
    cols = 4
    rows = -(-len(terms) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.3 * cols, 2.6 * rows), squeeze=False)
    for ax, term in zip(axes.flat, terms):
        for split, style in (("train", dict(label="training")), ("val", dict(marker="o", ms=3, label="validation"))):
            if f"{split}_{term}" in history:   # validation skips epochs: plot the points it has
                curve = history[["epoch", f"{split}_{term}"]].dropna()
                ax.plot(curve["epoch"], curve[f"{split}_{term}"], **style)
        ax.set_title(CURVE_LABELS.get(term, term), fontsize=9)
        ax.set_xlabel("epoch", fontsize=8)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.tick_params(labelsize=7)
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[len(terms):]:
        ax.set_visible(False)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def summary_line(history: pd.DataFrame, seconds: float) -> str:
    last = history.iloc[-1]
    keys = [k for k in ("train_sigma", "train_bce", "train_cls_recall", "val_cls_recall",
                        "train_grasp", "train_grasp_accuracy", "val_grasp") if k in history]
    figures = "  ".join(f"{k}={last[k]:.4g}" for k in keys)
    return f"trained {len(history)} epochs in {seconds / 60:.1f} min  final: {figures}"


def wall_minutes(history: pd.DataFrame) -> float:
    """A run's wall-clock minutes: its last ``elapsed`` (validation and saving included);
    for a history from before that column, the sum of its epochs' loop ``seconds``; NaN
    where it has neither."""
    if "elapsed" in history and len(history) and history["elapsed"].notna().all():
        return float(history["elapsed"].iloc[-1]) / 60
    return float(history["seconds"].sum()) / 60 if "seconds" in history else float("nan")


def split_validation(train_shapes: list[str], n_val: int, seed: int) -> tuple[list[str], list[str]]:
    """Hold out `n_val` training objects (seeded) for validation curves; never test objects."""
    shapes = sorted(train_shapes)
    rng = np.random.default_rng([seed, 11])
    val = set(rng.choice(shapes, size=min(n_val, max(len(shapes) - 1, 0)), replace=False).tolist())
    return [s for s in shapes if s not in val], sorted(val)


def epochs_factor(params: Params, method: str) -> int:
    """How many times `train.epochs` a method trains (and `lr_halve_every` scales): an L2G
    step costs about half a GPNet step, so L2G gets `l2g.epochs_factor` in a similar budget."""
    return params.l2g.epochs_factor if method == "l2g" else 1


def optimisation(params: Params, method: str) -> dict:
    """How a method's run is optimised, as :func:`train`'s keywords: its epochs (L2G:
    ``l2g.epochs_factor`` times ``train.epochs``, and ``lr_halve_every`` with them), views
    per epoch, rates, schedule and optimizer (GPNet's ``gpnet.optimizer``; L2G: Adam)."""
    t, factor = params.train, epochs_factor(params, method)
    kw = dict(epochs=t.epochs * factor, views_per_epoch=t.views_per_epoch, lr=t.lr,
              weight_decay=t.weight_decay, lr_halve_every=t.lr_halve_every * factor,
              temperature_lr=t.temperature_lr, schedule=t.schedule, warmup=t.warmup,
              lr_final=t.lr_final, optimizer="adam", momentum=0.9)
    if method == "gpnet":
        kw.update(optimizer=params.gpnet.optimizer, momentum=params.gpnet.momentum)
    return kw


def epoch_rates(params: Params, method: str) -> np.ndarray:
    """The main rate of each epoch's first step, as a run's history records it (``lr``)."""
    kw = optimisation(params, method)
    ratio = kw["lr_final"] / kw["lr"] if kw["lr"] else 0.0
    steps = kw["views_per_epoch"] // params.train.processes      # one view per replica per step
    return np.array([kw["lr"] * lr_factor(e * steps, steps, kw["epochs"], kw["schedule"], kw["lr_halve_every"],
                                          kw["warmup"], ratio) for e in range(kw["epochs"])])


def run_configuration(params: Params, run: str, data_root: str | Path, encoder_path: str | Path,
                      checkpoint: str | Path, progress: bool = True, on_epoch=None, replicas=None):
    """Train one entry of `train.configurations` on the benchmark; returns (model, history).

    Validation runs every `epochs_factor` epochs, so every method gets `train.epochs`
    validation points, one per `epochs_factor x views_per_epoch` training views.  With
    ``train.processes > 1`` the run is data-parallel (:mod:`l2g.parallel`): this process
    leads and spawns the other replicas, each with ``threads // processes`` threads.
    """
    from l2g.data.layout import GPNetData

    t = params.train
    if t.processes > 1 and replicas is None:
        from l2g.parallel import run_replicated
        return run_replicated(t.processes, max(1, t.threads // t.processes), run_configuration,
                              (params, run, data_root, encoder_path, checkpoint),
                              lead_kwargs=dict(progress=progress, on_epoch=on_epoch))
    torch.set_num_threads(t.threads if replicas is None else max(1, t.threads // t.processes))
    configuration = t.configurations[run]
    data = GPNetData(data_root)
    train_shapes, val_shapes = split_validation(data.train_shapes, t.val_objects, params.seed)
    kw = dict(n_points=t.n_points, cls_grasps=t.cls_grasps, cls_positive_ratio=t.cls_positive_ratio,
              progress=progress)
    train_set = ViewDataset(data, train_shapes, **kw)
    val_set = (ViewDataset(data, val_shapes, views=list(range(t.val_views)), allow_empty=True, **kw)
               if val_shapes else None)
    if val_set is not None and not len(val_set):
        print("no validation view has a visible positive grasp: no validation curves")
        val_set = None
    torch.manual_seed(params.seed)
    model = build_model(configuration, params, encoder_path)
    method = configuration["method"]
    history = train(model, method, train_set, val_set, **optimisation(params, method),
                    seed=params.seed, checkpoint=checkpoint, progress=progress, on_epoch=on_epoch,
                    device=t.device, val_every=epochs_factor(params, method), replicas=replicas, fingerprint={
                        "run": run, "configuration": configuration, "n_points": t.n_points,
                        "cls_grasps": t.cls_grasps, "cls_positive_ratio": t.cls_positive_ratio,
                        "model": dict(getattr(model, "config", {})), "train_shapes": train_shapes})
    return model, history
