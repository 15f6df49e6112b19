"""The report's figures: Tables 5.1-5.4 as bars, precision-coverage, the training curves
and Figure 5.1."""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pandas as pd

from l2g import claims as C
from l2g.config import run_name
from l2g.metrics import METRICS
from l2g.report.files import save_figure, write_csv
from l2g.report.names import COLUMN_NAMES, METRIC_NAMES, TOPS
from l2g.report.runs import HEADLINE, Runs, mean_precision, read_output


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
    plt.close(plot_timing(tables["table_5_3"][1], read_output(study.timing_per_object), paths["table_5_3"]))
    plt.close(plot_precision_coverage(runs, study, params.seeds, out_dir, plot_dir=study.plots))
    paths["precision_coverage"] = out_dir / "precision_coverage.png"
    paths.update({f"training_{k}": p for k, p in plot_training_curves(params, runs, study, out_dir).items()})
    return paths


# --------------------------------------------------------------------------- Tables 5.1-5.4 and 5.3
def plot_results_table(table: pd.DataFrame, per_view: dict[str, pd.DataFrame], seed: int, title: str,
                       path: str | Path):
    """A results table (5.1 / 5.2 / 5.4) as grouped bars: one panel per metric, one group per
    column (top 10 ... 100 %), one bar per run (ours, with its 95 % interval over the
    objects), the thesis' value of that run as a black diamond.  ``per_view``: run id -> rows."""
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, len(METRICS), figsize=(4.6 * len(METRICS), 3.6), sharey=True)
    for ax, metric in zip(axes, METRICS):
        _results_panel(ax, table, per_view, seed, metric)
    axes[0].set_ylabel("percent")
    handles, labels = axes[0].get_legend_handles_labels()
    handles.append(plt.Line2D([], [], color="k", marker="D", linestyle="", markersize=4))
    labels.append("thesis (published)")
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8, frameon=False)
    fig.suptitle(f"{title}. Bars: ours, with the 95 % interval over the objects")
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    save_figure(fig, path, dpi=110)
    return fig


def _results_panel(ax, table: pd.DataFrame, per_view: dict[str, pd.DataFrame], seed: int, metric: str) -> None:
    """One metric of :func:`plot_results_table`: a group of bars per column, a bar per run."""
    run_ids = list(dict.fromkeys(table["run_id"]))
    names = dict(zip(table["run_id"], table["run"]))
    width = 0.8 / len(run_ids)
    x = np.arange(len(TOPS))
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
    save_figure(fig, path, dpi=110)
    return fig


# --------------------------------------------------------------------------- precision, training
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
    save_figure(fig, Path(out_dir) / "precision_coverage.png", dpi=110)
    if plot_dir is not None:
        write_csv(pd.DataFrame(long), Path(plot_dir) / "precision_coverage.csv")
    return fig


def training_history(params, study, run: str, seed: int) -> pd.DataFrame:
    method = params.train.configurations[run]["method"]
    return read_output(study.training_csv(method, run, seed))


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
            paths[key] = save_figure(fig, Path(out_dir) / f"training_{key}.png", dpi=90)
            plt.close(fig)
    return paths


# --------------------------------------------------------------------------- Figure 5.1
def figure_5_1(params, study, runs=HEADLINE, out_dir: str | Path | None = None):
    """Figure 5.1 per method (its first seed's model): test objects (view 0), their clouds
    and grasps coloured by the simulator's verdict, the grasps from the run's digest
    (:func:`l2g.digest.figure_grasps`: its best 100 of the view by score), the meshes and
    clouds from the benchmark; a self-contained meshcat page and a PNG preview (its
    Chromium screenshot, see :func:`l2g.viz.write_figure`) each, in ``out_dir`` (default:
    the benchmark's figures folder)."""
    from l2g.data.layout import GPNetData
    from l2g.digest import FIGURE_VIEW, figure_shapes, read_digest
    from l2g.viz import write_figure

    data = GPNetData(study.data_root)
    out_dir = Path(out_dir) if out_dir is not None else study.figures
    out_dir.mkdir(parents=True, exist_ok=True)
    shapes = figure_shapes(data.test_shapes, params.evaluate.figure_objects)
    pngs = {}
    for run in runs:
        rows = read_digest(study, run, params.seeds[0], "figure")
        kept = set(rows["shape"])
        if not kept <= set(shapes):
            raise ValueError(f"{study.evaluation_csv(run, params.seeds[0], 'test', 'figure')}: holds objects "
                             f"Figure 5.1 does not draw ({sorted(kept - set(shapes))[0]}): evaluated with another "
                             "evaluate.figure_objects; rerun its evaluation")
        items = [_figure_item(rows, shape, data, study.data_root, FIGURE_VIEW) for shape in shapes]
        pngs[run] = out_dir / f"figure_5_1_{run}.png"
        name = run_name(params.train.configurations[run])
        write_figure(items, out_dir / f"figure_5_1_{run}.html", pngs[run],
                     f"Figure 5.1, {name}: green = success in simulation, red = failure")
    return pngs


def _figure_item(rows: pd.DataFrame, shape: str, data, data_root, view: int) -> dict:
    """One object of Figure 5.1: its mesh, the view's cloud and its grasps, green where they succeed."""
    from l2g.digest import figure_items
    from l2g.objects.loader import load_object
    from l2g.viz import GREEN, RED
    grasps = figure_items(rows, shape)
    colors = [GREEN if s == 0 else RED for s in grasps["status"]]
    return {"name": shape, "mesh": load_object(Path(data_root) / "objects" / f"{shape}.urdf"),
            "cloud": data.cloud(shape, view), "centers": grasps["centers"], "quats": grasps["quats"],
            "widths": grasps["widths"], "colors": colors,
            "label": f"{shape}: {sum(c == GREEN for c in colors)}/{len(colors)} succeed"}
