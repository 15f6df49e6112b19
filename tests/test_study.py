"""dvc.yaml and l2g.study name the same files: per benchmark, per run and seed."""
import shutil
from pathlib import Path

import pytest
import yaml

from l2g.digest import KINDS
from l2g.report.runs import HEADLINE
from l2g.study import Study, run_key

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def resolved(tmp_path_factory):
    """dvc.yaml's stages, resolved by DVC itself, for the gpnet benchmark and seeds [0, 2]:
    name -> deps, outs, the outs DVC caches (git does not hold them), cmd."""
    from dvc.repo import Repo
    repo = tmp_path_factory.mktemp("dvc_stages")
    Repo.init(str(repo), no_scm=True)
    shutil.copy(ROOT / "dvc.yaml", repo / "dvc.yaml")
    params = yaml.safe_load((ROOT / "params.yaml").read_text())
    params.update(benchmark="gpnet", seeds=[0, 2])
    (repo / "params.yaml").write_text(yaml.safe_dump(params))
    with Repo(str(repo)) as r:
        return {s.name: {"deps": {str(d.def_path) for d in s.deps}, "outs": {str(o.def_path) for o in s.outs},
                         "cached": {str(o.def_path) for o in s.outs if o.use_cache}, "cmd": s.cmd}
                for s in r.index.stages}


@pytest.fixture(scope="module")
def stages(resolved):
    """name -> (deps, outs, cmd)."""
    return {name: (s["deps"], s["outs"], s["cmd"]) for name, s in resolved.items()}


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
                kinds = (None, "precision", "protocols", *KINDS)      # KINDS: the digest the report reads
                assert {str(study.evaluation_csv(run, seed, "test", k)) for k in kinds} <= outs
                assert str(study.predictions(run, seed, "test")) in outs
    for run in HEADLINE:                      # one shift stage per model: it needs that model alone
        for seed in (0, 2):
            deps, outs, cmd = stages[f"domain_shift@{run}-{seed}"]
            assert str(study.evaluation_csv(run, seed, "shift")) in outs and f"-p run {run} -p seed {seed}" in cmd
            assert [d for d in deps if d.startswith("models/")] == [str(study.model(run, seed))]
    deps, outs, _ = stages["timing"]          # the first seed's models, as released (git holds them)
    assert {str(study.release(r)) for r in HEADLINE} <= deps and str(study.timing) in outs
    assert not [d for d in deps if d.startswith("models/")]
    for run in HEADLINE:
        assert str(study.release(run)) in stages[f"release@{run}"][1]
    _, outs, _ = stages["prepare"]
    assert {str(study.data_root), str(study.pretrain_shapes)} <= outs
    _, outs, _ = stages["pretrain_deco"]
    assert str(study.encoder) in outs
    deps, outs, _ = stages["release@l2g_deco"]
    assert str(study.model("l2g_deco", 0)) in deps and "release/gpnet/l2g_deco.pt" in outs
    assert all(p.startswith(("reports/gpnet", "data/gpnet", "models/gpnet", "release/gpnet"))
               for _, outs, _ in stages.values() for p in outs)


def test_the_stages_after_training_need_committed_files_and_the_benchmark_alone(resolved):
    """A clone on a fresh machine has git's files and no DVC cache: no models/, no .npz.  The
    timing, the report, its headline and the learning curve must run there, from the
    cache-free outputs (git holds them) and the benchmark (`dvc repro prepare` rebuilds
    it bit for bit): none of their deps is, holds or lies in a cached output but that."""
    cached = set().union(*(s["cached"] for s in resolved.values()))
    rebuilt = str(Study("gpnet").data_root)
    assert rebuilt in cached
    for name in ("timing", "report", "headline", "learning_curve"):
        deps = resolved[name]["deps"]
        needs = {d for d in deps for c in cached if d == c or c.startswith(d + "/") or d.startswith(c + "/")}
        assert needs <= {rebuilt}, (name, sorted(needs))
    assert rebuilt in resolved["report"]["deps"]      # Figure 5.1's meshes and clouds


def test_run_key():
    assert run_key("l2g_deco", 0) == "l2g_deco_seed0"
    assert Study("procedural").model("l2g_deco", 1) == Path("models/procedural/l2g_deco_seed1.pt")
