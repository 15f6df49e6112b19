"""``python -m l2g simulate`` end to end, and its one-line errors on bad input."""
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from l2g.geometry import contacts_to_grasp

# contacts of: top-down across the narrow side (success), in the air beside it
# (untouched), fingers sunk into the plane beside it (collides with the ground); each
# simulated at GPNet's protocol pose, 15 mm above the contacts' midpoint
C1 = np.array([[-0.02, 0, 0.045], [0.13, 0, 0.045], [0.13, 0, 0.0]])
C2 = C1 + [0.04, 0, 0]
EXPECTED = [0, 3, 1]


def _run(*args):
    return subprocess.run([sys.executable, "-m", "l2g", "simulate", *map(str, args)],
                          capture_output=True, text=True, timeout=120)


def _in_process(capsys, *args):
    """``python -m l2g simulate ARGS`` run by l2g.cli.main here: its status and stderr."""
    from l2g.cli import main

    capsys.readouterr()
    try:
        code = main(["simulate", *map(str, args)])
    except SystemExit as exc:          # argparse's own exits
        code = exc.code
    return subprocess.CompletedProcess(args, code, "", capsys.readouterr().err)


def _assert_error(proc, *words):
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr
    assert "Traceback" not in proc.stderr
    for word in words:
        assert word in lines[0], lines[0]


@pytest.fixture(scope="module")
def case(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    objects = d / "objects"
    objects.mkdir()
    box = trimesh.creation.box((0.04, 0.06, 0.08))
    box.apply_translation([0, 0, 0.04])
    box.export(objects / "cuboid.obj")
    cube = trimesh.creation.box((0.08, 0.08, 0.08))
    cube.apply_translation([0, 0, 0.04])
    cube.export(objects / "cube.obj")
    (objects / "broken.obj").write_text("this is not a mesh\n")
    centers, quats, widths = contacts_to_grasp(C1, C2, np.zeros(3))
    good = d / "in.npz"
    np.savez(good, centers=centers, quaternions=quats, widths=widths)
    return d, objects, centers, quats, widths, good


def test_simulate_one_object(case):
    d, objects, *_, good = case
    out = d / "out" / "labels.npz"
    proc = _run("--object", objects / "cuboid.obj", "--grasps", good, "--out", out)
    assert proc.returncode == 0, proc.stderr
    with np.load(out) as res:
        np.testing.assert_array_equal(res["status"], EXPECTED)
        np.testing.assert_array_equal(res["success"], [True, False, False])


def test_offset_zero_simulates_the_poses_as_given(case):
    d, objects, centers, quats, widths, _ = case
    # the protocol poses themselves, simulated with --offset 0, give the same verdicts
    posed = d / "posed.npz"
    np.savez(posed, centers=centers + [0, 0, 0.015], quaternions=quats)
    out = d / "posed_out.npz"
    proc = _run("--object", objects / "cuboid.obj", "--grasps", posed, "--out", out, "--offset", 0)
    assert proc.returncode == 0, proc.stderr
    with np.load(out) as res:
        np.testing.assert_array_equal(res["status"], EXPECTED)
    # ... while the contact midpoints as given put the fingers of the last one deeper
    # in the plane and the first one's palm 1.5 cm lower
    deep = d / "deep.npz"
    np.savez(deep, centers=centers - [0, 0, 0.035], quaternions=quats)
    proc = _run("--object", objects / "cuboid.obj", "--grasps", deep, "--out", out, "--offset", 0)
    assert proc.returncode == 0, proc.stderr
    with np.load(out) as res:
        assert res["status"][2] == 1 and res["status"][1] == 1   # both now in the ground
    for bad in ("-0.01", "0.06", "nan"):
        _assert_error(_run("--object", objects / "cuboid.obj", "--grasps", posed, "--out",
                           d / "never_offset.npz", "--offset", bad), "offset")
    assert not (d / "never_offset.npz").exists()


def test_simulate_folder_with_shapes(case):
    d, objects, centers, quats, widths, _ = case
    grasps = d / "shapes.npz"
    np.savez(grasps, centers=np.vstack([centers, centers]), quaternions=np.vstack([quats, quats]),
             shapes=np.array(["cuboid"] * 3 + ["cube"] * 3))
    out = d / "out_folder.npz"
    proc = _run("--object", objects, "--grasps", grasps, "--out", out, "--workers", 2)
    assert proc.returncode == 0, proc.stderr
    with np.load(out) as res:
        # the 8 cm cube is just inside the open gripper: its top-down grasp works too
        np.testing.assert_array_equal(res["status"], EXPECTED + [0, 3, 1])


def _bad_npz(d, name, **arrays):
    path = d / f"{name}.npz"
    np.savez(path, **arrays)
    return path


def test_bad_inputs(case, capsys):
    d, objects, centers, quats, widths, good = case
    obj = objects / "cuboid.obj"
    out = d / "never.npz"
    checks = [
        (("--object", obj, "--grasps", _bad_npz(d, "nokey", centers=centers), "--out", out),
         ("quaternions",)),
        (("--object", obj, "--grasps", _bad_npz(d, "shape", centers=centers[:, :2],
                                                quaternions=quats), "--out", out),
         ("centers", "shape")),
        (("--object", obj, "--grasps", _bad_npz(d, "nan", centers=np.full_like(centers, np.nan),
                                                quaternions=quats), "--out", out),
         ("NaN",)),
        (("--object", obj, "--grasps", _bad_npz(d, "unit", centers=centers,
                                                quaternions=quats * 1.01), "--out", out),
         ("unit",)),
        (("--object", objects, "--grasps", _bad_npz(d, "unknown", centers=centers,
                                                    quaternions=quats,
                                                    shapes=np.array(["cuboid", "sphere", "cube"])),
          "--out", out),
         ("sphere",)),
        (("--object", objects, "--grasps", good, "--out", out), ("shapes",)),
        (("--object", objects / "broken.obj", "--grasps", good, "--out", out), ("broken.obj",)),
        (("--object", objects / "missing.obj", "--grasps", good, "--out", out), ("missing.obj",)),
        (("--object", obj, "--grasps", d / "missing.npz", "--out", out), ("missing.npz",)),
        (("--object", obj, "--grasps", obj, "--out", out), ("cuboid.obj",)),
        (("--object", obj, "--grasps", good, "--out", out, "--workers", 0), ("workers",)),
        (("--object", obj, "--grasps", good), ("--out",)),
    ]
    # The first case as a user meets it (a process, its exit code and stderr); the rest
    # through the same entry point in this process (a process each costs ~1.5 s).
    _assert_error(_run(*checks[0][0]), *checks[0][1])
    for args, words in checks[1:]:
        _assert_error(_in_process(capsys, *args), *words)
    assert not out.exists()


def test_in_process_main_returns_status(case, capsys):
    from l2g.cli import main

    d, objects, *_, good = case
    assert main(["simulate", "--object", str(objects / "cuboid.obj"), "--grasps", str(good),
                 "--out", str(d / "inproc.npz")]) == 0
    assert main(["simulate", "--object", str(objects / "nope.obj"), "--grasps", str(good),
                 "--out", str(d / "inproc.npz")]) == 2
    assert capsys.readouterr().err.startswith("error: ")


def test_ray_backend_errors_are_one_line(case):
    d, objects, *_, good = case
    proc = _run("--object", objects / "cuboid.obj", "--grasps", good, "--out", d / "o.npz",
                "--backend", "ray", "--ray-address", "127.0.0.1:9")
    _assert_error(proc, "no Ray cluster reachable at '127.0.0.1:9'")
