"""Where success is lost: per object, how the predicted grasps end in simulation, and how
far they sit from good annotated grasps (:mod:`l2g.diagnostics`), from the digest each test
evaluation commits (:mod:`l2g.digest`), never from the predictions' .npz a clone lacks."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from l2g.config import run_name
from l2g.diagnostics import OUTCOMES  # noqa: F401 - simulator status codes -> outcome columns
from l2g.digest import object_outcomes, read_digest  # noqa: F401 - object_outcomes: the rows, computed there
from l2g.report.files import save_figure, write_csv
from l2g.report.markdown import markdown_table, pct
from l2g.report.runs import study_runs


def outcomes_by_object(params, study, runs=None, out_dir: str | Path | None = None) -> pd.DataFrame:
    """:func:`l2g.digest.object_outcomes` of each run's test predictions (its first seed's,
    from its digest), one CSV (``outcomes_by_object.csv`` in ``out_dir``, default the
    benchmark's reports folder, column ``run`` first); default runs: Table 5.1's."""
    out_dir = Path(out_dir) if out_dir is not None else study.reports
    name = lambda run: run_name(params.train.configurations[run])  # noqa: E731
    frames = [read_digest(study, run, params.seeds[0], "outcomes").assign(run=name(run))
              for run in runs or study_runs(params).table_5_1]
    df = pd.concat(frames, ignore_index=True)
    df = df[["run", *[c for c in df.columns if c != "run"]]]
    write_csv(df, Path(out_dir) / "outcomes_by_object.csv", float_format="%.5g")
    return df


def precision_diagnostics(params, study, out_dir: str | Path | None = None) -> tuple[pd.DataFrame, dict]:
    """The precision diagnostics (:mod:`l2g.diagnostics`) of the headline runs' test
    predictions (first seed, from their digests): writes ``diagnostics.csv`` (per object and
    pooled, by simulator outcome) to ``out_dir`` (default the benchmark's reports folder)
    and ``figures/diagnostics.png``; returns (the summary, {display name: error histograms})."""
    from l2g.diagnostics import plot_diagnostics

    out_dir = Path(out_dir) if out_dir is not None else study.reports
    summaries, histograms = [], {}
    for run in study_runs(params).headline:
        name = run_name(params.train.configurations[run])
        summary = read_digest(study, run, params.seeds[0], "diagnostics")
        summaries.append(summary.assign(run=name)[["run", *summary.columns]])
        histograms[name] = read_digest(study, run, params.seeds[0], "errors")
    summary = pd.concat(summaries, ignore_index=True)
    write_csv(summary, out_dir / "diagnostics.csv", float_format="%.5g")
    (out_dir / "figures").mkdir(exist_ok=True)
    plot_diagnostics(histograms, out_dir / "figures" / "diagnostics.png")
    return summary, histograms


# --------------------------------------------------------------------------- Markdown and figure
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


NO_GRASP = "no grasp kept"   # the words on an object's row in a run that kept none of its grasps


def plot_outcomes_by_object(outcomes: pd.DataFrame, out_dir: str | Path):
    """Stacked bars per object of how its grasps end in simulation (the outcome colours of
    every figure, :data:`l2g.viz.OUTCOME_COLOURS`), one panel per run, objects in the order
    of the last run's simulation success (L2G-DeCo in Table 5.1's order); a dot marks the
    rule-based success.  An object a run kept no grasp of has no bar there but the words
    :data:`NO_GRASP`."""
    import matplotlib.pyplot as plt

    from l2g.viz import OUTCOME_COLOURS
    runs = list(dict.fromkeys(outcomes["run"]))
    order = outcomes[outcomes["run"] == runs[-1]]["shape"].tolist()
    order += sorted(set(outcomes["shape"]) - set(order))
    fig, axes = plt.subplots(1, len(runs), figsize=(3.6 * len(runs), 0.22 * len(order) + 2.0), sharey=True,
                             squeeze=False)
    y = np.arange(len(order))
    for ax, run in zip(axes[0], runs):
        df = outcomes[outcomes["run"] == run].set_index("shape").reindex(order)
        left = np.zeros(len(order))
        for name, colour in OUTCOME_COLOURS.items():
            values = df[name].astype(float).fillna(0.0).to_numpy()   # a run without grasps: no rows
            ax.barh(y, values, left=left, color=colour, label=name.replace("_", " "), height=0.8)
            left += values
        ax.plot(df["rule_based_success"].astype(float), y, "k.", markersize=4, label="rule-based success")
        for row in np.flatnonzero(df["grasps"].isna().to_numpy()):
            ax.text(0.5, y[row], NO_GRASP, ha="center", va="center", fontsize=7, color="0.3")
        ax.set_title(run, fontsize=9)
        ax.set_xlim(0, 1)
        ax.set_xlabel("share of the object's grasps")
    axes[0][0].set_yticks(y, order, fontsize=7)
    axes[0][0].invert_yaxis()
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=7, frameon=False)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    save_figure(fig, Path(out_dir) / "outcomes_by_object.png", dpi=110)
    return fig
