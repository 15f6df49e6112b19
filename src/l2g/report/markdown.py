"""The tables in Markdown, as tables.md shows them, and the prose around them."""
from __future__ import annotations

import numpy as np
import pandas as pd

from l2g.metrics import COUNT_COLUMNS, METRICS
from l2g.report.names import COLUMN_NAMES, METRIC_NAMES, NAN4, TOPS
from l2g.study import Study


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


# --------------------------------------------------------------------------- the notes above the tables
def notes_markdown(params, names: dict[str, str]) -> str:
    """What the tables are of: the benchmark, scale, seeds and runs; how to read them."""
    seeds = params.seeds
    seed_note = (f"seed {seeds[0]}" if len(seeds) == 1 else
                 f"seeds {', '.join(map(str, seeds))} (a run's cell: the mean of its seeds' values, each seed's "
                 "computed as a single-seed run's, the claims' average; each seed's value on its own row below)")
    budget = Study.reported(params).variant     # "x8"; "" for the study's own runs
    trained = (f" {budget}" if budget else "")
    return (f"Benchmark `{params.benchmark}`, scale `{params.scale}`{trained}, {seed_note}; runs from params.yaml: "
            + ", ".join(f"`{r}` ({n})" for r, n in names.items()) + ". Percent with one decimal; *diff* = "
            "ours - thesis in percentage points. The thesis' numbers: docs/thesis_tables.csv (copied from the "
            "thesis; docs/published_numbers.md). **Headline protocol: GPNet's** (a view without a grasp is left "
            "out of the average; rotation distance 2 acos|q.q'|); the others are shown in the protocol table. "
            "Table 5.1's GPNet-PointNet++ thesis row is quoted by the thesis from the GPNet paper; Table 5.2's "
            "thesis GPNet row names no feature extractor and is set beside our GPNet-PointNet++. The thesis' "
            "GPNet keeps about 10 grasps per shape after NMS, L2G about 100: the top k % of each compares "
            "different counts, hence the count-fair table (the first 1, 5, 10 grasps of each view). *Views without "
            "a grasp*: the share of the views a row's averages leave out (or, where they are scored 0, count as "
            "0), beside every row."
            + (f" *{budget}*: the learning curve's points of {budget[1:]} times the scale's training views "
               f"(`curve.reported: {params.curve.reported}`, schedule `{params.train.schedule}`), presented in "
               "place of the study's own runs." if budget else "") + "\n")


def figures_note(benchmark: str) -> str:
    return (f"Figures: `reports/{benchmark}/figures/` (Tables 5.1-5.4 as bars with 95 % intervals, "
            "precision-coverage, training curves per run, Figure 5.1, outcomes by object).\n")


# --------------------------------------------------------------------------- Tables 5.1-5.4
EMPTY_HEADER = "views without a grasp (%)"


def seed_label(run: str, seed) -> str:
    """A row's label: the run's name, or 'run, seed k' for one seed's row of several."""
    return run if pd.isna(seed) else f"{run}, seed {int(seed)}"


def shaped_markdown(df: pd.DataFrame, title: str) -> str:
    """Table 5.1 / 5.2 / 5.4 in the thesis' shape: one table per metric; rows = runs, each
    followed by its seeds' rows where there are several; columns = the share of views
    without a grasp, top 10/30/50/100 % for ours, the thesis and ours - thesis (percent,
    pp; a seed's row: ours only)."""
    tops = [COLUMN_NAMES[t] for t in TOPS]
    header = (["run", EMPTY_HEADER] + [f"ours, {t}" for t in tops] + [f"thesis, {t}" for t in tops]
              + [f"diff, {t}" for t in tops])
    parts = [f"### {title}\n"]
    for metric in METRICS:
        sub = df[df["metric"] == metric]
        rows = []
        for run, group in sub.groupby("run", sort=False):
            ours = group[group["source"] == "ours"].iloc[0]
            thesis = group[group["source"] == "thesis"][TOPS]
            thesis = thesis.iloc[0] if len(thesis) else pd.Series(NAN4, index=TOPS)
            rows.append([run, pct(ours["empty_rate"]), *map(pct, ours[TOPS]), *map(pct, thesis),
                         *map(pp, ours[TOPS] - thesis)])
            rows += [[seed_label(run, r["seed"]), pct(r["empty_rate"]), *map(pct, r[TOPS]), *[""] * (2 * len(TOPS))]
                     for _, r in group[group["source"] == "seed"].iterrows()]
        parts.append(f"**{METRIC_NAMES[metric]}** (%, the top k % of each view's grasps by score; diff = ours - "
                     "thesis, percentage points; blank: the thesis has no such row)\n\n"
                     + markdown_table(header, rows))
    return "\n".join(parts)


def table_5_4_markdown(tables: dict[str, tuple[str, pd.DataFrame]]) -> str:
    """Table 5.4 in the thesis' shape, or why there is none."""
    if "table_5_4" not in tables:
        return "### Table 5.4\n\nNo classifier variant is listed in `train.l2g_runs`: no Table 5.4.\n"
    title, t54 = tables["table_5_4"]
    return shaped_markdown(t54, title)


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


# --------------------------------------------------------------------------- count-fair and protocol tables
def _per_metric_markdown(df: pd.DataFrame, label_cols: list[str], value_cols: list[str], note: str,
                         extra: dict | None = None) -> str:
    """One table per metric: the label columns (``run`` as :func:`seed_label` gives it, a
    seed's row under its run's), the ``extra`` columns formatted, the share of views without
    a grasp, then the values in percent."""
    parts = []
    extra = extra or {}
    for metric in METRICS:
        sub = df[df["metric"] == metric]
        rows = [[*(seed_label(r.run, r.seed) if c == "run" else str(getattr(r, c)) for c in label_cols),
                 *(f(getattr(r, c)) for c, f in extra.items()), pct(r.empty_rate),
                 *(pct(getattr(r, c)) for c in value_cols)] for r in sub.itertuples()]
        header = [*(COLUMN_NAMES.get(c, c.replace("_", " ")) for c in [*label_cols, *extra]), EMPTY_HEADER,
                  *(COLUMN_NAMES.get(c, c.replace("_", " ")) for c in value_cols)]
        parts.append(f"**{METRIC_NAMES[metric]}** ({note})\n\n" + markdown_table(header, rows))
    return "\n".join(parts)


def count_fair_markdown(count_fair: pd.DataFrame) -> str:
    return _per_metric_markdown(count_fair, ["run", "protocol"], [*COUNT_COLUMNS, "top10", "top100"], "%",
                                {"grasps_per_view": lambda v: f"{v:.1f}"})


def count_fair_intro(title: str) -> str:
    return (f"### {title}\n\nHeadline protocol. *first 1/5/10*: the first 1, 5, 10 grasps of each "
            "view (fewer where a view has fewer); *top 10/100 %*: that share of each view's grasps. The NMS "
            "control: L2G's grasps after GPNet's NMS (the simulated grasps' statuses reused), GPNet's grasps "
            "without NMS (the best 100 per view simulated).\n")


def protocol_markdown(protocols: pd.DataFrame) -> str:
    return _per_metric_markdown(protocols, ["run", "protocol"], ["top10", "top100"], "%")


def protocols_intro(title: str, protocols: pd.DataFrame, t51: pd.DataFrame, run: str) -> str:
    """The protocol table's heading and what its protocols are; which protocol of `run`
    comes closer to the thesis (:func:`closer_protocol`)."""
    closer = closer_protocol(protocols, t51, run)
    return (f"### {title}\n\nEach factor alone and both: empty views left out (GPNet) or scored 0; "
            "plain (GPNet) or half-turn-symmetric rotation distance. The original L2G evaluation compared L2G's "
            "contact midpoints with the annotations' protocol poses (midpoint + 15 mm along the gripper z; its "
            "`test_l2g.py` saves midpoints, GPNet's `_c.npy` centres are poses); the headline compares pose with "
            "pose. Simulation success does not depend on it.\n" + "".join(f"\n* {line}" for line in closer.values())
            + ("\n" if closer else ""))


def closer_protocol(protocols: pd.DataFrame, t51: pd.DataFrame, run: str) -> dict[str, str]:
    """For rule-based success and coverage: which of the headline (pose vs pose) and the
    original L2G comparison (midpoint vs pose) of `run` comes closer to the thesis' Table
    5.1 row (mean absolute gap over top 10 % and 100 %); {} without both."""
    out = {}
    thesis = t51[(t51["run"] == run) & (t51["source"] == "thesis")].set_index("metric")
    for metric in ("rule_based_success", "coverage"):
        sub = protocols[(protocols["run"] == run) & (protocols["metric"] == metric)
                        & protocols["seed"].isna()].set_index("protocol")
        pair = ["GPNet's (headline)", "original L2G: contact midpoints vs poses"]
        if not set(pair) <= set(sub.index) or metric not in thesis.index:
            continue
        gap = {p: float(np.mean([abs(sub.loc[p, c] - thesis.loc[metric, c]) for c in ("top10", "top100")]))
               for p in pair}
        best = min(gap, key=gap.get)
        out[metric] = (f"{METRIC_NAMES[metric]}: {best} comes closer to the thesis (mean gap "
                       f"{100 * gap[best]:.1f} pp, the other {100 * max(gap.values()):.1f} pp)")
    return out


# --------------------------------------------------------------------------- what the averages leave out
def training_markdown(training: pd.DataFrame, title: str) -> str:
    """Each run's training and whether its loss is flat by the study's rule."""
    rows = [[r.run, r.seed, r.epochs, f"{r.views:,}", "-" if pd.isna(r.minutes) else f"{r.minutes:.0f}",
             "-" if pd.isna(r.last_fifth_change) else f"{100 * r.last_fifth_change:+.1f} %",
             "yes" if r.converged else "**no**"] for r in training.itertuples()]
    return (f"## {title}\n\nThe study's rule (`l2g.convergence`): a run is converged when its total training "
            "loss changes by less than 2 % between the tenth of the run ending at 80 % of its epochs and the "
            "last tenth. Minutes: wall-clock of the training loop, validation included.\n\n"
            + markdown_table(["run", "seed", "epochs", "views", "minutes", "last-fifth change", "converged"], rows)
            + "\n")


def empty_views_markdown(empty: pd.DataFrame, title: str) -> str:
    return (f"### {title}\n\nLeft out of the headline averages (GPNet's protocol). A run's rate: the mean of its "
            "seeds' rates.\n\n" + markdown_table(
                ["run", "split", "views", "empty views", "empty rate (%)"],
                [[seed_label(r.run, r.seed), r.split, r.views, r.empty_views, pct(r.empty_rate)]
                 for r in empty.itertuples()]))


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
