"""Tables 5.1-5.4 of the thesis, ours beside the thesis' published numbers, and the claims.

CSV columns (stable, for scripts):
* Tables 5.1 / 5.2: metric, method, feature_extractor, source, top10, top30, top50, top100
* Table 5.4: metric, variant, source, top10, top30, top50, top100
* Table 5.3: method, source, min_s, max_s, mean_s, machine
* claims.csv: one row per quantity a claim rests on (see :func:`l2g.claims.claims_table`)
Fractions in [0, 1].  The thesis' numbers: docs/thesis_tables.csv (Tables 5.1, 5.2, 5.4,
percent, copied from the thesis) and :data:`THESIS_5_3`; see docs/published_numbers.md.

`reports/tables.md` shows each table in the thesis' shape: one table per metric, rows
method x feature extractor, columns top 10/30/50/100 % for ours, the thesis and the
difference (percentage points), then the count-fair and protocol tables and the claims.
Headline protocol: GPNet's (views without a grasp left out, plain rotation distance).
"""
from __future__ import annotations

import json
import platform
from pathlib import Path

import numpy as np
import pandas as pd

from l2g import claims as C
from l2g.geometry import quat_to_matrix
from l2g.metrics import COUNT_COLUMNS, METRICS, TOP_PERCENTS, match_matrix, summarize
from l2g.sim.protocol import Status

TOPS = [f"top{p}" for p in TOP_PERCENTS]
METHOD_NAMES = {"l2g": "L2G", "gpnet": "GPNet"}
ENCODER_NAMES = {"deco": "DeCo", "pointnet2": "PointNet++", "pointnet": "PointNet"}
NAN4 = [np.nan] * 4
METRIC_NAMES = {"rule_based_success": "rule-based success", "coverage": "coverage",
                "simulation_success": "simulation success"}

THESIS_CSV = Path(__file__).resolve().parents[2] / "docs" / "thesis_tables.csv"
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


def machine_description() -> str:
    import os
    return f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPU cores, {platform.system()} (CPU only)"


def _label(conf: dict) -> tuple[str, str]:
    return METHOD_NAMES[conf["method"]], ENCODER_NAMES[conf["encoder"]]


def _thesis_values(table: dict, metric: str, labels: tuple) -> list:
    """The thesis' row for our labels; a thesis row without feature extractor (Table 5.2's
    GPNet) stands for the method's row."""
    if (metric, *labels) in table:
        return table[(metric, *labels)]
    if len(labels) == 2 and (metric, labels[0], "") in table:
        return table[(metric, labels[0], "")]
    return NAN4


def _rows(summary: pd.DataFrame, **labels) -> list[dict]:
    return [{"metric": m, **labels, "source": "ours", **{t: float(summary.loc[m, t]) for t in TOPS}}
            for m in METRICS]


def _thesis_rows(table: dict, label_names: tuple, labels: tuple) -> list[dict]:
    return [{"metric": m, **dict(zip(label_names, labels)), "source": "thesis",
             **dict(zip(TOPS, _thesis_values(table, m, labels)))} for m in METRICS]


def method_table(summaries: dict[str, pd.DataFrame], configurations: dict, thesis: dict) -> pd.DataFrame:
    """Table 5.1 / 5.2 from {run: summary (metric x top*)}."""
    rows = []
    for run, summary in summaries.items():
        labels = _label(configurations[run])
        rows += _rows(summary, method=labels[0], feature_extractor=labels[1])
        rows += _thesis_rows(thesis, ("method", "feature_extractor"), labels)
    return _sorted(pd.DataFrame(rows), ["metric", "method", "feature_extractor", "source"])


def variant_table(base: pd.DataFrame, variant: pd.DataFrame, thesis: dict) -> pd.DataFrame:
    """Table 5.4: L2G base vs the classifier variant."""
    rows = []
    for name, summary in (("base", base), ("classifier_variant", variant)):
        rows += _rows(summary, variant=name)
        rows += _thesis_rows(thesis, ("variant",), (name,))
    return _sorted(pd.DataFrame(rows), ["metric", "variant", "source"])


def timing_table(ours: dict[str, dict], machine: str | None = None) -> pd.DataFrame:
    """Table 5.3 from {method name: {min_s, max_s, mean_s}}."""
    machine = machine or machine_description()
    rows = [{"method": m, "source": "ours", **t, "machine": machine} for m, t in ours.items()]
    rows += [{"method": m, "source": "thesis", "min_s": v[0], "max_s": v[1], "mean_s": v[2],
              "machine": THESIS_MACHINE} for m, v in THESIS_5_3.items() if m in ours]
    return pd.DataFrame(rows)


def _sorted(df: pd.DataFrame, keys: list[str]) -> pd.DataFrame:
    order = {m: i for i, m in enumerate(METRICS)}
    return (df.assign(_m=df["metric"].map(order)).sort_values(["_m", *keys[1:]], kind="stable")
            .drop(columns="_m").reset_index(drop=True))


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
        float(s.replace(" %", "").replace("x", ""))
        return True
    except ValueError:
        return s == ""


def pct(v) -> str:
    return "" if pd.isna(v) else f"{100 * v:.1f}"


def pp(v) -> str:
    return "" if pd.isna(v) else f"{100 * v:+.1f}"


def shaped_markdown(df: pd.DataFrame, label_cols: list[str], title: str) -> str:
    """Table 5.1 / 5.2 / 5.4 in the thesis' shape: one table per metric; rows = labels;
    columns = top 10/30/50/100 % for ours, the thesis and ours - thesis (percent, pp)."""
    tops = [t.replace("top", "") for t in TOPS]
    header = [c.replace("_", " ") for c in label_cols] + [f"ours {t}" for t in tops] + \
        [f"thesis {t}" for t in tops] + [f"diff {t}" for t in tops]
    parts = [f"### {title}\n"]
    for metric in METRICS:
        sub = df[df["metric"] == metric]
        rows = []
        for labels, group in sub.groupby(label_cols, sort=False):
            labels = labels if isinstance(labels, tuple) else (labels,)
            ours = group[group["source"] == "ours"][TOPS].iloc[0]
            thesis = group[group["source"] == "thesis"][TOPS]
            thesis = thesis.iloc[0] if len(thesis) else pd.Series(NAN4, index=TOPS)
            rows.append([*[str(v).replace("_", " ") for v in labels], *map(pct, ours), *map(pct, thesis),
                         *map(pp, ours - thesis)])
        parts.append(f"**{METRIC_NAMES[metric]}** (%, top k % of the grasps of each view; diff = ours - thesis, "
                     f"percentage points)\n\n" + markdown_table(header, rows))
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


def claims_markdown(claims: list[C.Claim]) -> str:
    parts = ["## Claims\n", f"**Decision rule.** {C.DECISION_RULE}\n"]
    for c in claims:
        rule = "every quantity" if c.rule == "every" else "most quantities"
        parts.append(f"### {c.text}: **{c.verdict}**\n\nRule: {rule} above the threshold. "
                     f"On the thesis' own numbers (point values, no interval): {c.thesis_verdict}.\n")
        if c.unit == "x":
            fmt = lambda v: "" if pd.isna(v) else f"{v:.1f}x"  # noqa: E731
        else:
            fmt = pp
        rows = [[q.label, fmt(q.estimate) or "n/a", f"[{fmt(q.low)}, {fmt(q.high)}]" if fmt(q.low) else "n/a",
                 fmt(q.threshold) if c.unit == "x" else "0", q.side, fmt(q.thesis)] for q in c.quantities]
        unit = "ratio" if c.unit == "x" else "difference, percentage points"
        parts.append(markdown_table([f"quantity ({unit})", "ours", "95 % CI", "threshold", "side", "thesis"], rows))
    return "\n".join(parts)


def write_tables(tables: dict[str, tuple[str, pd.DataFrame]], out_dir: str | Path,
                 sections: list[str]) -> Path:
    """Each table as CSV; the Markdown `sections` in one page, reports/tables.md."""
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
    Path(path).write_text(json.dumps(clean(metrics), indent=2, sort_keys=True) + "\n")


# --------------------------------------------------------------------------- the report stage
TABLE_5_1_RUNS = ("gpnet_pointnet2", "gpnet_deco", "l2g_deco")
TABLE_5_2_RUNS = ("gpnet_pointnet2", "l2g_deco")
TABLE_5_4_RUNS = ("l2g_deco", "l2g_deco_variant")
EVAL_DIR = Path("reports/eval")
VARIANT_NAMES = {"headline": "as evaluated", "with_gpnet_nms": "with GPNet's NMS",
                 "without_nms_top100": "without NMS (best 100 per view)"}


def _read(path: Path) -> pd.DataFrame:
    if not path.is_file():
        raise ValueError(f"{path}: missing; run the evaluation stages first (dvc repro)")
    return pd.read_csv(path)


def run_label(configurations: dict, run: str) -> str:
    method, encoder = _label(configurations[run])
    return f"{method}-{encoder}"


def _run_name(configurations: dict, run: str) -> str:
    return run_label(configurations, run) + (" (classifier variant)" if configurations[run].get("classifier_variant")
                                             else "")


def empty_view_table(per_view: dict[tuple[str, str], pd.DataFrame]) -> pd.DataFrame:
    """Views with no grasp, per (run label, split) (headline per-view rows: NaN simulation success)."""
    rows = []
    for (label, split), pv in per_view.items():
        sim = pv[pv["metric"] == "simulation_success"]
        empty = int(sim["top100"].isna().sum())
        rows.append({"run": label, "split": split, "views": len(sim), "empty_views": empty,
                     "empty_rate": empty / len(sim) if len(sim) else np.nan})
    return pd.DataFrame(rows)


def _summaries_of(variants: pd.DataFrame, skip_empty: bool) -> pd.DataFrame:
    v = variants[variants["n_grasps"] > 0] if skip_empty else variants
    return summarize(v, columns=[*TOPS, *COUNT_COLUMNS])


def count_fair_table(variants: dict[str, pd.DataFrame]) -> pd.DataFrame:
    """Headline protocol, first 1/5/10 grasps per view and top 10/100 %, each evaluation
    variant (as evaluated, the NMS control): metric, run, variant, grasps_per_view, k1.. top100."""
    rows = []
    for label, df in variants.items():
        for variant in ("headline", "with_gpnet_nms", "without_nms_top100"):
            v = df[(df["variant"] == variant)]
            if not len(v):
                continue
            s = _summaries_of(v, skip_empty=True)
            gpv = float(v.drop_duplicates(["shape", "view"])["n_grasps"].mean())
            rows += [{"metric": m, "run": label, "variant": VARIANT_NAMES[variant], "grasps_per_view": gpv,
                      **{c: float(s.loc[m, c]) for c in [*COUNT_COLUMNS, "top10", "top100"]}} for m in METRICS]
    return _sorted(pd.DataFrame(rows), ["metric"])


PROTOCOLS = {  # name: (variant rows, skip empty views)
    "GPNet's (headline)": ("headline", True),
    "empty views = 0": ("headline", False),
    "symmetric rotation": ("symmetric_rotation", True),
    "ours before (empty = 0, symmetric)": ("symmetric_rotation", False),
}


def protocol_table(variants: dict[str, pd.DataFrame]) -> pd.DataFrame:
    """Headline protocol vs our earlier variant, top 10 % and top 100 %: metric, run, protocol, top10, top100."""
    rows = []
    for label, df in variants.items():
        for name, (variant, skip) in PROTOCOLS.items():
            s = _summaries_of(df[df["variant"] == variant], skip_empty=skip)
            rows += [{"metric": m, "run": label, "protocol": name, "top10": float(s.loc[m, "top10"]),
                      "top100": float(s.loc[m, "top100"])} for m in METRICS]
    return _sorted(pd.DataFrame(rows), ["metric"])


def _per_metric_markdown(df: pd.DataFrame, label_cols: list[str], value_cols: list[str], note: str,
                         extra: dict | None = None) -> str:
    parts = []
    extra = extra or {}
    for metric in METRICS:
        sub = df[df["metric"] == metric]
        rows = [[*(str(getattr(r, c)) for c in label_cols), *(f(getattr(r, c)) for c, f in extra.items()),
                 *(pct(getattr(r, c)) for c in value_cols)] for r in sub.itertuples()]
        parts.append(f"**{METRIC_NAMES[metric]}** ({note})\n\n"
                     + markdown_table([c.replace("_", " ") for c in [*label_cols, *extra, *value_cols]], rows))
    return "\n".join(parts)


def count_fair_markdown(count_fair: pd.DataFrame) -> str:
    return _per_metric_markdown(count_fair, ["run", "variant"], [*COUNT_COLUMNS, "top10", "top100"], "%",
                                {"grasps_per_view": lambda v: f"{v:.1f}"})


def protocol_markdown(protocols: pd.DataFrame) -> str:
    return _per_metric_markdown(protocols, ["run", "protocol"], ["top10", "top100"], "%, top k %")


def summary_line(claims: list, t51: pd.DataFrame) -> str:
    """The report stage's `summary:` line (l2g.pipeline repeats it): the verdicts and L2G's headline figure."""
    verdicts = [c.verdict for c in claims]
    counts = ", ".join(f"{verdicts.count(v)} {v}" for v in (C.HOLDS, C.INCONCLUSIVE, C.FAILS))
    l2g = t51[(t51["method"] == "L2G") & (t51["source"] == "ours") & (t51["metric"] == "simulation_success")]
    value = pct(l2g["top10"].iloc[0]) if len(l2g) else ""
    return (f"summary: {len(claims)} claims ({counts}); L2G simulation success top 10 % "
            + (f"{value} %" if value else "n/a (no grasp)"))


def build_claims(params, per_view: dict, timing: pd.DataFrame, thesis: dict) -> list[C.Claim]:
    """The five claims of the thesis from the per-view rows {(run, split): rows} and per-object times."""
    confs, seed = params.train.configurations, params.seed
    lab = lambda run: run_label(confs, run)  # noqa: E731
    t51 = {(f"{m}-{e}", metric, top): v for (metric, m, e), vals in thesis["5.1"].items()
           for top, v in zip(TOPS, vals)}
    t52 = {(f"{m}-{e or 'PointNet++'}", metric, top): v for (metric, m, e), vals in thesis["5.2"].items()
           for top, v in zip(TOPS, vals)}
    t54 = {(variant, metric, top): v for (metric, variant), vals in thesis["5.4"].items()
           for top, v in zip(TOPS, vals)}
    l2g = TABLE_5_1_RUNS[-1]
    gpnets = {lab(r): per_view[(r, "test")] for r in TABLE_5_1_RUNS[:-1]}
    out = [
        C.outperforms("table_5_1", "L2G outperforms GPNet on every metric (Table 5.1)", "every",
                      (lab(l2g), per_view[(l2g, "test")]), gpnets, seed, t51),
        C.more_stable((lab(l2g), per_view[(l2g, "test")]), gpnets, seed, t51),
        C.outperforms("table_5_2", "L2G outperforms GPNet on most metrics under domain shift (Table 5.2)", "most",
                      (lab(TABLE_5_2_RUNS[1]), per_view[(TABLE_5_2_RUNS[1], "shift")]),
                      {lab(TABLE_5_2_RUNS[0]): per_view[(TABLE_5_2_RUNS[0], "shift")]}, seed, t52),
    ]
    times = {m: g.set_index("shape")["seconds"] for m, g in timing.groupby("method")}
    if {"L2G", "GPNet"} <= set(times):
        out.append(C.faster(("L2G", times["L2G"]), ("GPNet", times["GPNet"]), seed,
                            thesis_ratio=THESIS_5_3["GPNet"][2] / THESIS_5_3["L2G"][2]))
    base, variant = TABLE_5_4_RUNS
    out.append(C.outperforms("table_5_4", "The classifier variant improves on the base model (Table 5.4)", "most",
                             ("classifier_variant", per_view[(variant, "test")]),
                             {"base": per_view[(base, "test")]}, seed, t54))
    return out


def key_metrics(t51: pd.DataFrame, t53: pd.DataFrame, count_fair: pd.DataFrame | None = None,
                empty: pd.DataFrame | None = None, claims: list | None = None) -> dict:
    """The headline numbers for `dvc metrics show`."""
    out = {}
    ours = t51[t51["source"] == "ours"]
    for r in ours.itertuples():
        key = f"{r.method}-{r.feature_extractor}".lower().replace("+", "p")
        for t in ("top10", "top100"):
            out.setdefault(key, {})[f"{r.metric}_{t}"] = round(float(getattr(r, t)), 4)
    if count_fair is not None:
        for r in count_fair[count_fair["variant"] == VARIANT_NAMES["headline"]].itertuples():
            key = r.run.lower().replace("+", "p").replace(" (classifier variant)", "-variant")
            for c in (("k1", "k10") if r.metric == "simulation_success" else ("k10",)):
                out.setdefault(key, {})[f"{r.metric}_{c}"] = round(float(getattr(r, c)), 4)
    if empty is not None:
        for r in empty[empty["split"] == "test"].itertuples():
            key = r.run.lower().replace("+", "p").replace(" (classifier variant)", "-variant")
            out.setdefault(key, {})[f"empty_view_rate_{r.split}"] = round(float(r.empty_rate), 4)
    times = t53[t53["source"] == "ours"].set_index("method")["mean_s"]
    out["timing_mean_s"] = {m: round(float(v), 5) for m, v in times.items()}
    if {"GPNet", "L2G"} <= set(times.index):
        out["timing_mean_s"]["speedup_l2g_over_gpnet"] = round(float(times["GPNet"] / times["L2G"]), 2)
    if claims:
        verdict_code = {C.HOLDS: 1, C.INCONCLUSIVE: 0, C.FAILS: -1}
        out["claims"] = {c.key: verdict_code[c.verdict] for c in claims}
    return out


def build_report(params, data_root, out_dir: str | Path = "reports") -> dict:
    """Tables 5.1-5.4 (CSV + Markdown), count-fair and protocol tables, the claims and
    reports/metrics.json from the evaluation outputs.  Returns {"tables", "claims", "markdown"}."""
    confs = params.train.configurations
    thesis = load_thesis()
    runs = {(r, "test") for r in (*TABLE_5_1_RUNS, *TABLE_5_4_RUNS)} | {(r, "shift") for r in TABLE_5_2_RUNS}
    per_view = {key: _read(EVAL_DIR / f"{key[0]}_{key[1]}.csv") for key in sorted(runs)}
    summ = {key: summarize(pv) for key, pv in per_view.items()}
    t51 = method_table({r: summ[(r, "test")] for r in TABLE_5_1_RUNS}, confs, thesis["5.1"])
    t52 = method_table({r: summ[(r, "shift")] for r in TABLE_5_2_RUNS}, confs, thesis["5.2"])
    t54 = variant_table(summ[(TABLE_5_4_RUNS[0], "test")], summ[(TABLE_5_4_RUNS[1], "test")], thesis["5.4"])
    timing = _read(EVAL_DIR / "timing.csv")
    t53 = timing_table({r.method: {"min_s": r.min_s, "max_s": r.max_s, "mean_s": r.mean_s}
                        for r in timing.itertuples()}, machine=str(timing["machine"].iloc[0]))
    test_runs = list(dict.fromkeys([*TABLE_5_1_RUNS, *TABLE_5_4_RUNS]))
    variants = {_run_name(confs, r): _read(EVAL_DIR / f"{r}_test_variants.csv") for r in test_runs}
    count_fair = count_fair_table(variants)
    protocols = protocol_table(variants)
    empty = empty_view_table({(_run_name(confs, r), s): per_view[(r, s)] for r, s in sorted(per_view)})
    claims = build_claims(params, per_view, _read(EVAL_DIR / "timing_per_object.csv"), thesis)
    claims_df = C.claims_table(claims)

    tables = {
        "table_5_1": ("Table 5.1: test objects", t51),
        "table_5_2": ("Table 5.2: domain shift (shift objects)", t52),
        "table_5_3": ("Table 5.3: inference time per object (seconds)", t53),
        "table_5_4": ("Table 5.4: L2G base vs classifier variant (test objects)", t54),
        "count_fair": ("First k grasps per view and the NMS control (test objects)", count_fair),
        "protocols": ("Evaluation protocol: GPNet's vs ours (test objects)", protocols),
        "empty_views": ("Views without a grasp", empty),
        "claims": ("Claims", claims_df),
    }
    notes = (f"Scale `{params.scale}`, seed {params.seed}. Percent with one decimal; *diff* = ours - thesis in "
             "percentage points. The thesis' numbers: docs/thesis_tables.csv (copied from the thesis; "
             "docs/published_numbers.md). **Headline protocol: GPNet's** (a view without a grasp is left out of "
             "the average; rotation distance 2 acos|q.q'|); our earlier variant is shown in the protocol table. "
             "Table 5.1's GPNet-PointNet++ thesis row is quoted by the thesis from the GPNet paper; Table 5.2's "
             "thesis GPNet row names no feature extractor and is set beside our GPNet-PointNet++. The thesis' "
             "GPNet keeps about 10 grasps per shape after NMS, L2G about 100: top k % compares different counts, "
             "hence the count-fair table (first 1, 5, 10 grasps per view).\n")
    sections = [
        "# Results\n", notes,
        shaped_markdown(t51, ["method", "feature_extractor"], tables["table_5_1"][0]),
        shaped_markdown(t52, ["method", "feature_extractor"], tables["table_5_2"][0] +
                        " (thesis' GPNet: feature extractor not named)"),
        timing_markdown(t53, tables["table_5_3"][0]),
        shaped_markdown(t54, ["variant"], tables["table_5_4"][0]),
        f"### {tables['count_fair'][0]}\n\nHeadline protocol. k1/k5/k10: the first 1, 5, 10 grasps of each view "
        "(fewer where a view has fewer); top 10/100: percent of each view's grasps. The NMS control: L2G's grasps "
        "after GPNet's NMS (the simulated grasps' statuses reused), GPNet's grasps without NMS (the best 100 per "
        "view simulated).\n",
        count_fair_markdown(count_fair),
        f"### {tables['protocols'][0]}\n\nEach factor alone and both: empty views left out (GPNet) or scored 0; "
        "plain (GPNet) or half-turn-symmetric rotation distance.\n",
        protocol_markdown(protocols),
        f"### {tables['empty_views'][0]}\n\nLeft out of the headline averages (GPNet's protocol).\n\n" + markdown_table(
            ["run", "split", "views", "empty views", "empty rate (%)"],
            [[r.run, r.split, r.views, r.empty_views, pct(r.empty_rate)] for r in empty.itertuples()]),
        claims_markdown(claims),
    ]
    write_tables(tables, out_dir, sections)
    write_metrics(key_metrics(t51, t53, count_fair, empty, claims), Path(out_dir) / "metrics.json")
    return {"tables": tables, "claims": claims, "markdown": "\n".join(sections), "summary": summary_line(claims, t51)}


def plot_precision_coverage(params, out_dir: str | Path = "reports/figures"):
    """Precision against coverage, and precision against the score threshold: pooled over
    all kept grasps (solid) and averaged over objects (dashed, where the CSV has it)."""
    import matplotlib.pyplot as plt
    fig, (ax, by_score) = plt.subplots(1, 2, figsize=(10, 3.5))
    for run in dict.fromkeys([*TABLE_5_1_RUNS, *TABLE_5_4_RUNS]):
        path = EVAL_DIR / f"{run}_test_precision.csv"
        if path.is_file():
            pc = pd.read_csv(path)
            line, = ax.plot(pc["coverage"], pc["precision"], marker="o", markersize=3, label=run)
            by_score.plot(pc["threshold"], pc["precision"], marker="o", markersize=3, color=line.get_color())
            if "precision_per_object" in pc:
                by_score.plot(pc["threshold"], pc["precision_per_object"], linestyle="--",
                              color=line.get_color())
    ax.set_xlabel("coverage"); ax.set_ylabel("precision (simulation success)")
    ax.set_title("precision vs coverage over score thresholds 0.5-0.95", fontsize=9)
    ax.legend(fontsize=8)
    by_score.set_xlabel("score threshold"); by_score.set_ylabel("precision (simulation success)")
    by_score.set_title("solid: pooled over grasps; dashed: mean over objects", fontsize=9)
    fig.tight_layout()
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    fig.savefig(Path(out_dir) / "precision_coverage.png", dpi=110)
    return fig


def figure_5_1(params, data_root, runs=("gpnet_pointnet2", "l2g_deco"), out_dir: str | Path = "reports/figures"):
    """Figure 5.1 per method: test objects (view 0), their clouds and grasps coloured by the
    simulator's verdict; a self-contained meshcat page and a PNG preview (its Chromium
    screenshot, see :func:`l2g.viz.write_figure`) each."""
    from l2g.data.layout import GPNetData
    from l2g.objects.loader import load_object
    from l2g.viz import GREEN, RED, write_figure

    data = GPNetData(data_root)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    # One test object per category first, so the figure shows the variety of the set.
    by_category = {}
    for shape in data.test_shapes:
        by_category.setdefault(shape.rsplit("_", 1)[0], shape)
    shapes = list(dict.fromkeys([*by_category.values(), *data.test_shapes]))[: params.evaluate.figure_objects]
    pngs = {}
    for run in runs:
        pred = np.load(Path("data/eval") / f"{run}_test.npz")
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
        write_figure(items, out_dir / f"figure_5_1_{run}.html", pngs[run],
                     f"Figure 5.1 ({run}): green = success in simulation, red = failure")
    return pngs


# --------------------------------------------------------------------------- where success is lost
#: Simulator status codes -> outcome columns of :func:`object_outcomes` (success, collide_ground, ...).
OUTCOMES = {int(s): s.name.lower() for s in Status}


def object_outcomes(pred, grasps_of) -> pd.DataFrame:
    """Per object, pooled over its views' kept grasps: how the predictions end in simulation.

    ``pred``: the arrays of a ``data/eval/<run>_<split>.npz`` (``shapes``, ``centers``,
    ``quaternions``, ``widths``, ``status``); ``grasps_of(shape)``: the object's annotated
    grasps (``GPNetData.grasps``).  Columns: shape, grasps, annotated_success (the share of
    the object's annotated grasps that succeed: how forgiving it is), rule_based_success
    (headline rule), one share per simulator outcome (:data:`OUTCOMES`), axis_offset_mm
    (median distance, along each grasp's closing axis, from its centre to the nearest
    positive annotated grasp within the rule's thresholds; NaN when none is), width_gap_mm
    (median |width - that positive's width|, the same grasps), and failure_share (the
    object's share of the run's failed grasps).
    """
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
        gt_c, gt_q = g["centers"][pos], g["quats"][pos]
        matches = match_matrix(centers, quats, gt_c, gt_q, symmetric=HEADLINE_SYMMETRIC)
        matched = matches.any(axis=1)
        offset = width_gap = np.nan
        if matched.any():
            dist = np.linalg.norm(centers[:, None] - gt_c[None], axis=-1)
            nearest = np.where(matches, dist, np.inf).argmin(axis=1)[matched]
            closing = quat_to_matrix(quats[matched])[:, :, 0]
            along = np.abs(((centers[matched] - gt_c[nearest]) * closing).sum(axis=-1))
            offset = 1000.0 * float(np.median(along))
            width_gap = 1000.0 * float(np.median(np.abs(widths[matched] - g["widths"][pos][nearest])))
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


def outcomes_by_object(params, data_root, runs=TABLE_5_1_RUNS, out_dir: str | Path = "reports") -> pd.DataFrame:
    """:func:`object_outcomes` of each run's test predictions, one CSV
    (``reports/outcomes_by_object.csv``, column ``run`` first)."""
    from l2g.data.layout import GPNetData

    data = GPNetData(data_root)
    frames = []
    for run in runs:
        path = Path("data/eval") / f"{run}_test.npz"
        if not path.is_file():
            raise ValueError(f"{path}: missing; run the evaluation stages first (dvc repro)")
        frames.append(object_outcomes(np.load(path), data.grasps).assign(run=run_label(params.train.configurations,
                                                                                        run)))
    df = pd.concat(frames, ignore_index=True)
    df = df[["run", *[c for c in df.columns if c != "run"]]]
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    df.to_csv(Path(out_dir) / "outcomes_by_object.csv", index=False, float_format="%.5g")
    return df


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


def plot_outcomes_by_object(outcomes: pd.DataFrame, out_dir: str | Path = "reports/figures"):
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
            values = df[name].fillna(0).to_numpy()
            ax.barh(y, values, left=left, color=colour, label=name.replace("_", " "), height=0.8)
            left += values
        ax.plot(df["rule_based_success"], y, "k.", markersize=4, label="rule-based success")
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
