"""`dvc push` / `dvc pull` with a remote the user names: who ran the study pushes its cached
outputs, a reviewer's fresh clone pulls them bit for bit and `dvc repro` then reruns
nothing (README, "Run it"; docs/pipeline.md).  A tiny project with this repository's
`.dvc/config`, `.gitignore` and `.dvcignore` and a stage shaped like the study's (a
directory and a file cached under the benchmark's name, a `cache: false` report), a
local-directory remote."""
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
DVC = str(Path(sys.executable).parent / "dvc")
GIT = ["git", "-c", "user.email=ci@l2g", "-c", "user.name=ci", "-c", "init.defaultBranch=main"]

MAKE = '''\
import os, sys
from pathlib import Path
import numpy as np
name = sys.argv[1]
rng = np.random.default_rng(sum(map(ord, name)))
views = Path("data", name, "benchmark", "views")
views.mkdir(parents=True, exist_ok=True)
for k in range(3):
    np.save(views / f"view_{k}.npy", rng.normal(size=(64, 3)))
Path("models", name).mkdir(parents=True, exist_ok=True)
Path("models", name, "model.pt").write_bytes(rng.bytes(50_000))
Path("reports", name).mkdir(parents=True, exist_ok=True)
Path("reports", name, "summary.txt").write_text(f"{name}: 3 views\\n")
with open(os.environ["MAKE_LOG"], "a") as log:
    log.write(name + "\\n")
'''


def _stage_yaml() -> dict:
    return {"stages": {"make": {
        "cmd": f"{sys.executable} make.py ${{benchmark}}",
        "deps": ["make.py"],
        "params": ["benchmark"],
        "outs": ["data/${benchmark}/benchmark", "models/${benchmark}/model.pt",
                 {"reports/${benchmark}/summary.txt": {"cache": False}}]}}}


def _files(root: Path, *parts: str) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for part in parts
            for p in sorted((root / part).rglob("*")) if p.is_file()}


@pytest.mark.slow          # ~15 dvc and git calls: 15-30 s
def test_a_reviewer_pulls_the_outputs_from_a_named_remote_bit_for_bit_and_reruns_nothing(tmp_path):
    env = {**os.environ, "MAKE_LOG": str(tmp_path / "runs.log"), "DVC_NO_ANALYTICS": "1",
           "DVC_GLOBAL_CONFIG_DIR": str(tmp_path / "dvc_global"),
           "DVC_SYSTEM_CONFIG_DIR": str(tmp_path / "dvc_system"),
           "DVC_SITE_CACHE_DIR": str(tmp_path / "dvc_site")}

    def run(cwd, *cmd):
        r = subprocess.run(list(cmd), cwd=cwd, env=env, capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, f"{' '.join(cmd)}:\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}"
        return r.stdout

    def runs() -> list[str]:
        return (tmp_path / "runs.log").read_text().split()

    # Who ran the study: this repository's dvc settings, the study run for two benchmarks,
    # the second's lock kept beside its report (as reports/gpnet/dvc.lock).
    author = tmp_path / "author"
    author.mkdir()
    run(author, *GIT, "init", "-q")
    run(author, DVC, "init", "-q")
    for name in (".dvc/config", ".gitignore", ".dvcignore"):
        shutil.copyfile(ROOT / name, author / name)
    (author / "make.py").write_text(MAKE)
    (author / "dvc.yaml").write_text(yaml.safe_dump(_stage_yaml(), sort_keys=False))
    (author / "params.yaml").write_text("benchmark: gpnet\n")
    run(author, DVC, "repro", "-q")
    shutil.copyfile(author / "dvc.lock", author / "reports" / "gpnet" / "dvc.lock")
    (author / "params.yaml").write_text("benchmark: procedural\n")
    run(author, DVC, "repro", "-q")
    assert runs() == ["gpnet", "procedural"]
    run(author, *GIT, "add", "-A")
    run(author, *GIT, "commit", "-qm", "the study")
    tracked = run(author, *GIT, "ls-files").split()
    assert "reports/procedural/summary.txt" in tracked and not any(f.startswith(("data/", "models/"))
                                                                   for f in tracked)
    remote = tmp_path / "remote"
    run(author, DVC, "remote", "add", "-d", "myremote", str(remote))
    run(author, DVC, "push", "-q")                    # the root lock's outputs: procedural
    shutil.copyfile(author / "reports" / "gpnet" / "dvc.lock", author / "dvc.lock")
    (author / "params.yaml").write_text("benchmark: gpnet\n")
    run(author, DVC, "push", "-q")                    # and, with its `benchmark:`, the kept lock's
    run(author, *GIT, "checkout", "--", "dvc.lock", "params.yaml")
    assert run(author, *GIT, "status", "--porcelain").split() == ["M", ".dvc/config"]

    # A reviewer: a fresh clone (no data/, no models/, no cache), the remote named, pulled.
    reviewer = tmp_path / "reviewer"
    run(tmp_path, *GIT, "clone", "-q", str(author), str(reviewer))
    assert not (reviewer / "data").exists() and not (reviewer / ".dvc" / "cache").exists()
    run(reviewer, DVC, "remote", "add", "-d", "myremote", str(remote))
    run(reviewer, DVC, "pull", "-q")
    assert _files(reviewer, "data", "models") == _files(author, "data/procedural", "models/procedural")
    assert "up to date" in run(reviewer, DVC, "status")
    run(reviewer, DVC, "repro", "-q")
    assert runs() == ["gpnet", "procedural"]          # nothing retrained

    # The other benchmark's study: its lock and its `benchmark:`, then pull.
    shutil.copyfile(reviewer / "reports" / "gpnet" / "dvc.lock", reviewer / "dvc.lock")
    (reviewer / "params.yaml").write_text("benchmark: gpnet\n")
    run(reviewer, DVC, "pull", "-q")
    assert _files(reviewer, "data/gpnet", "models/gpnet") == _files(author, "data/gpnet", "models/gpnet")
    assert "up to date" in run(reviewer, DVC, "status")
    assert runs() == ["gpnet", "procedural"]
