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

compare    two evaluated runs side by side from the committed CSVs (no model or data needed)::

    python -m l2g compare [--benchmark NAME] [--split test|shift] [--metric M] [--root DIR] A B

    A, B: ``RUN`` (every seed evaluated), ``RUN_seedK`` or either after ``VARIANT/`` (a
    folder of ``reports/<benchmark>/variants/``).  Reads ``reports/<benchmark>/[variants/
    <variant>/]eval/<run>_seed<k>_<split>.csv`` and ``.../train/<method>/<run>_seed<k>.csv``;
    prints each run's seeds, epochs and views without a grasp, then per metric and top k %
    each run's mean, A - B and its 95 % bootstrap interval (:func:`l2g.claims.compare_runs`).

Bad input (a missing file or key, wrong shapes, NaN, non-unit quaternions, unknown
shape names, an object that does not load) prints one line ``error: ...`` on stderr
and exits with status 2.

Each command is a ``_add_<name>`` function that declares its arguments and a
``_run_<name>`` function that does the work; add new commands the same way.
"""
from __future__ import annotations

import argparse
import pathlib
import re
import sys
import textwrap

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


# --------------------------------------------------------------------------- compare
#: The order ``compare`` prints the metrics in: the README's (simulation success first).
COMPARE_METRICS = ("simulation_success", "coverage", "rule_based_success")
_RUN_SPEC = re.compile(r"(?:(?:variants/)?(?P<variant>[^/]+)/)?(?P<run>[^/]+?)(?:_seed(?P<seed>\d+))?")


def _add_compare(sub) -> None:
    p = sub.add_parser(
        "compare", help="two evaluated runs side by side, A - B with its bootstrap interval (committed CSVs)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="""\
Compare two evaluated runs from the CSVs the pipeline commits; no model or data needed.
Reads, for each seed of each run:
  reports/<benchmark>/[variants/<variant>/]eval/<run>_seed<k>_<split>.csv   (per view)
  reports/<benchmark>/[variants/<variant>/]train/<method>/<run>_seed<k>.csv (training)
Prints each run's seeds, training epochs and views without a grasp, then per metric
and top k % each run's mean (over its seeds of each seed's mean over the objects;
views without a grasp left out, as the headline), A - B and its 95 % bootstrap
interval as the report's claims draw it (the objects resampled, the same for A and B;
each run's seeds resampled apart; fixed seed): above / below when the whole interval
is on that side of 0.""",
        epilog="""\
examples:
  l2g compare --benchmark gpnet l2g_deco gpnet_pointnet2            # three seeds each
  l2g compare --benchmark gpnet l2g_deco_seed0 gpnet_pointnet2_seed0
  l2g compare --benchmark gpnet \\
      x10_l2g.classifier_fusion-before_pool_l2g.init-kaiming/l2g_deco x10/gpnet_pointnet2""")
    p.add_argument("a", metavar="A", help="run A: RUN (every seed evaluated), RUN_seedK (one seed), or either "
                   "after VARIANT/ (a folder of reports/<benchmark>/variants/, e.g. x10: the learning curve's "
                   "10x points)")
    p.add_argument("b", metavar="B", help="run B, in the same forms (A - B is printed)")
    p.add_argument("--benchmark", default=None,
                   help="the benchmark whose reports/<benchmark>/ is read (default: params.yaml's benchmark)")
    p.add_argument("--split", choices=("test", "shift"), default="test",
                   help="test objects (default) or the domain-shift objects")
    p.add_argument("--metric", choices=COMPARE_METRICS, action="append", default=None,
                   help="a metric to print (repeatable; default all three)")
    p.add_argument("--root", type=pathlib.Path, default=pathlib.Path("."),
                   help="the checkout whose reports/ and params.yaml are read (default: .)")
    p.set_defaults(func=_run_compare)


def _compare_benchmark(args) -> str:
    if args.benchmark:
        return args.benchmark
    import yaml
    params = args.root / "params.yaml"
    if not params.is_file():
        raise UsageError(f"{params}: no such file to take the benchmark from; name it with --benchmark")
    return str((yaml.safe_load(params.read_text()) or {}).get("benchmark") or "procedural")


def _compare_run(spec: str, benchmark: str, root: pathlib.Path, split: str):
    """(label, per-view rows with a ``seed`` column, training histories by seed) of one run spec."""
    import difflib

    from l2g.report.runs import evaluated_runs, read_history, read_seeds
    from l2g.study import Study

    match = _RUN_SPEC.fullmatch(spec)
    if not match:
        raise UsageError(f"{spec!r}: not a run (RUN, RUN_seedK, VARIANT/RUN or VARIANT/RUN_seedK)")
    variant, run = match.group("variant") or "", match.group("run")
    study = Study(benchmark, root, variant)
    base = Study(benchmark, root).reports
    if not base.is_dir():
        there = sorted(d.name for d in base.parent.iterdir() if d.is_dir()) if base.parent.is_dir() else []
        raise UsageError(f"{base}: no such benchmark folder (there: {', '.join(there) or 'none'})")
    if variant and not study.reports.is_dir():
        there = sorted(d.name for d in (base / "variants").glob("*") if d.is_dir())
        raise UsageError(f"{study.reports}: no such variant (variants there: {', '.join(there) or 'none'})")
    runs = evaluated_runs(study, split)
    if run not in runs:
        close = difflib.get_close_matches(run, list(runs), n=1)
        hint = f"did you mean {close[0]!r}? " if close else ""
        raise UsageError(f"no run {run!r} evaluated on the {split} objects in {study.eval_dir} "
                         f"({hint}runs there: {', '.join(runs) or 'none'})")
    seeds = runs[run]
    if match.group("seed") is not None:
        seed = int(match.group("seed"))
        if seed not in seeds:
            raise UsageError(f"{study.evaluation_csv(run, seed, split)}: missing "
                             f"({run}'s seeds there: {', '.join(map(str, seeds))})")
        seeds = [seed]
    histories = {s: read_history(study, run, s) for s in seeds}
    return f"{variant}/{run}" if variant else run, read_seeds(study, run, seeds, split), histories


def _run_compare(args) -> int:
    from l2g.claims import LEVEL, N_BOOT, compare_runs
    from l2g.report.tables import empty_view_table

    benchmark = _compare_benchmark(args)
    runs = [_compare_run(spec, benchmark, args.root, args.split) for spec in (args.a, args.b)]
    shapes = [set(per_view["shape"]) for _, per_view, _ in runs]
    if shapes[0] != shapes[1]:
        raise UsageError(f"A and B were evaluated on different {args.split} objects ({len(shapes[0] - shapes[1])} "
                         f"only in A, {len(shapes[1] - shapes[0])} only in B): a paired comparison needs the same")
    width = max(len(label) for label, _, _ in runs)
    print(f"reports/{benchmark}, {args.split} objects ({len(shapes[0])}):")
    for side, (label, per_view, histories) in zip("AB", runs):
        empty = empty_view_table({(label, args.split): per_view}).iloc[0]
        epochs = "/".join(dict.fromkeys(str(len(h)) for h in histories.values()))
        seeds = f"seed{'s' if len(histories) > 1 else ''} {', '.join(map(str, histories))}"
        print(f"  {side}  {label:<{width}}  {seeds}  {epochs} epochs  {empty['empty_views']} of {empty['views']} "
              f"views without a grasp ({100 * empty['empty_rate']:.1f} %)")
    metrics = [m for m in COMPARE_METRICS if m in (args.metric or COMPARE_METRICS)]
    table = compare_runs(runs[0][1], runs[1][1], seed=0, metrics=metrics)
    print(f"\n{'%':<24} {'A':>6} {'B':>6} {'A - B':>7}  {f'[{100 * LEVEL:.0f} % CI]':<16} A vs B")
    for metric in metrics:
        print(metric.replace("_", " "))
        for r in table[table["metric"] == metric].itertuples():
            interval = f"[{100 * r.low:+.1f}, {100 * r.high:+.1f}]"
            print(f"  {'top ' + r.column[3:] + ' %':<22} {100 * r.a:6.1f} {100 * r.b:6.1f} {100 * r.difference:+7.1f}  "
                  f"{interval:<16} {r.side}")
    print("\n" + textwrap.fill(
        f"Means: over a run's seeds of each seed's mean over the objects (l2g.metrics.summarize), as the "
        f"report's tables and claims take them. Interval: {N_BOOT} resamples, fixed seed, of the objects "
        f"(the same for A and B) and of each "
        f"run's seeds apart, as the claims draw them; above / below: the whole interval on that side of 0.", 100))
    return 0


# --------------------------------------------------------------------------- main
def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="l2g", description="Learning2Grasp reproduction tools.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    _add_simulate(sub)
    _add_gpnet_splits(sub)
    _add_compare(sub)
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
