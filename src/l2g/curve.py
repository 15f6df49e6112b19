"""The learning curve: simulation success against training views, a stage of the pipeline.

params.yaml's ``curve`` group lists runs (among the study's), budgets and seeds.  A
budget of ``m`` trains ``m x train.epochs`` epochs (L2G: times ``l2g.epochs_factor``) of
``train.views_per_epoch`` views, its schedule stretched with it (:func:`budget_params`:
``step`` halves the rate every ``m x train.lr_halve_every`` epochs; ``cosine`` is drawn
over the whole run whatever its length), so every budget keeps the study's schedule shape.  Each point of budget ``m >= 2`` is the variant ``x<m>`` of the
study (:class:`l2g.study.Study`: ``models/<benchmark>/variants/x<m>/``,
``reports/<benchmark>/variants/x<m>/``, ``data/<benchmark>/variants/x<m>/eval/``), trained
and evaluated by dvc.yaml's ``train_curve_*`` / ``evaluate_curve_*`` stages (notebooks 03,
04 and 05 with ``-p budget m``).  Budget 1 is the study itself: its points are the
pipeline's own ``<run>_seed<k>`` files, never trained again (one configuration, one
number).  The ``learning_curve`` stage (notebook 09) gathers every point
(:func:`gather`) into ``reports/<benchmark>/learning_curve.csv`` and draws
``reports/<benchmark>/learning_curve.png`` (:func:`write_curve`).

A point is gathered only when it is finished and is the one asked for: its evaluation's
per-view CSV (which :func:`l2g.evaluate.evaluate_run` writes last, and git keeps) exists, and its
training history has the budget's number of epochs and its schedule's learning rates
(:func:`check_history`); a stage notebook also refuses a trained model whose options are
not params.yaml's (:func:`check_trained`).
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd

from l2g import atomic, metrics
from l2g.config import ConfigError, Params, run_name
from l2g.study import Study

#: The original L2G's training: 500 epochs of its ~196 training shapes, one view each
#: (antoalli/L2G's log), about 98k views.
ORIGINAL_VIEWS = 98_000
CELLS = [(m, p) for m in ("simulation_success", "rule_based_success", "coverage") for p in (10, 100)]
SHORT = {"simulation_success": "sim", "rule_based_success": "rule", "coverage": "cov"}
#: A row's key: one point per run, budget and seed.
KEY = ["run", "budget", "seed"]
#: pretrain. keys that a trained model's encoder records (its config's encoder_kwargs)
ENCODER_OPTIONS = {"pretrain.deco_local_conv": "local_conv", "pretrain.deco_dynamic_graph": "dynamic_graph"}
#: The training losses a row reports, each its history's last epoch's, where the method logs it.
LOSSES = ("train_total", "train_centre", "train_bce", "train_grasp", "train_offset")


def variant(budget: int) -> str:
    """The study's variant of a budget: ``x3``; '' for budget 1, the study's own run."""
    if not isinstance(budget, (int, np.integer)) or isinstance(budget, bool) or budget < 1:
        raise ConfigError(f"a budget is a whole multiple of the study's training, >= 1; got {budget!r}")
    return "" if budget == 1 else f"x{int(budget)}"


def budget_params(params: Params, budget: int) -> Params:
    """``params`` with ``budget`` x the training schedule (epochs and lr_halve_every);
    budget 1 returns them unchanged."""
    variant(budget)
    if budget == 1:
        return params
    train = dataclasses.replace(params.train, epochs=params.train.epochs * budget,
                                lr_halve_every=params.train.lr_halve_every * budget)
    return dataclasses.replace(params, train=train)


def point_study(params: Params, budget: int, root: str | Path = ".") -> Study:
    """Where a point's files live: the study's own for budget 1, else its variant ``x<m>``."""
    return Study(params.benchmark, Path(root), variant(budget))


def _epochs(params: Params, method: str) -> int:
    from l2g.train import epochs_factor
    return params.train.epochs * epochs_factor(params, method)


def check_history(params: Params, method: str, history: pd.DataFrame, where: Path | str) -> None:
    """Refuse a training history that is not this schedule's: another number of epochs or
    another learning-rate schedule (``ConfigError``, naming ``where``)."""
    problems = _history_problems(params, method, history)
    if problems:
        raise ConfigError(f"{where} was trained otherwise ({'; '.join(problems)}): params.yaml has changed "
                          "since; train it again (dvc repro)")


def _history_problems(params: Params, method: str, history: pd.DataFrame) -> list[str]:
    epochs = _epochs(params, method)
    problems = []
    if len(history) != epochs:
        problems.append(f"{len(history)} epochs, not {epochs}")
    if "lr" in history and len(history) == epochs:
        from l2g.train import epoch_rates
        expected = epoch_rates(params, method)
        wrong = np.flatnonzero(~np.isclose(history["lr"].to_numpy(float), expected, rtol=1e-6, atol=0.0))
        if len(wrong):
            e = int(wrong[0])
            problems.append(f"learning rate {history['lr'].iloc[e]:g} at epoch {e + 1}, not the schedule's "
                            f"{expected[e]:g} (train.schedule {params.train.schedule})")
    return problems


def check_trained(params: Params, method: str, history: pd.DataFrame, model_config: dict,
                  where: Path | str, keys=None) -> None:
    """Refuse a finished training that is not this point's: another number of epochs,
    another learning-rate schedule, or a model option other than params' (``ConfigError``).

    ``keys`` (dotted params keys, e.g. ``l2g.init``) limits the options compared; None
    compares every key of the method's group that the model records, and DeCo's
    ``pretrain.deco_*`` where its encoder records them."""
    problems = _history_problems(params, method, history)
    group = getattr(params, method)
    fields = [f.name for f in dataclasses.fields(group)]
    if keys is None:
        keys = [f"{method}.{f}" for f in fields] + list(ENCODER_OPTIONS)
    encoder_config = model_config.get("encoder_kwargs") or {}
    for key in keys:
        name, _, field = key.partition(".")
        if name == method and field in fields and field in model_config:
            value = getattr(group, field)
            if model_config[field] != value:
                problems.append(f"{field} {model_config[field]!r}, not {value!r}")
        if key in ENCODER_OPTIONS and ENCODER_OPTIONS[key] in encoder_config:
            value = getattr(params.pretrain, key.partition(".")[2])
            if encoder_config[ENCODER_OPTIONS[key]] != value:
                problems.append(f"DeCo's {ENCODER_OPTIONS[key]} {encoder_config[ENCODER_OPTIONS[key]]!r}, not {value!r}")
    if problems:
        raise ConfigError(f"{where} was trained otherwise ({'; '.join(problems)}): params.yaml has changed "
                          "since; move it aside to train this point again")


def curve_row(params: Params, study: Study, run: str, budget: int) -> dict:
    """One point of the curve from its training and test CSVs (``params``: the point's,
    its seed and budget applied).  The losses are the history's last epoch's."""
    method = params.train.configurations[run]["method"]
    history = pd.read_csv(study.training_csv(method, run, params.seed))
    per_view = pd.read_csv(study.evaluation_csv(run, params.seed, "test"))
    summary = metrics.summarize(per_view)
    last = history.iloc[-1]
    row = {"run": run, "name": run_name(params.train.configurations[run]), "budget": int(budget),
           "seed": int(params.seed), "epochs": len(history),
           "train_views": len(history) * params.train.views_per_epoch,
           "train_minutes": round(history["seconds"].sum() / 60, 1)}
    for column in LOSSES:
        if column in history:
            row[f"final_{column}"] = last[column]
    for metric, p in CELLS:
        row[f"{SHORT[metric]}_top{p}"] = round(100 * summary.loc[metric, f"top{p}"], 2)
    return row


def points(params: Params) -> list[tuple[str, int, int]]:
    """Every point of the curve, (run, budget, seed): budget 1 (the study's runs) first."""
    c = params.curve
    return [(run, budget, seed) for run in [*c.l2g_runs, *c.gpnet_runs]
            for budget in [1, *sorted(c.budgets)] for seed in c.seeds]


def gather(params: Params, root: str | Path = ".") -> pd.DataFrame:
    """The curve's table: a row per run, budget and seed of params.yaml's ``curve`` (the
    study's own runs as budget 1), each from its own committed files.  A point whose
    evaluation did not finish (no per-view CSV, which the evaluation writes last) or whose
    training is not its budget's is refused, never read."""
    rows = []
    for run, budget, seed in points(params):
        p = budget_params(dataclasses.replace(params, seed=seed), budget)
        study = point_study(p, budget, root)
        method = p.train.configurations[run]["method"]
        needed = [study.training_csv(method, run, seed), study.evaluation_csv(run, seed, "test")]
        missing = [str(path) for path in needed if not path.is_file()]
        if missing:
            raise FileNotFoundError(f"learning curve: {run} x{budget} seed {seed} is not finished "
                                    f"({', '.join(missing)} missing): run dvc repro")
        check_history(p, method, pd.read_csv(needed[0]), needed[0])
        rows.append(curve_row(p, study, run, budget))
    table = pd.DataFrame(rows)
    if table.duplicated(KEY).any():
        raise ValueError(f"learning curve: a point twice: {table[table.duplicated(KEY)][KEY].to_dict('records')}")
    return table


def option_label(options: str) -> str:
    """A curve's legend words for its options: ``l2g.init=kaiming,...`` -> ``init kaiming, ...``."""
    return ", ".join(f"{key.rpartition('.')[2]} {value}" for key, _, value in
                     (item.partition("=") for item in options.split(",") if item))


def plot_curve(table: pd.DataFrame, thesis: dict[str, dict] | None = None):
    """Simulation success at top 10 % and 100 % against training views, one line per run
    (and option set, where the table has an ``options`` column): the mean of its seeds'
    values (:func:`l2g.metrics.seed_mean`, each seed's a single-seed run's, so that a
    budget-1 point is Table 5.1's cell), each seed a dot where a point has several; the
    thesis' value (trained on ~98k views) as a dashed level per run."""
    import matplotlib.pyplot as plt

    thesis = thesis or {}
    table = table.assign(options=table["options"].fillna("") if "options" in table else "")
    curves = list(table.groupby(["run", "name", "options"], sort=True))
    levels = [(run, name) for run, name in dict.fromkeys(zip(table["run"], table["name"])) if run in thesis]
    legend_height = 0.2 * (len(curves) + len(levels) + 1)     # inches, one line per label under the plots
    fig, axes = plt.subplots(1, 2, figsize=(10, 4 + legend_height), sharey=True)
    for ax, p in zip(axes, (10, 100)):
        for i, ((run, name, options), g) in enumerate(curves):
            mean = metrics.seed_mean(g[["train_views", f"sim_top{p}"]], "train_views")[f"sim_top{p}"]
            label = name + (f" ({option_label(options)})" if options else "")
            ax.plot(mean.index, mean.values, marker="o", color=f"C{i}", label=label)
            if g["train_views"].duplicated().any():       # several seeds somewhere: show each one
                ax.scatter(g["train_views"], g[f"sim_top{p}"], s=12, color=f"C{i}", alpha=0.5, zorder=3)
        for j, (run, name) in enumerate(levels):
            ax.axhline(thesis[run][p], color="k", linestyle=("--", "-.", (0, (5, 1)))[j % 3], linewidth=1,
                       label=f"the thesis: {name} ({thesis[run][10]:.1f} / {thesis[run][100]:.1f} %)")
        ax.axvline(ORIGINAL_VIEWS, color="0.5", linestyle=":", linewidth=1)
        ax.text(ORIGINAL_VIEWS, ax.get_ylim()[0], " the original L2G's\n training", fontsize=7, color="0.4",
                va="bottom", ha="right")
        ax.set_xscale("log")
        ax.set_xlim(min(500, table["train_views"].min() / 2), max(2 * ORIGINAL_VIEWS, table["train_views"].max() * 2))
        ax.xaxis.set_major_formatter(lambda v, _: f"{v / 1000:g}k")
        ax.set_xlabel("training views seen (log scale)")
        ax.set_title(f"top {p} % of grasps", fontsize=10)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("simulation success (%)")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=1, fontsize=8, frameon=False)
    seeds = table.groupby(["run", "options", "train_views"]).size()
    fig.suptitle("Simulation success against training views (" + (
        "one seed per point" if seeds.max() == 1 else
        f"lines: the mean of {seeds.min()}-{seeds.max()} seeds per point; dots: each seed") + ")", fontsize=11)
    fig.tight_layout(rect=(0, legend_height / (4 + legend_height), 1, 1))
    return fig


def thesis_values(table_5_1: Path) -> dict[str, dict]:
    """The thesis' simulation success per run id, in percent, {run: {10: v, 100: v}}, from
    the benchmark's report (its table_5_1.csv); {} before the report is built."""
    if not Path(table_5_1).is_file():
        return {}
    t = pd.read_csv(table_5_1)
    t = t[(t["metric"] == "simulation_success") & (t["source"] == "thesis")]
    return {r.run_id: {10: 100 * r.top10, 100: 100 * r.top100} for r in t.itertuples()}


def csv_path(params: Params, root: str | Path = ".") -> Path:
    return Study.of(params, root).reports / "learning_curve.csv"


def figure_path(params: Params, root: str | Path = ".") -> Path:
    """Beside its CSV: reports/<benchmark>/figures/ is the report stage's output, which
    DVC lets no other stage write into."""
    return Study.of(params, root).reports / "learning_curve.png"


def write_curve(params: Params, root: str | Path = ".") -> pd.DataFrame:
    """Gather the curve and write its CSV and figure (atomically); returns the table."""
    import matplotlib.pyplot as plt

    table = gather(params, root).sort_values(KEY).reset_index(drop=True)
    atomic.write_csv(table, csv_path(params, root), float_format="%.5g")
    fig = plot_curve(table, thesis_values(Study.of(params, root).reports / "table_5_1.csv"))
    try:
        atomic.save_figure(fig, figure_path(params, root), dpi=120, format="png")
    finally:
        plt.close(fig)
    return table
