"""params.yaml is validated strictly: typos and missing keys fail, naming the key."""
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from l2g.config import SCALES, ConfigError, load_params

ROOT = Path(__file__).resolve().parents[1]


def write(tmp_path, mutate):
    raw = yaml.safe_load((ROOT / "params.yaml").read_text())
    mutate(raw)
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


@pytest.mark.parametrize("scale", SCALES)
def test_every_scale_loads(scale):
    params = load_params(ROOT / "params.yaml", scale=scale)
    assert params.scale == scale
    assert set(params.train.l2g_runs + params.train.gpnet_runs) <= set(params.train.configurations)


def test_scale_overrides_apply_only_to_their_scale():
    smoke = load_params(ROOT / "params.yaml", scale="smoke")
    default = load_params(ROOT / "params.yaml", scale="default")
    assert smoke.prepare.n_train < default.prepare.n_train
    assert smoke.l2g.w_simp == default.l2g.w_simp


def test_mistyped_key_is_named(tmp_path):
    path = write(tmp_path, lambda r: r["prepare"].update(n_trian=3))
    with pytest.raises(ConfigError, match=r"prepare\.n_trian.*did you mean 'n_train'"):
        load_params(path)


def test_mistyped_key_in_a_scale_override_is_named(tmp_path):
    path = write(tmp_path, lambda r: r["scales"]["smoke"]["train"].update(epoch=3))
    with pytest.raises(ConfigError, match=r"scales\.smoke\.train\.epoch"):
        load_params(path, scale="default")


def test_missing_key_and_wrong_type(tmp_path):
    path = write(tmp_path, lambda r: r["l2g"].pop("w_simp"))
    with pytest.raises(ConfigError, match=r"missing key 'l2g\.w_simp'"):
        load_params(path)
    path = write(tmp_path, lambda r: r["train"].update(epochs="ten"))
    with pytest.raises(ConfigError, match=r"train\.epochs"):
        load_params(path)


def test_unknown_scale_and_unknown_run(tmp_path):
    path = write(tmp_path, lambda r: r.update(scale="huge"))
    with pytest.raises(ConfigError, match="scale"):
        load_params(path)
    path = write(tmp_path, lambda r: r["train"].update(l2g_runs=["l2g_decoo"]))
    with pytest.raises(ConfigError, match="did you mean 'l2g_deco'"):
        load_params(path)


def test_run_lists_must_match_their_method(tmp_path):
    path = write(tmp_path, lambda r: r["train"].update(l2g_runs=["gpnet_deco"]))
    with pytest.raises(ConfigError, match="not a l2g configuration"):
        load_params(path)


def test_renamed_key_is_reported_where_it_is_with_the_right_suggestion(tmp_path):
    # A typo in a group: named there, even though a scale overrides the correct key.
    def rename(raw):
        raw["l2g"]["n_sampels"] = raw["l2g"].pop("n_samples")
    path = write(tmp_path, rename)
    assert "n_samples" in yaml.safe_load(path.read_text())["scales"]["smoke"]["l2g"]
    with pytest.raises(ConfigError, match=r"unknown key 'l2g\.n_sampels' \(did you mean 'n_samples'\?\)"):
        load_params(path)

    # The same typo in a scale's override: named with its scale.
    def rename_override(raw):
        raw["scales"]["smoke"]["l2g"]["n_sampels"] = raw["scales"]["smoke"]["l2g"].pop("n_samples")
    path = write(tmp_path, rename_override)
    with pytest.raises(ConfigError, match=r"unknown key 'scales\.smoke\.l2g\.n_sampels' \(did you mean 'n_samples'\?\)"):
        load_params(path, scale="default")


def test_the_benchmark_entry_sets_the_objects_and_a_scale_still_overrides_its_counts(tmp_path):
    default = load_params(ROOT / "params.yaml")
    assert default.benchmark == "procedural" and default.prepare.objects == "procedural"
    path = write(tmp_path, lambda r: r.update(benchmark="gpnet"))
    gpnet, gpnet_smoke = load_params(path), load_params(path, scale="smoke")
    assert gpnet.prepare.objects.endswith("gpnet_data") and gpnet.prepare.n_train == 196
    assert gpnet_smoke.prepare.objects == gpnet.prepare.objects     # the benchmark's objects ...
    assert gpnet_smoke.prepare.n_train == 8                         # ... at the smoke scale's size


def test_unknown_benchmark_and_bad_entries_are_named(tmp_path):
    path = write(tmp_path, lambda r: r.update(benchmark="gpent"))
    with pytest.raises(ConfigError, match="did you mean 'gpnet'"):
        load_params(path)
    path = write(tmp_path, lambda r: r["benchmarks"]["gpnet"].update(n_trian=3))
    with pytest.raises(ConfigError, match=r"benchmarks\.gpnet\.n_trian"):
        load_params(path)
    path = write(tmp_path, lambda r: r["benchmarks"].update(mine={"objects": "/x"}))
    with pytest.raises(ConfigError, match=r"missing key 'benchmarks\.mine\.shift_objects'"):
        load_params(path)
    path = write(tmp_path, lambda r: r["benchmarks"].update({"My Objects": {"objects": "/x", "shift_objects": "/y"}}))
    with pytest.raises(ConfigError, match="names folders"):
        load_params(path)


def test_seeds_and_a_stage_seed(tmp_path):
    assert load_params(ROOT / "params.yaml", seed=3).seed == 3
    for bad in ([], [0, 0], [0, "1"]):
        path = write(tmp_path, lambda r: r.update(seeds=bad))
        with pytest.raises(ConfigError, match="seeds"):
            load_params(path)


def test_overrides_set_dotted_keys_and_a_typo_in_either_part_fails_naming_it():
    p = load_params(ROOT / "params.yaml", overrides={"l2g.init": "kaiming", "train.epochs": 5, "benchmark": "gpnet"})
    assert (p.l2g.init, p.train.epochs, p.benchmark) == ("kaiming", 5, "gpnet")
    with pytest.raises(ConfigError, match="no group 'l2gg'"):
        load_params(ROOT / "params.yaml", overrides={"l2gg.init": "kaiming"})
    with pytest.raises(ConfigError, match="l2g.inti"):
        load_params(ROOT / "params.yaml", overrides={"l2g.inti": "kaiming"})


@pytest.mark.parametrize("key, typo, message", [
    ("classifier_fusion", "before_poll", "l2g.classifier_fusion must be one of before_pool, after_pool, got 'before_poll'"),
    ("init", "kaimig", "l2g.init must be one of kaiming, torch, got 'kaimig'"),
])
def test_a_typo_in_an_l2g_choice_fails_on_loading(tmp_path, key, typo, message):
    path = write(tmp_path, lambda r: r["l2g"].update({key: typo}))
    with pytest.raises(ConfigError) as err:
        load_params(path)
    assert str(err.value) == f"params.yaml: {message}"


def test_loading_the_parameters_imports_no_model():
    """The parameters check their choices themselves (l2g.config holds them): reading
    params.yaml imports neither a model nor torch."""
    code = ("import sys; from l2g.config import load_params; load_params('params.yaml'); "
            "print(sorted(m for m in sys.modules if m == 'torch' or m.startswith('l2g.models')))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True,
                         env={**os.environ, "PYTHONPATH": str(ROOT / "src")})
    assert out.stdout.strip() == "[]"


def test_simulation_backend_is_validated(tmp_path):
    default = load_params(ROOT / "params.yaml")
    assert (default.simulation.backend, default.simulation.ray_address) == ("local", None)
    ray = load_params(ROOT / "params.yaml", overrides={"simulation.backend": "ray",
                                                       "simulation.ray_address": "10.0.0.1:6379"})
    assert (ray.simulation.backend, ray.simulation.ray_address) == ("ray", "10.0.0.1:6379")
    with pytest.raises(ConfigError, match=r"simulation\.backend must be one of local, ray, got 'dask'"):
        load_params(ROOT / "params.yaml", overrides={"simulation.backend": "dask"})
    with pytest.raises(ConfigError, match=r"simulation\.backnd.*did you mean 'backend'"):
        load_params(ROOT / "params.yaml", overrides={"simulation.backnd": "ray"})
    with pytest.raises(ConfigError, match=r"simulation\.ray_address"):
        load_params(ROOT / "params.yaml", overrides={"simulation.ray_address": 6379})
    with pytest.raises(ConfigError, match=r"simulation\.ray_address"):
        load_params(ROOT / "params.yaml", overrides={"simulation.ray_address": " "})
    path = write(tmp_path, lambda r: r.pop("simulation"))
    with pytest.raises(ConfigError, match=r"missing key 'simulation'"):
        load_params(path)


def test_a_stage_that_tracks_one_scales_overrides_of_a_group_tracks_every_scales():
    """dvc.yaml: a stage listing `scales.<s>.<group>` must list it for every scale that
    overrides that group, or editing that scale's overrides would rerun nothing."""
    raw = yaml.safe_load((ROOT / "params.yaml").read_text())
    overriding = {}
    for scale, groups in raw["scales"].items():
        for group in groups:
            overriding.setdefault(group, set()).add(scale)
    stages = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]
    checked = 0
    for name, stage in stages.items():
        listed = {str(k) for k in stage.get("do", stage).get("params", [])}
        for group in {k.split(".")[2] for k in listed if k.startswith("scales.")}:
            missing = {f"scales.{s}.{group}" for s in overriding.get(group, ())} - listed
            assert not missing, f"dvc.yaml stage {name!r} lacks {sorted(missing)}"
            checked += 1
    assert checked >= 5


@pytest.mark.parametrize("key, value, message", [
    ("train.schedule", "cosinus", "train.schedule must be one of step, cosine, got 'cosinus'"),
    ("train.warmup", 1.0, "train.warmup is a share of the run's steps, in [0, 1); got 1.0"),
    ("train.lr_final", 0.01, "train.lr_final must lie in [0, train.lr = 0.001]; got 0.01"),
    ("gpnet.optimizer", "SGD", "gpnet.optimizer must be one of adam, sgd, got 'SGD'"),
    ("gpnet.momentum", 1.0, "gpnet.momentum must lie in [0, 1); got 1.0"),
    ("train.processes", 3, "train.processes must be >= 1 and divide train.views_per_epoch (100); got 3"),
    ("train.processes", 0, "train.processes must be >= 1 and divide train.views_per_epoch (100); got 0"),
])
def test_a_bad_schedule_or_optimizer_fails_on_loading(key, value, message):
    with pytest.raises(ConfigError) as err:
        load_params(ROOT / "params.yaml", scale="default", overrides={key: value})
    assert str(err.value) == f"params.yaml: {message}"
