"""dvc.yaml and l2g.study name the same files: per benchmark, per run and seed."""
import shutil
from pathlib import Path

import pytest
import yaml

from l2g.study import Study, run_key

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def stages(tmp_path_factory):
    """dvc.yaml's stages, resolved by DVC itself, for the gpnet benchmark and seeds [0, 2]."""
    from dvc.repo import Repo
    repo = tmp_path_factory.mktemp("dvc_stages")
    Repo.init(str(repo), no_scm=True)
    shutil.copy(ROOT / "dvc.yaml", repo / "dvc.yaml")
    params = yaml.safe_load((ROOT / "params.yaml").read_text())
    params.update(benchmark="gpnet", seeds=[0, 2])
    (repo / "params.yaml").write_text(yaml.safe_dump(params))
    with Repo(str(repo)) as r:
        return {s.name: ({str(d.def_path) for d in s.deps}, {str(o.def_path) for o in s.outs}, s.cmd)
                for s in r.index.stages}


def test_every_run_and_seed_is_a_stage_writing_where_the_study_reads(stages):
    study = Study("gpnet")
    params = yaml.safe_load((ROOT / "params.yaml").read_text())
    for method, runs in (("l2g", params["train"]["l2g_runs"]), ("gpnet", params["train"]["gpnet_runs"])):
        for run in runs:
            for seed in (0, 2):
                deps, outs, cmd = stages[f"train_{method}@{run}-{seed}"]
                assert str(study.model(run, seed)) in outs and str(study.encoder) in deps
                assert str(study.training_csv(method, run, seed)) in outs
                assert f"-p seed {seed}" in cmd and f"--out {study.notebooks}" in cmd
                deps, outs, cmd = stages[f"evaluate_{method}@{run}-{seed}"]
                assert str(study.model(run, seed)) in deps and str(study.data_root) in deps
                assert {str(study.evaluation_csv(run, seed, "test", k)) for k in (None, "precision", "protocols")} <= outs
                assert str(study.predictions(run, seed, "test")) in outs
    for seed in (0, 2):
        _, outs, _ = stages[f"domain_shift@{seed}"]
        assert {str(study.evaluation_csv(r, seed, "shift")) for r in ("gpnet_pointnet2", "l2g_deco")} <= outs
    deps, outs, _ = stages["timing"]          # the first seed's models
    assert str(study.model("l2g_deco", 0)) in deps and str(study.timing) in outs
    _, outs, _ = stages["prepare"]
    assert {str(study.data_root), str(study.pretrain_shapes)} <= outs
    _, outs, _ = stages["pretrain_deco"]
    assert str(study.encoder) in outs
    deps, outs, _ = stages["release@l2g_deco"]
    assert str(study.model("l2g_deco", 0)) in deps and "release/gpnet/l2g_deco.pt" in outs
    assert all(p.startswith(("reports/gpnet", "data/gpnet", "models/gpnet", "release/gpnet"))
               for _, outs, _ in stages.values() for p in outs)


def test_run_key():
    assert run_key("l2g_deco", 0) == "l2g_deco_seed0"
    assert Study("procedural").model("l2g_deco", 1) == Path("models/procedural/l2g_deco_seed1.pt")
