"""The report's tables as DataFrames: Tables 5.1-5.4 (ours beside the thesis), the
count-fair and protocol tables, the views without a grasp and the objects without a
successful annotated grasp."""
from __future__ import annotations

import numpy as np
import pandas as pd

from l2g import claims as C
from l2g.machine import machine_description
from l2g.metrics import COUNT_COLUMNS, METRICS, empty_shares, empty_views, seed_mean, seed_summaries, summarize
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
        return results_table({r: per_view[(r, split)] for r in run_ids}, runs.names, by_name[table])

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
#: The columns of Tables 5.1, 5.2 and 5.4 (and their CSVs), in order.
RESULT_COLUMNS = ["metric", "run", "run_id", "source", "seed", *TOPS, "empty_rate"]


def by_seed(per_view: pd.DataFrame, columns=TOPS, shares: pd.Series | None = None
            ) -> list[tuple[int | None, pd.DataFrame, float]]:
    """A run's numbers and, with several seeds, each seed's: [(None, the run's summary,
    its share of views without a grasp), (seed, that seed's summary, its share), ...].
    The run's are :func:`l2g.metrics.summarize`'s (the mean of the seeds' numbers, the
    claims' average) and the mean of the seeds' shares; a seed's, a single-seed run's.
    ``shares``: each seed's share (default: :func:`l2g.metrics.empty_shares` of ``per_view``)."""
    shares = empty_shares(per_view) if shares is None else shares
    out = [(None, summarize(per_view, columns), float(seed_mean(shares)))]
    if len(shares) > 1:
        per_seed = seed_summaries(per_view, columns)
        out += [(int(s), per_seed.loc[s], float(shares[s])) for s in shares.index
                if s in per_seed.index.get_level_values("seed")]
    return out


def _rows(per_view: pd.DataFrame, run: str, run_id: str) -> list[dict]:
    return [{"metric": m, "run": run, "run_id": run_id, "source": "ours" if seed is None else "seed", "seed": seed,
             **{t: float(summary.loc[m, t]) for t in TOPS}, "empty_rate": empty}
            for seed, summary, empty in by_seed(per_view) for m in METRICS]


def _thesis_rows(thesis: dict, run: str, run_id: str) -> list[dict]:
    return [{"metric": m, "run": run, "run_id": run_id, "source": "thesis", "seed": None,
             **dict(zip(TOPS, thesis.get((run, m), NAN4))), "empty_rate": np.nan} for m in METRICS]


def results_table(per_view: dict[str, pd.DataFrame], names: dict[str, str], thesis: dict) -> pd.DataFrame:
    """Table 5.1 / 5.2 / 5.4 from {run id: per-view rows (a ``seed`` column for several
    seeds)}: per metric and run, ours (source ``ours``: the mean of the seeds' numbers),
    with several seeds each seed's (source ``seed``, its number in ``seed``), and the
    thesis' row of the same display name (NaN where the thesis has none); ``empty_rate``:
    the share of the views without a grasp (ours: the mean of the seeds' shares)."""
    rows = []
    for run_id, rows_of_run in per_view.items():
        rows += _rows(rows_of_run, names[run_id], run_id) + _thesis_rows(thesis, names[run_id], run_id)
    df = pd.DataFrame(rows, columns=RESULT_COLUMNS).astype({"seed": "Int64"})
    return _sorted(df, list(per_view))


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
    """Rows by metric (METRICS' order), then run (``run_order`` of ids): ours, each seed's, the thesis'."""
    keys = pd.DataFrame({"_m": df["metric"].map({m: i for i, m in enumerate(METRICS)}),
                         "_r": df["run_id"].map({r: i for i, r in enumerate(run_order)}),
                         "_s": df["source"].map({"ours": 0, "seed": 1, "thesis": 2})})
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


def _seed_rows(rows: pd.DataFrame, skip_empty: bool, columns: list[str]) -> list[dict]:
    """The run's and each seed's (:func:`by_seed`) values of one protocol's per-view rows,
    as table rows: metric, seed (None: the run's), the columns, grasps_per_view, empty_rate
    (views without a grasp are left out of the values when ``skip_empty``, scored 0 else)."""
    seeded = rows if "seed" in rows else rows.assign(seed=0)
    grasps = seeded.drop_duplicates(["seed", "shape", "view"]).groupby("seed")["n_grasps"].mean()
    kept = seeded[seeded["n_grasps"] > 0] if skip_empty else seeded
    out = []
    for seed, summary, share in by_seed(kept, columns, shares=empty_shares(seeded)):
        gpv = float(seed_mean(grasps)) if seed is None else float(grasps[seed])
        out += [{"metric": m, "seed": seed, **{c: float(summary.loc[m, c]) for c in columns},
                 "grasps_per_view": gpv, "empty_rate": share} for m in METRICS]
    return out


def count_fair_table(protocols: dict[str, pd.DataFrame]) -> pd.DataFrame:
    """Headline protocol, first 1/5/10 grasps per view and top 10/100 %, as evaluated and
    the NMS control: metric, run, protocol, seed (blank: the run's; several seeds: each
    seed's too), grasps_per_view, k1.. top100, empty_rate.  Views without a grasp are left
    out, as in the headline."""
    rows = []
    columns = [*COUNT_COLUMNS, "top10", "top100"]
    for name, df in protocols.items():
        for protocol in PROTOCOL_NAMES:
            v = df[(df["protocol"] == protocol)]
            if not len(v):
                continue
            rows += [{"run": name, "protocol": PROTOCOL_NAMES[protocol], **r}
                     for r in _seed_rows(v, skip_empty=True, columns=[*TOPS, *COUNT_COLUMNS])]
    order = ["metric", "run", "protocol", "seed", "grasps_per_view", *columns, "empty_rate"]
    return _by_metric(pd.DataFrame(rows)[order].astype({"seed": "Int64"}))


def protocol_table(protocols: dict[str, pd.DataFrame]) -> pd.DataFrame:
    """The headline protocol beside the others, top 10 % and top 100 %: metric, run,
    protocol, seed (as in :func:`count_fair_table`), top10, top100, empty_rate (a protocol a
    run was not evaluated with is left out)."""
    rows = []
    for name, df in protocols.items():
        for label, (protocol, skip) in PROTOCOLS.items():
            sub = df[df["protocol"] == protocol]
            if not len(sub):
                continue
            rows += [{"run": name, "protocol": label, **r} for r in _seed_rows(sub, skip, [*TOPS, *COUNT_COLUMNS])]
    order = ["metric", "run", "protocol", "seed", "top10", "top100", "empty_rate"]
    return _by_metric(pd.DataFrame(rows)[order].astype({"seed": "Int64"}))


def _by_metric(df: pd.DataFrame) -> pd.DataFrame:
    order = df["metric"].map({m: i for i, m in enumerate(METRICS)})
    return df.loc[order.sort_values(kind="stable").index].reset_index(drop=True)


# --------------------------------------------------------------------------- what the averages leave out
def empty_view_table(per_view: dict[tuple[str, str], pd.DataFrame]) -> pd.DataFrame:
    """Views with no grasp (:func:`l2g.metrics.empty_views`), per (run name, split): run,
    split, seed (blank: every seed's views; with several seeds, a row per seed too), views,
    empty_views, empty_rate (the run's: the mean of its seeds' rates)."""
    rows = []
    for (name, split), pv in per_view.items():
        empty = empty_views(pv)
        shares = empty.groupby(level="seed").mean()
        rows.append({"run": name, "split": split, "seed": None, "views": len(empty), "empty_views": int(empty.sum()),
                     "empty_rate": float(seed_mean(shares)) if len(empty) else np.nan})
        if len(shares) > 1:
            rows += [{"run": name, "split": split, "seed": int(s), "views": len(empty.loc[s]),
                      "empty_views": int(empty.loc[s].sum()), "empty_rate": float(shares[s])} for s in shares.index]
    return pd.DataFrame(rows, columns=["run", "split", "seed", "views", "empty_views", "empty_rate"]).astype(
        {"seed": "Int64"})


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
