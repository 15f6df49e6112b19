"""The shipped checkpoints (l2g.release, the `release` stage): the same model as the
trained one, smaller, byte-deterministic, and the files dvc.lock says the pipeline made."""
import copy
import hashlib
import io
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from l2g import release
from l2g.models import checkpoint as ckpt
from l2g.models.gpnet import GPNet
from l2g.models.gpnet import save_checkpoint as save_gpnet
from l2g.models.l2g import L2G
from l2g.models.l2g import save_checkpoint as save_l2g
from l2g.train import load_model

REPO = Path(__file__).resolve().parents[1]
#: trained model -> (shipped copy, training stage, release stage), per benchmark
RELEASED = {f"models/{b}/{run}_seed0.pt": (f"release/{b}/{run}.pt", f"train_{method}@{run}-0", f"release@{run}")
            for b in ("procedural", "gpnet") for method, run in (("l2g", "l2g_deco"), ("gpnet", "gpnet_pointnet2"))}


def md5(path) -> str:
    return hashlib.md5(Path(path).read_bytes()).hexdigest()


def trained_extra(model, seconds: float) -> dict:
    """What train() writes into a final checkpoint, plus a resume file's optimizer state."""
    model = copy.deepcopy(model)   # the weights saved stay as they are
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    sum(p.sum() for p in model.parameters()).backward()
    optimizer.step()          # Adam's moments: as large as the weights
    return {"epoch": 2, "method": "x", "optimizer": optimizer.state_dict(),
            "history": [{"epoch": 1, "seconds": seconds, "train_total": 0.5},
                        {"epoch": 2, "seconds": seconds * 2, "train_total": float("nan")}],
            "fingerprint": {"n_points": 256, "run": "tiny", "train_shapes": ["a_000", "b_001"]}}


def tiny(kind: str):
    torch.manual_seed(0)
    if kind == "l2g":
        # PyTorch's default init: the untrained model's grasps fit the gripper (some come out)
        return L2G(encoder="pointnet", n_samples=32, neighbourhood=16, score_threshold=0.0, init="torch"), save_l2g
    return GPNet(encoder="pointnet", local_k=16, max_proposals_train=256, cls_grasps=64, chunk_size=512,
                 head_width=0.25), save_gpnet


@pytest.fixture(scope="module")
def cloud():
    rng = np.random.default_rng(0)
    theta, z = rng.uniform(0, 2 * np.pi, 300), rng.uniform(0.005, 0.08, 300)
    return np.column_stack([0.03 * np.cos(theta), 0.03 * np.sin(theta), z])


def predictions(path, cloud) -> dict:
    model, _ = load_model(path)
    model.eval()
    torch.manual_seed(0)
    with torch.no_grad():
        return model.predict(cloud)


@pytest.mark.parametrize("kind", ["l2g", "gpnet"])
def test_release_is_the_same_model_smaller_and_byte_deterministic(tmp_path, cloud, kind):
    model, save = tiny(kind)
    with torch.no_grad():     # some weights exactly zero, as flush_tiny_ leaves them
        next(iter(model.parameters())).view(-1)[::3] = 0.0
    save(model, tmp_path / "run.pt", extra=trained_extra(model, seconds=12.5))
    dst = release.release_checkpoint(tmp_path / "run.pt", tmp_path / "out" / "run.pt")
    assert release.check_release(tmp_path / "run.pt", dst) == []
    assert dst.stat().st_size < (tmp_path / "run.pt").stat().st_size
    # Every weight bit for bit, so the same grasps, exactly.
    src_payload, rel_payload = ckpt.read(tmp_path / "run.pt"), ckpt.read(dst)
    for key, value in src_payload["state_dict"].items():
        assert rel_payload["state_dict"][key].dtype == value.dtype
        assert torch.equal(rel_payload["state_dict"][key], value)
    a, b = predictions(tmp_path / "run.pt", cloud), predictions(dst, cloud)
    assert len(a["scores"]) > 0 and a.keys() == b.keys()
    for key in a:
        np.testing.assert_array_equal(np.asarray(a[key]), np.asarray(b[key]), err_msg=key)
    # What load_model and predict need stays; the training state goes.
    extra = rel_payload["extra"]
    assert extra["fingerprint"] == src_payload["extra"]["fingerprint"] and extra["epoch"] == 2
    assert extra["released_from"] == "run.pt" and not {"history", "optimizer"} & set(extra)
    assert rel_payload["config"] == src_payload["config"] and rel_payload["kind"] == kind
    # Deterministic: a retraining with equal weights (another temporary file name inside
    # the source, other wall-clock seconds) gives the same bytes.
    save(model, tmp_path / "again" / "run.pt", extra=trained_extra(model, seconds=99.0))
    assert md5(tmp_path / "again" / "run.pt") != md5(tmp_path / "run.pt")
    again = release.release_checkpoint(tmp_path / "again" / "run.pt", tmp_path / "out2" / "run.pt")
    assert again.read_bytes() == dst.read_bytes()
    with zipfile.ZipFile(dst) as z:
        assert {i.date_time for i in z.infolist()} == {(1980, 1, 1, 0, 0, 0)}
        assert all(i.compress_type == zipfile.ZIP_DEFLATED for i in z.infolist())


def test_a_half_release_holds_the_float16_rounding_and_loads_as_float32(tmp_path, cloud):
    """--half: every floating weight is its float16 rounding (mutation: a weight left in
    float32, or rounded otherwise, fails the check), half the size, loaded as float32."""
    model, save = tiny("gpnet")
    save(model, tmp_path / "run.pt", extra=trained_extra(model, seconds=1.0))
    full = release.release_checkpoint(tmp_path / "run.pt", tmp_path / "full" / "run.pt")
    half = release.release_checkpoint(tmp_path / "run.pt", tmp_path / "half" / "run.pt", half=True)
    assert release.check_release(tmp_path / "run.pt", half) == []
    assert half.stat().st_size < 0.6 * full.stat().st_size
    src, rel = ckpt.read(tmp_path / "run.pt")["state_dict"], ckpt.read(half)
    assert rel["extra"]["weights"] == "float16"
    for key, value in src.items():
        want = value.half() if value.is_floating_point() else value
        assert rel["state_dict"][key].dtype == want.dtype and torch.equal(rel["state_dict"][key], want), key
    loaded, _ = load_model(half)
    assert all(p.dtype == torch.float32 for p in loaded.parameters())
    assert len(predictions(half, cloud)["scores"]) >= 0
    payload = ckpt.read(half)               # one weight not rounded: found
    key = next(k for k, v in src.items() if v.is_floating_point() and v.numel() > 1)
    payload["state_dict"][key] = src[key].clone()
    torch.save(payload, tmp_path / "bad.pt")
    assert any(key in p for p in release.check_release(tmp_path / "run.pt", tmp_path / "bad.pt"))


def test_check_release_names_what_differs_and_the_command_line(tmp_path, capsys, monkeypatch):
    model, save = tiny("l2g")
    save(model, tmp_path / "run.pt", extra=trained_extra(model, seconds=1.0))
    assert release.main([str(tmp_path / "run.pt"), "--out", str(tmp_path / "rel")]) == 0
    src, rel = tmp_path / "run.pt", tmp_path / "rel" / "run.pt"
    n = sum(t.numel() for t in ckpt.read(rel)["state_dict"].values())
    assert capsys.readouterr().out == (f"{src} ({src.stat().st_size / 1e6:.1f} MB) -> {rel} "
                                       f"({rel.stat().st_size / 1e6:.1f} MB, {n:,} weights bit for bit)\n")
    assert release.main(["--check", str(tmp_path / "run.pt"), str(tmp_path / "rel" / "run.pt")]) == 0
    assert capsys.readouterr().out == f"{rel}: the same model as {src}\n"
    # One weight moved by one unit in the last place: found.
    payload = ckpt.read(tmp_path / "rel" / "run.pt")
    key = next(iter(payload["state_dict"]))
    w = payload["state_dict"][key].view(-1)
    w[0] = torch.nextafter(w[0], torch.tensor(np.inf, dtype=w.dtype))
    payload["extra"]["fingerprint"] = {"n_points": 2048}
    torch.save(payload, tmp_path / "bad.pt")
    problems = release.check_release(tmp_path / "run.pt", tmp_path / "bad.pt")
    assert any("1 of" in p and key in p for p in problems) and any("fingerprint" in p for p in problems)
    capsys.readouterr()
    assert release.main(["--check", str(tmp_path / "run.pt"), str(tmp_path / "bad.pt")]) == 1
    out = capsys.readouterr()
    assert out.out == f"{tmp_path / 'bad.pt'}: NOT the model of {src}\n"
    assert "differs:" in out.err and "differs:" not in out.out
    assert release.main([str(tmp_path / "missing.pt"), "--out", str(tmp_path / "rel")]) == 2
    err = capsys.readouterr()
    assert "not found" in err.err and "error:" not in err.out
    # the defaults: release/ in the working folder, full precision; --half is a flag, --name a file name
    monkeypatch.chdir(tmp_path)
    assert release.main(["run.pt"]) == 0 and (tmp_path / "release" / "run.pt").exists()
    assert release.main(["run.pt", "--half", "--name", "small"]) == 0
    assert capsys.readouterr().out.endswith(" weights rounded to float16)\n")
    weights = ckpt.read(tmp_path / "release" / "small.pt")["state_dict"].values()
    assert {w.dtype for w in weights if w.is_floating_point()} == {torch.float16}
    # a release that does not reproduce its source is refused, naming it
    payload = ckpt.read(tmp_path / "release" / "run.pt")
    first = next(iter(payload["state_dict"]))
    payload["state_dict"][first] = payload["state_dict"][first] + 1
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    monkeypatch.setattr(release, "release_bytes", lambda src, half: buffer.getvalue())
    assert release.main(["run.pt", "--name", "broken"]) == 2
    assert "does not reproduce run.pt: " in capsys.readouterr().err


def test_float16_rounds_floating_tensors_only():
    assert release._half(torch.tensor([1.5], dtype=torch.float64)).dtype == torch.float16
    counter = torch.tensor([7, 9])
    assert release._half(counter).dtype == torch.int64 and release._half(counter).tolist() == [7, 9]


@pytest.fixture(scope="module")
def released_files(tmp_path_factory):
    """A tiny trained L2G checkpoint and its release (made once for the module)."""
    tmp = tmp_path_factory.mktemp("released")
    model, save = tiny("l2g")
    save(model, tmp / "run.pt", extra=trained_extra(model, seconds=1.0))
    dst = release.release_checkpoint(tmp / "run.pt", tmp / "rel" / "run.pt")
    assert release.check_release(tmp / "run.pt", dst) == []
    return tmp / "run.pt", dst


@pytest.fixture
def released(released_files):
    """(source, release, a fresh copy of the release's payload to alter)."""
    src, dst = released_files
    return src, dst, ckpt.read(dst)


def _check(src, payload, path) -> tuple[list[str], int]:
    """check_release and `python -m l2g.release --check` on a release holding `payload`."""
    torch.save(payload, path)
    return release.check_release(src, path), release.main(["--check", str(src), str(path)])


@pytest.mark.parametrize("key", ["kind", "version"])
def test_the_check_fails_a_release_of_another_kind_or_format_version(released, tmp_path, key):
    """A GPNet checkpoint shipped as L2G's, or one of another checkpoint format: refused, naming
    the field and both values."""
    src, _, payload = released
    payload[key] = "gpnet" if key == "kind" else 999
    problems, rc = _check(src, payload, tmp_path / "bad.pt")
    assert rc == 1 and any(p.startswith(f"{key} differs: ") and repr(payload[key]) in p for p in problems), problems
    assert any(repr(ckpt.read(src)[key]) in p for p in problems), problems


@pytest.mark.parametrize("key,value", [("score_threshold", 0.7), ("encoder", "deco"), ("n_samples", 64)])
def test_the_check_fails_a_release_whose_config_is_not_the_trained_one(released, tmp_path, capsys, key, value):
    """Another threshold or architecture shipped with the trained weights: not the model
    that was trained (its grasps differ), whatever its weights."""
    src, _, payload = released
    assert payload["config"][key] != value
    payload["config"][key] = value
    problems, rc = _check(src, payload, tmp_path / "bad.pt")
    assert rc == 1 and any("config" in p and key in p for p in problems), problems
    assert "NOT the model of" in capsys.readouterr().out
    del payload["config"][key]              # a key left out: differs too
    problems, rc = _check(src, payload, tmp_path / "bad.pt")
    assert rc == 1 and any("config" in p for p in problems), problems


def test_the_check_fails_a_release_missing_or_adding_weight_tensors(released, tmp_path, capsys):
    src, _, payload = released
    state = payload["state_dict"]
    first, last = sorted(state)[0], sorted(state)[-1]
    missing = copy.deepcopy(payload)
    del missing["state_dict"][last]
    problems, rc = _check(src, missing, tmp_path / "missing.pt")
    assert rc == 1 and any(last in p for p in problems), problems
    none = copy.deepcopy(payload)
    none["state_dict"] = {}                # no weights at all
    problems, rc = _check(src, none, tmp_path / "none.pt")
    assert rc == 1 and problems
    added = copy.deepcopy(payload)
    added["state_dict"]["stray.weight"] = state[first].clone()
    problems, rc = _check(src, added, tmp_path / "added.pt")
    assert rc == 1 and any("stray.weight" in p for p in problems), problems
    assert "NOT the model of" in capsys.readouterr().out


def _locks() -> dict[str, dict]:
    """Each lock file's stages: dvc.lock (the benchmark last run here) and the copy each
    other benchmark's committed report keeps of the dvc.lock that made it."""
    paths = [REPO / "dvc.lock", *sorted(REPO.glob("reports/*/dvc.lock"))]
    return {str(p.relative_to(REPO)): yaml.safe_load(p.read_text())["stages"] for p in paths if p.is_file()}


def _md5_of(entries, path):
    return next((e["md5"] for e in entries or [] if e["path"] == path), None)


@pytest.mark.parametrize("lock", list(_locks()) or ["dvc.lock"])
def test_shipped_checkpoints_are_what_dvc_lock_says_the_pipeline_trained(lock):
    """release/<benchmark>/<run>.pt is the output the lock records for its `release@<run>`
    stage, made from the very model (the study's models/<benchmark>/<run>_seed<k>.pt, or a
    learning-curve point's under variants/x<m>/ with curve.reported) that the lock records
    as the output of the stage that trained it."""
    stages = _locks().get(lock, {})
    released = {shipped: releaser for shipped, _, releaser in RELEASED.values()
                if releaser in stages and _md5_of(stages[releaser]["outs"], shipped)}
    if not released:
        pytest.skip(f"{lock} has no `release@<run>` stage yet (run `dvc repro release`)")
    for shipped, releaser in released.items():
        stage = stages[releaser]
        assert (REPO / shipped).is_file(), f"{shipped} is missing: `git checkout -- {shipped}`"
        assert md5(REPO / shipped) == _md5_of(stage["outs"], shipped), \
            f"{shipped} is not the file {lock}'s release stage wrote: run `dvc repro release`"
        [model] = [d["path"] for d in stage["deps"] if d["path"].startswith("models/")]
        run = Path(shipped).stem
        assert Path(model).name == f"{run}_seed0.pt", (shipped, model)
        trainers = [name for name, s in stages.items() if _md5_of(s.get("outs"), model)]
        assert trainers, f"{lock} has no stage that trained {model}"
        [trainer] = trainers
        assert trainer.startswith(("train_", "train_curve_")) and f"@{run}-" in trainer, trainer
        assert _md5_of(stage["deps"], model) == _md5_of(stages[trainer]["outs"], model), \
            f"{shipped} was released from another {model} than {trainer} trained: run `dvc repro release`"
        # Where the trained model is here (after `dvc repro`), compare the contents too.
        local = REPO / model
        if local.is_file() and md5(local) == _md5_of(stages[trainer]["outs"], model):
            assert release.check_release(local, REPO / shipped) == []


@pytest.mark.parametrize("lock", [lock for lock in _locks() if lock != "dvc.lock"] or ["reports/none/dvc.lock"])
def test_a_committed_reports_lock_is_the_run_that_wrote_that_report(lock):
    """reports/<benchmark>/dvc.lock (another benchmark's run, kept beside its report):
    every file its report stage wrote is the committed one, byte for byte, and its
    folders hold as many files as it wrote."""
    stages = _locks().get(lock, {})
    if "report" not in stages:
        pytest.skip(f"{lock}: no report stage (no other benchmark's report is committed)")
    files = [o for o in stages["report"]["outs"] if not o["md5"].endswith(".dir")]
    assert files, f"{lock}: its report stage lists no file"
    for out in files:
        assert (REPO / out["path"]).is_file(), f"{out['path']} is missing"
        assert md5(REPO / out["path"]) == out["md5"], f"{out['path']} is not what {lock}'s report stage wrote"
    for out in (o for o in stages["report"]["outs"] if o["md5"].endswith(".dir") and "nfiles" in o):
        found = sum(1 for f in (REPO / out["path"]).rglob("*") if f.is_file())
        assert found == out["nfiles"], f"{out['path']} holds {found} files, its report stage wrote {out['nfiles']}"


def test_shipped_checkpoints_load_and_predict_on_the_example():
    present = [REPO / s for s, *_ in RELEASED.values() if (REPO / s).is_file()]
    if not present:
        pytest.skip("no release/*.pt in this checkout yet")
    cloud = np.load(REPO / "examples" / "mug.npy").astype(np.float64)
    for path in present:
        model, extra = load_model(path)
        assert extra["fingerprint"]["n_points"] >= 256 and "history" not in extra
        from l2g.inference import predict_cloud
        grasps = predict_cloud(cloud, path)
        assert len(grasps["scores"]) > 0, path


def test_the_check_names_exactly_the_extra_entries_that_differ(released, tmp_path):
    """A release whose training record lost one entry, gained one and changed one: the
    check names those three and none of the entries that agree."""
    src, _, payload = released
    extra = payload["extra"]
    agreeing = sorted(k for k in extra if k != "released_from")
    assert len(agreeing) >= 3, agreeing
    dropped, changed = agreeing[0], agreeing[1]
    del extra[dropped]
    extra[changed] = ("not", "the", "trained", "value")
    extra["stray"] = 1
    problems, rc = _check(src, payload, tmp_path / "bad.pt")
    assert rc == 1 and f"extra differs on {sorted([dropped, changed, 'stray'])}" in problems, problems
