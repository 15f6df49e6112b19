"""The report's figures: Tables 5.1-5.4 as bars, precision-coverage, the training curves
and Figure 5.1."""
from __future__ import annotations

import re
import shutil
import textwrap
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
FIGURE_K = 10           # grasps Figure 5.1 draws of each method on each object: its best by score
NAME_CHARS = 8          # a hash name (GPNet's ShapeNetSem objects) is drawn as its first 8 characters
HASH_NAME = re.compile(r"[0-9a-f]{16,}")
PANEL_INCHES = (2.9, 2.6)
FONT_SIZE = 10          # points: every word of Figure 5.1 but its title
TITLE_SIZE = 11
BLOCK_GAP = 0.25        # inches between two blocks of objects


def figure_5_1(params, study, runs=HEADLINE, out_dir: str | Path | None = None, k: int = FIGURE_K):
    """Figure 5.1 as the thesis draws it: grasps on several test objects, successes against
    failures.  One PNG, ``figure_5_1.png``: a row of panels per method (its first seed's
    model), a column per figure object (:func:`l2g.digest.figure_shapes`; several blocks of
    columns where they are many), each panel the object's mesh, the cloud of view
    :data:`l2g.digest.FIGURE_VIEW` the network saw, seen from that view's camera, and the
    method's best ``k`` grasps of that view by score, each in the colour of its simulator
    outcome (:data:`l2g.viz.OUTCOME_COLOURS`); every word at one size.  A view where a
    method kept no grasp, and a method whose digest is missing, say so in their panels.
    The grasps come from the runs' digests (:func:`l2g.digest.figure_grasps`: the best 100
    of the view), the meshes and clouds from the benchmark.  Beside it, per run with a
    digest, a self-contained meshcat page of the same grasps, ``figure_5_1_<run>.html``.
    In ``out_dir`` (default: the benchmark's figures folder); returns (the PNG, {run: page})."""
    import matplotlib.pyplot as plt

    from l2g.digest import FIGURE_VIEW
    from l2g.viz import outcome_key, write_meshcat_html

    out_dir = Path(out_dir) if out_dir is not None else study.figures
    out_dir.mkdir(parents=True, exist_ok=True)
    objects, panels, names, title = figure_5_1_panels(params, study, runs, k)
    png = out_dir / "figure_5_1.png"
    fig = plot_figure_5_1(objects, panels, names, k, title)
    save_figure(fig, png, dpi=100)
    plt.close(fig)
    pages, what = {}, title.split(": ", 1)[1].replace("each method's", "its", 1)
    for run, grasps in panels.items():
        if grasps is None:
            continue
        items = [_page_item(objects[shape], shape, grasps[shape], k, FIGURE_VIEW) for shape in objects]
        pages[run] = write_meshcat_html(items, out_dir / f"figure_5_1_{run}.html",
                                        title=f"Figure 5.1, {names[run]}: {what}; {outcome_key()}")
    return png, pages


def figure_5_1_panels(params, study, runs=HEADLINE, k: int = FIGURE_K):
    """What :func:`figure_5_1` draws: (objects {shape: {mesh, cloud, camera}}, panels {run:
    {shape: its best ``k`` grasps (:func:`top_grasps`)}, or None where the run has no digest},
    names {run: display name}, the figure's title)."""
    from l2g.data.layout import GPNetData
    from l2g.digest import FIGURE_VIEW, figure_shapes

    data = GPNetData(study.data_root)
    shapes = figure_shapes(data.test_shapes, params.evaluate.figure_objects)
    seed = params.seeds[0]
    objects = {shape: _figure_object(data, study.data_root, shape, FIGURE_VIEW) for shape in shapes}
    panels = {}
    for run in runs:
        rows = _figure_digest(study, run, seed, shapes)
        panels[run] = None if rows is None else {shape: top_grasps(rows, shape, k) for shape in shapes}
    names = {run: run_name(params.train.configurations[run]) for run in runs}
    benchmark = "GPNet's" if params.benchmark == "gpnet" else f"the {params.benchmark} benchmark's"
    title = (f"Figure 5.1: each method's best {k} grasps by score on view {FIGURE_VIEW} of "
             f"{len(shapes)} of {benchmark} test objects (models of seed {seed})")
    return objects, panels, names, title


def _figure_digest(study, run: str, seed: int, shapes: list[str]) -> pd.DataFrame | None:
    """A run's Figure 5.1 grasps (its digest), None where it has no digest; an error where
    the digest holds objects the figure does not draw."""
    from l2g.digest import read_digest
    path = study.evaluation_csv(run, seed, "test", "figure")
    if not path.is_file():
        print(f"figure 5.1: {path} is missing; its panels say so")
        return None
    rows = read_digest(study, run, seed, "figure")
    extra = set(rows["shape"]) - set(shapes)
    if extra:
        raise ValueError(f"{path}: holds objects Figure 5.1 does not draw ({sorted(extra)[0]}): evaluated with "
                         "another evaluate.figure_objects; rerun its evaluation")
    return rows


def top_grasps(rows: pd.DataFrame, shape: str, k: int = FIGURE_K) -> dict:
    """An object's best ``k`` grasps by score of a run's Figure 5.1 rows (ties: the digest's
    order), as :func:`l2g.digest.figure_items` gives them, with their ``scores``; fewer
    where the view kept fewer."""
    from l2g.digest import figure_items
    mine = rows[rows["shape"] == shape]
    mine = mine.iloc[np.argsort(-mine["score"].to_numpy(float), kind="stable")[:k]]
    return {**figure_items(mine, shape), "scores": mine["score"].to_numpy(float)}


def _figure_object(data, data_root, shape: str, view: int) -> dict:
    """What every method's panel of an object draws: its mesh, the view's cloud and camera."""
    from l2g.objects.loader import load_object
    info = data.camera_info(shape)
    return {"mesh": load_object(Path(data_root) / "objects" / f"{shape}.urdf"), "cloud": data.cloud(shape, view),
            "camera": info["positions"][list(info["views"]).index(view)]}


def short_name(shape: str) -> str:
    """An object's name as Figure 5.1 writes it: a hash name (GPNet's ShapeNetSem objects,
    32 hexadecimal digits) cut to its first :data:`NAME_CHARS` and an ellipsis, every other
    name whole."""
    return shape[:NAME_CHARS] + "\u2026" if HASH_NAME.fullmatch(shape) else shape


def panel_text(grasps: dict | None, k: int, view: int) -> str:
    """The words of a Figure 5.1 panel: how many of the method's grasps succeed, that it
    kept fewer than ``k``, that it kept none in the view, or that it has no digest."""
    if grasps is None:
        return "not evaluated:\nno digest of this run"
    n, ok = len(grasps["status"]), int(np.sum(grasps["status"] == 0))
    if n == 0:
        return f"no grasp kept\nin view {view}"
    return f"{ok} of {n} succeed" + ("" if n >= k else " (all it kept)")


def figure_grid(n_objects: int, n_runs: int, aspect: float = 4 / 3) -> int:
    """Objects per block of Figure 5.1 (its columns): the divisor of ``n_objects`` whose
    canvas (blocks of ``n_runs`` rows each) comes nearest ``aspect`` (width / height), so
    that every cell holds a panel."""
    n_objects = max(n_objects, 1)
    divisors = [c for c in range(1, n_objects + 1) if n_objects % c == 0]
    shape = lambda c: c * PANEL_INCHES[0] / (n_objects // c * max(n_runs, 1) * PANEL_INCHES[1])  # noqa: E731
    return min(divisors, key=lambda c: abs(np.log(shape(c) / aspect)))


def plot_figure_5_1(objects: dict[str, dict], panels: dict[str, dict | None], names: dict[str, str], k: int,
                    title: str):
    """The Figure 5.1 canvas: ``objects`` {shape: {mesh, cloud, camera}}, ``panels`` {run:
    {shape: its grasps (:func:`top_grasps`) or None where the run has no digest}},
    ``names`` {run: display name}.  Every panel of an object shares its scale; the words of
    each panel: :func:`panel_text`.  Returns the figure; its panels' axes carry ``run`` and
    ``shape`` attributes (the tests read them)."""
    import matplotlib.pyplot as plt

    from l2g.digest import FIGURE_VIEW
    from l2g.viz import OUTCOME_COLOURS
    shapes, runs = list(objects), list(panels)
    cols = figure_grid(len(shapes), len(runs))
    blocks = -(-len(shapes) // cols)
    rows = blocks * len(runs)
    width = cols * PANEL_INCHES[0] + 0.35
    title = textwrap.fill(title, int(width * 72 / (TITLE_SIZE * 0.55)))     # DejaVu Sans: ~0.55 em a letter
    key_cols = min(len(OUTCOME_COLOURS), max(1, int(width / 1.6)))         # the colour key's entries a row
    header = 0.25 + 0.2 * (title.count("\n") + 1)                            # inches
    footer = 0.15 + 0.25 * -(-len(OUTCOME_COLOURS) // key_cols)
    height = rows * PANEL_INCHES[1] + (blocks - 1) * BLOCK_GAP + header + footer
    fig = plt.figure(figsize=(width, height))
    fig.text(0.5, 1 - 0.12 / height, title, ha="center", va="top", fontsize=TITLE_SIZE)
    for b in range(blocks):
        for r, run in enumerate(runs):
            row = b * len(runs) + r
            bottom = 1 - (header + (row + 1) * PANEL_INCHES[1] + b * BLOCK_GAP) / height
            fig.text(0.18 / width, bottom + 0.5 * PANEL_INCHES[1] / height, names[run], rotation=90,
                     ha="center", va="center", fontsize=FONT_SIZE, fontweight="bold")
            for c, shape in enumerate(shapes[b * cols:(b + 1) * cols]):
                ax = fig.add_axes((0.35 / width + c * PANEL_INCHES[0] / width, bottom,
                                   PANEL_INCHES[0] / width, PANEL_INCHES[1] / height), projection="3d")
                ax.run, ax.shape = run, shape
                grasps = None if panels[run] is None else panels[run][shape]
                _figure_panel(ax, objects[shape], grasps, _panel_limits(objects[shape], panels, shape))
                text = panel_text(grasps, k, FIGURE_VIEW)
                if r == 0:      # the object's name heads its column of the block
                    ax.text2D(0.5, 0.995, short_name(shape), transform=ax.transAxes, ha="center", va="top",
                              fontsize=FONT_SIZE, fontweight="bold")
                if grasps is None or len(grasps["status"]) == 0:   # the words instead of grasps
                    ax.text2D(0.5, 0.5, text, transform=ax.transAxes, ha="center", va="center",
                              fontsize=FONT_SIZE, color="0.2",
                              bbox={"facecolor": "white", "alpha": 0.85, "edgecolor": "0.6"})
                else:
                    ax.text2D(0.5, 0.91 if r == 0 else 0.97, text, transform=ax.transAxes, ha="center", va="top",
                              fontsize=FONT_SIZE)
    handles = [plt.Line2D([], [], color=c, linewidth=2.5) for c in OUTCOME_COLOURS.values()]
    fig.legend(handles, [n.replace("_", " ") for n in OUTCOME_COLOURS], loc="lower center", ncol=key_cols,
               fontsize=FONT_SIZE, frameon=False)
    return fig


def _panel_limits(obj: dict, panels: dict, shape: str) -> tuple[np.ndarray, float]:
    """(centre, half size) of an object's panels: its mesh and every run's grasps on it."""
    from l2g.viz import gripper_segments
    points = [np.asarray(obj["mesh"].vertices, float)]
    for run_panels in panels.values():
        g = None if run_panels is None else run_panels[shape]
        if g is not None and len(g["centers"]):
            points.append(gripper_segments(g["centers"], g["quats"], g["widths"]).reshape(-1, 3))
    pts = np.concatenate(points)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    return (lo + hi) / 2, float((hi - lo).max()) / 2


def _figure_panel(ax, obj: dict, grasps: dict | None, limits) -> None:
    """One panel: the mesh (shaded, half transparent), the view's cloud, the grasps on top."""
    from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection

    from l2g.diagnostics import OUTCOMES
    from l2g.viz import OUTCOME_COLOURS, gripper_segments
    mesh = obj["mesh"]
    tris = np.asarray(mesh.vertices, float)[np.asarray(mesh.faces)]
    normals = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    camera = np.asarray(obj["camera"], float)
    light = camera / max(np.linalg.norm(camera), 1e-9)
    shade = 0.55 + 0.45 * np.abs(normals @ light)
    ax.computed_zorder = False           # in drawing order: the grasps over the object
    ax.add_collection3d(Poly3DCollection(tris, facecolors=np.c_[np.outer(shade, (0.72, 0.74, 0.84)),
                                                                np.full(len(tris), 0.55)], edgecolors="none"))
    cloud = np.asarray(obj["cloud"], float)
    if len(cloud):
        step = max(1, len(cloud) // 1500)
        ax.scatter(*cloud[::step].T, s=0.4, c="0.15", alpha=0.5, linewidths=0, depthshade=False)
    if grasps is not None and len(grasps["centers"]):
        segs = gripper_segments(grasps["centers"], grasps["quats"], grasps["widths"])
        colours = np.repeat([OUTCOME_COLOURS[OUTCOMES[int(s)]] for s in grasps["status"]], segs.shape[1])
        # failures first, successes drawn over them
        order = np.argsort(np.repeat(grasps["status"] == 0, segs.shape[1]), kind="stable")
        ax.add_collection3d(Line3DCollection(segs.reshape(-1, 2, 3)[order], colors=colours[order],
                                             linewidths=1.1))
    centre, half = limits
    for axis, c in zip("xyz", centre):
        getattr(ax, f"set_{axis}lim")(c - half, c + half)
    ax.set_box_aspect((1, 1, 1), zoom=1.35)
    ax.view_init(elev=float(np.clip(np.degrees(np.arctan2(camera[2], np.hypot(*camera[:2]))), 10, 60)),
                 azim=float(np.degrees(np.arctan2(camera[1], camera[0]))))
    ax.set_axis_off()


def _page_item(obj: dict, shape: str, grasps: dict, k: int, view: int) -> dict:
    """One object of a Figure 5.1 meshcat page: its mesh, the view's cloud and the run's
    grasps in their outcomes' colours, labelled with its name and the panel's words."""
    from l2g.diagnostics import OUTCOMES
    from l2g.viz import outcome_rgb
    return {"name": shape, "mesh": obj["mesh"], "cloud": obj["cloud"], "centers": grasps["centers"],
            "quats": grasps["quats"], "widths": grasps["widths"],
            "colors": [outcome_rgb(OUTCOMES[int(s)]) for s in grasps["status"]],
            "label": f"{short_name(shape)}: " + panel_text(grasps, k, view).replace("\n", " ")}
