"""Command line interface: ``python -m l2g COMMAND ...`` (or the ``l2g`` script).

Commands
--------
simulate   label grasps with the GPNet-protocol simulator::

    python -m l2g simulate --object MESH_OR_URDF --grasps IN.npz --out OUT.npz [--workers N]
                           [--offset METRES] [--mode fast|reference]
                           [--backend local|ray] [--ray-address ADDRESS]

    IN.npz: ``centers`` (N, 3) contact midpoints (as ``predict`` writes them) and
    ``quaternions`` (N, 4, w x y z) in the object's frame (the object resting on
    z = 0), optional ``widths`` (N,) (accepted, not used: the gripper always starts
    fully open).  Each grasp is simulated at GPNet's protocol pose, the centre moved
    ``--offset`` metres (default 0.015) along the gripper z axis; ``--offset 0``
    simulates the poses exactly as given (like GPNet-simulator's pose files).  The
    object is simulated as its convex decomposition: a URDF's collision OBJ parts
    (GPNet-simulator's files are read as they are), a mesh's ``<stem>_vhacd.obj``,
    an OBJ's own ``o`` parts, else V-HACD's.  When ``--object`` is a folder of objects,
    IN.npz also holds ``shapes`` (N,) strings: each grasp's object file stem.
    OUT.npz: ``status`` (N,) int8 (0 success, 1 collides with ground, 2 collides with
    object, 3 untouched, 5 fallen, 6 timeout) and ``success`` (N,) bool.

predict    grasps for a point cloud with a trained model (L2G or GPNet)::

    python -m l2g predict --cloud FILE [--model CHECKPOINT] --out GRASPS.npz [--html VIEW.html] [--top K]
                          [--remove-table]

    FILE: .npy / .ply / .pcd / .xyz holding one partial view of a single object, (N, 3)
    points, N >= 32, in the benchmark's frame: metres, z up, the table plane at z = 0,
    the object roughly centred in x, y (as ``examples/*.npy``).  A cloud spanning more
    than 1 unit is refused (millimetres?); ``--remove-table`` drops the table's points
    (z <= 2 mm), else more than 5 % of them get a warning, as do points over 1 cm below
    the table (z down? a camera-frame cloud?) (``warning: ...`` on stderr; the grasps are
    still computed).  A centroid over 5 cm from the z axis is recentred: predicted moved
    onto the axis, the grasps moved back (one warning line says by how much).  No grasp
    at all comes with one warning line saying why (exit status 0).  GRASPS.npz:
    ``centers``, ``quaternions`` (w, x, y, z), ``widths``, ``contacts`` (N, 2, 3),
    ``scores``, sorted by score, in the input's frame: usable as IN.npz of ``simulate``.
    Without ``--model``:
    models/procedural/l2g_deco_seed0.pt when `dvc repro` has trained it, else release/procedural/l2g_deco.pt, the
    git-tracked copy (the ``release@l2g_deco`` stage; GPNet-PointNet++: release/procedural/gpnet_pointnet2.pt).

demo       ``predict`` on a shipped example cloud, no `dvc repro` needed::

    python -m l2g demo [--cloud FILE] [--model CHECKPOINT] [--out DIR]

    writes DIR/grasps.npz and DIR/grasps.html (default DIR: demo/) for examples/mug.npy
    and prints the paths, the number of grasps and the time taken.

gpnet-splits  write GPNet's train / test split files into a GPNet-simulator ``gpnet_data/``
    folder (the ``gpnet`` benchmark reads them; :mod:`l2g.objects.splits`)::

    python -m l2g gpnet-splits DIR [--overwrite]

Bad input (a missing file or key, wrong shapes, NaN, non-unit quaternions, unknown
shape names, an object that does not load) prints one line ``error: ...`` on stderr
and exits with status 2.

Each command is a ``_add_<name>`` function that declares its arguments and a
``_run_<name>`` function that does the work; add new commands the same way.
"""
from __future__ import annotations

import argparse
import pathlib
import sys

import numpy as np

from l2g import atomic


class UsageError(ValueError):
    """Bad command line input (reported as one ``error:`` line, exit status 2)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line instead of usage + message
        raise UsageError(f"{self.prog}: {message}")


# --------------------------------------------------------------------------- simulate
def _add_simulate(sub) -> None:
    p = sub.add_parser("simulate", help="label grasps with the GPNet-protocol simulator",
                       description="Simulate grasps (GPNet protocol) and write their statuses.")
    p.add_argument("--object", required=True, type=pathlib.Path,
                   help="object file (.urdf, .obj, .stl, .ply) or a folder of them")
    p.add_argument("--grasps", required=True, type=pathlib.Path,
                   help="input .npz: centers, quaternions [, widths] [, shapes]")
    p.add_argument("--out", required=True, type=pathlib.Path, help="output .npz: status, success")
    p.add_argument("--workers", type=int, default=1,
                   help="processes (default 1; with --backend ray: a local Ray instance's CPUs)")
    p.add_argument("--backend", choices=("local", "ray"), default="local",
                   help="local processes (default) or Ray tasks (the cluster at --ray-address or "
                        "$RAY_ADDRESS, else a local Ray instance); the statuses are the same")
    p.add_argument("--ray-address", default=None, metavar="ADDRESS",
                   help="the Ray cluster for --backend ray (host:port, ray://host:port or auto)")
    p.add_argument("--mode", choices=("fast", "reference"), default="fast",
                   help="fast (default) or GPNet's slower reference procedure")
    p.add_argument("--offset", type=float, default=None, metavar="METRES",
                   help="move the centres this far along the gripper z before simulating "
                        "(GPNet's protocol: 0.015, the default; 0 = as given; at most 0.05)")
    p.set_defaults(func=_run_simulate)


def _read_grasps(path: pathlib.Path) -> dict[str, np.ndarray]:
    if not path.is_file():
        raise UsageError(f"{path}: no such file")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {key: data[key] for key in data.files}
    except Exception as exc:  # zipfile, pickle and format errors alike
        raise UsageError(f"{path}: cannot read grasps ({type(exc).__name__}: {exc})") from None
    for key in ("centers", "quaternions"):
        if key not in arrays:
            raise UsageError(f"{path}: missing array {key!r} (has {sorted(arrays)})")
    for key in ("centers", "quaternions", "widths"):
        if key in arrays and not np.issubdtype(arrays[key].dtype, np.number):
            raise UsageError(f"{path}: {key!r} must be numeric, got dtype {arrays[key].dtype}")
    return arrays


def _load_objects(obj: pathlib.Path, arrays: dict, grasps: pathlib.Path):
    """(meshes by name, masses by name, convex parts by name, shapes (N,)) for the grasps."""
    from l2g.objects.decompose import simulation_parts
    from l2g.objects.loader import load_object, load_object_folder, object_mass

    n = len(arrays["centers"])
    if obj.is_dir():
        if "shapes" not in arrays:
            raise UsageError(f"{grasps}: missing array 'shapes' (needed when --object is a folder)")
        shapes = arrays["shapes"]
        if shapes.dtype.kind not in "US":
            raise UsageError(f"{grasps}: 'shapes' must hold strings, got dtype {shapes.dtype}")
        shapes = shapes.astype(str)
        if shapes.shape != (n,):
            raise UsageError(f"{grasps}: 'shapes' must have shape ({n},), got {shapes.shape}")
        files = load_object_folder(obj)
        names = sorted(set(shapes.tolist()))
        unknown = [s for s in names if s not in files]
        if unknown:
            raise UsageError(f"{grasps}: unknown shape {unknown[0]!r} (no such object in {obj})")
        meshes = {s: load_object(files[s]) for s in names}
        masses = {s: object_mass(files[s]) for s in names}
        parts = {s: simulation_parts(files[s]) for s in names}
        return meshes, masses, parts, shapes
    if not obj.exists():
        raise UsageError(f"{obj}: no such file or folder")
    return ({"object": load_object(obj)}, {"object": object_mass(obj)},
            {"object": simulation_parts(obj)}, np.full(n, "object"))


def _run_simulate(args) -> int:
    from l2g.sim import PROTOCOL_OFFSET, Status, check_offset, simulate_shapes
    from l2g.sim.backend import BackendError

    if args.workers < 1:
        raise UsageError(f"--workers must be at least 1, got {args.workers}")
    try:
        offset = check_offset(PROTOCOL_OFFSET if args.offset is None else args.offset)
    except ValueError as exc:
        raise UsageError(f"--{exc}") from None
    arrays = _read_grasps(args.grasps)
    meshes, masses, parts, shapes = _load_objects(args.object, arrays, args.grasps)
    try:
        status = simulate_shapes(meshes, shapes, arrays["centers"], arrays["quaternions"],
                                 arrays.get("widths"), masses=masses, workers=args.workers,
                                 progress=sys.stderr.isatty(), mode=args.mode, parts=parts,
                                 offset=offset, backend=args.backend, ray_address=args.ray_address)
    except BackendError as exc:
        raise UsageError(str(exc)) from None
    success = status == Status.SUCCESS
    with atomic.atomic_path(args.out) as tmp, open(tmp, "wb") as f:
        np.savez(f, status=status, success=success)
    print(f"simulated {len(status)} grasps: {int(success.sum())} successful -> {args.out}")
    return 0


# --------------------------------------------------------------------------- gpnet-splits
def _add_gpnet_splits(sub) -> None:
    p = sub.add_parser("gpnet-splits", help="write GPNet's train/test split files into a gpnet_data/ folder",
                       description="Write train_set.csv (196 objects) and test_set.csv (GPNet's 30 test "
                                   "objects) into GPNet-simulator's gpnet_data/ folder.")
    p.add_argument("folder", type=pathlib.Path, help="GPNet-simulator's gpnet_data/ (with urdf/)")
    p.add_argument("--overwrite", action="store_true", help="replace existing split files")
    p.set_defaults(func=_run_gpnet_splits)


def _run_gpnet_splits(args) -> int:
    from l2g.objects.splits import write_gpnet_splits
    n_train, n_test = write_gpnet_splits(args.folder, overwrite=args.overwrite)
    print(f"{args.folder}: train_set.csv ({n_train} objects), test_set.csv ({n_test} objects)")
    return 0


# --------------------------------------------------------------------------- main
def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="l2g", description="Learning2Grasp reproduction tools.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    _add_simulate(sub)
    _add_gpnet_splits(sub)
    from l2g.inference import add_demo_parser, add_predict_parser
    add_predict_parser(sub)
    add_demo_parser(sub)
    return parser


def _error(message: str) -> None:
    print("error: " + " ".join(message.split()), file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    """Run a command; returns the exit status (0 ok, 2 bad input)."""
    try:
        args = build_parser().parse_args(argv)
        return args.func(args)
    except (ValueError, OSError) as exc:
        _error(str(exc))
        return 2
    except Exception as exc:  # never a traceback: whatever it is, name it on one line
        _error(f"{type(exc).__name__}: {exc}")
        return 2
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
