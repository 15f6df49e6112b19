"""Does a float16 release change Table 5.1?  A model's test-split evaluation with its
weights rounded to float16 (what ``python -m l2g.release --half`` ships), beside the
pipeline's evaluation of the same float32 model.

    python benchmarks/half_precision.py [--run gpnet_pointnet2] [--benchmark procedural] [--seed 0] [--variant x8]

Evaluates exactly as the evaluation stage does (same views, cloud sampling seed,
simulator, headline protocol) and prints Table 5.1's cells (percent) of both and their
difference, plus how many predicted grasps differ.  Needs the pipeline's outputs of the
run (``dvc repro evaluate_gpnet@<run>-<k>``, or with ``--variant x<m>`` the learning curve's
point of budget ``m``, ``evaluate_curve_gpnet@<run>-<m>-<k>``), made on the same kind of CPU.
"""
from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from l2g import metrics
from l2g.config import load_params
from l2g.data.layout import GPNetData
from l2g.evaluate import score_records, simulated_predictions
from l2g.release import release_checkpoint
from l2g.study import Study
from l2g.train import load_model


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", default="gpnet_pointnet2")
    ap.add_argument("--benchmark", default="procedural")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--variant", default="", help="a learning-curve point, x<m> (default: the study's own run)")
    args = ap.parse_args()
    params = load_params("params.yaml", seed=args.seed)
    study = Study(args.benchmark, variant=args.variant)
    source = study.model(args.run, args.seed)
    torch.set_num_threads(params.train.threads)
    with tempfile.TemporaryDirectory() as tmp:
        half = release_checkpoint(source, Path(tmp) / "half.pt", half=True)
        size = half.stat().st_size / 1e6
        model, _ = load_model(half)
    data = GPNetData(study.data_root)
    e = params.evaluate
    gpnet = params.train.configurations[args.run]["method"] == "gpnet"
    records, _ = simulated_predictions(model.eval(), gpnet, data, data.test_shapes, e.views, e.n_points,
                                       params.seed, e.workers, progress=True)
    per_view, _ = score_records(records, data)
    ours16 = metrics.summarize(per_view)
    ours32 = metrics.summarize(pd.read_csv(study.evaluation_csv(args.run, args.seed, "test")))
    pipeline = np.load(study.predictions(args.run, args.seed, "test"))
    n16 = sum(len(r["centers"]) for r in records)
    print(f"\n{args.run} seed {args.seed}: float32 {source.stat().st_size / 1e6:.1f} MB (the pipeline's), "
          f"float16 release {size:.1f} MB; predicted grasps {len(pipeline['scores'])} (float32), {n16} (float16)")
    print(f"{'metric':<20} {'column':<7} {'float32':>8} {'float16':>8} {'diff (pp)':>9}")
    for metric in metrics.METRICS:
        for col in ours16.columns:
            a, b = 100 * ours32.loc[metric, col], 100 * ours16.loc[metric, col]
            print(f"{metric:<20} {col:<7} {a:8.2f} {b:8.2f} {b - a:+9.2f}")


if __name__ == "__main__":
    main()
