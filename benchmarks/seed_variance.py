"""Seed variance: the headline runs retrained with other training seeds, scored on the test set.

    python benchmarks/seed_variance.py [--seeds 0,1,2] [--runs l2g_deco,gpnet_pointnet2]
                                       [--epochs-factors 3,6] [--data data/procedural/benchmark]
                                       [--out /tmp/l2g_seeds] [--csv PATH]

Table 5.1's comparison rests on one training run per method.  This retrains each run of
``--runs`` at the default scale with each seed of ``--seeds`` (the seed of the
validation hold-out, the initial weights, the views drawn and the targets; everything
else as params.yaml), on the same benchmark and the same pretrained DeCo encoder, and
scores every model on the same test clouds (sampled with params.yaml's seed) in
simulation, as the evaluation stage does.  The seed of params.yaml reuses the
pipeline's ``models/procedural/<run>_seed0.pt`` (the same seed trains bitwise the same weights).

``--epochs-factors 3,6`` also trains the L2G runs 6 x ``train.epochs`` epochs instead of
params.yaml's ``l2g.epochs_factor`` (3; the learning-rate halvings and the validations
stretched with it, as in the pipeline), as rows ``<run>_x6``: does a longer run than the
default scale's move the results?  GPNet runs are scored once.  Before eb461e7 long runs
slowed down 3x on a CPU (tiny weights of unused units, products in the subnormal range:
see the README's inference cost); ``benchmarks/training.py --state`` times it.

Prints one row per run and seed (simulation success and coverage at top 10/30/50/100 %,
grasps per view), the classifier's final validation BCE and recall (from the checkpoint's
history), each run's mean and sample standard deviation over the seeds, and
the L2G minus GPNet difference per seed (the first run of ``--runs`` minus the second).
Checkpoints go to ``--out`` (an interrupted run resumes there; a finished one is
reused).  This measures the spread of our reproduction, not a result to tune on: no
setting is chosen from it.
"""
from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from l2g import metrics
from l2g.config import load_params
from l2g.data.layout import GPNetData
from l2g.evaluate import score_records, simulated_predictions
from l2g.train import load_model, run_configuration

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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--runs", default="l2g_deco,gpnet_pointnet2")
    ap.add_argument("--data", default="data/procedural/benchmark")
    ap.add_argument("--encoder", default="models/procedural/deco_pretrained.pt")
    ap.add_argument("--epochs-factors", default=None,
                    help="L2G trains N x train.epochs for each N listed (default: params.yaml's l2g.epochs_factor)")
    ap.add_argument("--out", default="/tmp/l2g_seeds")
    ap.add_argument("--csv", default=None, help="also write the per-seed rows here")
    args = ap.parse_args()
    base = load_params()
    data = GPNetData(args.data)
    seeds = [int(s) for s in args.seeds.split(",")]
    runs = args.runs.split(",")
    factors = ([base.l2g.epochs_factor] if args.epochs_factors is None
               else [int(f) for f in args.epochs_factors.split(",")])
    unknown = [r for r in runs if r not in base.train.configurations]
    if unknown:
        raise SystemExit(f"unknown run(s) {unknown}: choose from {sorted(base.train.configurations)}")
    if min(factors) < 1:
        raise SystemExit(f"--epochs-factors must be at least 1, not {min(factors)}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for factor in factors:
        stretched = factor != base.l2g.epochs_factor
        params = dataclasses.replace(base, l2g=dataclasses.replace(base.l2g, epochs_factor=factor))
        for seed in seeds:
            for run in runs:
                method = base.train.configurations[run]["method"]
                if stretched and method != "l2g":
                    continue  # GPNet's length does not depend on l2g.epochs_factor: scored once
                label = f"{run}_x{factor}" if stretched else run
                pipeline_model = seed == base.seed and not stretched   # models/ holds it already
                checkpoint = Path(f"models/procedural/{run}_seed{seed}.pt") if pipeline_model else out / f"{label}_seed{seed}.pt"
                t0 = time.perf_counter()
                if not pipeline_model and not checkpoint.is_file():
                    # the checkpoint is written when training ends; a .resume file holds the epochs before
                    run_configuration(dataclasses.replace(params, seed=seed), run, args.data, args.encoder,
                                      checkpoint)
                if not checkpoint.is_file():
                    raise SystemExit(f"{checkpoint} is missing: run `dvc repro` (or `dvc checkout`) first")
                minutes = (time.perf_counter() - t0) / 60
                model, extra = load_model(checkpoint)
                row = test_scores(test_records(model, method, base, data, f"{label} seed {seed}"), data)
                history = pd.DataFrame(extra["history"])
                final = {c: history[c].dropna().iloc[-1] for c in VALIDATION if c in history}  # L2G's classifier
                rows.append({"run": label, "seed": seed, "epochs": len(history), "train_min": minutes, **row,
                             **final})
                print(f"{label} seed {seed}: " + "  ".join(f"{c} {row[c]:.1%}" for c in COLUMNS), flush=True)
    table = pd.DataFrame(rows)
    if args.csv:
        table.to_csv(args.csv, index=False, float_format="%.5g")
    print(f"\n{len(data.test_shapes)} test objects x {base.evaluate.views} views, default scale; "
          f"train min ~0: a checkpoint reused")
    print_table(table, runs)


def _line(run: str, seed, trained: str, values, fmt: str, rest: str = "") -> str:
    return f"{run:<16} {seed:>4} {trained:>16} " + " ".join(format(values[c], fmt) for c in COLUMNS) + rest


def _rest(values) -> str:
    """Grasps per view, then the final validation BCE and recall where the run has them."""
    return f" {values['grasps']:7.1f}" + "".join(
        f" {values[c]:8.3f}" if c in values and pd.notna(values[c]) else f" {'':>8}" for c in VALIDATION)


def print_table(table: pd.DataFrame, runs: list[str]) -> None:
    """Per-seed rows, each run's mean and sd, and the first run minus the second per seed."""
    print(f"{'run':<16} {'seed':>4} {'epochs':>6} {'train min':>9} " + " ".join(f"{c:>7}" for c in COLUMNS)
          + f" {'grasps':>7} {'val BCE':>8} {'val rec':>8}")
    for _, r in table.iterrows():
        print(_line(r["run"], r["seed"], f"{r['epochs']:>6} {r['train_min']:9.1f}", r, "7.1%", _rest(r)))
    for run, group in table.groupby("run", sort=False):
        if len(group) < 2:
            continue
        values = group[COLUMNS + ["grasps"] + [c for c in VALIDATION if c in group]]
        for name, stat in (("mean", values.mean()), ("sd", values.std(ddof=1))):
            print(_line(run, name, "", stat, "7.1%", _rest(stat)))
    if len(runs) >= 2:
        first, second = (table[table["run"] == r].set_index("seed")[COLUMNS] for r in runs[:2])
        diff = 100 * (first - second).dropna()
        print(f"\n{runs[0]} minus {runs[1]}, per seed (percentage points):")
        for seed, d in diff.iterrows():
            print(_line("", seed, "", d, "+7.1f"))
        print(_line("", "min", "", diff.min(), "+7.1f"))


if __name__ == "__main__":
    main()
