"""Simulation success of run A minus run B at every k, with the 95 % bootstrap interval the
report's claims use (l2g.claims: the test objects resampled, paired, and each run's seeds
resampled apart).  Each run is one or more per-view test CSVs, one per training seed:

    python scripts/compare_runs.py \
        --a reports/gpnet/variants/x10_<options>/eval/l2g_deco_seed{0,1}_test.csv \
        --b reports/gpnet/variants/x10/eval/gpnet_pointnet2_seed0_test.csv

A difference is "above" (A better) or "below" when its whole interval is on one side of 0
(the claims' rule).
"""
import argparse
import re
import sys

import pandas as pd

from l2g.claims import Quantity, paired_difference, per_object
from l2g.metrics import PERCENT_COLUMNS


def read_run(paths: list[str]) -> pd.DataFrame:
    """The per-view rows of one run's seeds, a ``seed`` column taken from each file's name."""
    frames = []
    for path in paths:
        found = re.search(r"_seed(\d+)_", path)
        if not found:
            sys.exit(f"error: {path}: no _seed<k>_ in the file name, so its seed is unknown")
        frames.append(pd.read_csv(path).assign(seed=int(found.group(1))))
    seeds = [f["seed"].iloc[0] for f in frames]
    if len(set(seeds)) < len(seeds):
        sys.exit(f"error: two files of one run have the same seed: {paths}")
    return pd.concat(frames)


def compare(a: pd.DataFrame, b: pd.DataFrame, seed: int = 0) -> pd.DataFrame:
    """One row per k: each run's mean over seeds and objects, A - B and its interval (points)."""
    rows = []
    for column in PERCENT_COLUMNS:
        sa, sb = (per_object(run, "simulation_success", column) for run in (a, b))
        q = Quantity(column, *(100 * v for v in paired_difference(sa, sb, seed)))
        rows.append({"k": column, "A": 100 * sa.mean(axis=1).mean(), "B": 100 * sb.mean(axis=1).mean(),
                     "A - B": q.estimate, "low": q.low, "high": q.high, "side": q.side})
    return pd.DataFrame(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--a", nargs="+", required=True, help="run A's per-view test CSVs, one per seed")
    ap.add_argument("--b", nargs="+", required=True, help="run B's per-view test CSVs, one per seed")
    args = ap.parse_args(argv)
    a, b = read_run(args.a), read_run(args.b)
    print(f"A: {a['seed'].nunique()} seed(s), B: {b['seed'].nunique()} seed(s); simulation success, %")
    print(compare(a, b).to_string(index=False, float_format="%.1f"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
