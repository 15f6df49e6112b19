"""The headline numbers as `dvc metrics show` prints them: one small file per run.

    python -m l2g.headline reports/<benchmark>

reads the report's ``metrics.json`` and ``table_5_3.csv`` there and writes
``reports/<benchmark>/headline/<run>.json``: the run's simulation success and coverage at
the top 10 % and 100 % of its grasps (percent, the mean of the seeds' values: Table 5.1,
as in ``metrics.json``) and, for a run that Table 5.3 times, ``speedup``: how many times faster
than GPNet-PointNet++ it predicts (1.0 for GPNet-PointNet++ itself).  DVC prints a row per
file and a column per key, so a handful of keys per file keeps both benchmarks' runs in
one table that fits a terminal (``metrics.json``, with its claims, keeps the whole set).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import pandas as pd

from l2g.atomic import write_text

FOLDER = "headline"
#: metrics.json's keys of a run, in the order they are written
KEYS = ("sim10", "sim100", "cov10", "cov100")
#: the method the speed-ups are relative to (Table 5.3's `method`)
REFERENCE = "GPNet"


def headline(metrics: dict, timing: pd.DataFrame | None = None) -> dict[str, dict]:
    """Per run of ``metrics`` (metrics.json), its headline keys; ``timing`` (Table 5.3) adds
    each timed run's speed-up over the REFERENCE method."""
    rows = {run: {k: value[k] for k in KEYS if k in value}
            for run, value in metrics.items() if isinstance(value, dict) and set(KEYS) & set(value)}
    if timing is not None and "source" in timing:
        ours = timing[timing["source"] == "ours"]
        reference = ours.loc[ours["method"] == REFERENCE, "mean_s"]
        if len(reference) == 1 and float(reference.iloc[0]) > 0:
            for run, seconds in zip(ours["run"], ours["mean_s"]):
                if run in rows and float(seconds) > 0 and math.isfinite(float(seconds)):
                    rows[run]["speedup"] = round(float(reference.iloc[0]) / float(seconds), 1)
    return rows


def write_headline(reports: str | Path) -> list[Path]:
    """Writes ``<reports>/headline/<run>.json`` from ``<reports>/metrics.json`` (and
    ``table_5_3.csv`` where there is one); a file of a run no longer in metrics.json is
    removed.  Returns the files written."""
    reports = Path(reports)
    metrics = json.loads((reports / "metrics.json").read_text())
    timing = pd.read_csv(reports / "table_5_3.csv") if (reports / "table_5_3.csv").is_file() else None
    folder = reports / FOLDER
    written = [write_text(folder / f"{run}.json", json.dumps(row, indent=2) + "\n")
               for run, row in headline(metrics, timing).items()]
    for stale in set(folder.glob("*.json")) - set(written):
        stale.unlink()
    return written


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m l2g.headline", description=__doc__.splitlines()[0])
    parser.add_argument("reports", help="a benchmark's reports folder, reports/<benchmark>")
    args = parser.parse_args(argv)
    if not (Path(args.reports) / "metrics.json").is_file():
        print(f"error: no {Path(args.reports) / 'metrics.json'} (run the report stage first)", file=sys.stderr)
        return 2
    written = write_headline(args.reports)
    print(f"{len(written)} runs' headline in {Path(args.reports) / FOLDER}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
