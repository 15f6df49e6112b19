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
* Tables 5.1 / 5.2 / 5.4: metric, run, run_id, source, seed, top10, top30, top50, top100,
  empty_rate; source ``ours`` (the run's value), ``seed`` (with several seeds, each seed's,
  its number in ``seed``) or ``thesis``; empty_rate: the share of views without a grasp
* Table 5.3: method, run, source, min_s, max_s, mean_s, machine
* claims.csv: one row per quantity a claim rests on (see :func:`l2g.claims.claims_table`)
Fractions in [0, 1].  The thesis' numbers: docs/thesis_tables.csv (Tables 5.1, 5.2, 5.4,
percent, copied from the thesis) and :data:`THESIS_5_3`; see docs/published_numbers.md.

`reports/<benchmark>/tables.md` shows each table in the thesis' shape: one table per metric, rows
the runs, columns top 10/30/50/100 % for ours, the thesis and the difference
(percentage points), then the count-fair and protocol tables and the claims.
Headline protocol: GPNet's (views without a grasp left out, plain rotation distance).

Seeds: with several seeds (params.yaml ``seeds``) a run's per-view rows of every seed
are read together (column ``seed``); a table cell is then the mean of the seeds' values,
each seed's computed as a single-seed run's (the mean over the objects of each object's
mean over its views: :func:`l2g.metrics.summarize`, the claims' point estimate too), each
seed's value on a row of its own below it, and the claims' intervals resample seeds and
objects (:mod:`l2g.claims`).  Every row shows its share of views without a grasp.
Figure 5.1, the outcomes by object and Table 5.3 use the first seed's models.

Committed files alone: the evaluations' CSVs, the digests of their grasps
(:mod:`l2g.digest`), the training curves and the timing, and the benchmark for Figure
5.1's meshes and clouds; never a model or the predictions' .npz (DVC's cache), so a clone
on a fresh machine finishes the report (docs/pipeline.md).

The package: :func:`build_report` (here) assembles the report from ``runs`` (which runs,
their evaluation outputs), ``thesis`` (the published numbers), ``tables`` (the tables as
DataFrames), ``verdicts`` (the claims and how they read), ``markdown`` (the tables in
Markdown), ``files`` (the files, written atomically), ``figures`` (the figures, Figure 5.1)
and ``outcomes`` (where success is lost); every name callers use is importable from here.
"""
from __future__ import annotations

from pathlib import Path

# The report's parts, and every name its callers use (notebooks, l2g.readme, the tests).
from l2g.report.figures import (figure_5_1, plot_precision_coverage, plot_results_table, plot_timing,
                                plot_training_curves, report_figures, training_history)
from l2g.report.files import key_metrics, save_figure, write_csv, write_metrics, write_tables
from l2g.report.markdown import (closer_protocol, count_fair_intro, count_fair_markdown, empty_views_markdown,
                                 figures_note, markdown_table, notes_markdown, objects_without_positives_markdown,
                                 pct, pp, protocol_markdown, protocols_intro, shaped_markdown, table_5_4_markdown,
                                 timing_markdown, training_markdown, verdict_cell)
from l2g.report.names import COLUMN_NAMES, METRIC_NAMES, NAN4, TOPS
from l2g.report.outcomes import (OUTCOMES, diagnostics_markdown, object_outcomes, outcomes_by_object,
                                 outcomes_markdown, plot_outcomes_by_object, precision_diagnostics)
from l2g.report.runs import (HEADLINE, Evaluations, Runs, mean_precision, read_evaluations, read_output,
                             read_seeds, study_runs)
from l2g.report.tables import (PROTOCOL_NAMES, PROTOCOLS, count_fair_table, empty_view_table,
                               measured_timing_table, objects_without_positives, protocol_table, report_tables,
                               results_table, timing_table, training_table)
from l2g.report.thesis import THESIS_5_3, THESIS_CSV, THESIS_MACHINE, load_thesis, thesis_by_name
from l2g.report.verdicts import build_claims, claims_markdown, report_claims, summary_line, verdicts_markdown


def build_report(params, study, out_dir: str | Path | None = None) -> dict:
    """Tables 5.1-5.4 (CSV + Markdown), count-fair and protocol tables, the claims and
    metrics.json from the evaluation outputs (every seed of params.yaml's ``seeds``) of the
    runs params.yaml lists, in the benchmark ``study`` (:class:`l2g.study.Study`); written
    to ``out_dir`` (default: the benchmark's reports folder).
    Returns {"tables", "claims", "markdown", "summary", "runs", "per_view"}."""
    runs, thesis = study_runs(params), load_thesis()
    evaluations = read_evaluations(study, runs, params.seeds)
    claims = report_claims(params, runs, evaluations.per_view, evaluations.timing_per_object, thesis)
    tables = report_tables(runs, evaluations, thesis, claims)
    tables["training"] = ("Training: length and convergence", training_table(params, study, runs))
    sections = report_sections(params, runs, tables, claims, evaluations.objects)
    out_dir = Path(out_dir) if out_dir is not None else study.reports
    (out_dir / "table_5_4.csv").unlink(missing_ok=True)   # a table the runs no longer make leaves nothing behind
    write_tables(tables, out_dir, sections)
    write_metrics(key_metrics(runs, tables, claims), out_dir / "metrics.json")
    t51 = tables["table_5_1"][1]
    return {"tables": tables, "claims": claims, "markdown": "\n".join(sections), "runs": runs,
            "per_view": evaluations.per_view, "summary": summary_line(claims, t51, runs.name(runs.headline[1]))}


def report_sections(params, runs: Runs, tables: dict, claims: list, objects) -> list[str]:
    """tables.md, section by section: the verdicts first, then the tables, the claims last.
    ``objects``: the prepare stage's objects.csv (None: no section on objects without a
    successful annotated grasp)."""
    title = {key: t for key, (t, _) in tables.items()}
    table = {key: df for key, (_, df) in tables.items()}
    l2g = runs.name(runs.headline[1])
    no_positives = [] if objects is None else [objects_without_positives_markdown(objects_without_positives(objects))]
    return [
        "# Results\n", notes_markdown(params, runs.names),
        "## Verdicts\n", verdicts_markdown(claims),
        figures_note(params.benchmark),
        shaped_markdown(table["table_5_1"], title["table_5_1"]),
        shaped_markdown(table["table_5_2"], title["table_5_2"] + " (thesis' GPNet: feature extractor not named)"),
        timing_markdown(table["table_5_3"], title["table_5_3"]),
        table_5_4_markdown(tables),
        count_fair_intro(title["count_fair"]),
        count_fair_markdown(table["count_fair"]),
        protocols_intro(title["protocols"], table["protocols"], table["table_5_1"], l2g),
        protocol_markdown(table["protocols"]),
        empty_views_markdown(table["empty_views"], title["empty_views"]),
        training_markdown(table["training"], title["training"]),
        *no_positives,
        claims_markdown(claims, len(params.seeds)),
    ]
