"""The pipeline's learning curve (issue 45, its tests: issue 48): params.yaml's curve group,
the dvc.yaml stages that train, evaluate and gather its points, and l2g.curve, which
gathers them.  Each point is its own: a second seed never replaces the first, a point
trained for another budget or other options is never reused, the losses reported are the
last epoch's, and an interrupted evaluation never counts as finished."""
import shutil
from pathlib import Path

import pandas as pd
import pytest
import yaml

from l2g import curve as C
from l2g.config import ConfigError, Train, load_params
from l2g.study import Study

ROOT = Path(__file__).resolve().parents[1]
PARAMS = ROOT / "params.yaml"


def _params(**overrides):
    return load_params(PARAMS, scale="default", overrides={"benchmark": "gpnet", **overrides})


# --------------------------------------------------------------------- the parameters
def test_a_budget_multiplies_the_schedule_and_names_its_variant():
    base = _params()
    p = C.budget_params(base, 3)
    assert (p.train.epochs, p.train.lr_halve_every) == (3 * base.train.epochs, 3 * base.train.lr_halve_every)
    assert p.train.views_per_epoch == base.train.views_per_epoch and p.l2g == base.l2g
    assert C.budget_params(base, 1) is base
    assert C.point_study(p, 3, "r") == Study("gpnet", Path("r"), "x3")
    assert C.point_study(base, 1).model("l2g_deco", 0) == Path("models/gpnet/l2g_deco_seed0.pt")
    assert C.point_study(p, 3).predictions("l2g_deco", 0, "test") == Path("data/gpnet/variants/x3/eval/l2g_deco_seed0_test.npz")
    for bad in (0, -2, 1.5, "2", True):
        with pytest.raises(ConfigError, match="budget"):
            C.budget_params(base, bad)


def _one_line_error(**overrides) -> str:
    with pytest.raises(ConfigError) as info:
        _params(**overrides)
    message = str(info.value)
    assert "\n" not in message
    return message


def test_budget_one_is_the_study_itself_and_is_refused_in_one_line():
    message = _one_line_error(**{"curve.budgets": [1, 3]})
    assert "curve.budgets lists 1" in message and "one configuration, one number" in message
    for bad in ([0], [2, 2], ["3"], [2.0], [True]):
        assert "curve.budgets" in _one_line_error(**{"curve.budgets": bad})


def test_the_curves_runs_and_seeds_must_be_the_studys():
    message = _one_line_error(**{"curve.l2g_runs": ["l2g_deco_scratch"]})     # a configuration, not a study run
    assert "curve.l2g_runs lists 'l2g_deco_scratch'" in message and "train.l2g_runs" in message
    assert "train.gpnet_runs" in _one_line_error(**{"curve.gpnet_runs": ["l2g_deco"]})
    assert "curve.seeds lists 3" in _one_line_error(**{"curve.seeds": [0, 3]})
    assert "curve.seeds" in _one_line_error(**{"curve.seeds": []})
    assert "no run" in _one_line_error(**{"curve.l2g_runs": [], "curve.gpnet_runs": []})
    # a study with more seeds may give its curve those seeds
    assert _params(seeds=[0, 1], **{"curve.seeds": [1, 0]}).curve.seeds == [1, 0]


def test_a_typo_in_the_curve_fails_naming_it_and_no_scale_may_change_the_curve(tmp_path):
    with pytest.raises(ConfigError, match=r"curve\.budget'.*did you mean 'budgets'"):
        _params(**{"curve.budget": [2]})
    raw = yaml.safe_load(PARAMS.read_text())
    raw["scales"]["smoke"]["curve"] = {"budgets": [2]}
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(raw))
    with pytest.raises(ConfigError, match=r"scales\.smoke\.curve.*DVC reads") as info:
        load_params(path, scale="default")
    assert "\n" not in str(info.value)


def _resolved_stages(tmp_path: Path, params_text: str) -> dict:
    """dvc.yaml's stages as DVC resolves them with this params.yaml: name -> stage."""
    from dvc.repo import Repo
    repo = tmp_path / "dvc"
    repo.mkdir()
    Repo.init(str(repo), no_scm=True)
    shutil.copy(ROOT / "dvc.yaml", repo / "dvc.yaml")
    (repo / "params.yaml").write_text(params_text)
    with Repo(str(repo)) as r:
        import networkx as nx
        graph = r.index.graph
        stages = {s.name: s for s in graph.nodes}
        return {name: {"cmd": s.cmd, "deps": {str(d.def_path) for d in s.deps},
                       "outs": {str(o.def_path) for o in s.outs},
                       "upstream": {u.name for u in nx.descendants(graph, s)}}
                for name, s in stages.items()}


def test_the_default_and_smoke_scales_train_no_curve_point(tmp_path, smoke_params):
    """DVC accepts an empty matrix: the default curve.budgets [] makes no curve stage (the
    default `dvc repro` trains nothing more), its curve the study's runs alone; so does the
    smoke repro's."""
    default = load_params(PARAMS)
    assert default.scale == "default" and default.curve.budgets == []
    assert C.points(default) == [(run, 1, 0) for run in [*default.curve.l2g_runs, *default.curve.gpnet_runs]]
    stages = _resolved_stages(tmp_path, PARAMS.read_text())
    assert not [s for s in stages if "_curve_" in s] and "learning_curve" in stages

    smoke_file = tmp_path / "smoke.yaml"
    smoke_file.write_text(smoke_params(PARAMS.read_text()))
    smoke = load_params(smoke_file)
    assert smoke.scale == "smoke" and smoke.curve.budgets == [] and smoke.curve.seeds == [0]
    assert (smoke.curve.l2g_runs, smoke.curve.gpnet_runs) == (["l2g_deco"], ["gpnet_pointnet2"])
    assert smoke.train.epochs == load_params(PARAMS, scale="smoke").train.epochs      # the smoke scale's own


# --------------------------------------------------------------------- the stages
def test_each_curve_stage_tracks_what_its_point_is_trained_and_evaluated_with():
    """A curve stage lists the deps and params of the study's stage it repeats (the run's
    method group, every train key, DeCo's pretrain keys, the scales'), and its budget, seed
    and run are in its command, so DVC retrains a point whose budget or options changed."""
    stages = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]
    train_keys = {f"train.{f}" for f in Train.__dataclass_fields__} - {"train.l2g_runs", "train.gpnet_runs",
                                                                      "train.configurations"}
    for method in ("l2g", "gpnet"):
        study, point = stages[f"train_{method}"], stages[f"train_curve_{method}"]
        assert point["params"] == study["params"] and point["deps"] == study["deps"]
        listed = set(point["params"])
        assert {method, "scale", "benchmark", "train.configurations.${item.run}",
                "pretrain.deco_dynamic_graph", "pretrain.deco_local_conv"} | train_keys <= listed
        assert {f"scales.{s}.train" for s in ("smoke", "long", "paper")} <= listed
        assert point["matrix"] == {"run": f"${{curve.{method}_runs}}", "budget": "${curve.budgets}",
                                   "seed": "${curve.seeds}"}
        evaluate, point_eval = stages[f"evaluate_{method}"], stages[f"evaluate_curve_{method}"]
        assert point_eval["params"] == evaluate["params"] and point_eval["matrix"] == point["matrix"]
        model = "models/${benchmark}/variants/x${item.budget}/${item.run}_seed${item.seed}.pt"
        assert point_eval["deps"] == [model if d.startswith("models/") else d for d in evaluate["deps"]]
        assert model in point["outs"]
        shift, point_shift = stages["domain_shift"], stages[f"domain_shift_curve_{method}"]
        assert point_shift["params"] == shift["params"] and point_shift["matrix"] == point["matrix"]
        assert point_shift["deps"] == [model if d.startswith("models/") else d for d in shift["deps"]]
        for stage in (point, point_eval, point_shift):
            for flag in ("-p run ${item.run}", "-p seed ${item.seed}", "-p budget ${item.budget}"):
                assert flag in stage["cmd"], (flag, stage["cmd"])
    gather = stages["learning_curve"]
    assert {"curve", "seeds", "train.epochs", "train.lr", "train.views_per_epoch", "l2g.epochs_factor",
            "train.configurations"} <= set(gather["params"])


def test_each_point_is_a_stage_of_its_own_and_the_gather_follows_all_of_them(tmp_path):
    raw = yaml.safe_load(PARAMS.read_text())
    raw.update(benchmark="gpnet", seeds=[0, 1])
    raw["curve"].update(budgets=[2, 5], seeds=[0, 1])
    stages = _resolved_stages(tmp_path, yaml.safe_dump(raw))
    study = Study("gpnet")
    points = [(run, m, k) for run in ("l2g_deco", "gpnet_pointnet2") for m in (2, 5) for k in (0, 1)]
    for run, m, k in points:
        method = "l2g" if run.startswith("l2g") else "gpnet"
        x = Study("gpnet", variant=f"x{m}")
        train = stages[f"train_curve_{method}@{run}-{m}-{k}"]
        assert {str(x.model(run, k)), str(x.training_csv(method, run, k))} <= train["outs"]
        assert f"-p budget {m}" in train["cmd"] and f"-p seed {k}" in train["cmd"]
        evaluate = stages[f"evaluate_curve_{method}@{run}-{m}-{k}"]
        assert str(x.model(run, k)) in evaluate["deps"] and str(x.predictions(run, k, "test")) in evaluate["outs"]
        assert str(x.evaluation_csv(run, k, "test")) in evaluate["outs"]
        shift = stages[f"domain_shift_curve_{method}@{run}-{m}-{k}"]
        assert str(x.model(run, k)) in shift["deps"] and str(x.evaluation_csv(run, k, "shift")) in shift["outs"]
        assert f"-p budget {m}" in shift["cmd"] and str(x.predictions(run, k, "shift")) in shift["outs"]
        assert f"evaluate_curve_{method}@{run}-{m}-{k}" in stages["learning_curve"]["upstream"]
    assert {f"evaluate_{m}@{r}-{k}" for m, r in (("l2g", "l2g_deco"), ("gpnet", "gpnet_pointnet2"))
            for k in (0, 1)} <= stages["learning_curve"]["upstream"]
    assert {str(study.reports / "learning_curve.csv"), str(study.reports / "learning_curve.png")} <= \
        stages["learning_curve"]["outs"]


# --------------------------------------------------------------------- the gather
def _write_point(study: Study, method: str, run: str, seed: int, epochs: int, success: float, lr: float,
                 losses: list[float] | None = None, evaluated: bool = True) -> None:
    """A point's committed files: its training history and (written last by a finished
    evaluation) its per-view test CSV."""
    losses = losses or [1.0] * epochs
    history = pd.DataFrame({"epoch": range(1, epochs + 1), "lr": lr, "seconds": 6.0,
                            "train_total": losses, "train_bce": [v / 2 for v in losses]})
    per_view = pd.DataFrame([{"shape": s, "view": v, "metric": m, "top10": success, "top30": success,
                              "top50": success, "top100": success / 2}
                             for s in ("a", "b") for v in (0, 1)
                             for m in ("rule_based_success", "simulation_success", "coverage")])
    files = [(study.training_csv(method, run, seed), history)]
    if evaluated:
        files.append((study.evaluation_csv(run, seed, "test"), per_view))
    for path, frame in files:
        path.parent.mkdir(parents=True, exist_ok=True)
        frame.to_csv(path, index=False)


def _curve_params(**curve):
    return _params(seeds=[0, 1], **{"curve.seeds": [0, 1], "curve.budgets": [2], "curve.gpnet_runs": [],
                                    **{f"curve.{k}": v for k, v in curve.items()}})


def _epochs(params, budget):
    return params.train.epochs * budget * params.l2g.epochs_factor


def _rates(params, budget, method="l2g"):
    """The learning rate of each epoch of a budget's run, as its history records it."""
    from l2g.train import epoch_rates
    return epoch_rates(C.budget_params(params, budget), method)


def _write_curve(root: Path, params, success: dict, **kw) -> None:
    for (budget, seed), value in success.items():
        _write_point(C.point_study(params, budget, root), "l2g", "l2g_deco", seed, _epochs(params, budget), value,
                     _rates(params, budget), **kw)


def test_a_second_seed_never_replaces_the_first(tmp_path):
    params = _curve_params()
    success = {(1, 0): 0.40, (1, 1): 0.30, (2, 0): 0.60, (2, 1): 0.50}
    _write_curve(tmp_path, params, success)
    table = C.gather(params, tmp_path)
    assert len(table) == 4
    got = {(r.budget, r.seed): r.sim_top10 for r in table.itertuples()}
    assert got == {key: 100 * value for key, value in success.items()}
    assert (table["sim_top100"] == table["sim_top10"] / 2).all()
    written = C.write_curve(params, tmp_path)
    assert C.csv_path(params, tmp_path) == tmp_path / "reports" / "gpnet" / "learning_curve.csv"
    on_disk = pd.read_csv(C.csv_path(params, tmp_path))
    assert len(on_disk) == 4 and {(r.budget, r.seed): r.sim_top10 for r in on_disk.itertuples()} == got
    assert list(written[C.KEY].itertuples(index=False, name=None)) == sorted(("l2g_deco", b, s) for b, s in got)
    assert C.figure_path(params, tmp_path).stat().st_size > 10_000


def test_a_point_trained_for_another_budget_is_never_gathered(tmp_path):
    params = _curve_params(seeds=[0])
    _write_curve(tmp_path, params, {(1, 0): 0.4})
    x2 = C.point_study(params, 2, tmp_path)
    # budget 1's training in budget 2's place: half the epochs
    _write_point(x2, "l2g", "l2g_deco", 0, _epochs(params, 1), 0.6, _rates(params, 1))
    with pytest.raises(ConfigError, match=f"{_epochs(params, 1)} epochs, not {_epochs(params, 2)}"):
        C.gather(params, tmp_path)
    # the budget's epochs, another first learning rate
    _write_point(x2, "l2g", "l2g_deco", 0, _epochs(params, 2), 0.6, _rates(params, 2) / 10)
    with pytest.raises(ConfigError, match="learning rate .* at epoch 1,"):
        C.gather(params, tmp_path)
    # the budget's epochs and first rate, budget 1's halvings (every 9 epochs, not 18)
    halved_early = _rates(params, 1)[0] * 0.5 ** (pd.RangeIndex(_epochs(params, 2)) // 9)
    _write_point(x2, "l2g", "l2g_deco", 0, _epochs(params, 2), 0.6, halved_early.to_numpy())
    with pytest.raises(ConfigError, match="learning rate .* at epoch 10,"):
        C.gather(params, tmp_path)
    # another schedule altogether
    cosine = C.budget_params(_params(seeds=[0, 1], **{"train.schedule": "cosine"}), 2)
    _write_point(x2, "l2g", "l2g_deco", 0, _epochs(params, 2), 0.6, _rates(cosine, 1))
    with pytest.raises(ConfigError, match="train.schedule step"):
        C.gather(params, tmp_path)
    _write_point(x2, "l2g", "l2g_deco", 0, _epochs(params, 2), 0.6, _rates(params, 2))
    assert len(C.gather(params, tmp_path)) == 2


def test_a_model_trained_with_other_options_is_refused():
    params = C.budget_params(_params(), 2)
    history = pd.DataFrame({"epoch": range(1, _epochs(params, 1) + 1), "lr": _rates(params, 1)})
    config = {"init": params.l2g.init, "n_samples": params.l2g.n_samples,
              "encoder_kwargs": {"local_conv": params.pretrain.deco_local_conv,
                                 "dynamic_graph": params.pretrain.deco_dynamic_graph}}
    C.check_trained(params, "l2g", history, config, "m.pt")      # as asked: passes
    with pytest.raises(ConfigError, match="init 'torch', not 'kaiming'"):
        C.check_trained(params, "l2g", history, {**config, "init": "torch"}, "m.pt")
    with pytest.raises(ConfigError, match="n_samples 32, not 500"):
        C.check_trained(params, "l2g", history, {**config, "n_samples": 32}, "m.pt")
    with pytest.raises(ConfigError, match="DeCo's local_conv 'gpdnet', not 'mean_edgeconv'"):
        C.check_trained(params, "l2g", history, {**config, "encoder_kwargs": {"local_conv": "gpdnet"}}, "m.pt")
    with pytest.raises(ConfigError, match="epochs, not"):
        C.check_trained(C.budget_params(_params(), 3), "l2g", history, config, "m.pt")
    with pytest.raises(ConfigError, match="learning rate"):
        C.check_trained(params, "l2g", history.assign(lr=params.train.lr * 3), config, "m.pt")
    gpnet = pd.DataFrame({"epoch": range(1, params.train.epochs + 1), "lr": _rates(params, 1, "gpnet")})
    with pytest.raises(ConfigError, match="grid_size 8, not 10"):
        C.check_trained(params, "gpnet", gpnet, {"grid_size": 8}, "m.pt")


@pytest.mark.parametrize("run", ["gpnet_pointnet2", "l2g_deco_scratch"])
def test_a_model_built_as_params_asks_passes_the_check(run):
    """The notebooks check every model they train: one built from the params must pass,
    one built from other params must not."""
    from l2g.train import build_model

    params = C.budget_params(load_params(PARAMS, scale="smoke"), 2)
    method = params.train.configurations[run]["method"]
    history = pd.DataFrame({"epoch": range(1, C._epochs(params, method) + 1), "lr": _rates(params, 1, method)})
    config = dict(build_model(params.train.configurations[run], params).config)
    C.check_trained(params, method, history, config, "m.pt")
    key = {"gpnet": "gpnet.gate", "l2g": "l2g.w_cls"}[method]
    other = load_params(PARAMS, scale="smoke", overrides={key: 0.5})
    with pytest.raises(ConfigError, match=key.partition(".")[2]):
        C.check_trained(C.budget_params(other, 2), method, history, config, "m.pt")


def test_the_reported_losses_are_the_last_epochs(tmp_path):
    params = _curve_params(seeds=[0], budgets=[])
    n = _epochs(params, 1)
    losses = [3.0 - i / n for i in range(n)]
    losses[n // 2] = 0.1        # the lowest loss mid-run: not the one reported
    _write_point(C.point_study(params, 1, tmp_path), "l2g", "l2g_deco", 0, n, 0.5, _rates(params, 1), losses=losses)
    row = C.gather(params, tmp_path).iloc[0]
    assert row["final_train_total"] == pytest.approx(losses[-1])
    assert row["final_train_bce"] == pytest.approx(losses[-1] / 2)
    assert (row["epochs"], row["train_views"]) == (n, n * params.train.views_per_epoch)


def test_an_interrupted_evaluation_never_counts_as_finished(tmp_path):
    """The evaluation writes its per-view CSV last (tests/test_evaluate.py): a point with its
    training and no per-view CSV stopped mid-way, and is refused, never gathered."""
    params = _curve_params(seeds=[0])
    _write_curve(tmp_path, params, {(1, 0): 0.4})
    x2 = C.point_study(params, 2, tmp_path)
    _write_point(x2, "l2g", "l2g_deco", 0, _epochs(params, 2), 0.6, _rates(params, 2), evaluated=False)
    per_view = x2.evaluation_csv("l2g_deco", 0, "test")
    with pytest.raises(FileNotFoundError, match="x2 seed 0 is not finished") as info:
        C.write_curve(params, tmp_path)
    assert str(per_view) in str(info.value) and "\n" not in str(info.value)
    assert not C.csv_path(params, tmp_path).exists()            # nothing half-gathered is written
    # the study's own run, interrupted the same way, is refused too
    C.point_study(params, 1, tmp_path).evaluation_csv("l2g_deco", 0, "test").unlink()
    _write_point(x2, "l2g", "l2g_deco", 0, _epochs(params, 2), 0.6, _rates(params, 2))
    with pytest.raises(FileNotFoundError, match="x1 seed 0 is not finished"):
        C.gather(params, tmp_path)


def test_the_learning_curve_cli_still_reads_its_own_rows():
    """l2g.learning_curve is a thin CLI over l2g.curve: the same figure and cells."""
    from l2g import learning_curve as LC
    assert LC.plot_curve is C.plot_curve and LC.CELLS is C.CELLS and LC.thesis_values is C.thesis_values


# --------------------------------------------------------------------- the reported budget
_ALL_RUNS = {"curve.l2g_runs": ["l2g_deco", "l2g_deco_variant"], "curve.gpnet_runs": ["gpnet_pointnet2", "gpnet_deco"],
             "curve.budgets": [8]}


def test_the_reported_runs_are_the_studys_or_one_budgets_with_every_run_and_seed():
    assert Study.reported(_params()) == Study("gpnet")           # "": the study's own runs
    for bad in ("x8", "variants/x8", "variants/x4/", "../x8/"):
        assert "curve.reported" in _one_line_error(**_ALL_RUNS, **{"curve.reported": bad})
    message = _one_line_error(**{**_ALL_RUNS, "curve.gpnet_runs": ["gpnet_pointnet2"], "curve.reported": "variants/x8/"})
    assert "gpnet_deco" in message                                # a study run the tables would lack
    assert "curve.seeds" in _one_line_error(**_ALL_RUNS, seeds=[0, 1], **{"curve.reported": "variants/x8/"})
    study = Study.reported(_params(**_ALL_RUNS, **{"curve.reported": "variants/x8/"}))
    x8 = Study("gpnet", variant="x8")
    # the runs' files are the points'; what the report writes and the timing it reads are the benchmark's
    assert study.model("l2g_deco", 0) == x8.model("l2g_deco", 0)
    assert study.evaluation_csv("l2g_deco", 0, "shift") == x8.evaluation_csv("l2g_deco", 0, "shift")
    assert study.training_csv("l2g", "l2g_deco", 0) == x8.training_csv("l2g", "l2g_deco", 0)
    own = Study("gpnet")
    assert (study.reports, study.figures, study.timing, study.data_reports) == \
        (own.reports, own.figures, own.timing, own.data_reports)
    assert study.release("l2g_deco") == own.release("l2g_deco")


def test_the_report_and_the_release_follow_the_reported_budget(tmp_path):
    raw = yaml.safe_load(PARAMS.read_text())
    raw.update(benchmark="gpnet")
    raw["curve"].update(l2g_runs=_ALL_RUNS["curve.l2g_runs"], gpnet_runs=_ALL_RUNS["curve.gpnet_runs"], budgets=[8])
    (tmp_path / "own").mkdir(), (tmp_path / "x8").mkdir()
    own = _resolved_stages(tmp_path / "own", yaml.safe_dump(raw))
    raw["curve"]["reported"] = "variants/x8/"
    x8 = _resolved_stages(tmp_path / "x8", yaml.safe_dump(raw))
    study, point = Study("gpnet"), Study("gpnet", variant="x8")
    for run in ("l2g_deco", "gpnet_pointnet2"):
        assert str(study.model(run, 0)) in own[f"release@{run}"]["deps"]
        assert str(point.model(run, 0)) in x8[f"release@{run}"]["deps"]
        assert str(point.model(run, 0)) in x8[f"release@{run}"]["cmd"]
        method = "l2g" if run.startswith("l2g") else "gpnet"
        assert f"train_curve_{method}@{run}-8-0" in x8[f"release@{run}"]["upstream"]
    assert {str(point.eval_dir), str(point.train_dir), str(study.timing)} <= x8["report"]["deps"]
    assert str(study.eval_dir) not in x8["report"]["deps"]
    assert {str(study.eval_dir), str(study.train_dir)} <= own["report"]["deps"]
    assert x8["report"]["outs"] == own["report"]["outs"]           # written where the study's report is


def test_a_points_line_is_the_mean_of_its_seeds_as_table_5_1_takes_it(tmp_path):
    """Budget 1 with two seeds, seed 1 leaving a view without a grasp: the curve's line
    passes through l2g.metrics.summarize of both seeds' per-view rows, Table 5.1's cell and
    the claims' run mean (mutation: the seeds' views pooled per object give 33.3, not 32.5)."""
    import matplotlib.pyplot as plt

    import numpy as np
    from l2g import claims
    from l2g.metrics import summarize

    params = _curve_params(budgets=[])
    _write_curve(tmp_path, params, {(1, 0): 0.40, (1, 1): 0.30})
    study = C.point_study(params, 1, tmp_path)
    path = study.evaluation_csv("l2g_deco", 1, "test")
    holed = pd.read_csv(path)
    holed.loc[holed["view"] == 1, ["top10", "top30", "top50", "top100"]] = 0.1
    holed.loc[(holed["shape"] == "a") & (holed["view"] == 1), ["top10", "top30", "top50", "top100"]] = np.nan
    holed.to_csv(path, index=False)
    both = pd.concat([pd.read_csv(study.evaluation_csv("l2g_deco", k, "test")).assign(seed=k) for k in (0, 1)])
    cell = 100 * summarize(both).loc["simulation_success", "top10"]
    assert cell == pytest.approx(100 * claims.run_mean(claims.per_object(both, "simulation_success", "top10")))
    pooled = 100 * both[both["metric"] == "simulation_success"].groupby("shape")["top10"].mean().mean()
    assert abs(cell - pooled) > 0.5                                     # the fixture tells the two apart
    table = C.gather(params, tmp_path)
    assert sorted(table["sim_top10"]) == pytest.approx(sorted([40.0, 100 * np.mean([0.3, 0.2])]))
    fig = C.plot_curve(table)
    try:
        line = fig.axes[0].get_lines()[0]
        assert list(line.get_ydata()) == pytest.approx([cell], abs=0.01)
    finally:
        plt.close(fig)
