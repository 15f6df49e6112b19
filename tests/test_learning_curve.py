"""The learning curve's points: a budget multiplies the schedule, options reach the
params, each variant keeps its own files, and the table keeps earlier points."""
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
    with pytest.raises(ConfigError, match="no group 'l2gg'"):
        LC.budget_params(PARAMS, "gpnet", 1, {"l2gg.init": "kaiming"}, seed=0)
    with pytest.raises(ConfigError, match="init"):
        LC.budget_params(PARAMS, "gpnet", 1, {"l2g.init": "xavier"}, seed=0)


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


def _write_run(study: Study, method: str, run: str, epochs: int, success: float):
    history = pd.DataFrame({"epoch": range(1, epochs + 1), "seconds": [30.0] * epochs,
                            "train_total": [1.0] * epochs, "train_bce": [0.5] * epochs})
    per_view = pd.DataFrame([{"shape": s, "view": v, "metric": m, "top10": success, "top30": success,
                              "top50": success, "top100": success / 2}
                             for s in ("a", "b") for v in (0, 1)
                             for m in ("rule_based_success", "simulation_success", "coverage")])
    for path, frame in ((study.training_csv(method, run, 0), history), (study.evaluation_csv(run, 0, "test"), per_view)):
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
