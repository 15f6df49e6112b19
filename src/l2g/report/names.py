"""The tables' value columns and how tables and figures name metrics and columns."""
from __future__ import annotations

import numpy as np

from l2g.metrics import COUNT_COLUMNS, TOP_COUNTS, TOP_PERCENTS

TOPS = [f"top{p}" for p in TOP_PERCENTS]
NAN4 = [np.nan] * 4
METRIC_NAMES = {"rule_based_success": "rule-based success", "coverage": "coverage",
                "simulation_success": "simulation success"}
#: How a column is written in tables and figures: "top 10 %" (of a view's grasps), "first 10".
COLUMN_NAMES = {**{f"top{p}": f"top {p} %" for p in TOP_PERCENTS},
                **{c: f"first {k}" for c, k in zip(COUNT_COLUMNS, TOP_COUNTS)}}
