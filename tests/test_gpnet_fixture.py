"""GPNet-simulator's own files and verdicts (../shared/fixtures/gpnet_sim/, see its README).

The fixture holds 8 of GPNet's training objects as GPNet-simulator ships them and 970
grasps labelled by GPNet's unmodified simulator at its protocol pose (contact
midpoint + 15 mm along the gripper z).  The project itself never needs it.
"""
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
FIXTURE = ROOT.parent / "shared" / "fixtures" / "gpnet_sim"
pytestmark = pytest.mark.skipif(not (FIXTURE / "grasps.npz").is_file(),
                                reason=f"GPNet-simulator fixture not found at {FIXTURE}")


@pytest.fixture(scope="module")
def fixture():
    with np.load(FIXTURE / "grasps.npz") as d:
        return {k: d[k] for k in d.files}


def test_gpnet_files_load_as_they_are():
    from l2g.objects.loader import load_collision_parts, load_object, object_mass, read_obj_parts
    urdf = FIXTURE / "urdf" / "128ecbc10df5b05d96eaf1340564a4de.urdf"
    assert urdf.read_text().startswith("\n")                  # blank line before <?xml
    mesh = load_object(urdf)
    parts = load_collision_parts(urdf)
    assert len(parts) == len(read_obj_parts(FIXTURE / "processed" / f"{urdf.stem}.obj")) == 56
    assert 0 < object_mass(urdf) < 0.01 and len(mesh.faces) > 0


def test_simulate_agrees_with_gpnet_verdicts(fixture, tmp_path, capsys):
    from l2g.cli import main
    grasps, out = tmp_path / "grasps.npz", tmp_path / "out.npz"
    np.savez(grasps, centers=fixture["centers"], quaternions=fixture["quaternions"],
             widths=fixture["widths"], shapes=fixture["shapes"])
    assert main(["simulate", "--object", str(FIXTURE / "urdf"), "--grasps", str(grasps),
                 "--out", str(out), "--workers", "2"]) == 0
    with np.load(out) as res:
        status = res["status"]
    gpnet = fixture["status"]
    success = np.mean((status == 0) == (gpnet == 0))
    same = np.mean(status == gpnet)
    with capsys.disabled():
        print(f"\nGPNet fixture: success agreement {success:.1%}, status agreement {same:.1%} "
              f"of {len(gpnet)} grasps ({int((status == 0).sum())} successes vs GPNet's "
              f"{int((gpnet == 0).sum())})")
    assert success >= 0.95
    assert same >= 0.90
    # at the contact midpoints (no offset) far fewer of GPNet's successes survive
    assert main(["simulate", "--object", str(FIXTURE / "urdf"), "--grasps", str(grasps),
                 "--out", str(out), "--offset", "0", "--workers", "2"]) == 0
    with np.load(out) as res:
        deep = res["status"]
    assert np.mean((deep == 0) == (gpnet == 0)) < success - 0.05


def _gpnet_data(tmp_path) -> Path:
    """A gpnet_data/ folder of the fixture's objects, 6 train / 2 test."""
    root = tmp_path / "gpnet_data"
    root.mkdir()
    (root / "urdf").symlink_to(FIXTURE / "urdf")
    (root / "processed").symlink_to(FIXTURE / "processed")
    names = sorted(p.stem for p in (FIXTURE / "urdf").glob("*.urdf"))
    (root / "train_set.csv").write_text("".join(f"{n}\n" for n in names[:6]))
    (root / "test_set.csv").write_text("".join(f"{n}\n" for n in names[6:]))
    return root


def test_tiny_benchmark_from_gpnet_objects(tmp_path):
    from l2g.config import load_params
    from l2g.data.layout import GPNetData
    from l2g.data.prepare import prepare_benchmark
    from l2g.objects.loader import load_collision_parts, read_obj_parts

    src = _gpnet_data(tmp_path)
    smoke = load_params(ROOT / "params.yaml", scale="smoke").prepare
    p = replace(smoke, n_train=6, n_test=2, n_shift=1, pairs_per_object=3, train_views=1,
                test_views=1, workers=1, objects=str(src))
    table = prepare_benchmark(tmp_path / "bench", p, seed=0, progress=False)
    data = GPNetData(tmp_path / "bench")
    assert data.train_shapes == sorted(p.stem for p in (FIXTURE / "urdf").glob("*.urdf"))[:6]
    assert len(data.test_shapes) == 2 and len(data.shift_shapes) == 1
    objects = tmp_path / "bench" / "objects"
    for name in data.train_shapes + data.test_shapes:
        # the simulator uses GPNet's parts as given; the URDF's mass is kept
        given = read_obj_parts(FIXTURE / "processed" / f"{name}.obj")
        ours = load_collision_parts(objects / f"{name}.urdf")
        assert len(ours) == len(given)
        row = table.set_index("name").loc[name]
        assert row["parts"] == len(given) and row["candidates"] > 0
        assert data.grasps(name)["success"].shape == (row["candidates"],)
    assert table.set_index("name").loc["cylinder007", "category"] == "cylinder"


def test_bad_object_sources_name_the_path(tmp_path):
    from l2g.objects.catalog import benchmark_objects
    with pytest.raises(ValueError, match="nowhere.*no such folder"):
        benchmark_objects(0, 1, 1, 0, objects=str(tmp_path / "nowhere"))
    with pytest.raises(ValueError, match="train_set.csv: no such split file"):
        benchmark_objects(0, 1, 1, 0, objects=str(tmp_path))
    with pytest.raises(ValueError, match="shift_objects.*nothing"):
        benchmark_objects(0, 0, 0, 1, shift_objects=str(tmp_path / "nothing"))
