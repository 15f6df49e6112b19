"""Simulation backends (l2g.sim.backend): Ray gives the local pool's verdicts and files byte for
byte, a Ray worker killed mid-run loses and duplicates nothing, an interrupted `prepare`
resumes where it stopped, and the local backend never imports Ray.

One Ray instance serves the module: the cluster at $RAY_ADDRESS when set, else a local
instance of 2 CPUs started here (and stopped at the end).
"""
import hashlib
import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import trimesh

from l2g.config import load_params
from l2g.data import prepare as prep
from l2g.data.annotation import sample_antipodal
from l2g.sim import backend, protocol_pose, simulate_shapes

ROOT = Path(__file__).resolve().parents[1]


def digest(root: Path) -> dict:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def ray_instance():
    ray = pytest.importorskip("ray")
    joined = ray.is_initialized()
    backend.connect(workers=2)
    yield ray
    if not joined:
        backend.shutdown()


@pytest.fixture(scope="module")
def mix():
    """Antipodal candidates on three simple objects (several chunks each), jittered so
    that every kind of verdict shows up."""
    meshes = {"box": trimesh.creation.box((0.04, 0.06, 0.08)),
              "cylinder": trimesh.creation.cylinder(0.03, 0.1, sections=24),
              "flat": trimesh.creation.box((0.12, 0.09, 0.03))}
    shapes, centers, quats = [], [], []
    rng = np.random.default_rng(0)
    for name, mesh in meshes.items():
        mesh.apply_translation([0, 0, -mesh.bounds[0, 2]])
        cand = sample_antipodal(mesh, np.random.default_rng(len(name)), 12)
        shapes += [name] * len(cand["centers"])
        centers.append(cand["centers"] + rng.normal(0, 0.004, cand["centers"].shape))
        quats.append(cand["quats"])
    shapes, centers, quats = np.array(shapes), np.concatenate(centers), np.concatenate(quats)
    order = rng.permutation(len(shapes))          # objects interleaved, as in an evaluation
    reference = simulate_shapes(meshes, shapes[order], centers[order], quats[order], workers=1, progress=False)
    assert len(np.unique(reference)) >= 3 and len(reference) > 3 * 64
    return meshes, shapes[order], centers[order], quats[order], reference


def _tiny_prepare():
    smoke = load_params(ROOT / "params.yaml", scale="smoke").prepare
    return replace(smoke, n_train=3, n_test=2, n_shift=1, pairs_per_object=4, train_views=2, test_views=1, workers=1)


RAY = load_params(ROOT / "params.yaml", overrides={"simulation.backend": "ray"}).simulation


@pytest.fixture(scope="module")
def tiny_local(tmp_path_factory):
    """The tiny benchmark written by the local backend in this process (today's path)."""
    root = tmp_path_factory.mktemp("local") / "benchmark"
    table = prep.prepare_benchmark(root, _tiny_prepare(), seed=3, progress=False)
    return digest(root), table


def test_ray_gives_the_local_verdicts(ray_instance, mix):
    meshes, shapes, centers, quats, reference = mix
    two = simulate_shapes(meshes, shapes, centers, quats, workers=2, progress=False)
    on_ray = simulate_shapes(meshes, shapes, centers, quats, workers=2, progress=False, backend="ray")
    np.testing.assert_array_equal(two, reference)
    np.testing.assert_array_equal(on_ray, reference)
    # one task at a time (a single worker's order), results as they finish: the same
    from l2g.sim.pool import CHUNK, _init_worker, _run_chunk
    from l2g.sim.world import object_spec
    specs = {n: object_spec(m) for n, m in meshes.items()}
    posed = protocol_pose(centers, quats)        # as simulate_shapes sends them
    tasks = [(n, idx[i:i + CHUNK], posed[idx[i:i + CHUNK]], quats[idx[i:i + CHUNK]], "fast", True)
             for n in specs for idx in [np.flatnonzero(shapes == n)] for i in range(0, len(idx), CHUNK)]
    out = np.full(len(shapes), -1, np.int16)
    for _, (index, status) in backend.run_tasks(_run_chunk, tasks[::-1], backend="ray", initializer=_init_worker,
                                                shared=specs, max_in_flight=1):
        out[index] = status
    np.testing.assert_array_equal(out, reference)


def test_a_killed_worker_loses_and_duplicates_nothing(ray_instance, mix, tmp_path, monkeypatch):
    meshes, shapes, centers, quats, reference = mix
    marker = tmp_path / "crashed"
    monkeypatch.setattr(backend, "_CRASH_ONCE", str(marker))
    # simulate_shapes raises on a grasp simulated twice or never
    on_ray = simulate_shapes(meshes, shapes, centers, quats, workers=2, progress=False, backend="ray")
    assert marker.exists()                     # a worker died mid-run (its task was retried)
    np.testing.assert_array_equal(on_ray, reference)


def test_ray_prepare_is_byte_identical_even_after_a_killed_worker(ray_instance, tiny_local, tmp_path, monkeypatch):
    files, table = tiny_local
    marker = tmp_path / "crashed"
    monkeypatch.setattr(backend, "_CRASH_ONCE", str(marker))
    on_ray = prep.prepare_benchmark(tmp_path / "benchmark", replace(_tiny_prepare(), workers=2), seed=3,
                                    progress=False, simulation=RAY)
    assert marker.exists()
    assert digest(tmp_path / "benchmark") == files
    assert on_ray.drop(columns=["source"]).equals(table.drop(columns=["source"]))
    assert not (tmp_path / ".benchmark.partial").exists()       # the progress goes once complete


def test_an_interrupted_prepare_resumes_and_writes_the_same_bytes(tiny_local, tmp_path, monkeypatch):
    files, table = tiny_local
    root = tmp_path / "benchmark"
    p = _tiny_prepare()
    done = []

    def stop_after_two(name):
        done.append(name)
        if len(done) == 2:
            raise KeyboardInterrupt("stopped")
    monkeypatch.setattr(prep, "_object_done", stop_after_two)
    with pytest.raises(KeyboardInterrupt):
        prep.prepare_benchmark(root, p, seed=3, progress=False)
    progress = tmp_path / ".benchmark.partial"
    assert sorted(f.stem for f in progress.glob("*.json")) == sorted(done)
    monkeypatch.setattr(prep, "_object_done", lambda name: None)

    # DVC empties a stage's outputs before it reruns it; the progress lies beside them
    import shutil
    shutil.rmtree(root)
    ran = []
    job = prep._object_job
    monkeypatch.setattr(prep, "_object_job", lambda j: ran.append(j["name"]) or job(j))
    again = prep.prepare_benchmark(root, p, seed=3, progress=False)
    assert len(ran) == len(again) - 2 and not set(ran) & set(done)      # only the objects not finished
    assert digest(root) == files
    assert again.drop(columns=["source"]).equals(table.drop(columns=["source"]))
    assert not progress.exists()

    # a changed parameter never reuses stale work: interrupted again, rerun with more pairs
    done.clear()
    monkeypatch.setattr(prep, "_object_done", stop_after_two)
    with pytest.raises(KeyboardInterrupt):
        prep.prepare_benchmark(root, p, seed=3, progress=False)
    monkeypatch.setattr(prep, "_object_done", lambda name: None)
    ran.clear()
    more = prep.prepare_benchmark(root, replace(p, pairs_per_object=5), seed=3, progress=False)
    assert sorted(ran) == sorted(more["name"])


def test_fingerprint_covers_every_field_and_the_bytes():
    job = {"name": "a", "split": "train", "mesh": b"v 0 0 0\n", "parts": None, "mass": 0.1, "n_pairs": 4,
           "n_views": 2, "seed": 3, "index": 0}
    base = prep.job_fingerprint(job)
    for key, value in [("mesh", b"v 0 0 1\n"), ("parts", b""), ("mass", 0.2), ("n_pairs", 5), ("n_views", 3),
                       ("seed", 4), ("index", 1), ("split", "test")]:
        assert prep.job_fingerprint({**job, key: value}) != base, key


def test_the_local_backend_never_imports_ray():
    code = """
import sys
import numpy as np, trimesh
import l2g.data.prepare
from l2g.geometry import contacts_to_grasp
from l2g.sim import simulate_shapes
from l2g.sim.backend import run_tasks
mesh = trimesh.creation.box((0.04, 0.06, 0.08)); mesh.apply_translation([0, 0, 0.04])
c, q, _ = contacts_to_grasp(np.array([[-0.02, 0, 0.045]] * 70), np.array([[0.02, 0, 0.045]] * 70), np.zeros(70))
assert (simulate_shapes({"a": mesh}, ["a"] * 70, c, q, workers=1, progress=False) == 0).all()
assert sorted(run_tasks(abs, [-1, -2, -3], workers=2)) == [(0, 1), (1, 2), (2, 3)]   # the pool
print(sorted(m for m in sys.modules if m == "ray" or m.startswith("ray.")))
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == "[]"


def test_backend_errors_are_one_line(monkeypatch):
    with pytest.raises(ValueError, match="unknown simulation backend 'dask'"):
        backend.check_backend("dask")
    with pytest.raises(ValueError, match="backend"):
        simulate_shapes({"a": None}, [], np.zeros((0, 3)), np.zeros((0, 4)), backend="dask")
    monkeypatch.setitem(sys.modules, "ray", None)            # as if Ray were not installed
    with pytest.raises(backend.BackendError, match="Ray cannot be imported.*pip install") as err:
        backend.connect(2)
    assert "\n" not in str(err.value)
    with pytest.raises(backend.BackendError, match="no Ray cluster reachable at '127.0.0.1:9'") as err:
        backend._check_reachable("127.0.0.1:9")
    assert "\n" not in str(err.value)
    with pytest.raises(backend.BackendError, match="should be host:port"):
        backend._check_reachable("nowhere")


def test_the_backend_is_in_no_stage_params():
    """The backend changes no byte, so switching it must rerun nothing: no stage of dvc.yaml
    lists the `simulation` group (and dvc.lock stays valid)."""
    import yaml
    stages = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]
    for name, stage in stages.items():
        body = stage.get("do", stage)
        for key in body.get("params", []):
            assert not str(key).startswith("simulation"), (name, key)
    assert "simulation" not in json.dumps(yaml.safe_load((ROOT / "dvc.lock").read_text()))


def test_a_dead_local_worker_stops_the_run_in_one_line():
    """A pool worker killed mid-run (here: its task exits the process) must end the run
    with one line, not leave it waiting forever for the lost result."""
    import os
    with pytest.raises(backend.BackendError, match="worker process died") as err:
        list(backend.run_tasks(os._exit, [1, 1, 1], workers=2))
    assert "\n" not in str(err.value)


def test_a_cluster_without_cpus_is_an_error_not_a_hang(monkeypatch):
    class NoCPUs:            # a head started with --num-cpus 0 and no worker yet
        @staticmethod
        def cluster_resources():
            return {"memory": 1e9}
    monkeypatch.setattr(backend, "connect", lambda workers, address: NoCPUs)
    with pytest.raises(backend.BackendError, match="no CPUs"):
        list(backend.run_tasks(abs, [-1, -2], backend="ray"))


def test_the_store_reuses_only_intact_objects_and_places_them_once(tmp_path):
    """A marker over files that no longer hold the bytes it lists (a machine that went
    down before its writes reached the disk) is not reused; placing an object twice (a
    run interrupted after placing, rerun on the same folder) leaves no stray files."""
    store = prep._Progress(tmp_path / "benchmark")
    result = {"row": {"name": "a", "candidates": 2},
              "files": {"annotations/a_c.npy": b"centres", "images/a/render0.exr": b"depth"}}
    store.put("a", "fp", result)
    assert store.row("a", "fp") == result["row"] and store.row("a", "other") is None
    root = tmp_path / "benchmark"
    for _ in range(2):
        store.place("a", root)
    assert sorted(p.relative_to(root).as_posix() for p in root.rglob("*") if p.is_file()) == \
        ["annotations/a_c.npy", "images/a/render0.exr"]
    assert (root / "annotations" / "a_c.npy").read_bytes() == b"centres"
    (store.dir / "a" / "images" / "a" / "render0.exr").write_bytes(b"dep")      # truncated
    assert store.row("a", "fp") is None
    store.put("a", "fp", result)
    (store.dir / "a" / "annotations" / "a_c.npy").unlink()                     # lost
    assert store.row("a", "fp") is None


def test_the_fingerprint_covers_the_code_and_the_libraries(monkeypatch):
    job = {"name": "a", "split": "train", "mesh": b"v 0 0 0\n", "parts": None, "mass": 0.1, "n_pairs": 4,
           "n_views": 2, "seed": 3, "index": 0}
    base = prep.job_fingerprint(job)
    assert "open3d" in prep._LIBRARIES            # the depth renderer and the ray caster
    prep._code_digest.cache_clear()
    monkeypatch.setattr(prep, "_LIBRARIES", prep._LIBRARIES[:-1])
    try:
        assert prep.job_fingerprint(job) != base
    finally:
        prep._code_digest.cache_clear()
