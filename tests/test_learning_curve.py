"""The learning curve's points: a budget multiplies the schedule, options reach the
params, each variant keeps its own files, and the table keeps earlier points."""
import dataclasses
from pathlib import Path

import pandas as pd
import pytest

from l2g import learning_curve as LC
from l2g.config import ConfigError, load_params
from l2g.study import Study

ROOT = Path(__file__).resolve().parents[1]
PARAMS = ROOT / "params.yaml"


def test_a_budget_multiplies_the_epochs_and_the_halving_interval_and_options_reach_the_params():
    base = load_params(PARAMS, scale="default")
    p = LC.budget_params(PARAMS, "gpnet", 3, {"l2g.init": "kaiming"}, seed=2)
    assert p.benchmark == "gpnet" and p.seed == 2 and p.l2g.init == "kaiming"
    assert p.train.epochs == 3 * base.train.epochs
    assert p.train.lr_halve_every == 3 * base.train.lr_halve_every
    assert p.train.views_per_epoch == base.train.views_per_epoch
    assert LC.budget_params(PARAMS, "gpnet", 1, {}, seed=0).train.epochs == base.train.epochs
    with pytest.raises(ConfigError, match="budget"):
        LC.budget_params(PARAMS, "gpnet", 0, {}, seed=0)
    with pytest.raises(ConfigError, match="l2gg.init"):
        LC.budget_params(PARAMS, "gpnet", 1, {"l2gg.init": "kaiming"}, seed=0)
    with pytest.raises(ConfigError, match="init"):
        LC.budget_params(PARAMS, "gpnet", 1, {"l2g.init": "xavier"}, seed=0)


def test_the_long_scale_trains_exactly_the_curves_10x_point():
    """params.yaml's `long` scale is the learning curve's budget 10 as a pipeline scale:
    every parameter but the scale's name is the same, so it retrains the measured point."""
    long = load_params(PARAMS, scale="long", overrides={"benchmark": "gpnet"})
    point = LC.budget_params(PARAMS, "gpnet", 10, {}, seed=0)
    assert long.scale == "long" and long.train.epochs == 10 * load_params(PARAMS).train.epochs
    assert dataclasses.replace(long, scale="default") == point


@pytest.mark.parametrize("key, value, why", [
    ("scale", "smoke", "only"), ("prepare.n_train", 10, "only"), ("evaluate.views", 3, "only"),
    ("train.epochs", 24, "schedule"), ("train.l2g_runs", "x", "schedule"),
    ("l2g.init", "../../x", "letters"), ("l2g.init", "a b", "letters")])
def test_an_option_the_curve_cannot_honour_is_refused_naming_it(key, value, why):
    with pytest.raises(ConfigError, match=why) as info:
        LC.variant_name(1, {key: value})
    assert key in str(info.value)


def test_each_variant_has_its_own_models_and_reports_and_shares_the_data_and_encoder():
    assert LC.variant_name(1, {}) == ""
    assert LC.variant_name(3, {}) == "x3"
    assert LC.variant_name(1, {"l2g.init": "kaiming", "l2g.classifier_fusion": "before_pool"}) == \
        "x1_l2g.classifier_fusion-before_pool_l2g.init-kaiming"
    own, x3 = Study("gpnet"), Study("gpnet", variant="x3")
    assert x3.model("l2g_deco", 0) == Path("models/gpnet/variants/x3/l2g_deco_seed0.pt")
    assert x3.evaluation_csv("l2g_deco", 0, "test") == Path("reports/gpnet/variants/x3/eval/l2g_deco_seed0_test.csv")
    assert x3.predictions("l2g_deco", 0, "test") == Path("data/gpnet/variants/x3/eval/l2g_deco_seed0_test.npz")
    assert (x3.data_root, x3.encoder) == (own.data_root, own.encoder)
    assert own.model("l2g_deco", 0) == Path("models/gpnet/l2g_deco_seed0.pt")


def _write_run(study: Study, method: str, run: str, epochs: int, success: float, history: bool = True):
    history_frame = pd.DataFrame({"epoch": range(1, epochs + 1), "seconds": [30.0] * epochs,
                            "train_total": [1.0] * epochs, "train_bce": [0.5] * epochs})
    per_view = pd.DataFrame([{"shape": s, "view": v, "metric": m, "top10": success, "top30": success,
                              "top50": success, "top100": success / 2}
                             for s in ("a", "b") for v in (0, 1)
                             for m in ("rule_based_success", "simulation_success", "coverage")])
    files = [(study.evaluation_csv(run, 0, "test"), per_view)]
    if history:
        files.append((study.training_csv(method, run, 0), history_frame))
    for path, frame in files:
        path.parent.mkdir(parents=True, exist_ok=True)
        frame.to_csv(path, index=False)


def test_points_are_read_from_each_variant_and_a_repeated_point_replaces_the_old_row(tmp_path):
    params = LC.budget_params(PARAMS, "gpnet", 3, {}, seed=0)
    x3 = Study("gpnet", tmp_path, "x3")
    _write_run(x3, "l2g", "l2g_deco", epochs=108, success=0.6)
    row = LC.curve_row(params, x3, "l2g_deco", 3, {})
    assert (row["epochs"], row["train_views"], row["train_minutes"]) == (108, 108 * params.train.views_per_epoch, 54.0)
    assert (row["sim_top10"], row["sim_top100"], row["final_train_bce"]) == (60.0, 30.0, 0.5)

    table = tmp_path / "curve.csv"
    LC.update_table(table, [row, {**row, "budget": 1, "sim_top10": 40.0}])
    merged = LC.update_table(table, [{**row, "sim_top10": 65.0}])
    assert len(merged) == 2
    assert merged.set_index("budget").loc[3, "sim_top10"] == 65.0
    assert merged.set_index("budget").loc[1, "sim_top10"] == 40.0
    assert (merged["options"] == "").all()      # an empty option set stays '' through the CSV


def test_a_missing_pipeline_run_or_a_bad_option_is_one_line_of_error(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "data" / "gpnet" / "benchmark").mkdir(parents=True)
    assert LC.main(["--params", str(PARAMS), "--benchmark", "gpnet", "--runs", "l2g_deco", "--budgets", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "l2g_deco_seed0.pt" in err[0] and "dvc repro" in err[0]
    assert LC.main(["--params", str(PARAMS), "--benchmark", "gpnet", "--set", "l2g.init"]) == 2
    assert "key=value" in capsys.readouterr().err


def _fake_training(monkeypatch, calls: list):
    """run_configuration / load_model / evaluate_run stand-ins: the history and files a
    real training and evaluation leave, counted."""
    import l2g.evaluate
    import l2g.train

    def history(params, method="l2g"):
        n = params.train.epochs * (params.l2g.epochs_factor if method == "l2g" else 1)
        return pd.DataFrame({"epoch": range(1, n + 1), "lr": l2g.train.epoch_rates(params, method), "seconds": 6.0,
                             "train_total": 1.0})

    class Model:
        config = {"init": "kaiming", "classifier_fusion": "before_pool"}

    def run_configuration(params, run, data_root, encoder, checkpoint, progress=True):
        calls.append(("train", Path(checkpoint).parent.name))
        Path(checkpoint).write_bytes(b"model")
        trained[str(checkpoint)] = history(params)
        return None, trained[str(checkpoint)]

    def load_model(path):
        return Model(), {"history": trained[str(path)].to_dict("records")}

    def evaluate_run(params, run, split, study, progress=True):
        calls.append(("evaluate", study.variant))
        _write_run(study, "l2g", run, epochs=1, success=0.5, history=False)     # the per-view CSV
        study.predictions(run, params.seed, split).parent.mkdir(parents=True, exist_ok=True)
        study.predictions(run, params.seed, split).write_bytes(b"npz")

    trained = {}
    monkeypatch.setattr(l2g.train, "run_configuration", run_configuration)
    monkeypatch.setattr(l2g.train, "load_model", load_model)
    monkeypatch.setattr(l2g.evaluate, "evaluate_run", evaluate_run)
    return trained, history


def test_a_point_is_trained_and_evaluated_once_then_read_and_a_changed_schedule_is_refused(tmp_path, monkeypatch):
    calls = []
    trained, history = _fake_training(monkeypatch, calls)
    (tmp_path / "data" / "gpnet" / "benchmark").mkdir(parents=True)
    options = {"l2g.init": "kaiming"}
    row = LC.run_point(PARAMS, "gpnet", "l2g_deco", 2, options, 0, root=tmp_path, progress=False)
    assert calls == [("train", "x2_l2g.init-kaiming"), ("evaluate", "x2_l2g.init-kaiming")]
    base = load_params(PARAMS, scale="default")
    assert row["epochs"] == 2 * base.train.epochs * base.l2g.epochs_factor and row["options"] == "l2g.init=kaiming"
    assert row["sim_top10"] == 50.0

    # Stopped after training, before its CSV: the history comes from the checkpoint.
    x2 = Study("gpnet", tmp_path, "x2_l2g.init-kaiming")
    x2.training_csv("l2g", "l2g_deco", 0).unlink()
    again = LC.run_point(PARAMS, "gpnet", "l2g_deco", 2, options, 0, root=tmp_path, progress=False)
    assert len(calls) == 2 and again == row

    # The same folder, trained with another model option or schedule, is refused.
    with pytest.raises(ConfigError, match="init 'kaiming', not 'torch'"):
        LC.check_trained(LC.budget_params(PARAMS, "gpnet", 2, {"l2g.init": "torch"}, 0), "l2g",
                         history(LC.budget_params(PARAMS, "gpnet", 2, {}, 0)), {"init": "kaiming"},
                         {"l2g.init": "torch"}, Path("m.pt"))
    params3 = LC.budget_params(PARAMS, "gpnet", 3, options, 0)
    with pytest.raises(ConfigError, match="epochs, not"):
        LC.check_trained(params3, "l2g", history(LC.budget_params(PARAMS, "gpnet", 2, options, 0)), {},
                         options, Path("m.pt"))

    # The pipeline's own run is never trained or evaluated here.
    with pytest.raises(FileNotFoundError, match="dvc repro"):
        LC.run_point(PARAMS, "gpnet", "l2g_deco", 1, {}, 0, root=tmp_path, progress=False)
    assert len(calls) == 2


def _fake_pretraining(monkeypatch, calls: list):
    """pretraining_clouds / pretrain_and_probe / load_encoder stand-ins: an encoder file
    that records the options it was built with."""
    import json

    import l2g.data.layout
    import l2g.models.deco_pretrain
    import l2g.pretraining

    def pretrain_and_probe(shapes, probe, p, seed, out_path):
        calls.append(("pretrain", Path(out_path).parent.name))
        Path(out_path).write_text(json.dumps({"local_conv": p.deco_local_conv, "dynamic_graph": p.deco_dynamic_graph}))
        return {"history": {"denoise": [0.1], "contrastive": [2.0]}, "probe_pretrained": 0.8,
                "probe_random": 0.7, "probe_note": "", "probe_majority": 0.5}

    class Encoder:
        def __init__(self, path):
            self.config = json.loads(Path(path).read_text())

    monkeypatch.setattr(l2g.data.layout, "GPNetData", lambda root: None)
    monkeypatch.setattr(l2g.pretraining, "pretraining_clouds", lambda data, npz, p, seed: ([], {}))
    monkeypatch.setattr(l2g.pretraining, "pretrain_and_probe", pretrain_and_probe)
    monkeypatch.setattr(l2g.models.deco_pretrain, "load_encoder", Encoder)


def test_pretrain_options_pretrain_one_deco_shared_by_budgets_and_refused_where_they_change_nothing(
        tmp_path, monkeypatch):
    calls, encoders = [], []
    _fake_training(monkeypatch, calls)
    _fake_pretraining(monkeypatch, calls)
    import l2g.train
    run_configuration = l2g.train.run_configuration
    monkeypatch.setattr(l2g.train, "run_configuration", lambda params, run, data_root, encoder, checkpoint, progress:
                        (encoders.append(Path(encoder)), run_configuration(params, run, data_root, encoder,
                                                                           checkpoint, progress))[1])
    (tmp_path / "data" / "gpnet" / "benchmark").mkdir(parents=True)
    (tmp_path / "data" / "gpnet" / "pretrain_shapes.npz").write_bytes(b"shapes")
    options = {"pretrain.deco_local_conv": "gpdnet", "pretrain.deco_dynamic_graph": True}
    name = "pretrain.deco_dynamic_graph-True_pretrain.deco_local_conv-gpdnet"
    assert LC.encoder_variant(options) == name and LC.encoder_variant({"l2g.init": "kaiming"}) == ""
    for budget in (1, 2):
        LC.run_point(PARAMS, "gpnet", "l2g_deco", budget, options, 0, root=tmp_path, progress=False)
    assert [c for c in calls if c[0] == "pretrain"] == [("pretrain", name)]       # once, for both budgets
    assert [c[1] for c in calls if c[0] == "train"] == [f"x1_{name}", f"x2_{name}"]
    encoder = tmp_path / "models" / "gpnet" / "variants" / name / "deco_pretrained.pt"
    assert encoders == [encoder, encoder]
    assert (tmp_path / "reports" / "gpnet" / "variants" / name / "pretrain_metrics.json").is_file()
    # without pretrain. options the benchmark's own DeCo is used
    assert LC.pretrained_encoder(PARAMS, "gpnet", {"l2g.init": "kaiming"}, tmp_path) == Study("gpnet", tmp_path).encoder

    # an encoder in that folder built otherwise is refused, and so is a model whose DeCo is another
    encoder.write_text('{"local_conv": "mean_edgeconv", "dynamic_graph": true}')
    with pytest.raises(ConfigError, match="local_conv 'mean_edgeconv', not 'gpdnet'"):
        LC.pretrained_encoder(PARAMS, "gpnet", options, tmp_path)
    params = LC.budget_params(PARAMS, "gpnet", 1, options, 0)
    history = pd.DataFrame({"epoch": range(1, 37), "lr": params.train.lr})
    with pytest.raises(ConfigError, match="DeCo's local_conv 'mean_edgeconv', not 'gpdnet'"):
        LC.check_trained(params, "l2g", history, {"encoder_kwargs": {"local_conv": "mean_edgeconv"}}, options,
                         Path("m.pt"))
    # a run without a pretrained DeCo would not change: refused before anything runs
    n = len(calls)
    with pytest.raises(ConfigError, match="gpnet_pointnet2 has no pretrained DeCo"):
        LC.run_point(PARAMS, "gpnet", "gpnet_pointnet2", 1, options, 0, root=tmp_path, progress=False)
    assert len(calls) == n


def test_the_figure_names_each_run_and_option_set_and_the_thesis_level_of_each_run():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    table = pd.DataFrame([
        {"run": "gpnet_pointnet2", "name": "GPNet-PointNet++", "options": "", "train_views": v, "sim_top10": s,
         "sim_top100": s - 5} for v, s in ((1200, 44.0), (3600, 68.7))] + [
        {"run": "l2g_deco", "name": "L2G-DeCo", "options": o, "train_views": 3600, "sim_top10": 50.0,
         "sim_top100": 40.0} for o in ("l2g.init=torch", "l2g.classifier_fusion=before_pool,l2g.init=kaiming")])
    fig = LC.plot_curve(table, {"l2g_deco": {10: 91.0, 100: 79.4}})
    try:
        labels = [t.get_text() for t in fig.legends[0].get_texts()]
        assert labels == ["GPNet-PointNet++", "L2G-DeCo (classifier_fusion before_pool, init kaiming)",
                          "L2G-DeCo (init torch)", "the thesis: L2G-DeCo (91.0 / 79.4 %)"]
        top10, top100 = fig.axes[:2]
        for ax, level in ((top10, 91.0), (top100, 79.4)):      # the legend's one line per panel
            assert [line.get_ydata()[0] for line in ax.lines if line.get_label().startswith("the thesis")] == [level]
        assert list(top10.lines[0].get_xdata()) == [1200, 3600] and list(top10.lines[0].get_ydata()) == [44.0, 68.7]
        assert top10.get_ylabel() == "simulation success (%)" and "log scale" in top10.get_xlabel()
        assert len(top10.collections) == 0 and "one seed per point" in fig._suptitle.get_text()
    finally:
        plt.close(fig)


def test_the_figure_draws_the_mean_over_seeds_and_each_seed():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    table = pd.DataFrame([
        {"run": "l2g_deco", "name": "L2G-DeCo", "options": "", "train_views": v, "seed": seed, "sim_top10": s,
         "sim_top100": s - 10} for v, seed, s in ((3600, 0, 50.0), (36000, 0, 86.0), (36000, 1, 70.0))])
    fig = LC.plot_curve(table)
    try:
        top10 = fig.axes[0]
        assert list(top10.lines[0].get_ydata()) == [50.0, 78.0]          # the mean at 36k views
        assert sorted(map(tuple, top10.collections[0].get_offsets().tolist())) == [
            (3600, 50.0), (36000, 70.0), (36000, 86.0)]
        assert "mean of 1-2 seeds" in fig._suptitle.get_text()
    finally:
        plt.close(fig)
