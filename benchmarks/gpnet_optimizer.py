"""GPNet as its original trains it (SGD with momentum 0.9, 4,000 proposals per step)
against this study's departure (Adam, 2,000), on training objects only.

    python benchmarks/gpnet_optimizer.py --data data/gpnet/benchmark --out /tmp/gpnet_optimizer \\
        [--reference reports/gpnet/train/gpnet/gpnet_pointnet2_seed0.csv] [--scale default]

Trains GPNet-PointNet++ (seed 0, params.yaml's schedule and budget) once per setting
whose history is not given: ``--reference`` is the pipeline's own history of the Adam
setting with the same params (the committed seed-0 run), which saves training it again.
Prints, per setting, the means over the last five epochs of the training losses and of
the validation losses (held-out training objects: the choice never looks at a test
object) and the wall-clock minutes.  The two proposal counts sample the same 1:1:2 shares
of proposals, so their BCEs are comparable.
"""
from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import pandas as pd

from l2g.config import load_params
from l2g.train import run_configuration, wall_minutes

SETTINGS = {"adam, 2,000 proposals (ours)": {"optimizer": "adam", "max_proposals_train": 2000},
            "sgd + momentum, 4,000 proposals (GPNet's)": {"optimizer": "sgd", "max_proposals_train": 4000}}
COLUMNS = ["train_total", "train_proposal", "train_grasp", "val_total", "val_grasp"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="data/gpnet/benchmark")
    ap.add_argument("--out", required=True, help="folder for the histories and checkpoints trained here")
    ap.add_argument("--reference", default=None, help="the Adam setting's history, already trained")
    ap.add_argument("--scale", default=None)
    args = ap.parse_args()
    base = load_params(scale=args.scale, overrides={"benchmark": "gpnet"})
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for i, (name, gpnet) in enumerate(SETTINGS.items()):
        if i == 0 and args.reference:
            history = pd.read_csv(args.reference)
        else:
            params = dataclasses.replace(base, gpnet=dataclasses.replace(base.gpnet, **gpnet))
            _, history = run_configuration(params, "gpnet_pointnet2", args.data, None, out / f"gpnet_{i}.pt")
            history.to_csv(out / f"gpnet_{i}.csv", index=False)
        last = history.tail(5)
        rows.append({"setting": name, "epochs": len(history), **{c: last[c].mean() for c in COLUMNS if c in last},
                     "minutes": wall_minutes(history)})
    print(f"GPNet-PointNet++, seed 0, scale {base.scale}: means of the last 5 epochs")
    print(pd.DataFrame(rows).to_string(index=False, float_format=lambda v: f"{v:.4f}"))


if __name__ == "__main__":
    main()
