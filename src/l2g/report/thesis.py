"""The thesis' published numbers (docs/thesis_tables.csv, :data:`THESIS_5_3`), keyed as
the report's runs are named."""
from __future__ import annotations

from pathlib import Path

import pandas as pd

from l2g.config import run_name
from l2g.report.names import TOPS

THESIS_CSV = Path(__file__).resolve().parents[3] / "docs" / "thesis_tables.csv"
# Table 5.3 of the thesis: seconds per object (min, max, mean), on the thesis' GPU.
THESIS_5_3 = {"GPNet": (1.18, 44.04, 10.24), "L2G": (0.02, 0.27, 0.08)}
THESIS_MACHINE = "GPU (thesis)"


def load_thesis(path: str | Path = THESIS_CSV) -> dict[str, dict]:
    """The thesis' Tables 5.1, 5.2 (keys (metric, method, feature_extractor)) and 5.4 (keys
    (metric, variant)), as fractions: {"5.1": {...}, "5.2": {...}, "5.4": {...}}."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: missing (the thesis' numbers, docs/published_numbers.md)")
    df = pd.read_csv(path, dtype={"table": str}, keep_default_na=False, na_values={c: [""] for c in TOPS})
    out: dict[str, dict] = {"5.1": {}, "5.2": {}, "5.4": {}}
    for r in df.itertuples():
        values = [getattr(r, t) / 100 for t in TOPS]
        if r.table == "5.4":
            out["5.4"][(r.metric, r.variant)] = values
        elif r.table in out:
            out[r.table][(r.metric, r.method, r.feature_extractor)] = values
        else:
            raise ValueError(f"{path}: unknown table {r.table!r}")
    return out


def thesis_by_name(thesis: dict) -> dict[str, dict]:
    """The thesis' rows keyed (display name, metric), as our runs are named: Table 5.2's
    GPNet row, which names no feature extractor, stands beside our GPNet-PointNet++ (the
    model of GPNet's paper); Table 5.4's base and variant are L2G-DeCo and its variant."""
    base = {"method": "l2g", "encoder": "deco", "pretrained": True, "classifier_variant": False}
    names = {"base": run_name(base), "classifier_variant": run_name({**base, "classifier_variant": True})}
    return {
        "5.1": {(f"{m}-{e}", metric): v for (metric, m, e), v in thesis["5.1"].items()},
        "5.2": {(f"{m}-{e or 'PointNet++'}", metric): v for (metric, m, e), v in thesis["5.2"].items()},
        "5.4": {(names[variant], metric): v for (metric, variant), v in thesis["5.4"].items()},
    }


def thesis_quantities(table: dict) -> dict:
    """{(display name, metric, top*): fraction}, as :mod:`l2g.claims` looks the thesis up."""
    return {(name, metric, top): v for (name, metric), vals in table.items() for top, v in zip(TOPS, vals)}
