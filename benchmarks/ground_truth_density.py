"""Ground-truth density: rule-based success and coverage re-scored against denser test annotations.

    python benchmarks/ground_truth_density.py --data data/gpnet/benchmark \
        --eval data/gpnet/eval/l2g_deco_seed0_test.npz --eval data/gpnet/eval/gpnet_pointnet2_seed0_test.npz \
        [--pairs 1600,3200] [--objects 30] [--out /tmp/l2g_gt_density] [--workers 2]

Rule-based success and coverage compare each predicted grasp with the *positive
ground-truth* grasps of its object (metrics.py).  GPNet's release annotates ~100k
simulated candidates per object; our default ~5.4k (``prepare.pairs_per_object: 400``
antipodal pairs x 9-18 pitches).  A sparser ground truth leaves good predictions
unmatched (rule-based success falls) and holds fewer grasps to cover (coverage, a
fraction of them, rises).  The thesis' two numbers were measured on GPNet's dense one.

This adds pairs to every test object, drawn and simulated as ``prepare`` does (the
same sampler and simulator, the object's mass and convex parts; a generator seeded by
(seed, object index, 2, level), so never a pair ``prepare`` or
``annotation_density.py`` drew).  Levels are nested: ``--pairs 1600,3200`` means 1200
pairs on top of the default 400, then 1600 more.  The predictions (the evaluation
files) are not re-run: simulation success does not depend on the ground truth.
Prints, per run and density, the two metrics at top 10 % and 100 % under the headline
protocol (pose vs pose) and the original L2G evaluator's (contact midpoint vs pose).
Resumable: every (object, level) annotation is a file in ``--out``.
"""
from __future__ import annotations

import argparse
import multiprocessing as mp
from pathlib import Path

import numpy as np
import pandas as pd
import trimesh
from tqdm.auto import tqdm

from l2g import metrics
from l2g.config import load_params
from l2g.data.annotation import annotate
from l2g.data.layout import GPNetData
from l2g.diagnostics import load_predictions
from l2g.evaluate import HEADLINE_SYMMETRIC, score_records
from l2g.objects.loader import object_mass, read_obj_parts
from l2g.sim import Status


def annotate_level(job: tuple) -> str:
    """Simulate `extra` new pairs of one object at one level into `path` (positives only)."""
    data_root, name, index, level, extra, seed, path = job
    objects = Path(data_root) / "objects"
    mesh = trimesh.load(objects / f"{name}.obj", process=False, force="mesh")
    new = annotate(mesh, np.random.default_rng([seed, index, 2, level]), extra,
                   mass=object_mass(objects / f"{name}.urdf"), parts=read_obj_parts(objects / f"{name}_vhacd.obj"))
    ok = new["success"]
    tmp = Path(path).with_suffix(".partial.npz")
    np.savez(tmp, centers=new["centers"][ok], quats=new["quats"][ok], candidates=len(ok))
    tmp.rename(path)
    return name


def dense_positives(data: GPNetData, shapes: list[str], levels: list[int], base_pairs: int, out: Path,
                    seed: int, workers: int) -> dict:
    """{level pairs: {shape: (centres, quats, candidates)}}, the default annotation first."""
    index = {s: i for i, s in enumerate(sorted(set(data.train_shapes) | set(data.test_shapes)))}
    jobs, previous = [], base_pairs
    for level, pairs in enumerate(levels, start=1):
        for s in shapes:
            path = out / f"{s}_level{level}_{pairs}.npz"
            if not path.is_file():
                jobs.append((str(data.root), s, index[s], level, pairs - previous, seed, str(path)))
        previous = pairs
    if jobs:
        with mp.get_context("spawn").Pool(workers) as pool:
            for _ in tqdm(pool.imap_unordered(annotate_level, jobs), total=len(jobs), desc="annotating"):
                pass
    result, current = {}, {}
    for s in shapes:
        g = data.grasps(s)
        current[s] = (g["centers"][g["success"]], g["quats"][g["success"]], len(g["success"]))
    result[base_pairs] = dict(current)
    for level, pairs in enumerate(levels, start=1):
        for s in shapes:
            add = np.load(out / f"{s}_level{level}_{pairs}.npz")
            c, q, n = current[s]
            current[s] = (np.concatenate([c, add["centers"]]), np.concatenate([q, add["quats"]]),
                          n + int(add["candidates"]))
        result[pairs] = dict(current)
    return result


def records_of(path: Path) -> list[dict]:
    """An evaluation file's predictions, one record per (object, view), in their scored order."""
    try:
        d = load_predictions(path)
    except ValueError as exc:
        raise SystemExit(f"{exc} (run the evaluate stage)")
    keys = pd.DataFrame({"shape": d["shapes"], "view": d["views"]})
    return [{"shape": shape, "view": int(view), "centers": d["centers"][idx], "quaternions": d["quaternions"][idx],
             "scores": d["scores"][idx], "sim_success": d["status"][idx] == int(Status.SUCCESS)}
            for (shape, view), idx in keys.groupby(["shape", "view"], sort=True).indices.items()]


class DensePositives:
    """GPNetData's ``grasps(shape)`` for the evaluation's scoring, from one level's positives."""

    def __init__(self, positives: dict):
        self.positives = positives

    def grasps(self, shape: str) -> dict:
        centers, quats, _ = self.positives[shape]
        return {"centers": centers, "quats": quats, "success": np.ones(len(centers), bool)}


def rescore(records: list[dict], positives: dict, pred_offset: float | None) -> pd.DataFrame:
    """The evaluation's headline scoring of ``records`` against one level's positives."""
    rows, _ = score_records(records, DensePositives(positives), HEADLINE_SYMMETRIC, pred_offset=pred_offset)
    return metrics.summarize(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="data/gpnet/benchmark")
    ap.add_argument("--eval", action="append", required=True, help="an evaluation .npz (repeat for several runs)")
    ap.add_argument("--pairs", default="1600", help="comma-separated total pairs per test object, increasing")
    ap.add_argument("--objects", type=int, default=None, help="only the first N test objects (default all)")
    ap.add_argument("--out", default="/tmp/l2g_gt_density")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    params = load_params()
    data = GPNetData(args.data)
    shapes = data.test_shapes[:args.objects] if args.objects else data.test_shapes
    if not shapes:
        raise SystemExit(f"{args.data} has no test object")
    base = params.prepare.pairs_per_object
    levels = [int(p) for p in args.pairs.split(",")]
    if any(b <= a for a, b in zip([base, *levels], levels)):
        raise SystemExit(f"--pairs must increase from the default {base}: got {args.pairs}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    positives = dense_positives(data, shapes, levels, base, out, params.seed, args.workers)
    runs = {Path(p).stem: [r for r in records_of(Path(p)) if r["shape"] in shapes] for p in args.eval}
    rows = []
    for pairs, pos in positives.items():
        cand = np.mean([n for _, _, n in pos.values()])
        n_pos = np.mean([len(c) for c, _, _ in pos.values()])
        for run, records in runs.items():
            for protocol, offset in (("pose vs pose", None), ("midpoint vs pose", 0.0)):
                s = rescore(records, pos, offset) * 100
                rows.append({"run": run, "pairs": pairs, "candidates": round(cand), "positives": round(n_pos),
                             "protocol": protocol,
                             **{f"{m}_{t}": s.loc[m, t] for m in ("rule_based_success", "coverage")
                                for t in ("top10", "top100")}})
    table = pd.DataFrame(rows).sort_values(["run", "protocol", "pairs"])
    table.to_csv(out / "ground_truth_density.csv", index=False)
    print(f"{len(shapes)} test objects of {args.data}; candidates and positives are means per object")
    print(table.to_string(index=False, float_format=lambda v: f"{v:.1f}"))
    print(f"written: {out / 'ground_truth_density.csv'}")


if __name__ == "__main__":
    main()
