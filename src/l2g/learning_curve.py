"""Simulation success against training views: the study's runs trained for longer (or
with other model options) on one benchmark, outside the pipeline.

Superseded by the pipeline's learning curve (params.yaml ``curve``, dvc.yaml's
``train_curve_*`` / ``evaluate_curve_*`` / ``learning_curve`` stages, :mod:`l2g.curve`),
which shares its budgets, checks, rows and figure; this CLI stays for the committed
points it made (model options, ``reports/<benchmark>/variants/``) until the pipeline
reproduces them.

A budget of ``m`` trains ``m x train.epochs`` epochs (L2G: times ``l2g.epochs_factor``)
of ``train.views_per_epoch`` views, and halves the learning rate every
``m x train.lr_halve_every`` epochs, so every budget keeps the default's schedule shape
(halved each quarter of the run).  Each (options, budget) pair is a variant of the study
(:class:`l2g.study.Study`): its model, predictions and evaluation CSVs live under
``variants/<name>/``, and a long training resumes from its resume file when the command
is run again.  Budget 1 without options is the pipeline's own run: its committed
model and evaluation are read (``dvc repro`` makes them), never trained or written here.

    python -m l2g.learning_curve --benchmark gpnet --runs l2g_deco gpnet_pointnet2 --budgets 1 3 10
    python -m l2g.learning_curve --benchmark gpnet --runs l2g_deco --budgets 1 \\
        --set l2g.classifier_fusion=before_pool --set l2g.init=kaiming
    python -m l2g.learning_curve --benchmark gpnet --runs l2g_deco --budgets 1 \\
        --set pretrain.deco_local_conv=gpdnet --set pretrain.deco_dynamic_graph=true

Writes ``reports/<benchmark>/learning_curve.csv`` (one row per run, options, budget and
seed; rows of earlier invocations are kept, a repeated one is replaced) and
``reports/<benchmark>/learning_curve.png``.  A finished point is reused only when it was
trained as asked (epochs, first learning rate, model options); otherwise it is refused.

``pretrain.`` options build another DeCo: it is pretrained once (the benchmark's
pretraining budget, its ``seed``) into ``models/<benchmark>/variants/<those options>/``
and shared by every point that asks for the same ones; a run without a pretrained DeCo
refuses them, since they would change nothing.
"""
from __future__ import annotations

import argparse
import re
import sys
import time
from pathlib import Path

import pandas as pd
import yaml

from l2g import atomic, curve
from l2g.config import ConfigError, Params, load_params
from l2g.curve import CELLS, ENCODER_OPTIONS, ORIGINAL_VIEWS, SHORT, option_label, plot_curve, thesis_values  # noqa: F401
from l2g.study import Study

KEY = ["run", "options", "budget", "seed"]


#: What ``--set`` may change: how a run is trained and built, and how its DeCo is built
#: and pretrained.  The schedule is the budget's; the data and the evaluation are the
#: benchmark's own.
OPTION_GROUPS = ("train.", "l2g.", "gpnet.", "pretrain.")
FIXED_OPTIONS = ("train.epochs", "train.lr_halve_every", "train.l2g_runs", "train.gpnet_runs")
_SAFE_VALUE = re.compile(r"[A-Za-z0-9_.+-]+")


def check_options(options: dict) -> None:
    """Refuse an option the curve cannot honour (``ConfigError``, naming it)."""
    for key, value in options.items():
        if not key.startswith(OPTION_GROUPS) or key in FIXED_OPTIONS:
            raise ConfigError(f"--set {key}: a learning-curve point may change keys under "
                              f"{', '.join(g.rstrip('.') for g in OPTION_GROUPS)} only, not the schedule "
                              f"({', '.join(FIXED_OPTIONS)}), the data or the evaluation")
        if not _SAFE_VALUE.fullmatch(str(value)):
            raise ConfigError(f"--set {key}={value!r}: a value names a folder, so it may hold only letters, "
                              "digits and _.+- (write 0.0001, not 1e-4)")


def variant_name(budget: int, options: dict) -> str:
    """The variant's folder: ``x3``, ``x1_l2g.init-kaiming``; '' for the pipeline's own run."""
    check_options(options)
    if budget == 1 and not options:
        return ""
    return "_".join([f"x{budget}", *(f"{k}-{v}" for k, v in sorted(options.items()))])


def pretrain_options(options: dict) -> dict:
    """The ``pretrain.`` part of ``options``: what builds another DeCo."""
    return {k: v for k, v in options.items() if k.startswith("pretrain.")}


def encoder_variant(options: dict) -> str:
    """The folder of the DeCo that ``options`` pretrain ('' for the benchmark's own):
    named by the pretrain. options alone, so budgets and model options share it."""
    check_options(options)
    return "_".join(f"{k}-{v}" for k, v in sorted(pretrain_options(options).items()))


def budget_params(params_file: str | Path, benchmark: str, budget: int, options: dict, seed: int) -> Params:
    """params.yaml (its default scale) with the benchmark, the options and ``budget`` x
    the training schedule."""
    if budget < 1:
        raise ConfigError(f"a budget is a whole multiple of the default training, >= 1; got {budget}")
    check_options(options)
    params = load_params(params_file, scale="default", seed=seed, overrides={"benchmark": benchmark, **options})
    return curve.budget_params(params, budget)


def curve_row(params: Params, study: Study, run: str, budget: int, options: dict) -> dict:
    """One point of the curve from a variant's (or the pipeline's) training and test CSVs:
    :func:`l2g.curve.curve_row` with the point's options."""
    row = curve.curve_row(params, study, run, budget)
    options = ",".join(f"{k}={v}" for k, v in sorted(options.items()))
    return {"run": row.pop("run"), "name": row.pop("name"), "options": options, **row}


def check_trained(params: Params, method: str, history: pd.DataFrame, model_config: dict,
                  options: dict, where: Path) -> None:
    """Refuse a finished training that is not this point's: another number of epochs,
    another first learning rate, or a model option other than asked (``ConfigError``)."""
    curve.check_trained(params, method, history, model_config, where, keys=list(options))


def pretrained_encoder(params_file: str | Path, benchmark: str, options: dict, root: str | Path = ".") -> Path:
    """The pretrained DeCo that ``options``' pretrain. keys ask for: the benchmark's own
    when there are none; else pretrained here once (with the benchmark's data, pretraining
    budget and ``seed``, as the pretrain_deco stage does) and reused; its probe metrics go
    beside it, under reports/<benchmark>/variants/<those options>/."""
    own = Study(benchmark, Path(root))
    name = encoder_variant(options)
    if not name:
        return own.encoder
    study = Study(benchmark, Path(root), name)
    path = study.models / "deco_pretrained.pt"
    params = load_params(params_file, scale="default", overrides={"benchmark": benchmark, **pretrain_options(options)})
    if path.is_file():
        from l2g.models.deco_pretrain import load_encoder
        config = load_encoder(path).config
        wrong = [f"{field} {config.get(field)!r}, not {options[key]!r}" for key, field in ENCODER_OPTIONS.items()
                 if key in options and config.get(field) != options[key]]
        if wrong:
            raise ConfigError(f"{path} was pretrained otherwise ({'; '.join(wrong)}): move it aside to pretrain again")
        return path
    if not own.pretrain_shapes.is_file():
        raise FileNotFoundError(f"{own.pretrain_shapes}: no pretraining shapes (run `dvc repro prepare` with "
                                f"benchmark: {benchmark})")
    import torch

    from l2g.data.layout import GPNetData
    from l2g.pretraining import pretrain_and_probe, pretraining_clouds, write_pretrain_metrics

    torch.set_num_threads(params.pretrain.threads)
    shapes, probe = pretraining_clouds(GPNetData(own.data_root), own.pretrain_shapes, params.pretrain, params.seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    print(f"pretraining DeCo ({name}) -> {path}", flush=True)
    t0 = time.perf_counter()
    result = pretrain_and_probe(shapes, probe, params.pretrain, params.seed, path)
    metrics_out = write_pretrain_metrics(result, time.perf_counter() - t0, study.pretrain_metrics)
    print(f"pretrained in {metrics_out['seconds']:.0f} s", flush=True)
    return path


def run_point(params_file: str | Path, benchmark: str, run: str, budget: int, options: dict, seed: int,
              root: str | Path = ".", progress: bool = True) -> dict:
    """Train (or resume, or find trained) and evaluate one point; returns its row."""
    from l2g.evaluate import evaluate_run
    from l2g.train import load_model, run_configuration

    params = budget_params(params_file, benchmark, budget, options, seed)
    if run not in params.train.configurations:
        raise ConfigError(f"unknown run {run!r}; train.configurations has {', '.join(params.train.configurations)}")
    study = Study(params.benchmark, Path(root), variant_name(budget, options))
    configuration = params.train.configurations[run]
    method = configuration["method"]
    if pretrain_options(options) and not (configuration["encoder"] == "deco" and configuration["pretrained"]):
        raise ConfigError(f"--set {', '.join(pretrain_options(options))}: {run} has no pretrained DeCo, "
                          "so these options would change nothing")
    if not study.data_root.is_dir():
        raise FileNotFoundError(f"{study.data_root}: no prepared benchmark (run `dvc repro prepare` with "
                                f"benchmark: {benchmark})")
    model_path = study.model(run, seed)
    csv = study.training_csv(method, run, seed)
    evaluated = study.evaluation_csv(run, seed, "test")      # written last by the evaluation
    done = model_path.is_file() and csv.is_file() and evaluated.is_file()
    if not study.variant and not done:     # the pipeline's own files are DVC's to write
        raise FileNotFoundError(f"{model_path}, its training CSV or its test evaluation is missing: run "
                                f"`dvc repro` with benchmark: {benchmark} first")
    if model_path.is_file():
        model, extra = load_model(model_path)
        history = pd.read_csv(csv) if csv.is_file() else pd.DataFrame(extra["history"])
        check_trained(params, method, history, dict(getattr(model, "config", {})), options, model_path)
        del model
    else:
        model_path.parent.mkdir(parents=True, exist_ok=True)
        print(f"training {run} x{budget} {options or ''} -> {model_path}", flush=True)
        t0 = time.perf_counter()
        encoder = pretrained_encoder(params_file, benchmark, options, root)
        _, history = run_configuration(params, run, study.data_root, encoder, model_path, progress=progress)
        print(f"trained in {time.perf_counter() - t0:.0f} s", flush=True)
    if not csv.is_file():
        atomic.write_csv(history, csv, float_format="%.5g")
    # The evaluation writes its per-view CSV last: without it, it did not finish.
    if not evaluated.is_file():
        print(f"evaluating {run} x{budget} on the test split", flush=True)
        evaluate_run(params, run, "test", study, progress=progress)
    return curve_row(params, study, run, budget, options)


def update_table(path: Path, rows: list[dict]) -> pd.DataFrame:
    """Merge ``rows`` into the CSV at ``path`` (a repeated key replaces the old row)."""
    new = pd.DataFrame(rows)
    if path.is_file():
        old = pd.read_csv(path, dtype={"options": str}).fillna({"options": ""})
        merged = pd.concat([old, new]).drop_duplicates(KEY, keep="last")
    else:
        merged = new
    merged = merged.sort_values(KEY).reset_index(drop=True)
    atomic.write_csv(merged, path, float_format="%.5g")
    return merged


def _parse_set(items: list[str]) -> dict:
    options = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"--set wants key=value, got {item!r}")
        options[key] = yaml.safe_load(value)
    return options


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m l2g.learning_curve", description=__doc__.split("\n\n")[0])
    ap.add_argument("--benchmark", default=None, help="a key of params.yaml's benchmarks (default: its benchmark)")
    ap.add_argument("--runs", nargs="+", default=["l2g_deco", "gpnet_pointnet2"])
    ap.add_argument("--budgets", nargs="+", type=int, default=[1, 3])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a train., l2g., gpnet. or pretrain. key of params.yaml to change for these runs "
                         "(repeatable), e.g. l2g.init=kaiming; pretrain. keys pretrain another DeCo first; "
                         "numbers as 0.0001, not 1e-4")
    ap.add_argument("--params", default="params.yaml")
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    try:
        options = _parse_set(a.set)
        benchmark = a.benchmark or load_params(a.params).benchmark
        rows = []
        for run in a.runs:
            for budget in a.budgets:
                rows.append(run_point(a.params, benchmark, run, budget, options, a.seed, progress=not a.no_progress))
                table = update_table(Study(benchmark).reports / "learning_curve.csv", rows)   # kept as each ends
    except (ConfigError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    reports = Study(benchmark).reports
    fig = plot_curve(table, thesis_values(reports / "table_5_1.csv"))
    atomic.save_figure(fig, reports / "learning_curve.png", dpi=120)   # beside its CSV, outside the report's outputs
    cols = ["name", "options", "budget", "train_views", "train_minutes", "sim_top10", "sim_top100",
            "rule_top10", "cov_top100"]
    print(table[cols].to_string(index=False))
    return 0


if __name__ == "__main__":
    sys.exit(main())
