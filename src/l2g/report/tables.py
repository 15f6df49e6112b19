"""The report's tables as DataFrames: Tables 5.1-5.4 (ours beside the thesis), the
count-fair and protocol tables, the views without a grasp and the objects without a
successful annotated grasp."""
from __future__ import annotations

import numpy as np
import pandas as pd

from l2g import claims as C
from l2g.machine import machine_description
from l2g.metrics import COUNT_COLUMNS, METRICS, summarize
from l2g.report.names import NAN4, TOPS
from l2g.report.runs import Evaluations, Runs, read_output
from l2g.report.thesis import THESIS_5_3, THESIS_MACHINE, thesis_by_name
from l2g.sim.protocol import Status


def report_tables(runs: Runs, evaluations: Evaluations, thesis: dict,
                  claims: list[C.Claim]) -> dict[str, tuple[str, pd.DataFrame]]:
    """Every table the report writes, {key (its CSV's name): (title, table)}; Table 5.4
    only where a classifier variant is listed."""
    by_name = thesis_by_name(thesis)
    per_view = evaluations.per_view

    def results(split: str, run_ids: list[str], table: str) -> pd.DataFrame:
        return results_table({r: summarize(per_view[(r, split)]) for r in run_ids}, runs.names, by_name[table])

    t54 = results("test", [runs.base, *runs.variants], "5.4") if runs.variants else None
    return {
        "table_5_1": ("Table 5.1: test objects", results("test", runs.table_5_1, "5.1")),
        "table_5_2": ("Table 5.2: domain shift (shift objects)", results("shift", list(runs.headline), "5.2")),
        "table_5_3": ("Table 5.3: inference time per object (seconds)", measured_timing_table(evaluations.timing)),
        **({"table_5_4": ("Table 5.4: L2G base vs classifier variant (test objects)", t54)} if t54 is not None
           else {}),
        "count_fair": ("First k grasps per view and the NMS control (test objects)",
                       count_fair_table(evaluations.protocols)),
        "protocols": ("Evaluation protocol: GPNet's vs the others (test objects)",
                      protocol_table(evaluations.protocols)),
        "empty_views": ("Views without a grasp",
                        empty_view_table({(runs.name(r), s): pv for (r, s), pv in per_view.items()})),
        "claims": ("Claims", C.claims_table(claims)),
    }


def training_table(params, study, runs: Runs) -> pd.DataFrame:
    """Each run's training, seed by seed: its epochs, views, wall-clock minutes (validation
    included; the history's ``elapsed``, else the sum of its epochs' ``seconds``), schedule,
    and the study's convergence rule on it (:mod:`l2g.convergence`)."""
    from l2g.convergence import is_converged, last_fifth_change
    from l2g.train import wall_minutes
    rows = []
    for run in runs.names:
        method = params.train.configurations[run]["method"]
        for seed in params.seeds:
            h = read_output(study.training_csv(method, run, seed))
            rows.append({"run": runs.name(run), "run_id": run, "seed": int(seed), "epochs": len(h),
                         "views": len(h) * params.train.views_per_epoch, "minutes": wall_minutes(h),
                         "last_fifth_change": last_fifth_change(h), "converged": is_converged(h)})
    return pd.DataFrame(rows)


# --------------------------------------------------------------------------- Tables 5.1-5.4
def _rows(summary: pd.DataFrame, run: str, run_id: str) -> list[dict]:
    return [{"metric": m, "run": run, "run_id": run_id, "source": "ours",
             **{t: float(summary.loc[m, t]) for t in TOPS}} for m in METRICS]


def _thesis_rows(thesis: dict, run: str, run_id: str) -> list[dict]:
    return [{"metric": m, "run": run, "run_id": run_id, "source": "thesis",
             **dict(zip(TOPS, thesis.get((run, m), NAN4)))} for m in METRICS]


def results_table(summaries: dict[str, pd.DataFrame], names: dict[str, str], thesis: dict) -> pd.DataFrame:
    """Table 5.1 / 5.2 / 5.4 from {run id: summary (metric x top*)}: ours and the thesis'
    row of the same display name (NaN where the thesis has none)."""
    rows = []
    for run_id, summary in summaries.items():
        rows += _rows(summary, names[run_id], run_id) + _thesis_rows(thesis, names[run_id], run_id)
    return _sorted(pd.DataFrame(rows), list(summaries))


def timing_table(ours: dict[str, dict], machine: str | None = None) -> pd.DataFrame:
    """Table 5.3 from {method name: {run, min_s, max_s, mean_s}}."""
    machine = machine or machine_description()
    rows = [{"method": m, "source": "ours", **t, "machine": machine} for m, t in ours.items()]
    rows += [{"method": m, "run": ours[m].get("run", ""), "source": "thesis", "min_s": v[0], "max_s": v[1],
              "mean_s": v[2], "machine": THESIS_MACHINE} for m, v in THESIS_5_3.items() if m in ours]
    return pd.DataFrame(rows)[["method", "run", "source", "min_s", "max_s", "mean_s", "machine"]]


def measured_timing_table(timing: pd.DataFrame) -> pd.DataFrame:
    """Table 5.3 from the timing stage's CSV (one row per method, the machine it ran on)."""
    return timing_table({r.method: {"run": r.run, "min_s": r.min_s, "max_s": r.max_s, "mean_s": r.mean_s}
                         for r in timing.itertuples()}, machine=str(timing["machine"].iloc[0]))


def _sorted(df: pd.DataFrame, run_order: list[str]) -> pd.DataFrame:
    """Rows by metric (METRICS' order), then run (``run_order`` of ids), ours before the thesis."""
    keys = pd.DataFrame({"_m": df["metric"].map({m: i for i, m in enumerate(METRICS)}),
                         "_r": df["run_id"].map({r: i for i, r in enumerate(run_order)}),
                         "_s": df["source"].map({"ours": 0, "thesis": 1})})
    order = keys.sort_values(["_m", "_r", "_s"], kind="stable").index
    return df.loc[order].reset_index(drop=True)


# --------------------------------------------------------------------------- count-fair and protocol tables
PROTOCOL_NAMES = {"headline": "as evaluated", "with_gpnet_nms": "with GPNet's NMS",
                  "without_nms_top100": "without NMS (best 100 per view)"}

PROTOCOLS = {  # name: (per-view rows of protocol, skip empty views)
    "GPNet's (headline)": ("headline", True),
    "empty views = 0": ("headline", False),
    "symmetric rotation": ("symmetric_rotation", True),
    "ours before (empty = 0, symmetric)": ("symmetric_rotation", False),
    "original L2G: contact midpoints vs poses": ("midpoint_vs_pose", True),
}


def _summaries_of(rows: pd.DataFrame, skip_empty: bool) -> pd.DataFrame:
    v = rows[rows["n_grasps"] > 0] if skip_empty else rows
    return summarize(v, columns=[*TOPS, *COUNT_COLUMNS])


def count_fair_table(protocols: dict[str, pd.DataFrame]) -> pd.DataFrame:
    """Headline protocol, first 1/5/10 grasps per view and top 10/100 %, as evaluated and
    the NMS control: metric, run, protocol, grasps_per_view, k1.. top100.  Views without a
    grasp are left out, as in the headline."""
    rows = []
    for name, df in protocols.items():
        for protocol in PROTOCOL_NAMES:
            v = df[(df["protocol"] == protocol)]
            if not len(v):
                continue
            s = _summaries_of(v, skip_empty=True)
            gpv = float(v.drop_duplicates(["shape", "view"])["n_grasps"].mean())
            rows += [{"metric": m, "run": name, "protocol": PROTOCOL_NAMES[protocol], "grasps_per_view": gpv,
                      **{c: float(s.loc[m, c]) for c in [*COUNT_COLUMNS, "top10", "top100"]}} for m in METRICS]
    return _by_metric(pd.DataFrame(rows))


def protocol_table(protocols: dict[str, pd.DataFrame]) -> pd.DataFrame:
    """The headline protocol beside the others, top 10 % and top 100 %: metric, run,
    protocol, top10, top100 (a protocol a run was not evaluated with is left out)."""
    rows = []
    for name, df in protocols.items():
        for label, (protocol, skip) in PROTOCOLS.items():
            sub = df[df["protocol"] == protocol]
            if not len(sub):
                continue
            s = _summaries_of(sub, skip_empty=skip)
            rows += [{"metric": m, "run": name, "protocol": label, "top10": float(s.loc[m, "top10"]),
                      "top100": float(s.loc[m, "top100"])} for m in METRICS]
    return _by_metric(pd.DataFrame(rows))


def _by_metric(df: pd.DataFrame) -> pd.DataFrame:
    order = df["metric"].map({m: i for i, m in enumerate(METRICS)})
    return df.loc[order.sort_values(kind="stable").index].reset_index(drop=True)


# --------------------------------------------------------------------------- what the averages leave out
def empty_view_table(per_view: dict[tuple[str, str], pd.DataFrame]) -> pd.DataFrame:
    """Views with no grasp, per (run name, split) (headline per-view rows: NaN simulation success)."""
    rows = []
    for (name, split), pv in per_view.items():
        sim = pv[pv["metric"] == "simulation_success"]
        empty = int(sim["top100"].isna().sum())
        rows.append({"run": name, "split": split, "views": len(sim), "empty_views": empty,
                     "empty_rate": empty / len(sim) if len(sim) else np.nan})
    return pd.DataFrame(rows)


def objects_without_positives(objects: pd.DataFrame) -> pd.DataFrame:
    """Test and shift objects whose ground truth holds no successful grasp (their rule-based
    success and coverage are NaN, simulation success is still scored), each with its size,
    mass and what its simulated candidates did instead (the commonest verdict).
    ``objects``: the prepare stage's ``data/objects.csv``."""
    none = objects[(objects["positives"] == 0) & objects["split"].isin(["test", "shift"])]
    rows = []
    for r in none.itertuples():
        counts = {Status(int(c.removeprefix("status_"))).name.lower().replace("_", " "): getattr(r, c)
                  for c in objects.columns if c.startswith("status_")}
        worst = max(counts, key=counts.get) if r.candidates else "no candidate"
        rows.append({"object": r.name, "split": r.split, "category": r.category,
                     "largest_side_mm": 1000 * max(r.extent_x, r.extent_y, r.extent_z),
                     "mass_g": 1000 * r.mass, "candidates": int(r.candidates),
                     "commonest_verdict": worst,
                     "share": counts[worst] / r.candidates if r.candidates else np.nan})
    return pd.DataFrame(rows, columns=["object", "split", "category", "largest_side_mm", "mass_g", "candidates",
                                       "commonest_verdict", "share"])
