"""The report's files: each table as CSV, tables.md, metrics.json and the figures, every
one written atomically (:mod:`l2g.atomic`)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from l2g.atomic import save_figure, write_csv, write_text  # noqa: F401 - the report's writers
from l2g.report.runs import Runs


def write_tables(tables: dict[str, tuple[str, pd.DataFrame]], out_dir: str | Path,
                 sections: list[str]) -> Path:
    """Each table as CSV; the Markdown `sections` in one page, tables.md."""
    out_dir = Path(out_dir)
    for key, (_, df) in tables.items():
        write_csv(df, out_dir / f"{key}.csv", float_format="%.6g")
    return write_text(out_dir / "tables.md", "\n".join(sections))


def key_metrics(runs: Runs, tables: dict[str, tuple[str, pd.DataFrame]], claims: list) -> dict:
    """The headline set for `dvc metrics show` / `dvc exp show` (the full set is in the
    CSVs): per run id, simulation success and coverage at top 10 % and 100 % (percent);
    the speed ratio; each claim's verdict as a word."""
    out = {}
    ours = pd.concat([tables[k][1] for k in ("table_5_1", "table_5_4") if k in tables])
    ours = ours[ours["source"] == "ours"].drop_duplicates(["metric", "run_id"]).set_index(["run_id", "metric"])
    short = {"simulation_success": "sim", "coverage": "cov"}
    for run in runs.names:
        out[run] = {f"{short[m]}{p}": round(100 * float(ours.loc[(run, m), f"top{p}"]), 1)
                    for m in short for p in (10, 100)}
    t53 = tables["table_5_3"][1]
    times = t53[t53["source"] == "ours"].set_index("method")["mean_s"]
    if {"GPNet", "L2G"} <= set(times.index):
        out["speedup"] = round(float(times["GPNet"] / times["L2G"]), 1)
    out["claims"] = {c.key: c.verdict for c in claims}
    return out


def write_metrics(metrics: dict, path: str | Path) -> None:
    """metrics.json; a value that could not be computed (NaN) is written as null."""
    clean = lambda v: {k: clean(x) for k, x in v.items()} if isinstance(v, dict) else (  # noqa: E731
        None if isinstance(v, float) and np.isnan(v) else v)
    write_text(path, json.dumps(clean(metrics), indent=2, sort_keys=False) + "\n")
