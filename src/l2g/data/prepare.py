"""The `prepare` stage: generate the GPNet-style benchmark from a seed.

Objects (train / test / shift; procedural or real, ``prepare.objects`` /
``prepare.shift_objects``) -> convex decomposition (``objects/<name>_vhacd.obj``, what
the simulator builds the object from) -> annotation (antipodal candidates labelled by
the simulator at GPNet's protocol pose) -> depth views -> the GPNet release layout
under ``root`` (docs/data.md).
Objects are processed in parallel, one job per object (a local process or a Ray task:
``params.yaml``'s ``simulation.backend``, :mod:`l2g.sim.backend`); each object draws
from its own generator seeded by (seed, object index), so the output does not depend
on the backend or the number of workers.  Each finished object is kept until the
whole benchmark is written, so an interrupted run resumes where it stopped.  Also writes the unlabelled shapes for DeCo
pretraining (complete surface samples of training objects + pybullet_data shapes).
"""
from __future__ import annotations

import functools
import hashlib
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
import trimesh
from tqdm.auto import tqdm

from l2g import atomic
from l2g.config import Prepare, Simulation
from l2g.data.annotation import annotate
from l2g.data.layout import MARKER, GPNetData, write_annotations, write_splits, write_view_images
from l2g.data.views import DepthRenderer, camera_poses
from l2g.objects.catalog import benchmark_objects, pretraining_shapes, write_objects
from l2g.objects.decompose import decompose, write_parts
from l2g.objects.loader import read_obj_parts
from l2g.sim.backend import run_tasks
from l2g.sim.protocol import Status

PRETRAIN_POINTS = 2048


def _object_job(job: dict) -> dict:
    """One object's convex parts (unless it came with them), annotation and depth views,
    written by the layout's own writers into a scratch folder: returns its summary row
    and those files (path relative to the benchmark root -> bytes).  Pure: the same job
    gives the same bytes in any process, on any machine, at any attempt."""
    name = job["name"]
    with tempfile.TemporaryDirectory(prefix="l2g_prepare_") as tmp:
        root = Path(tmp)
        mesh_path = root / "objects" / f"{name}.obj"
        mesh_path.parent.mkdir()
        mesh_path.write_bytes(job["mesh"])
        parts_path = mesh_path.with_name(f"{name}_vhacd.obj")
        inputs = {mesh_path, root / MARKER}
        mesh = trimesh.load(mesh_path, process=False, force="mesh")
        if job["parts"] is not None:      # the object came with its parts (GPNet's)
            parts_path.write_bytes(job["parts"])
            inputs.add(parts_path)
        else:
            write_parts(decompose(mesh), parts_path)
        parts = read_obj_parts(parts_path)   # as every later reader sees them
        rng = np.random.default_rng([job["seed"], job["index"]])
        grasps = annotate(mesh, rng, job["n_pairs"], mass=job["mass"], parts=parts, workers=1, progress=False)
        write_annotations(root, name, grasps)
        positions, quats = camera_poses(job["n_views"], rng)
        renderer = DepthRenderer(mesh)
        depths = np.stack([renderer.render(p, q) for p, q in zip(positions, quats)])
        write_view_images(root, name, depths, positions, quats)
        files = {f.relative_to(root).as_posix(): f.read_bytes() for f in sorted(root.rglob("*"))
                 if f.is_file() and f not in inputs}
    status = np.asarray(grasps["status"])
    row = {"name": name, "parts": len(parts), "candidates": len(status),
           "positives": int(np.sum(grasps["success"])),
           **{f"status_{s}": int(np.sum(status == s)) for s in (0, 1, 2, 3, 5, 6)}}
    return {"row": row, "files": files}


#: The columns of an object's summary row, in order (rows read back from a resumed run's
#: markers come in the same order as fresh ones).
ROW_COLUMNS = ["name", "parts", "candidates", "positives", *(f"status_{s}" for s in (0, 1, 2, 3, 5, 6))]

#: What an object's files depend on besides its job: the code `prepare` runs (the
#: stage's dvc.yaml dependencies) and the libraries that compute them.
_CODE = ("geometry.py", "objects", "sim", "data/annotation.py", "data/views.py", "data/layout.py",
         "data/prepare.py")
_LIBRARIES = ("numpy", "scipy", "trimesh", "manifold3d", "rtree", "pybullet", "open3d", "OpenEXR")


@functools.cache
def _code_digest() -> str:
    import importlib.metadata as metadata
    package = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for entry in _CODE:
        path = package / entry
        for f in sorted(path.rglob("*") if path.is_dir() else [path]):
            if f.is_file() and "__pycache__" not in f.parts and f.suffix != ".pyc":
                h.update(f.relative_to(package).as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
    h.update(f"python=={sys.version}\0".encode())
    for lib in _LIBRARIES:
        try:
            h.update(f"{lib}=={metadata.version(lib)}\0".encode())
        except metadata.PackageNotFoundError:
            h.update(f"{lib}\0".encode())
    return h.hexdigest()


def job_fingerprint(job: dict) -> str:
    """What an object's files are a function of: every field of its job (the mesh's and
    given parts' bytes included), the code `prepare` runs (``_CODE``), Python's version and
    those of the libraries that compute the files (``_LIBRARIES``).  A finished object is
    reused only under the same fingerprint, so a changed parameter, object, line of that
    code or listed version never reuses stale work."""
    h = hashlib.sha256(_code_digest().encode())
    h.update(json.dumps({k: v for k, v in job.items() if k not in ("mesh", "parts")}, sort_keys=True).encode())
    h.update(hashlib.sha256(job["mesh"]).digest())
    h.update(b"-" if job["parts"] is None else hashlib.sha256(job["parts"]).digest())
    return h.hexdigest()


class _Progress:
    """Finished objects of an interrupted `prepare`, beside the benchmark (its root is a
    DVC output, which DVC empties before it reruns the stage): ``.<root>.partial/``
    holds each finished object's files (``<name>/``) and then, written atomically
    after them, ``<name>.json`` (its job's fingerprint and summary row).  Removed once
    the benchmark is complete."""

    def __init__(self, root: Path):
        self.dir = root.parent / f".{root.name}.partial"

    def row(self, name: str, fingerprint: str) -> dict | None:
        """The summary row of a finished object, None unless it finished under this
        fingerprint and its files are still the bytes its marker lists (a machine that
        went down before its writes reached the disk leaves files that do not match)."""
        try:
            done = json.loads((self.dir / f"{name}.json").read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        if done.get("fingerprint") != fingerprint or not isinstance(done.get("files"), dict):
            return None
        folder = self.dir / name
        try:
            present = {f.relative_to(folder).as_posix() for f in folder.rglob("*") if f.is_file()}
            if present != set(done["files"]) or any(
                    _sha256((folder / rel).read_bytes()) != digest for rel, digest in done["files"].items()):
                return None
        except OSError:
            return None
        return done["row"]

    def put(self, name: str, fingerprint: str, result: dict) -> None:
        """Store an object's files (one folder, renamed into place whole), then its marker
        (one file, :func:`l2g.atomic.write_text`): a marker always follows its files."""
        self.dir.mkdir(parents=True, exist_ok=True)
        marker, final = self.dir / f"{name}.json", self.dir / name
        marker.unlink(missing_ok=True)
        _write_folder(final, result["files"])
        text = json.dumps({"fingerprint": fingerprint, "row": result["row"],
                           "files": {rel: _sha256(data) for rel, data in result["files"].items()}})
        atomic.write_text(marker, text)

    def place(self, name: str, root: Path) -> None:
        """Put an object's files into the benchmark: hard links (no second copy; the
        progress keeps its own until it is removed), else copies."""
        images = root / "images" / name
        if images.is_dir():          # views of an earlier, longer run go, as write_view_images did
            shutil.rmtree(images)
        src_dir = self.dir / name
        for src in sorted(src_dir.rglob("*")):
            if src.is_file():
                _link_into_place(src, root / src.relative_to(src_dir))

    def remove(self) -> None:
        shutil.rmtree(self.dir, ignore_errors=True)


def _write_folder(final: Path, files: dict[str, bytes]) -> None:
    """Folder placement by a directory rename: ``files`` (path relative to the folder ->
    bytes) are written into a temporary folder beside ``final``, which one ``os.rename``
    then puts in place of it (a folder is renamed whole, not file by file)."""
    tmp = final.with_name(f".{final.name}.{os.getpid()}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    for rel, data in files.items():
        path = tmp / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)      # inside the temporary folder, which nobody reads
    shutil.rmtree(final, ignore_errors=True)
    os.rename(tmp, final)


def _link_into_place(src: Path, dest: Path) -> None:
    """Hard-link placement: ``dest`` becomes a hard link to ``src`` (a copy where the file
    system has none), made at a temporary name beside it and put in place by one
    ``os.replace``.  Not :func:`l2g.atomic.atomic_path`, which creates the temporary file
    itself: a link has to be made at a name that does not exist."""
    dest.parent.mkdir(parents=True, exist_ok=True)
    if dest.is_file() and os.path.samefile(src, dest):
        return          # placed by an interrupted run already (a rename onto it would do nothing)
    tmp = dest.with_name(f".{dest.name}.{os.getpid()}.tmp")
    tmp.unlink(missing_ok=True)
    try:
        os.link(src, tmp)
    except OSError:
        shutil.copyfile(src, tmp)
    os.replace(tmp, dest)


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _object_done(name: str) -> None:
    """Called after each object's files and marker are stored (a test hook)."""


def prepare_benchmark(root: str | Path, p: Prepare, seed: int, progress: bool = True,
                      simulation: Simulation | None = None) -> pd.DataFrame:
    """Write the whole benchmark under `root`; returns one summary row per object.

    ``simulation`` (``params.simulation``; None: local) picks where the objects' jobs
    run (:mod:`l2g.sim.backend`): ``p.workers`` local processes, or Ray tasks.  Every
    finished object is kept beside ``root`` until the benchmark is complete, so an
    interrupted run resumes at the objects it had not finished; the files are the same
    bytes whatever the backend, the workers or the interruptions."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    backend, address = (simulation.backend, simulation.ray_address) if simulation else ("local", None)
    specs = benchmark_objects(seed, n_train=p.n_train, n_test=p.n_test, n_shift=p.n_shift,
                              objects=p.objects, shift_objects=p.shift_objects)
    for f in (root / "objects").glob("*_vhacd.obj"):   # decompositions of an earlier run
        f.unlink()
    objects = write_objects(specs, root / "objects", density=p.density, decompose=False)
    jobs = []
    for i, (s, row) in enumerate(zip(specs, objects.itertuples())):
        given = root / "objects" / f"{s.name}_vhacd.obj"     # written above where the object has its own
        jobs.append({"name": s.name, "split": s.split, "mesh": (root / "objects" / f"{s.name}.obj").read_bytes(),
                     "parts": given.read_bytes() if given.is_file() else None, "mass": float(row.mass),
                     "n_pairs": p.pairs_per_object,
                     "n_views": p.train_views if s.split == "train" else p.test_views, "seed": seed, "index": i})
    fingerprints = [job_fingerprint(job) for job in jobs]
    store = _Progress(root)
    rows = [store.row(job["name"], fp) for job, fp in zip(jobs, fingerprints)]
    todo = [i for i, r in enumerate(rows) if r is None]
    t0, grasps = time.perf_counter(), 0
    with tqdm(total=len(jobs), initial=len(jobs) - len(todo), desc="objects", unit="object",
              disable=not progress) as bar:
        for k, result in run_tasks(_object_job, [jobs[i] for i in todo], workers=p.workers, backend=backend,
                                   address=address):
            i = todo[k]
            if rows[i] is not None:     # a retried job's result is taken once, never twice
                raise RuntimeError(f"object {jobs[i]['name']} was prepared twice")
            store.put(jobs[i]["name"], fingerprints[i], result)
            rows[i] = result["row"]
            _object_done(jobs[i]["name"])
            grasps += result["row"]["candidates"]
            bar.update()
            bar.set_postfix(grasps_per_s=f"{grasps / max(time.perf_counter() - t0, 1e-9):.0f}", refresh=False)
    missing = [job["name"] for job, r in zip(jobs, rows) if r is None]
    if missing:
        raise RuntimeError(f"{len(missing)} objects were not prepared (first: {missing[0]})")
    for job in jobs:
        store.place(job["name"], root)
    write_splits(root, [s.name for s in specs if s.split == "train"],
                 [s.name for s in specs if s.split == "test"], [s.name for s in specs if s.split == "shift"])
    store.remove()
    return objects.merge(pd.DataFrame(rows, columns=ROW_COLUMNS), on="name")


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
    with atomic.atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, **out)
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
