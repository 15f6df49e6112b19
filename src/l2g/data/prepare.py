"""The `prepare` stage: generate the GPNet-style benchmark from a seed.

Objects (train / test / shift; procedural or real, ``prepare.objects`` /
``prepare.shift_objects``) -> convex decomposition (``objects/<name>_vhacd.obj``, what
the simulator builds the object from) -> annotation (antipodal candidates labelled by
the simulator at GPNet's protocol pose) -> depth views -> the GPNet release layout
under ``root`` (docs/data.md).
Objects are processed in parallel, one process per object at a time; each object
draws from its own generator seeded by (seed, object index), so the output does not
depend on the number of workers.  Also writes the unlabelled shapes for DeCo
pretraining (complete surface samples of training objects + pybullet_data shapes).
"""
from __future__ import annotations

import multiprocessing as mp
from pathlib import Path

import numpy as np
import pandas as pd
import trimesh
from tqdm.auto import tqdm

from l2g.config import Prepare
from l2g.data.annotation import annotate
from l2g.data.layout import GPNetData, write_annotations, write_splits, write_view_images
from l2g.data.views import DepthRenderer, camera_poses
from l2g.objects.catalog import benchmark_objects, pretraining_shapes, write_objects
from l2g.objects.decompose import decompose, write_parts
from l2g.objects.loader import read_obj_parts
from l2g.sim.protocol import Status

PRETRAIN_POINTS = 2048


def _object_job(job: tuple) -> dict:
    name, split, mesh_path, mass, n_pairs, n_views, seed, index = job
    mesh = trimesh.load(mesh_path, process=False, force="mesh")
    parts_path = Path(mesh_path).with_name(f"{name}_vhacd.obj")
    if parts_path.is_file():      # the object came with its parts (GPNet's)
        parts = read_obj_parts(parts_path)
    else:
        parts = decompose(mesh)
        write_parts(parts, parts_path)
        parts = read_obj_parts(parts_path)   # as every later reader sees them
    rng = np.random.default_rng([seed, index])
    grasps = annotate(mesh, rng, n_pairs, mass=mass, parts=parts, workers=1, progress=False)
    root = Path(mesh_path).parents[1]
    write_annotations(root, name, grasps)
    positions, quats = camera_poses(n_views, rng)
    renderer = DepthRenderer(mesh)
    depths = np.stack([renderer.render(p, q) for p, q in zip(positions, quats)])
    write_view_images(root, name, depths, positions, quats)
    status = np.asarray(grasps["status"])
    return {"name": name, "parts": len(parts), "candidates": len(status),
            "positives": int(np.sum(grasps["success"])),
            **{f"status_{s}": int(np.sum(status == s)) for s in (0, 1, 2, 3, 5, 6)}}


def prepare_benchmark(root: str | Path, p: Prepare, seed: int, progress: bool = True) -> pd.DataFrame:
    """Write the whole benchmark under `root`; returns one summary row per object."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    specs = benchmark_objects(seed, n_train=p.n_train, n_test=p.n_test, n_shift=p.n_shift,
                              objects=p.objects, shift_objects=p.shift_objects)
    for f in (root / "objects").glob("*_vhacd.obj"):   # decompositions of an earlier run
        f.unlink()
    objects = write_objects(specs, root / "objects", density=p.density, decompose=False)
    jobs = [(s.name, s.split, str(root / "objects" / f"{s.name}.obj"), float(row.mass), p.pairs_per_object,
             p.train_views if s.split == "train" else p.test_views, seed, i)
            for i, (s, row) in enumerate(zip(specs, objects.itertuples()))]
    bar = dict(total=len(jobs), desc="objects", disable=not progress)
    if p.workers > 1:
        with mp.get_context("spawn").Pool(p.workers) as pool:
            rows = list(tqdm(pool.imap(_object_job, jobs), **bar))
    else:
        rows = [_object_job(j) for j in tqdm(jobs, **bar)]
    write_splits(root, [s.name for s in specs if s.split == "train"],
                 [s.name for s in specs if s.split == "test"], [s.name for s in specs if s.split == "shift"])
    return objects.merge(pd.DataFrame(rows), on="name")


def _even_surface_points(mesh: trimesh.Trimesh, count: int, seed: int) -> np.ndarray:
    """At most `count` roughly evenly spaced surface points: trimesh's sample_surface_even
    (3 x count uniform samples, then those closer than sqrt(area / 3 count) removed), the
    same points, without its warning when fewer than `count` survive (the caller pads)."""
    points, _ = trimesh.sample.sample_surface(mesh, count * 3, seed=seed)
    points, _ = trimesh.points.remove_close(points, np.sqrt(mesh.area / (3 * count)))
    return points[:count]


def write_pretraining_shapes(path: str | Path, root: str | Path, n_extra: int, seed: int) -> dict:
    """Unlabelled shapes for DeCo: complete surface samples of the training objects plus
    `n_extra` pybullet_data shapes (never test or shift objects).  Saved as one .npz."""
    data = GPNetData(root)
    rng = np.random.default_rng([seed, 7])
    clouds, sources = [], []
    for name in data.train_shapes:
        mesh = trimesh.load(Path(root) / "objects" / f"{name}.obj", process=False, force="mesh")
        clouds.append(_even_surface_points(mesh, PRETRAIN_POINTS, seed=int(rng.integers(2**31))))
        sources.append(f"train:{name}")
    for i, mesh in enumerate(pretraining_shapes(seed, n_extra)):
        clouds.append(_even_surface_points(mesh, PRETRAIN_POINTS, seed=int(rng.integers(2**31))))
        sources.append(f"pybullet_data:{i}")
    # Rejection leaves fewer than PRETRAIN_POINTS points on some shapes: pad by resampling.
    fixed = [c[rng.choice(len(c), PRETRAIN_POINTS, replace=len(c) < PRETRAIN_POINTS)] for c in clouds]
    out = {"points": np.stack(fixed).astype(np.float32), "sources": np.array(sources)}
    np.savez_compressed(path, **out)
    return out


def data_summary(objects: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(per category x split counts and positive rates, status histogram per split; its
    columns are the simulator's status names, e.g. ``success``, ``collide_object``).

    Only the (split, category) pairs that have objects are listed (GPNet's objects have
    3 categories, not the procedural 8; ``observed=True`` also for a categorical
    column), and an object without a category is counted under ``(no category)``
    rather than dropped."""
    category = objects["category"].astype("string").fillna("").str.strip()
    objects = objects.assign(category=category.mask(category == "", "(no category)").astype(str))
    per_cat = objects.groupby(["split", "category"], observed=True, sort=True).agg(
        objects=("name", "count"), candidates=("candidates", "sum"), positives=("positives", "sum"))
    per_cat = per_cat[per_cat["objects"] > 0]
    per_cat["positive_rate"] = per_cat["positives"] / per_cat["candidates"].clip(lower=1)
    status_cols = [c for c in objects.columns if c.startswith("status_")]
    hist = objects.groupby("split")[status_cols].sum()
    hist.columns = [Status(int(c.removeprefix("status_"))).name.lower() for c in status_cols]
    return per_cat.reset_index(), hist
