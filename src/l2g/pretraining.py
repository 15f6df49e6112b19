"""The `pretrain_deco` stage: DeCo pretraining data, the run, and the frozen-feature probe.

Pretraining shapes never include test or shift objects: complete surface samples of
the training objects and pybullet_data's random shapes (``data/pretrain_shapes.npz``),
plus the first ``views_per_shape`` partial views of each training object.  Clouds are
given in the frame the grasping networks see (divided by ``NORMALIZER``) and pretrained
at that scale (DeCo used the unit sphere; the grasping networks never see that scale).

The probe: a linear classifier of the object category on frozen global features of
*other* views (views ``views_per_shape`` and up, never pretrained on) of training
objects, trained on half of the objects and tested on the other half; pretrained
encoder vs the same architecture randomly initialised, same seed.  Categories come
from the benchmark's ``objects/objects.csv`` (else from the names,
:func:`l2g.objects.catalog.category_from_name`).  The probe is only meaningful when its
train half has at least two categories and its test half shares some of them: GPNet's
objects used to give 0.0 % for both encoders because each ShapeNetSem hash was taken
for a category of its own, so no test category was ever seen in training.  Such a
probe now gives NaN and ``probe["note"]`` says why.  The score is the balanced accuracy
(:func:`l2g.models.deco_pretrain.linear_probe`): GPNet's objects are mostly
``shapenetsem``, where plain accuracy scored both encoders under the 82.5 % of always
answering that.  ``probe["majority"]``, the score of always answering the probe-train
half's most frequent category, is then 1 / (number of test categories): chance.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from l2g import atomic
from l2g.config import Pretrain
from l2g.data.layout import GPNetData
from l2g.data.views import NORMALIZER, sample_points
from l2g.objects.catalog import category_from_name


def _categories(data: GPNetData) -> dict[str, str]:
    """{object name: category} from the benchmark's objects.csv ({} when it has none)."""
    csv = data.root / "objects" / "objects.csv"
    if not csv.is_file():
        return {}
    table = pd.read_csv(csv, usecols=["name", "category"], dtype=str, keep_default_na=False)
    return dict(zip(table["name"], table["category"]))


def _category(name: str, known: dict[str, str]) -> str:
    # procedural names are <category>_<NNN>: both ways give the same category for them
    return known.get(name) or category_from_name(name)


def probe_note(probe: dict) -> str:
    """Why the probe cannot give a meaningful accuracy ("" when it can)."""
    train, test = list(probe["train_labels"]), list(probe["test_labels"])
    cats = list(probe.get("categories", []))
    if not train or not test:
        return ("no held-out probe views (each training object needs more than "
                "pretrain.views_per_shape views)")
    seen = set(train)
    if len(seen) < 2:
        name = cats[train[0]] if cats else train[0]
        return f"the probe's train objects are all of one category ({name}): nothing to classify"
    if not seen & set(test):
        return ("no category of the probe's test objects appears among its train objects "
                f"({len(set(test))} test vs {len(seen)} train categories, all different)")
    return ""


def _majority(probe: dict) -> float:
    """Balanced accuracy of always answering the most frequent probe-train category."""
    from l2g.models.deco_pretrain import balanced_accuracy
    train, test = np.asarray(probe["train_labels"]), np.asarray(probe["test_labels"])
    if not len(train) or not len(test):
        return float("nan")
    values, counts = np.unique(train, return_counts=True)
    return balanced_accuracy(np.full(len(test), values[np.argmax(counts)]), test)


def pretraining_clouds(data: GPNetData, shapes_npz: str, p: Pretrain, seed: int) -> tuple[list, dict]:
    """(unlabelled clouds for pretraining, probe set {train,test}_{clouds,labels})."""
    rng = np.random.default_rng([seed, 21])
    stored = np.load(shapes_npz)
    clouds = [c / NORMALIZER for c in stored["points"]]
    probe = {"train_clouds": [], "train_labels": [], "test_clouds": [], "test_labels": []}
    names = sorted(data.train_shapes)
    known = _categories(data)
    probe_test = set(names[1::2])
    for name in names:
        n_views = data.num_views(name)
        for v in range(n_views):
            cloud = data.cloud(name, v)
            if len(cloud) < 32:
                continue
            pts = sample_points(cloud, p.n_points, rng) / NORMALIZER
            if v < p.views_per_shape:
                clouds.append(pts)
            elif v < p.views_per_shape + 2:
                part = "test" if name in probe_test else "train"
                probe[f"{part}_clouds"].append(pts)
                probe[f"{part}_labels"].append(_category(name, known))
    cats = sorted(set(probe["train_labels"]) | set(probe["test_labels"]))
    for part in ("train", "test"):
        probe[f"{part}_labels"] = np.array([cats.index(c) for c in probe[f"{part}_labels"]])
        probe[f"{part}_clouds"] = np.stack(probe[f"{part}_clouds"]).astype(np.float32) if len(
            probe[f"{part}_clouds"]) else np.zeros((0, p.n_points, 3), np.float32)
    probe["categories"] = cats
    probe["note"] = probe_note(probe)
    probe["majority"] = _majority(probe)
    return [c.astype(np.float32) for c in clouds], probe


def probe_accuracy(encoder, probe: dict) -> float:
    """Linear-probe balanced accuracy on the probe's test views; NaN when :func:`probe_note`
    gives a reason (e.g. no test category seen in training: the answer would be 0)."""
    from l2g.models.deco_pretrain import extract_global_features, linear_probe
    if probe_note(probe):
        return float("nan")
    ftr = extract_global_features(encoder, probe["train_clouds"])
    fte = extract_global_features(encoder, probe["test_clouds"])
    return float(linear_probe(ftr, probe["train_labels"], fte, probe["test_labels"]))


def pretrain_and_probe(shapes: list, probe: dict, p: Pretrain, seed: int, out_path: str) -> dict:
    """Pretrain DeCo on `shapes`, save it to `out_path`, probe it against a random init."""
    from l2g.models.deco_pretrain import pretrain, save_encoder
    from l2g.models.encoders import build_encoder

    torch.manual_seed(seed)
    random_init = build_encoder("deco", dynamic_graph=p.deco_dynamic_graph, local_conv=p.deco_local_conv)
    torch.manual_seed(seed)
    encoder = build_encoder("deco", dynamic_graph=p.deco_dynamic_graph, local_conv=p.deco_local_conv)
    # unit_sphere=False: pretrain at the scale the grasping networks see (the table frame
    # divided by NORMALIZER), not DeCo's unit sphere, so the features transfer unscaled.
    history = pretrain(encoder, shapes, epochs=p.epochs, batch_size=p.batch_size, lr=p.lr, seed=seed,
                       n_points=p.n_points, progress=True, unit_sphere=False)
    save_encoder(encoder, out_path)
    return {"history": {k: list(history[k]) for k in ("denoise", "contrastive")},
            "probe_pretrained": probe_accuracy(encoder, probe),
            "probe_random": probe_accuracy(random_init, probe),
            # NaN accuracies come with a reason; the majority rate is the chance level to beat
            "probe_note": probe_note(probe), "probe_majority": _majority(probe)}


def write_pretrain_metrics(result: dict, seconds: float, path: str | Path) -> dict:
    """The pretraining's metrics file (final losses, probe accuracies, wall time) from
    :func:`pretrain_and_probe`'s result; returns what it wrote."""
    metrics = {"denoise_loss_final": float(result["history"]["denoise"][-1]),
               "contrastive_loss_final": float(result["history"]["contrastive"][-1]),
               "probe_balanced_accuracy_pretrained": float(result["probe_pretrained"]),
               "probe_balanced_accuracy_random": float(result["probe_random"]),
               "seconds": round(seconds, 1)}
    atomic.write_text(path, json.dumps(metrics, indent=2) + "\n")
    return metrics
