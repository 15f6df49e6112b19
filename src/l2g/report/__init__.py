"""Tables 5.1-5.4 of the thesis, ours beside the thesis' published numbers, the claims,
the report's figures and ``metrics.json``, for one benchmark (its files: :mod:`l2g.study`;
everything is written to ``reports/<benchmark>/``).

The runs come from params.yaml: every run of ``train.gpnet_runs`` and ``train.l2g_runs``
(each evaluated on the test objects) is a row of Table 5.1, except L2G's classifier
variants, which Table 5.4 sets beside the base model.  Table 5.2 (domain shift), Table
5.3 (timing), the claims and Figure 5.1 compare the thesis' two headline models,
:data:`HEADLINE`.  A run is named by its id (its key in ``train.configurations``, in
file names) and its display name (:func:`l2g.config.run_name`, in tables and figures).

CSV columns (stable, for scripts):
* Tables 5.1 / 5.2 / 5.4: metric, run, run_id, source, top10, top30, top50, top100
* Table 5.3: method, run, source, min_s, max_s, mean_s, machine
* claims.csv: one row per quantity a claim rests on (see :func:`l2g.claims.claims_table`)
Fractions in [0, 1].  The thesis' numbers: docs/thesis_tables.csv (Tables 5.1, 5.2, 5.4,
percent, copied from the thesis) and :data:`THESIS_5_3`; see docs/published_numbers.md.

`reports/<benchmark>/tables.md` shows each table in the thesis' shape: one table per metric, rows
the runs, columns top 10/30/50/100 % for ours, the thesis and the difference
(percentage points), then the count-fair and protocol tables and the claims.
Headline protocol: GPNet's (views without a grasp left out, plain rotation distance).

Seeds: with several seeds (params.yaml ``seeds``) a run's per-view rows of every seed
are read together (column ``seed``); a table cell is then the mean over the objects of
each object's mean over its views of every seed, and the claims' intervals resample
seeds and objects (:mod:`l2g.claims`).  Figure 5.1, the outcomes by object and Table
5.3 use the first seed's models.
"""
from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd

from l2g import claims as C
from l2g.config import run_name
from l2g.machine import machine_description
from l2g.metrics import COUNT_COLUMNS, METRICS, TOP_COUNTS, TOP_PERCENTS, summarize
from l2g.sim.protocol import Status

TOPS = [f"top{p}" for p in TOP_PERCENTS]
NAN4 = [np.nan] * 4
METRIC_NAMES = {"rule_based_success": "rule-based success", "coverage": "coverage",
                "simulation_success": "simulation success"}
#: How a column is written in tables and figures: "top 10 %" (of a view's grasps), "first 10".
COLUMN_NAMES = {**{f"top{p}": f"top {p} %" for p in TOP_PERCENTS},
                **{c: f"first {k}" for c, k in zip(COUNT_COLUMNS, TOP_COUNTS)}}

THESIS_CSV = Path(__file__).resolve().parents[3] / "docs" / "thesis_tables.csv"
# Table 5.3 of the thesis: seconds per object (min, max, mean), on the thesis' GPU.
THESIS_5_3 = {"GPNet": (1.18, 44.04, 10.24), "L2G": (0.02, 0.27, 0.08)}
THESIS_MACHINE = "GPU (thesis)"
#: The thesis' two headline models (GPNet, L2G): Table 5.2, Table 5.3, the claims, Figure 5.1.
HEADLINE = ("gpnet_pointnet2", "l2g_deco")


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


# --------------------------------------------------------------------------- the runs
@dataclasses.dataclass(frozen=True)
class Runs:
    """The study's runs as params.yaml lists them (ids), and what each table shows."""
    names: dict            # id -> display name, every evaluated run, in Table 5.1's order
    table_5_1: list        # GPNet runs, then L2G runs, classifier variants left out
    variants: list         # L2G classifier variants (Table 5.4, each beside the base)
    base: str              # the L2G run the variants are compared with
    headline: tuple        # (GPNet run, L2G run)

    def name(self, run: str) -> str:
        return self.names[run]


def study_runs(params) -> Runs:
    """The runs of params.yaml's ``train.gpnet_runs`` and ``train.l2g_runs``; a headline run
    missing from them is an error naming the key."""
    t = params.train
    listed = [*t.gpnet_runs, *t.l2g_runs]
    for run, key in zip(HEADLINE, ("train.gpnet_runs", "train.l2g_runs")):
        if run not in listed:
            raise ValueError(f"params.yaml: {key} must list '{run}' (the thesis' headline model: Tables 5.2, "
                             "5.3, the claims and Figure 5.1 compare it)")
    confs = t.configurations
    names = {r: run_name(confs[r]) for r in dict.fromkeys(listed)}
    if len(set(names.values())) < len(names):
        raise ValueError("params.yaml: two listed runs have the same configuration (the same display name): "
                         + ", ".join(names))
    variants = [r for r in names if confs[r].get("classifier_variant")]
    return Runs(names=names, table_5_1=[r for r in names if r not in variants], variants=variants,
                base=HEADLINE[1], headline=HEADLINE)


# --------------------------------------------------------------------------- tables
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


def _sorted(df: pd.DataFrame, run_order: list[str]) -> pd.DataFrame:
    """Rows by metric (METRICS' order), then run (``run_order`` of ids), ours before the thesis."""
    keys = pd.DataFrame({"_m": df["metric"].map({m: i for i, m in enumerate(METRICS)}),
                         "_r": df["run_id"].map({r: i for i, r in enumerate(run_order)}),
                         "_s": df["source"].map({"ours": 0, "thesis": 1})})
    order = keys.sort_values(["_m", "_r", "_s"], kind="stable").index
    return df.loc[order].reset_index(drop=True)


# --------------------------------------------------------------------------- Markdown
def markdown_table(header: list[str], rows: list[list]) -> str:
    """A GitHub-flavoured Markdown table of already formatted cells (numbers right-aligned)."""
    def cell(v) -> str:
        return str(v).replace("|", "\\|")
    rows = [[cell(v) for v in r] for r in rows]
    numeric = [all(_is_number(r[i]) for r in rows) if rows else False for i in range(len(header))]
    lines = ["| " + " | ".join(header) + " |",
             "|" + "|".join("---:" if n else ":---" for n in numeric) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def _is_number(s: str) -> bool:
    try:
        float(s.replace(" %", "").replace("x", "").replace("[", "").replace("]", "").split(",")[0])
        return True
    except ValueError:
        return s == ""


def pct(v) -> str:
    return "" if pd.isna(v) else f"{100 * v:.1f}"


def pp(v) -> str:
    return "" if pd.isna(v) else f"{100 * v:+.1f}"


def shaped_markdown(df: pd.DataFrame, title: str) -> str:
    """Table 5.1 / 5.2 / 5.4 in the thesis' shape: one table per metric; rows = runs;
    columns = top 10/30/50/100 % for ours, the thesis and ours - thesis (percent, pp)."""
    tops = [COLUMN_NAMES[t] for t in TOPS]
    header = ["run"] + [f"ours, {t}" for t in tops] + [f"thesis, {t}" for t in tops] + [f"diff, {t}" for t in tops]
    parts = [f"### {title}\n"]
    for metric in METRICS:
        sub = df[df["metric"] == metric]
        rows = []
        for run, group in sub.groupby("run", sort=False):
            ours = group[group["source"] == "ours"][TOPS].iloc[0]
            thesis = group[group["source"] == "thesis"][TOPS]
            thesis = thesis.iloc[0] if len(thesis) else pd.Series(NAN4, index=TOPS)
            rows.append([run, *map(pct, ours), *map(pct, thesis), *map(pp, ours - thesis)])
        parts.append(f"**{METRIC_NAMES[metric]}** (%, the top k % of each view's grasps by score; diff = ours - "
                     "thesis, percentage points; blank: the thesis has no such row)\n\n"
                     + markdown_table(header, rows))
    return "\n".join(parts)


def timing_markdown(t53: pd.DataFrame, title: str) -> str:
    rows = []
    for method, g in t53.groupby("method", sort=False):
        o = g[g["source"] == "ours"].iloc[0]
        t = g[g["source"] == "thesis"]
        t = t.iloc[0] if len(t) else None
        f = lambda v: f"{v:.3f}"  # noqa: E731
        rows.append([method, f(o.min_s), f(o.max_s), f(o.mean_s),
                     *([f(t.min_s), f(t.max_s), f(t.mean_s)] if t is not None else ["", "", ""])])
    machine = t53[t53["source"] == "ours"]["machine"].iloc[0]
    return (f"### {title}\n\nOurs on {machine}; the thesis' on a GPU.\n\n"
            + markdown_table(["method", "ours min", "ours max", "ours mean", "thesis min", "thesis max",
                              "thesis mean"], rows))


def claims_markdown(claims: list[C.Claim], n_seeds: int = 1) -> str:
    parts = ["## Claims\n", f"**Decision rule.** {C.decision_rule(n_seeds)}\n"]
    for c in claims:
        rule = "every quantity" if c.rule == "every" else "most quantities"
        parts.append(f"### {c.text}: **{c.verdict}**\n\nRule: {rule} above the threshold. "
                     f"On the thesis' own numbers (point values, no interval): {c.thesis_verdict}.\n")
        fmt = _claim_format(c)
        rows = [[q.label, fmt(q.estimate) or "n/a", f"[{fmt(q.low)}, {fmt(q.high)}]" if fmt(q.low) else "n/a",
                 fmt(q.threshold) if c.unit == "x" else "0", q.side, fmt(q.thesis)] for q in c.quantities]
        unit = "ratio" if c.unit == "x" else "difference, percentage points"
        parts.append(markdown_table([f"quantity ({unit})", "ours", "95 % CI", "threshold", "side", "thesis"], rows))
    return "\n".join(parts)


def _claim_format(claim: C.Claim):
    if claim.unit == "x":
        return lambda v: "" if pd.isna(v) else f"{v:.1f}x"
    return pp


def _to_decide(claim: C.Claim) -> str:
    if claim.verdict != C.INCONCLUSIVE:
        return ""
    growth, verdict = C.samples_to_decide(claim)
    return "never (an estimate on its threshold)" if not np.isfinite(growth) else f"~{growth:.1f}x: {verdict}"


def verdicts_markdown(claims: list[C.Claim]) -> str:
    """One line per claim: its verdict, the verdict its first seed alone gives (several
    seeds), the quantity that decides it with its interval, and for an inconclusive claim
    the growth in seeds x objects that would decide it (:func:`l2g.claims.samples_to_decide`)."""
    rows = []
    several = next((c.first_seed[0] for c in claims if c.first_seed), None)
    for c in claims:
        fmt = _claim_format(c)
        # The quantity nearest to its threshold (relative to its interval) decides the verdict.
        q = min(c.quantities, key=lambda q: abs(q.estimate - q.threshold) / max(q.high - q.low, 1e-12)
                if not np.isnan(q.estimate) else np.inf)
        rows.append([c.text, f"**{c.verdict}**", *([c.first_seed[1] if c.first_seed else ""]
                                                      if several is not None else []),
                     f"{sum(x.side == 'above' for x in c.quantities)} of "
                     f"{len(c.quantities)}", q.label, f"{fmt(q.estimate)} [{fmt(q.low)}, {fmt(q.high)}]",
                     _to_decide(c)])
    return (markdown_table(["claim", "verdict", *([f"seed {several} alone"] if several is not None else []),
                            "quantities above threshold", "closest call", "ours [95 % CI]",
                            "seeds x objects to decide"], rows)
            + "\n*Seeds x objects to decide*: for an inconclusive claim, how many times today's seeds x "
            "objects would decide it, and how, were its estimates to stay and its intervals narrow as "
            "1/sqrt(n).\n")


def write_tables(tables: dict[str, tuple[str, pd.DataFrame]], out_dir: str | Path,
                 sections: list[str]) -> Path:
    """Each table as CSV; the Markdown `sections` in one page, tables.md."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    for key, (_, df) in tables.items():
        df.to_csv(out_dir / f"{key}.csv", index=False, float_format="%.6g")
    path = out_dir / "tables.md"
    path.write_text("\n".join(sections))
    return path


def write_metrics(metrics: dict, path: str | Path) -> None:
    """metrics.json; a value that could not be computed (NaN) is written as null."""
    clean = lambda v: {k: clean(x) for k, x in v.items()} if isinstance(v, dict) else (  # noqa: E731
        None if isinstance(v, float) and np.isnan(v) else v)
    Path(path).write_text(json.dumps(clean(metrics), indent=2, sort_keys=False) + "\n")


# --------------------------------------------------------------------------- the report stage
PROTOCOL_NAMES = {"headline": "as evaluated", "with_gpnet_nms": "with GPNet's NMS",
                  "without_nms_top100": "without NMS (best 100 per view)"}


def _read(path: Path) -> pd.DataFrame:
    if not path.is_file():
        raise ValueError(f"{path}: missing; run the evaluation stages first (dvc repro)")
    return pd.read_csv(path)


def read_seeds(study, run: str, seeds, split: str, kind: str | None = None) -> pd.DataFrame:
    """A run's evaluation CSV of every seed, one frame with a ``seed`` column."""
    return pd.concat([_read(study.evaluation_csv(run, s, split, kind)).assign(seed=int(s)) for s in seeds],
                     ignore_index=True)


def mean_precision(study, run: str, seeds) -> pd.DataFrame:
    """The precision-coverage rows of a run (per score threshold), averaged over its seeds."""
    frames = [_read(study.evaluation_csv(run, s, "test", "precision")) for s in seeds]
    if len(frames) == 1:
        return frames[0]
    pc = pd.concat(frames).groupby("threshold", sort=True).mean(numeric_only=True).reset_index()
    pc["on_curve"] = pc["on_curve"] > 0   # a threshold on the curve of any seed
    return pc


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


def objects_without_positives_markdown(none: pd.DataFrame) -> str:
    head = ("### Objects without a successful grasp in the ground truth\n\nTheir rule-based success and coverage "
            "are undefined (left out of those averages); their predicted grasps are still simulated.\n\n")
    if none.empty:
        return head + "None: every test and shift object has annotated successful grasps.\n"
    return head + markdown_table(
        ["object", "split", "category", "largest side (mm)", "mass (g)", "simulated candidates",
         "commonest verdict instead (%)"],
        [[r.object, r.split, r.category, f"{r.largest_side_mm:.0f}", f"{r.mass_g:.1f}", r.candidates,
          verdict_cell(r.commonest_verdict, r.share)] for r in none.itertuples()])


def verdict_cell(verdict: str, share: float) -> str:
    """'object collision (62.0 %)'; an object without a simulated candidate says only that."""
    return verdict if np.isnan(share) else f"{verdict} ({pct(share)})"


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


PROTOCOLS = {  # name: (per-view rows of protocol, skip empty views)
    "GPNet's (headline)": ("headline", True),
    "empty views = 0": ("headline", False),
    "symmetric rotation": ("symmetric_rotation", True),
    "ours before (empty = 0, symmetric)": ("symmetric_rotation", False),
    "original L2G: contact midpoints vs poses": ("midpoint_vs_pose", True),
}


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


def closer_protocol(protocols: pd.DataFrame, t51: pd.DataFrame, run: str) -> dict[str, str]:
    """For rule-based success and coverage: which of the headline (pose vs pose) and the
    original L2G comparison (midpoint vs pose) of `run` comes closer to the thesis' Table
    5.1 row (mean absolute gap over top 10 % and 100 %); {} without both."""
    out = {}
    thesis = t51[(t51["run"] == run) & (t51["source"] == "thesis")].set_index("metric")
    for metric in ("rule_based_success", "coverage"):
        sub = protocols[(protocols["run"] == run) & (protocols["metric"] == metric)].set_index("protocol")
        pair = ["GPNet's (headline)", "original L2G: contact midpoints vs poses"]
        if not set(pair) <= set(sub.index) or metric not in thesis.index:
            continue
        gap = {p: float(np.mean([abs(sub.loc[p, c] - thesis.loc[metric, c]) for c in ("top10", "top100")]))
               for p in pair}
        best = min(gap, key=gap.get)
        out[metric] = (f"{METRIC_NAMES[metric]}: {best} comes closer to the thesis (mean gap "
                       f"{100 * gap[best]:.1f} pp, the other {100 * max(gap.values()):.1f} pp)")
    return out


def protocol_markdown(protocols: pd.DataFrame) -> str:
    return _per_metric_markdown(protocols, ["run", "protocol"], ["top10", "top100"], "%")


def _per_metric_markdown(df: pd.DataFrame, label_cols: list[str], value_cols: list[str], note: str,
                         extra: dict | None = None) -> str:
    parts = []
    extra = extra or {}
    for metric in METRICS:
        sub = df[df["metric"] == metric]
        rows = [[*(str(getattr(r, c)) for c in label_cols), *(f(getattr(r, c)) for c, f in extra.items()),
                 *(pct(getattr(r, c)) for c in value_cols)] for r in sub.itertuples()]
        header = [COLUMN_NAMES.get(c, c.replace("_", " ")) for c in [*label_cols, *extra, *value_cols]]
        parts.append(f"**{METRIC_NAMES[metric]}** ({note})\n\n" + markdown_table(header, rows))
    return "\n".join(parts)


def count_fair_markdown(count_fair: pd.DataFrame) -> str:
    return _per_metric_markdown(count_fair, ["run", "protocol"], [*COUNT_COLUMNS, "top10", "top100"], "%",
                                {"grasps_per_view": lambda v: f"{v:.1f}"})


def summary_line(claims: list, t51: pd.DataFrame, l2g: str) -> str:
    """The report stage's `summary:` line (l2g.pipeline repeats it): the verdicts and L2G's headline figure."""
    verdicts = [c.verdict for c in claims]
    counts = ", ".join(f"{verdicts.count(v)} {v}" for v in (C.HOLDS, C.INCONCLUSIVE, C.FAILS))
    row = t51[(t51["run"] == l2g) & (t51["source"] == "ours") & (t51["metric"] == "simulation_success")]
    value = pct(row["top10"].iloc[0]) if len(row) else ""
    return (f"summary: {len(claims)} claims ({counts}); {l2g} simulation success top 10 % "
            + (f"{value} %" if value else "n/a (no grasp)"))


def _thesis_quantities(table: dict) -> dict:
    """{(display name, metric, top*): fraction}, as :mod:`l2g.claims` looks the thesis up."""
    return {(name, metric, top): v for (name, metric), vals in table.items() for top, v in zip(TOPS, vals)}


def build_claims(params, runs: Runs, per_view: dict, timing: pd.DataFrame, thesis: dict) -> list[C.Claim]:
    """The thesis' claims from the per-view rows {(run id, split): rows} and per-object
    times; Table 5.4's claim is made for each classifier variant (none listed: none made)."""
    seed = params.seed
    by_name = thesis_by_name(thesis)
    t51, t52, t54 = (_thesis_quantities(by_name[k]) for k in ("5.1", "5.2", "5.4"))
    gpnet, l2g = runs.headline
    ours = (runs.name(l2g), per_view[(l2g, "test")])
    gpnets = {runs.name(r): per_view[(r, "test")] for r in runs.table_5_1
              if params.train.configurations[r]["method"] == "gpnet"}
    out = [
        C.outperforms("table_5_1", f"{ours[0]} outperforms GPNet on every metric (Table 5.1)", "every",
                      ours, gpnets, seed, t51),
        C.more_stable(ours, gpnets, seed, t51),
        C.outperforms("table_5_2", f"{ours[0]} outperforms GPNet on most metrics under domain shift (Table 5.2)",
                      "most", (runs.name(l2g), per_view[(l2g, "shift")]),
                      {runs.name(gpnet): per_view[(gpnet, "shift")]}, seed, t52),
    ]
    times = {m: g.set_index("shape")["seconds"] for m, g in timing.groupby("method")}
    if {"L2G", "GPNet"} <= set(times):
        out.append(C.faster(("L2G", times["L2G"]), ("GPNet", times["GPNet"]), seed,
                            thesis_ratio=THESIS_5_3["GPNet"][2] / THESIS_5_3["L2G"][2]))
    for i, variant in enumerate(runs.variants):
        out.append(C.outperforms("table_5_4" if i == 0 else f"table_5_4_{variant}",
                                 f"The classifier variant ({runs.name(variant)}) improves on the base model "
                                 "(Table 5.4)", "most", (runs.name(variant), per_view[(variant, "test")]),
                                 {runs.name(runs.base): per_view[(runs.base, "test")]}, seed, t54))
    return out


def key_metrics(runs: Runs, t51: pd.DataFrame, t54: pd.DataFrame | None, t53: pd.DataFrame,
                claims: list) -> dict:
    """The headline set for `dvc metrics show` / `dvc exp show` (the full set is in the
    CSVs): per run id, simulation success and coverage at top 10 % and 100 % (percent);
    the speed ratio; each claim's verdict as a word."""
    out = {}
    ours = pd.concat([t51, t54]) if t54 is not None else t51
    ours = ours[ours["source"] == "ours"].drop_duplicates(["metric", "run_id"]).set_index(["run_id", "metric"])
    short = {"simulation_success": "sim", "coverage": "cov"}
    for run in runs.names:
        out[run] = {f"{short[m]}{p}": round(100 * float(ours.loc[(run, m), f"top{p}"]), 1)
                    for m in short for p in (10, 100)}
    times = t53[t53["source"] == "ours"].set_index("method")["mean_s"]
    if {"GPNet", "L2G"} <= set(times.index):
        out["speedup"] = round(float(times["GPNet"] / times["L2G"]), 1)
    out["claims"] = {c.key: c.verdict for c in claims}
    return out


def build_report(params, study, out_dir: str | Path | None = None) -> dict:
    """Tables 5.1-5.4 (CSV + Markdown), count-fair and protocol tables, the claims and
    metrics.json from the evaluation outputs (every seed of params.yaml's ``seeds``) of the
    runs params.yaml lists, in the benchmark ``study`` (:class:`l2g.study.Study`); written
    to ``out_dir`` (default: the benchmark's reports folder).
    Returns {"tables", "claims", "markdown", "summary", "runs", "per_view"}."""
    runs = study_runs(params)
    thesis = load_thesis()
    by_name = thesis_by_name(thesis)
    gpnet, l2g = runs.headline
    seeds = params.seeds
    keys = [(r, "test") for r in runs.names] + [(r, "shift") for r in runs.headline]
    per_view = {key: read_seeds(study, key[0], seeds, key[1]) for key in keys}
    summ = {key: summarize(pv) for key, pv in per_view.items()}
    t51 = results_table({r: summ[(r, "test")] for r in runs.table_5_1}, runs.names, by_name["5.1"])
    t52 = results_table({r: summ[(r, "shift")] for r in runs.headline}, runs.names, by_name["5.2"])
    t54 = (results_table({r: summ[(r, "test")] for r in [runs.base, *runs.variants]}, runs.names, by_name["5.4"])
           if runs.variants else None)
    timing = _read(study.timing)
    t53 = timing_table({r.method: {"run": r.run, "min_s": r.min_s, "max_s": r.max_s, "mean_s": r.mean_s}
                        for r in timing.itertuples()}, machine=str(timing["machine"].iloc[0]))
    protocol_rows = {runs.name(r): read_seeds(study, r, seeds, "test", "protocols") for r in runs.names}
    count_fair = count_fair_table(protocol_rows)
    protocols = protocol_table(protocol_rows)
    empty = empty_view_table({(runs.name(r), s): per_view[(r, s)] for r, s in keys})
    objects_csv = study.data_reports / "objects.csv"
    no_positives = objects_without_positives(pd.read_csv(objects_csv)) if objects_csv.is_file() else None
    timing_per_object = _read(study.timing_per_object)
    claims = build_claims(params, runs, per_view, timing_per_object, thesis)
    if len(seeds) > 1:   # several seeds: each verdict beside the one the first seed alone gives
        alone = {k: pv[pv["seed"] == seeds[0]].drop(columns="seed") for k, pv in per_view.items()}
        first = {c.key: c.verdict for c in build_claims(params, runs, alone, timing_per_object, thesis)}
        claims = [dataclasses.replace(c, first_seed=(seeds[0], first[c.key])) for c in claims]
    claims_df = C.claims_table(claims)

    tables = {
        "table_5_1": ("Table 5.1: test objects", t51),
        "table_5_2": ("Table 5.2: domain shift (shift objects)", t52),
        "table_5_3": ("Table 5.3: inference time per object (seconds)", t53),
        **({"table_5_4": ("Table 5.4: L2G base vs classifier variant (test objects)", t54)} if t54 is not None
           else {}),
        "count_fair": ("First k grasps per view and the NMS control (test objects)", count_fair),
        "protocols": ("Evaluation protocol: GPNet's vs the others (test objects)", protocols),
        "empty_views": ("Views without a grasp", empty),
        "claims": ("Claims", claims_df),
    }
    seed_note = (f"seed {seeds[0]}" if len(seeds) == 1 else
                 f"seeds {', '.join(map(str, seeds))} (each cell pooled over the seeds' views)")
    notes = (f"Benchmark `{params.benchmark}`, scale `{params.scale}`, {seed_note}; runs from params.yaml: "
             + ", ".join(f"`{r}` ({n})" for r, n in runs.names.items()) + ". Percent with one decimal; *diff* = "
             "ours - thesis in percentage points. The thesis' numbers: docs/thesis_tables.csv (copied from the "
             "thesis; docs/published_numbers.md). **Headline protocol: GPNet's** (a view without a grasp is left "
             "out of the average; rotation distance 2 acos|q.q'|); the others are shown in the protocol table. "
             "Table 5.1's GPNet-PointNet++ thesis row is quoted by the thesis from the GPNet paper; Table 5.2's "
             "thesis GPNet row names no feature extractor and is set beside our GPNet-PointNet++. The thesis' "
             "GPNet keeps about 10 grasps per shape after NMS, L2G about 100: the top k % of each compares "
             "different counts, hence the count-fair table (the first 1, 5, 10 grasps of each view).\n")
    closer = closer_protocol(protocols, t51, runs.name(l2g))
    sections = [
        "# Results\n", notes,
        "## Verdicts\n", verdicts_markdown(claims),
        f"Figures: `reports/{params.benchmark}/figures/` (Tables 5.1-5.4 as bars with 95 % intervals, precision-coverage, "
        "training curves per run, Figure 5.1, outcomes by object).\n",
        shaped_markdown(t51, tables["table_5_1"][0]),
        shaped_markdown(t52, tables["table_5_2"][0] + " (thesis' GPNet: feature extractor not named)"),
        timing_markdown(t53, tables["table_5_3"][0]),
        shaped_markdown(t54, tables["table_5_4"][0]) if t54 is not None else
        "### Table 5.4\n\nNo classifier variant is listed in `train.l2g_runs`: no Table 5.4.\n",
        f"### {tables['count_fair'][0]}\n\nHeadline protocol. *first 1/5/10*: the first 1, 5, 10 grasps of each "
        "view (fewer where a view has fewer); *top 10/100 %*: that share of each view's grasps. The NMS control: "
        "L2G's grasps after GPNet's NMS (the simulated grasps' statuses reused), GPNet's grasps without NMS (the "
        "best 100 per view simulated).\n",
        count_fair_markdown(count_fair),
        f"### {tables['protocols'][0]}\n\nEach factor alone and both: empty views left out (GPNet) or scored 0; "
        "plain (GPNet) or half-turn-symmetric rotation distance. The original L2G evaluation compared L2G's "
        "contact midpoints with the annotations' protocol poses (midpoint + 15 mm along the gripper z; its "
        "`test_l2g.py` saves midpoints, GPNet's `_c.npy` centres are poses); the headline compares pose with "
        "pose. Simulation success does not depend on it.\n" + "".join(f"\n* {line}" for line in closer.values())
        + ("\n" if closer else ""),
        protocol_markdown(protocols),
        f"### {tables['empty_views'][0]}\n\nLeft out of the headline averages (GPNet's protocol).\n\n" + markdown_table(
            ["run", "split", "views", "empty views", "empty rate (%)"],
            [[r.run, r.split, r.views, r.empty_views, pct(r.empty_rate)] for r in empty.itertuples()]),
        *([objects_without_positives_markdown(no_positives)] if no_positives is not None else []),
        claims_markdown(claims, len(seeds)),
    ]
    out_dir = Path(out_dir) if out_dir is not None else study.reports
    for stale in ("table_5_4.csv",):       # a table the runs no longer make leaves nothing behind
        (out_dir / stale).unlink(missing_ok=True)
    write_tables(tables, out_dir, sections)
    write_metrics(key_metrics(runs, t51, t54, t53, claims), out_dir / "metrics.json")
    return {"tables": tables, "claims": claims, "markdown": "\n".join(sections), "runs": runs,
            "per_view": per_view, "summary": summary_line(claims, t51, runs.name(l2g))}


# --------------------------------------------------------------------------- figures
def plot_results_table(table: pd.DataFrame, per_view: dict[str, pd.DataFrame], seed: int, title: str,
                       path: str | Path):
    """A results table (5.1 / 5.2 / 5.4) as grouped bars: one panel per metric, one group per
    column (top 10 ... 100 %), one bar per run (ours, with its 95 % interval over the
    objects), the thesis' value of that run as a black diamond.  ``per_view``: run id -> rows."""
    import matplotlib.pyplot as plt
    run_ids = list(dict.fromkeys(table["run_id"]))
    names = dict(zip(table["run_id"], table["run"]))
    fig, axes = plt.subplots(1, len(METRICS), figsize=(4.6 * len(METRICS), 3.6), sharey=True)
    width = 0.8 / len(run_ids)
    x = np.arange(len(TOPS))
    for ax, metric in zip(axes, METRICS):
        for i, run in enumerate(run_ids):
            rows = table[(table["run_id"] == run) & (table["metric"] == metric)].set_index("source")
            ours = 100 * rows.loc["ours", TOPS].to_numpy(float)
            lo, hi = np.array([C.object_interval(per_view[run], metric, t, seed) for t in TOPS]).T * 100
            err = np.vstack([ours - lo, hi - ours])
            pos = x - 0.4 + width * (i + 0.5)
            ax.bar(pos, ours, width * 0.9, yerr=np.where(np.isnan(err), 0, err), capsize=2,
                   label=names[run], color=f"C{i}")
            if "thesis" in rows.index:
                ax.plot(pos, 100 * rows.loc["thesis", TOPS].to_numpy(float), "kD", markersize=4)
        ax.set_xticks(x, [COLUMN_NAMES[t] for t in TOPS])
        ax.set_xlabel("grasps kept per view (by score)")
        ax.set_title(METRIC_NAMES[metric])
        ax.set_ylim(0, 100)
    axes[0].set_ylabel("percent")
    handles, labels = axes[0].get_legend_handles_labels()
    handles.append(plt.Line2D([], [], color="k", marker="D", linestyle="", markersize=4))
    labels.append("thesis (published)")
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8, frameon=False)
    fig.suptitle(f"{title}. Bars: ours, with the 95 % interval over the objects")
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return fig


def plot_timing(t53: pd.DataFrame, per_object: pd.DataFrame, path: str | Path):
    """Table 5.3 as bars: mean inference time per object of each method (log scale), ours
    with the range over the objects, the thesis' (on a GPU) beside."""
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(5.5, 3.4))
    methods = list(dict.fromkeys(t53["method"]))
    for j, source in enumerate(("ours", "thesis")):
        rows = t53[t53["source"] == source].set_index("method").reindex(methods)
        mean = rows["mean_s"].to_numpy(float)
        err = np.vstack([mean - rows["min_s"].to_numpy(float), rows["max_s"].to_numpy(float) - mean])
        label = ("ours: " + str(rows["machine"].dropna().iloc[0])) if source == "ours" else "thesis (GPU)"
        ax.bar(np.arange(len(methods)) + (j - 0.5) * 0.38, mean, 0.36, yerr=err, capsize=3, label=label,
               color=("C0", "0.6")[j])
    ax.set_yscale("log")
    ax.set_xticks(np.arange(len(methods)), methods)
    ax.set_ylabel("seconds per object (log scale)")
    ax.set_title("Table 5.3: inference time per object (bar: mean, line: min-max)", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return fig


def plot_precision_coverage(runs: Runs, study, seeds, out_dir: str | Path, plot_dir: str | Path | None = None):
    """Precision against coverage as the original evaluator draws it (left), and precision
    against the score threshold (right: the original's mean over views and objects, solid;
    pooled over all kept grasps, dashed, a labelled extra), percent, one line per run
    (the mean over its seeds).  ``plot_dir`` also gets the curve as ``precision_coverage.csv``
    for `dvc plots`."""
    import matplotlib.pyplot as plt
    fig, (ax, by_score) = plt.subplots(1, 2, figsize=(10.5, 3.8))
    long = []
    for i, (run, name) in enumerate(runs.names.items()):
        pc = mean_precision(study, run, seeds)
        curve = pc[pc["on_curve"]].sort_values("coverage")
        ax.plot(100 * curve["coverage"], 100 * curve["precision_max"], marker="o", markersize=3, label=name,
                color=f"C{i}")
        by_score.plot(pc["threshold"], 100 * pc["precision"], marker="o", markersize=3, color=f"C{i}", label=name)
        by_score.plot(pc["threshold"], 100 * pc["precision_pooled"], linestyle="--", color=f"C{i}")
        long += [{"run": name, "score_threshold": r.threshold, "coverage_pct": round(100 * r.coverage, 3),
                  "precision_pct": round(100 * r.precision_max, 3)} for r in curve.itertuples()]
    ax.set_xlabel("coverage (%)"); ax.set_ylabel("precision: simulation success (%)")
    ax.set_title("precision vs coverage (original evaluator: interpolated)", fontsize=9)
    ax.legend(fontsize=7)
    by_score.set_xlabel("score threshold"); by_score.set_ylabel("precision: simulation success (%)")
    by_score.set_title("solid: mean over views and objects (original); dashed: pooled over grasps", fontsize=9)
    fig.tight_layout()
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    fig.savefig(Path(out_dir) / "precision_coverage.png", dpi=110)
    if plot_dir is not None:
        Path(plot_dir).mkdir(parents=True, exist_ok=True)
        pd.DataFrame(long).to_csv(Path(plot_dir) / "precision_coverage.csv", index=False)
    return fig


def training_history(params, study, run: str, seed: int) -> pd.DataFrame:
    method = params.train.configurations[run]["method"]
    return _read(study.training_csv(method, run, seed))


def plot_training_curves(params, runs: Runs, study, out_dir: str | Path) -> dict[str, Path]:
    """Each run's training curves of each seed (:func:`l2g.train.plot_history`) as a figure
    of its own, ``training_<run>_seed<k>.png``; keyed ``<run>_seed<k>``."""
    import matplotlib.pyplot as plt

    from l2g.study import run_key
    from l2g.train import plot_history
    paths = {}
    for run, name in runs.names.items():
        for seed in params.seeds:
            key = run_key(run, seed)
            fig = plot_history(training_history(params, study, run, seed),
                               f"{name} (`{run}`), seed {seed}: training curves per epoch")
            paths[key] = Path(out_dir) / f"training_{key}.png"
            fig.savefig(paths[key], dpi=90)
            plt.close(fig)
    return paths


def report_figures(params, report: dict, study, out_dir: str | Path | None = None) -> dict[str, Path]:
    """Every figure of the report but Figure 5.1 and the outcomes (their own functions):
    Tables 5.1-5.4, precision-coverage, training curves, in ``out_dir`` (default: the
    benchmark's figures folder).  The folder is emptied first, so that a run no longer
    listed leaves no figure behind."""
    import matplotlib.pyplot as plt
    out_dir = Path(out_dir) if out_dir is not None else study.figures
    if out_dir.is_dir():
        shutil.rmtree(out_dir)
    out_dir.mkdir(parents=True)
    runs, tables, pv = report["runs"], report["tables"], report["per_view"]
    paths = {}
    for key, split in (("table_5_1", "test"), ("table_5_2", "shift"), ("table_5_4", "test")):
        if key in tables:
            title, table = tables[key]
            paths[key] = out_dir / f"{key}.png"
            plt.close(plot_results_table(table, {r: pv[(r, split)] for r in set(table["run_id"])}, params.seed,
                                         title, paths[key]))
    paths["table_5_3"] = out_dir / "table_5_3.png"
    plt.close(plot_timing(tables["table_5_3"][1], _read(study.timing_per_object), paths["table_5_3"]))
    plt.close(plot_precision_coverage(runs, study, params.seeds, out_dir, plot_dir=study.plots))
    paths["precision_coverage"] = out_dir / "precision_coverage.png"
    paths.update({f"training_{k}": p for k, p in plot_training_curves(params, runs, study, out_dir).items()})
    return paths


def figure_5_1(params, study, runs=HEADLINE, out_dir: str | Path | None = None):
    """Figure 5.1 per method (its first seed's model): test objects (view 0), their clouds
    and grasps coloured by the simulator's verdict; a self-contained meshcat page and a PNG
    preview (its Chromium screenshot, see :func:`l2g.viz.write_figure`) each, in ``out_dir``
    (default: the benchmark's figures folder)."""
    from l2g.data.layout import GPNetData
    from l2g.objects.loader import load_object
    from l2g.viz import GREEN, RED, write_figure

    data_root = study.data_root
    data = GPNetData(data_root)
    out_dir = Path(out_dir) if out_dir is not None else study.figures
    out_dir.mkdir(parents=True, exist_ok=True)
    # One test object per category first, so the figure shows the variety of the set.
    from l2g.objects.catalog import category_from_name
    by_category = {}
    for shape in data.test_shapes:
        by_category.setdefault(category_from_name(shape), shape)
    shapes = list(dict.fromkeys([*by_category.values(), *data.test_shapes]))[: params.evaluate.figure_objects]
    pngs = {}
    for run in runs:
        pred = np.load(study.predictions(run, params.seeds[0], "test"))
        items = []
        for shape in shapes:
            sel = (pred["shapes"] == shape) & (pred["views"] == 0)
            colors = [GREEN if s == 0 else RED for s in pred["status"][sel]]
            items.append({"name": shape, "mesh": load_object(Path(data_root) / "objects" / f"{shape}.urdf"),
                          "cloud": data.cloud(shape, 0), "centers": pred["centers"][sel],
                          "quats": pred["quaternions"][sel], "widths": pred["widths"][sel], "colors": colors})
        for it in items:
            it["label"] = f"{it['name']}: {sum(c == GREEN for c in it['colors'])}/{len(it['colors'])} succeed"
        pngs[run] = out_dir / f"figure_5_1_{run}.png"
        name = run_name(params.train.configurations[run])
        write_figure(items, out_dir / f"figure_5_1_{run}.html", pngs[run],
                     f"Figure 5.1, {name}: green = success in simulation, red = failure")
    return pngs


# --------------------------------------------------------------------------- where success is lost
#: Simulator status codes -> outcome columns of :func:`object_outcomes` (success, collide_ground, ...).
OUTCOMES = {int(s): s.name.lower() for s in Status}


def object_outcomes(pred, grasps_of) -> pd.DataFrame:
    """Per object, pooled over its views' kept grasps: how the predictions end in simulation.

    ``pred``: the arrays of a ``data/<benchmark>/eval/<run>_seed<k>_<split>.npz`` (``shapes``, ``centers``,
    ``quaternions``, ``widths``, ``status``); ``grasps_of(shape)``: the object's annotated
    grasps (``GPNetData.grasps``).  Columns: shape, grasps, annotated_success (the share of
    the object's annotated grasps that succeed: how forgiving it is), rule_based_success
    (headline rule), one share per simulator outcome (:data:`OUTCOMES`), axis_offset_mm
    (median distance, along each grasp's closing axis, from its centre to the nearest
    positive annotated grasp within the rule's thresholds, :func:`l2g.diagnostics.object_errors`;
    NaN when none is), width_gap_mm (median |width - that positive's width|, the same
    grasps), and failure_share (the object's share of the run's failed grasps).
    """
    from l2g.diagnostics import object_errors
    from l2g.evaluate import HEADLINE_SYMMETRIC   # (l2g.evaluate imports torch)

    status = np.asarray(pred["status"])
    unknown = sorted(set(np.unique(status).tolist()) - set(OUTCOMES))
    if unknown:
        raise ValueError(f"unknown simulator status codes {unknown} (known: {sorted(OUTCOMES)})")
    rows = []
    for shape in sorted(set(np.asarray(pred["shapes"]).tolist())):
        sel = np.asarray(pred["shapes"]) == shape
        centers, quats, st = np.asarray(pred["centers"])[sel], np.asarray(pred["quaternions"])[sel], status[sel]
        widths = np.asarray(pred["widths"])[sel]
        g = grasps_of(shape)
        pos = np.asarray(g["success"], bool)
        err = object_errors(centers, quats, widths, g, symmetric=HEADLINE_SYMMETRIC)
        matched = err["matched"]
        offset = width_gap = np.nan
        if matched.any():
            offset = float(np.median(err["axis_offset_abs_mm"][matched]))
            width_gap = float(np.median(np.abs(err["width_error_mm"][matched])))
        annotated = float(pos.mean()) if len(pos) else np.nan
        rows.append({"shape": shape, "grasps": int(sel.sum()), "annotated_success": annotated,
                     "rule_based_success": float(matched.mean()),
                     **{name: float(np.mean(st == code)) for code, name in OUTCOMES.items()},
                     "axis_offset_mm": offset, "width_gap_mm": width_gap, "failed": int(np.sum(st != 0))})
    columns = ["shape", "grasps", "annotated_success", "rule_based_success", *OUTCOMES.values(),
               "axis_offset_mm", "width_gap_mm", "failed"]
    df = pd.DataFrame(rows, columns=columns)
    total = df["failed"].sum()
    df["failure_share"] = df["failed"] / total if total else 0.0
    return df.drop(columns="failed").sort_values(["success", "shape"], kind="stable").reset_index(drop=True)


def outcomes_by_object(params, study, runs=None, out_dir: str | Path | None = None) -> pd.DataFrame:
    """:func:`object_outcomes` of each run's test predictions (its first seed's), one CSV
    (``outcomes_by_object.csv`` in ``out_dir``, default the benchmark's reports folder,
    column ``run`` first); default runs: Table 5.1's."""
    from l2g.data.layout import GPNetData

    data = GPNetData(study.data_root)
    out_dir = Path(out_dir) if out_dir is not None else study.reports
    frames = []
    for run in runs or study_runs(params).table_5_1:
        path = study.predictions(run, params.seeds[0], "test")
        if not path.is_file():
            raise ValueError(f"{path}: missing; run the evaluation stages first (dvc repro)")
        frames.append(object_outcomes(np.load(path), data.grasps).assign(
            run=run_name(params.train.configurations[run])))
    df = pd.concat(frames, ignore_index=True)
    df = df[["run", *[c for c in df.columns if c != "run"]]]
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    df.to_csv(Path(out_dir) / "outcomes_by_object.csv", index=False, float_format="%.5g")
    return df


def precision_diagnostics(params, study, out_dir: str | Path | None = None) -> tuple[pd.DataFrame, dict]:
    """:func:`l2g.diagnostics.diagnose` of the headline runs' test predictions (first seed):
    writes ``diagnostics.csv`` (per object and pooled, by simulator outcome) to ``out_dir``
    (default the benchmark's reports folder) and ``figures/diagnostics.png``; returns
    (the summary, {display name: per-grasp errors})."""
    from l2g.data.layout import GPNetData
    from l2g.diagnostics import diagnose, plot_diagnostics

    data = GPNetData(study.data_root)
    out_dir = Path(out_dir) if out_dir is not None else study.reports
    summaries, errors = [], {}
    for run in study_runs(params).headline:
        path = study.predictions(run, params.seeds[0], "test")
        if not path.is_file():
            raise ValueError(f"{path}: missing; run the evaluation stages first (dvc repro)")
        name = run_name(params.train.configurations[run])
        errors[name], summary = diagnose(data, path, run=name)
        summaries.append(summary)
    summary = pd.concat(summaries, ignore_index=True)
    out_dir.mkdir(parents=True, exist_ok=True)
    summary.to_csv(out_dir / "diagnostics.csv", index=False, float_format="%.5g")
    (out_dir / "figures").mkdir(exist_ok=True)
    plot_diagnostics(errors, out_dir / "figures" / "diagnostics.png")
    return summary, errors


def diagnostics_markdown(summary: pd.DataFrame) -> str:
    """The pooled rows of :func:`precision_diagnostics`: per run and outcome, how far the
    grasps sit from the nearest good annotated grasp (matched: within the rule's thresholds)."""
    signed = lambda x: "-" if np.isnan(x) else f"{x:+.1f}"  # noqa: E731
    plain = lambda x: "-" if np.isnan(x) else f"{x:.1f}"    # noqa: E731
    groups = {"all": "all grasps", "success": "success", "collide_object": "collide object",
              "collide_ground": "collide table"}
    pooled = summary[(summary["shape"] == "all") & summary["group"].isin(list(groups))]
    rows = [[r.run, groups[r.group], r.grasps, pct(r.share_of_object), pct(r.matched),
             f"{signed(r.width_error_mm_median)} ({signed(r.width_error_mm_p10)}, {signed(r.width_error_mm_p90)})",
             plain(r.axis_offset_abs_mm_median), plain(r.perp_offset_mm_median)]
            for r in pooled.itertuples()]
    return markdown_table(["run", "outcome", "grasps", "share (%)", "matched (%)",
                           "width error, median (p10, p90) (mm)", "|offset along closing axis|, median (mm)",
                           "offset across it, median (mm)"], rows)


def outcomes_markdown(outcomes: pd.DataFrame, worst: int = 5) -> str:
    """Per run, the ``worst`` objects by simulation success and the share of the run's
    failed grasps they hold."""
    mm = lambda x: "-" if np.isnan(x) else f"{x:.1f}"  # noqa: E731
    parts = []
    for run, df in outcomes.groupby("run", sort=False):
        top = df.head(worst)
        objects = "object with the lowest simulation success holds" if len(top) == 1 else \
            "objects with the lowest simulation success hold"
        parts.append(f"**{run}**: the {len(top)} {objects} {pct(top['failure_share'].sum())} % of its "
                     f"failed grasps.\n")
        parts.append(markdown_table(
            ["object", "grasps", "annotated success (%)", "rule-based (%)", "simulation (%)",
             "collide object (%)", "collide table (%)", "fallen (%)", "offset along closing axis (mm)",
             "width gap (mm)", "share of failures (%)"],
            [[r.shape, r.grasps, pct(r.annotated_success), pct(r.rule_based_success), pct(r.success),
              pct(r.collide_object), pct(r.collide_ground), pct(r.fallen), mm(r.axis_offset_mm),
              mm(r.width_gap_mm), pct(r.failure_share)]
             for r in top.itertuples()]))
    return "\n".join(parts)


def plot_outcomes_by_object(outcomes: pd.DataFrame, out_dir: str | Path):
    """Stacked bars per object of how its grasps end in simulation, one panel per run,
    objects in the order of the last run's simulation success (L2G-DeCo in Table 5.1's
    order); a dot marks the rule-based success."""
    import matplotlib.pyplot as plt
    runs = list(dict.fromkeys(outcomes["run"]))
    order = outcomes[outcomes["run"] == runs[-1]]["shape"].tolist()
    order += sorted(set(outcomes["shape"]) - set(order))
    fig, axes = plt.subplots(1, len(runs), figsize=(3.6 * len(runs), 0.22 * len(order) + 2.0), sharey=True,
                             squeeze=False)
    colours = {"success": "tab:green", "collide_object": "tab:red", "collide_ground": "tab:brown",
               "fallen": "tab:orange", "untouched": "tab:gray", "timeout": "tab:purple"}
    y = np.arange(len(order))
    for ax, run in zip(axes[0], runs):
        df = outcomes[outcomes["run"] == run].set_index("shape").reindex(order)
        left = np.zeros(len(order))
        for name, colour in colours.items():
            values = df[name].astype(float).fillna(0.0).to_numpy()   # a run without grasps: no rows
            ax.barh(y, values, left=left, color=colour, label=name.replace("_", " "), height=0.8)
            left += values
        ax.plot(df["rule_based_success"].astype(float), y, "k.", markersize=4, label="rule-based success")
        ax.set_title(run, fontsize=9)
        ax.set_xlim(0, 1)
        ax.set_xlabel("share of the object's grasps")
    axes[0][0].set_yticks(y, order, fontsize=7)
    axes[0][0].invert_yaxis()
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=7, frameon=False)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    fig.savefig(Path(out_dir) / "outcomes_by_object.png", dpi=110)
    return fig
