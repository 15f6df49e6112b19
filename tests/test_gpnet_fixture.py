"""GPNet-simulator's own files and verdicts (../shared/fixtures/gpnet_sim/, see its README).

The fixture holds 8 of GPNet's training objects as GPNet-simulator ships them and 970
grasps labelled by GPNet's unmodified simulator at its protocol pose (contact
midpoint + 15 mm along the gripper z).  The project itself never needs it.
"""
import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
FIXTURE = Path(os.environ.get("L2G_SHARED", ROOT.parent / "shared")) / "fixtures" / "gpnet_sim"
pytestmark = pytest.mark.skipif(not (FIXTURE / "grasps.npz").is_file(),
                                reason=f"GPNet-simulator fixture not found at {FIXTURE}")


#: Agreement with GPNet's verdicts on the fixture's 970 grasps, measured (fast mode):
#: success (status == 0 alike) and exact status.
MEASURED_SUCCESS_AGREEMENT = 959
MEASURED_STATUS_AGREEMENT = 948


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
    n_success, n_same = int(np.sum((status == 0) == (gpnet == 0))), int(np.sum(status == gpnet))
    success, same = n_success / len(gpnet), n_same / len(gpnet)
    with capsys.disabled():
        print(f"\nGPNet fixture: success agreement {n_success}/{len(gpnet)} ({success:.2%}), "
              f"status agreement {n_same}/{len(gpnet)} ({same:.2%}); {int((status == 0).sum())} "
              f"successes vs GPNet's {int((gpnet == 0).sum())}")
    # Pinned to the measured agreement (959 and 948 of 970, fast mode, the pinned
    # pybullet; workers 1 and 2 alike) less one grasp, not to the README's 95 %: two
    # verdicts turned against GPNet's fail it.  (Dropping the hold or the both-finger
    # rule turns 1-3 verdicts *towards* GPNet's, which no lower bound sees:
    # test_hold_phase_* and test_one_finger_* below, and test_sim's at-rest and
    # both-finger tests, catch those.)
    assert n_success >= MEASURED_SUCCESS_AGREEMENT - 1, n_success
    assert n_same >= MEASURED_STATUS_AGREEMENT - 1, n_same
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


# --------------------------------------------------------------------------- hold and both fingers
def _traced_grasp(fixture, i):
    """Fast-mode verdict of fixture grasp i, with per-step (fingers touching, object
    linear velocity, gripper lift) and the index of the step that ends the lift."""
    import pybullet as pb
    from l2g.objects.decompose import simulation_parts
    from l2g.objects.loader import load_object, object_mass
    from l2g.sim import protocol_pose
    from l2g.sim.pool import FAST_SOLVER_ITERATIONS
    from l2g.sim.protocol import LIFT_HEIGHT, fingers_touching, grasp_fast
    from l2g.sim.world import World, object_spec

    urdf = FIXTURE / "urdf" / f"{fixture['shapes'][i]}.urdf"
    spec = object_spec(load_object(urdf), mass=object_mass(urdf), parts=simulation_parts(urdf))
    centre, quat = fixture["centers"][i:i + 1], fixture["quaternions"][i:i + 1]
    trace = []
    with World(spec, FAST_SOLVER_ITERATIONS) as world:
        step = world.step

        def traced_step():
            step()
            c = world.client
            trace.append((fingers_touching(world),
                          np.array(pb.getBaseVelocity(world.object, physicsClientId=c)[0]),
                          float(np.linalg.norm(world.gripper.lift_positions()))))
        world.step = traced_step
        status = grasp_fast(world, protocol_pose(centre, quat)[0], quat[0, [1, 2, 3, 0]])
    lift_end = next(k for k, (_, _, lift) in enumerate(trace) if lift >= LIFT_HEIGHT - 1e-6)
    return status, trace, lift_end


@pytest.mark.parametrize("i", [54, 815])
def test_hold_phase_fails_an_object_flung_out_of_the_grip(fixture, i):
    """Two of GPNet's light objects (< 0.2 g) squeezed upwards out of the fingers during
    the lift: when the lift stops both fingers still touch them, so a verdict taken
    there says success; in the hold that follows the object is in free flight (its
    vertical velocity falls by g dt a step, its horizontal velocity stays), it leaves
    the fingers and the verdict is FALLEN.  (GPNet's slow position-controlled lift, with
    no hold, keeps 815: one of the 11 success disagreements; it finds 54 untouched.)"""
    from l2g.sim import Status
    from l2g.sim.world import GRAVITY, TIME_STEP

    status, trace, end = _traced_grasp(fixture, i)
    assert trace[end][0] == (True, True)                   # touching as the lift ends
    hold = [v for _, v, _ in trace[end:]]
    assert len(hold) >= 4, "no hold phase after the lift"
    dv = np.diff(np.array(hold), axis=0)
    np.testing.assert_allclose(dv[:, 2], GRAVITY * TIME_STEP, atol=0.002)    # free fall
    np.testing.assert_allclose(dv[:, :2], 0.0, atol=0.002)
    assert trace[-1][0] == (False, False)
    assert status == Status.FALLEN


def test_one_finger_left_touching_is_not_a_success(fixture):
    """Fixture grasp 702 (a 76 mg object): both fingers hold it through the lift, then
    it turns away from the second finger during the hold and hangs on the first alone.
    Success needs both fingers: FALLEN (GPNet, with no hold, says success)."""
    from l2g.sim import Status

    status, trace, end = _traced_grasp(fixture, 702)
    assert trace[end][0] == (True, True)
    assert trace[-1][0] == (True, False)
    assert status == Status.FALLEN
