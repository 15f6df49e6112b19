"""Annotation density: a run (L2G-DeCo by default) retrained on training objects with denser grasp annotations.

    python benchmarks/annotation_density.py [--extra-pairs 1600] [--run l2g_deco] [--seed N]
                                            [--baseline PATH] [--data data/procedural/benchmark]
                                            [--out /tmp/l2g_density] [--workers 2]

GPNet's release annotates ~100k simulated grasps per object; the default scale ~5.4k
(``prepare.pairs_per_object: 400`` antipodal pairs x 9-18 pitches).  L2G learns its
sampler, regression and classifier targets from these annotations, so a sparse
annotation may be what keeps its simulation success at top 10 % below the thesis'.

This copies the benchmark to ``--out``/data and adds ``--extra-pairs`` pairs to every
training object there, drawn and simulated as ``prepare`` does (the same sampler and
simulator, the object's own mass and convex decomposition; a generator seeded by
(seed, object index, 1), so never a pair the ``prepare`` stage drew).  The test objects,
their annotations and every view stay as they are.  It then trains ``--run`` on the
copy with params.yaml's default settings and the training seed ``--seed`` (default
params.yaml's), and scores it beside ``--baseline`` (default the pipeline's
``models/procedural/<run>_seed0.pt``; for another seed, the same run trained on the default annotation
with that seed, e.g. the pipeline's ``models/procedural/<run>_seed1.pt`` from ``dvc exp run -S 'seeds=[0,1]'``)
on the same test clouds in simulation, as the evaluation stage does.

Simulation success does not depend on the annotations; coverage does (on the test
objects, whose annotations are unchanged).  The validation objects are training
objects, so their BCE and recall are measured against denser labels and are not
comparable.  The seed spread of the default run is the pipeline's (params.yaml ``seeds``,
docs/findings.md "Seed variance").  An interrupted run resumes: annotated objects are
listed in ``--out``/annotated.txt, and training resumes from its checkpoint.
This diagnoses our reproduction; it is not a setting chosen on the test objects.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing as mp
import shutil
import time
from pathlib import Path

import numpy as np
import pandas as pd
import trimesh
import torch
from tqdm.auto import tqdm

from l2g import metrics
from l2g.config import load_params
from l2g.data.annotation import annotate
from l2g.data.layout import GPNetData, write_annotations
from l2g.evaluate import score_records, simulated_predictions
from l2g.objects.loader import object_mass, read_obj_parts
from l2g.sim import Status
from l2g.train import load_model, run_configuration

FIELDS = ("centers", "quats", "widths", "contacts", "cos", "success", "status")
COLUMNS = [f"{m}@{k}" for m in ("sim", "cov") for k in metrics.TOP_PERCENTS]
VALIDATION = ("val_bce", "val_cls_recall")


def test_records(model, method: str, params, data: GPNetData, label: str) -> list[dict]:
    """One model's simulated predictions on the test views, as the evaluation stage makes them."""
    e = params.evaluate
    torch.set_num_threads(params.train.threads)
    print(f"{label}: predicting and simulating", flush=True)
    return simulated_predictions(model, method == "gpnet", data, data.test_shapes, e.views, e.n_points,
                                 params.seed, e.workers, desc=f"{label} predicting")[0]


def test_scores(records: list[dict], data: GPNetData) -> dict:
    """Headline metrics of test_records' output, as `evaluate.evaluate_run` scores them."""
    summary = metrics.summarize(score_records(records, data)[0])
    row = {f"sim@{k}": summary.loc["simulation_success", f"top{k}"] for k in metrics.TOP_PERCENTS}
    row |= {f"cov@{k}": summary.loc["coverage", f"top{k}"] for k in metrics.TOP_PERCENTS}
    row["grasps"] = float(np.mean([len(r["centers"]) for r in records]))
    return row


def densify(job: tuple) -> dict:
    """Write to `root` one object's annotations from `source` with `extra_pairs` simulated
    pairs added (always from the source's: doing it twice gives the same files)."""
    source, root, name, index, extra_pairs, seed = job
    objects = Path(source) / "objects"
    mesh = trimesh.load(objects / f"{name}.obj", process=False, force="mesh")
    parts = read_obj_parts(objects / f"{name}_vhacd.obj")
    old = GPNetData(source).grasps(name)
    new = annotate(mesh, np.random.default_rng([seed, index, 1]), extra_pairs,
                   mass=object_mass(objects / f"{name}.urdf"), parts=parts)
    merged = {k: np.concatenate([old[k], new[k]]) for k in FIELDS}
    write_annotations(root, name, merged)
    return {"name": name, "candidates_before": len(old["success"]), "candidates_after": len(merged["success"]),
            "positives_before": int(old["success"].sum()), "positives_after": int(merged["success"].sum())}


def dense_copy(source: Path, out: Path, extra_pairs: int, seed: int, workers: int) -> pd.DataFrame:
    """The benchmark under out/data with every training object densified (resumable)."""
    data_dir, done_file, stats_file = out / "data", out / "annotated.txt", out / "annotated.csv"
    if not data_dir.is_dir():
        shutil.rmtree(out / "data.partial", ignore_errors=True)   # a copy cut short
        shutil.copytree(source, out / "data.partial")
        (out / "data.partial").rename(data_dir)
    done = set(done_file.read_text().split()) if done_file.is_file() else set()
    shapes = GPNetData(data_dir).train_shapes
    if not shapes:
        raise SystemExit(f"{source} has no training object")
    jobs = [(str(source), str(data_dir), name, i, extra_pairs, seed)
            for i, name in enumerate(shapes) if name not in done]
    rows = [pd.read_csv(stats_file)] if stats_file.is_file() else []
    with mp.get_context("spawn").Pool(workers) as pool, done_file.open("a") as log:
        for row in tqdm(pool.imap_unordered(densify, jobs), total=len(jobs), desc="annotating"):
            rows.append(pd.DataFrame([row]))
            pd.concat(rows).to_csv(stats_file, index=False)   # then the name: a crash between redoes it
            log.write(row["name"] + "\n")
            log.flush()
    return pd.concat(rows).drop_duplicates("name", keep="last")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--extra-pairs", type=int, default=1600, help="pairs added to every training object")
    ap.add_argument("--run", default="l2g_deco")
    ap.add_argument("--data", default="data/procedural/benchmark")
    ap.add_argument("--encoder", default="models/procedural/deco_pretrained.pt")
    ap.add_argument("--out", default="/tmp/l2g_density")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=None, help="training seed (default: params.yaml's)")
    ap.add_argument("--baseline", default=None, help="the run trained on the default annotation with this seed "
                    "(default: models/procedural/<run>_seed0.pt, params.yaml's seed)")
    args = ap.parse_args()
    params = load_params()
    seed = params.seed if args.seed is None else args.seed
    if seed != params.seed and args.baseline is None:
        raise SystemExit(f"--seed {seed} needs --baseline: {args.run} trained on the default annotation with seed "
                         f"{seed} (dvc exp run -S 'seeds=[0,{seed}]' writes models/procedural/{args.run}_seed{seed}.pt)")
    if args.run not in params.train.configurations:
        raise SystemExit(f"unknown run {args.run!r}: choose from {sorted(params.train.configurations)}")
    if args.extra_pairs < 1:
        raise SystemExit(f"--extra-pairs must be at least 1, not {args.extra_pairs}")
    baseline = Path(args.baseline or f"models/procedural/{args.run}_seed0.pt")
    if not baseline.is_file():
        raise SystemExit(f"{baseline} is missing" + ("" if args.baseline else ": run `dvc repro` (or `dvc checkout`)"))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    settings = {"extra_pairs": args.extra_pairs, "data": str(Path(args.data).resolve())}   # of the annotation
    settings_file = out / "settings.json"
    if settings_file.is_file() and json.loads(settings_file.read_text()) != settings:
        raise SystemExit(f"{out} holds a run with other settings ({settings_file.read_text().strip()}): "
                         "choose another --out")
    settings_file.write_text(json.dumps(settings) + "\n")

    t0 = time.perf_counter()
    stats = dense_copy(Path(args.data), out, args.extra_pairs, params.seed, args.workers)
    annotate_min = (time.perf_counter() - t0) / 60
    checkpoint = out / f"{args.run}_dense_seed{seed}.pt"
    t0 = time.perf_counter()
    if not checkpoint.is_file():   # written when training ends; a .resume file holds the epochs before
        run_configuration(dataclasses.replace(params, seed=seed), args.run, out / "data", args.encoder, checkpoint)
    train_min = (time.perf_counter() - t0) / 60

    method = params.train.configurations[args.run]["method"]
    test_data = GPNetData(args.data)
    rows, per_object, outcomes = [], {}, {}
    for label, path, pairs in ((f"{args.run} seed {seed}", baseline, params.prepare.pairs_per_object),
                               (f"{args.run} seed {seed} dense", checkpoint, params.prepare.pairs_per_object + args.extra_pairs)):
        model, extra = load_model(path)
        history = pd.DataFrame(extra["history"])
        records = test_records(model, method, params, test_data, label)
        rows.append({"run": label, "pairs": pairs, **test_scores(records, test_data),
                     **{c: history[c].dropna().iloc[-1] for c in VALIDATION if c in history}})
        kept = [r for r in records if len(r["status"])]
        per_object[label] = pd.Series([np.mean(r["status"] == 0) for r in kept],
                                      [r["shape"] for r in kept]).groupby(level=0).mean()
        shapes = [r["shape"] for r in kept for _ in r["status"]]
        outcomes[label] = pd.DataFrame({"status": np.concatenate([r["status"] for r in kept]),
                                        "width": np.concatenate([r["widths"] for r in kept])}, shapes)
    table = pd.DataFrame(rows)
    table.to_csv(out / f"results_seed{seed}.csv", index=False, float_format="%.5g")

    train_stats = stats.sum(numeric_only=True)
    print(f"\ntraining objects: {len(stats)}, candidates {train_stats['candidates_before']:.0f} -> "
          f"{train_stats['candidates_after']:.0f}, positives {train_stats['positives_before']:.0f} -> "
          f"{train_stats['positives_after']:.0f}; annotating {annotate_min:.1f} min, training {train_min:.1f} min "
          f"(~0: reused from {out})")
    print(f"{len(test_data.test_shapes)} test objects x {params.evaluate.views} views; validation BCE / recall "
          "of the dense run are against denser labels\n")
    print(f"{'run':<24} {'pairs':>5} " + " ".join(f"{c:>7}" for c in COLUMNS) + f" {'grasps':>7} {'val BCE':>8} "
          f"{'val rec':>8}")
    for _, r in table.iterrows():
        print(f"{r['run']:<24} {r['pairs']:>5} " + " ".join(f"{r[c]:7.1%}" for c in COLUMNS)
              + f" {r['grasps']:7.1f}" + "".join(f" {r[c]:8.3f}" for c in VALIDATION if c in r))
    moved = print_per_object(pd.DataFrame(per_object), outcomes, test_data)
    moved_categories = sorted({n.rsplit("_", 1)[0] for n in moved})
    for label, data in (("default", test_data), ("dense", GPNetData(out / "data"))):
        for category in moved_categories:
            annotations = [data.grasps(n) for n in data.train_shapes if n.rsplit("_", 1)[0] == category]
            widths = np.concatenate([g["widths"][g["success"]] for g in annotations] or [np.zeros(0)])
            if not len(widths):     # no category in the name (GPNet's objects) or no success
                continue
            shares = np.histogram(widths, bins=np.arange(0, 0.0951, 0.01))[0] / len(widths)
            print(f"training {category}s, {label} annotation: widths of the successes in 10 mm bins from 0: "
                  + " ".join(f"{x:.1%}" for x in shares))


def print_per_object(success: pd.DataFrame, outcomes: dict[str, pd.DataFrame], data: GPNetData,
                     changed: float = 0.4) -> list[str]:
    """Simulation success of all grasps per test object (views averaged), sorted by the change
    (a decomposition after the fact, not a result), and how the grasps end and how wide they
    are on the objects whose success changed by more than `changed`; returns those objects."""
    base, dense = success.columns
    empty = success.index[success.isna().any(axis=1)]     # no grasp on any view for one of the runs
    success = success.dropna()
    success["change"] = success[dense] - success[base]
    success = success.sort_values("change")
    print(f"\nsimulation success of all grasps per test object:\n{success.round(3).to_string()}")
    moved = success.index[success["change"].abs() > changed]
    rest = success.drop(moved)
    if len(empty):
        print(f"left out, no grasp on any view for one of the runs: {', '.join(empty)}")
    print(f"mean over the {len(rest)} objects whose success changed by at most {changed:.0%}: "
          f"{rest[base].mean():.1%} -> {rest[dense].mean():.1%}")
    if len(moved):
        print(f"how the grasps end on {', '.join(moved)}:")
        quartiles = lambda w: " / ".join(f"{1000 * q:.0f}" for q in np.percentile(w, [25, 50, 75]))  # noqa: E731
        for label, grasps in outcomes.items():
            s = grasps[grasps.index.isin(moved)]
            print(f"  {label:<22} width quartiles {quartiles(s['width'])} mm; " + "  ".join(
                f"{Status(k).name.lower()} {np.mean(s['status'] == k):.1%}" for k in sorted(np.unique(s["status"]))))
        for shape in moved:
            g = data.grasps(shape)
            print(f"  {shape} annotated successes: width quartiles {quartiles(g['widths'][g['success']])} mm")
    return list(moved)


if __name__ == "__main__":
    main()
