"""The trained model as a tool: a point cloud file in, a grasp list out (`l2g predict`, `l2g demo`).

What a cloud must be (the frame of the benchmark the models were trained in):

* one partial view of a single object standing on a table: (N, 3) points, N >= 32
  (.npy, or .ply / .pcd / .xyz through open3d);
* in **metres**; a cloud spanning more than 1 unit is refused ("in millimetres? divide
  by 1000");
* **z up with the table plane at z = 0**: points of the table itself (z <= 2 mm) are
  dropped by ``--remove-table`` (else the model takes them for the object, and a
  warning says so when they are more than 5 % of the cloud); points more than 1 cm
  below the table get a warning (a camera-frame cloud? z down?);
* the object **roughly centred in x, y** (the benchmark's objects stand at the origin
  and their views' centroids lie within 3.3 cm of it).  The networks see
  ``cloud / (0.11, 0.11, 0.22)``, so an object off to the side is outside what they
  were trained on (an off-centre cloud used to give no grasp at all): a cloud whose
  centroid lies farther than 5 cm from the z axis is **recentred**, moved in x, y so
  that its centroid lies on the axis, and the grasps are moved back into its frame
  (:func:`predict_cloud`; a translation in x, y keeps the table plane and the
  orientations).  Warnings go to stderr as ``warning: ...`` lines, one for the
  recentring too; the grasps are still computed.  When none comes back, one line says
  why (:func:`no_grasp_reason`).

The output is in the input's frame and directly usable by `python -m l2g simulate`:
``centers`` (N, 3) contact midpoints and ``contacts`` (N, 2, 3) in metres,
``quaternions`` (N, 4) in **(w, x, y, z)** order (the gripper frame in the cloud's
frame: x the closing axis, the palm along +z; docs/data.md), ``widths`` (N,) in metres,
``scores`` (N,), sorted by score.
Without ``--model`` the shipped model that grasps real objects best is used (``DEFAULT_MODEL``,
as ``benchmarks/predict_models.py`` measures it: this path, on held-out objects' views,
simulated; docs/benchmarks.md).
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from l2g import atomic

REPO = Path(__file__).resolve().parents[2]
#: The default ``--model``: the shipped model (release/, in git) that grasps real objects best,
#: by benchmarks/predict_models.py (README.md and examples/README.md name it).
DEFAULT_MODEL = REPO / "release" / "gpnet" / "l2g_deco.pt"
EXAMPLES = REPO / "examples"
#: The cloud `l2g demo` runs on.
DEMO_CLOUD = EXAMPLES / "mug.npy"
CLOUD_EXTENSIONS = (".npy", ".ply", ".pcd", ".xyz")
MAX_EXTENT = 1.0   # m: a cloud wider than this is almost surely not in metres
TABLE_Z = 0.002    # m: points at or below this height are the table's (l2g.data.views.TABLE_Z)
OFF_CENTRE = 0.05  # m: a cloud whose centroid lies farther than this from the z axis is recentred
BELOW_TABLE = 0.01  # m: points lower than -BELOW_TABLE are warned about
TABLE_FRACTION = 0.05  # warn when more than this fraction of the points are the table's


class InputError(ValueError):
    """Bad user input, reported as one line."""


def cloud_warnings(points: np.ndarray) -> list[str]:
    """What about a (P, 3) cloud (metres) departs from the benchmark's frame: one line each."""
    points = np.asarray(points, dtype=np.float64)
    out = []
    z = points[:, 2]
    on_table = float(np.mean((z <= TABLE_Z) & (z >= -BELOW_TABLE)))
    if on_table > TABLE_FRACTION:
        out.append(f"{on_table:.0%} of the points lie on the table plane (z <= {TABLE_Z * 1000:.0f} mm); "
                   "the model takes them for the object: pass --remove-table to drop them")
    low = int(np.sum(points[:, 2] < -BELOW_TABLE))
    if low:
        out.append(f"{low} points lie more than {BELOW_TABLE * 100:.0f} cm below the table plane "
                   f"(lowest z = {points[:, 2].min():.3f} m): the cloud must be z up with the table at "
                   "z = 0 (a camera-frame cloud?)")
    return out


def centring_offset(points: np.ndarray) -> np.ndarray:
    """The (3,) offset (cx, cy, 0) by which :func:`predict_cloud` moves a cloud whose x, y
    centroid lies more than ``OFF_CENTRE`` from the z axis (zeros otherwise): it predicts
    on ``points - offset`` and adds the offset back to the grasps."""
    cx, cy = np.asarray(points, dtype=np.float64)[:, :2].mean(axis=0)
    if np.hypot(cx, cy) <= OFF_CENTRE:
        return np.zeros(3)
    return np.array([cx, cy, 0.0])


def centring_line(offset: np.ndarray) -> str:
    """The one line that says a cloud was recentred, and by how much."""
    cx, cy = (round(float(v), 3) + 0.0 for v in offset[:2])     # + 0.0: no "-0.000"
    return (f"the cloud's centroid is {np.hypot(cx, cy):.2f} m from the z axis (x = {cx:.3f}, y = {cy:.3f} m), "
            f"outside the trained frame (objects centred within ~{OFF_CENTRE * 100:.0f} cm): recentred, predicted "
            f"on the cloud moved by ({-cx + 0.0:.3f}, {-cy + 0.0:.3f}, 0) m and the grasps moved back into its frame")


def shift_grasps(grasps: dict, offset: np.ndarray) -> dict:
    """``grasps`` translated by ``offset`` (centres and contacts; orientations, widths and scores unchanged)."""
    offset = np.asarray(offset, dtype=np.float64)
    out = dict(grasps)
    out["centers"] = np.asarray(grasps["centers"]) + offset
    out["contacts"] = np.asarray(grasps["contacts"]) + offset
    return out


def load_cloud(path: str | Path, remove_table: bool = False, warn=None) -> np.ndarray:
    """Read a (P, 3) cloud from .npy / .ply / .pcd / .xyz and check it is usable.

    InputError (one line) when it cannot be used: a missing or unreadable file, not
    (N, 3), empty, NaN, wider than 1 unit (not metres), fewer than 32 points.  What
    :func:`cloud_warnings` finds goes to ``warn`` (default: a ``warning:`` line on stderr).
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    ext = path.suffix.lower()
    if ext not in CLOUD_EXTENSIONS:
        raise InputError(f"{path}: unknown cloud format {ext!r} (expected {', '.join(CLOUD_EXTENSIONS)})")
    try:
        if ext == ".npy":
            points = np.load(path, allow_pickle=False)
        else:
            import open3d as o3d
            points = np.asarray(o3d.io.read_point_cloud(str(path)).points)
    except Exception as exc:
        raise InputError(f"{path}: cannot read cloud ({type(exc).__name__}: {exc})") from None
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise InputError(f"{path}: expected an (N, 3) array of points, got shape {points.shape}")
    if len(points) == 0:
        raise InputError(f"{path}: the cloud is empty")
    if not np.isfinite(points).all():
        raise InputError(f"{path}: the cloud contains NaN or infinite coordinates")
    if remove_table:
        points = points[points[:, 2] > TABLE_Z]
        if len(points) == 0:
            raise InputError(f"{path}: nothing is left above the table (z > 2 mm)")
    extent = float(np.ptp(points, axis=0).max())
    if extent > MAX_EXTENT:
        raise InputError(f"{path}: the cloud spans {extent:.1f} units; it must be in metres "
                         "(a cloud in millimetres? divide by 1000)")
    if len(points) < 32:
        raise InputError(f"{path}: only {len(points)} points; at least 32 are needed")
    warn = warn or (lambda line: print(f"warning: {line}", file=sys.stderr))
    for line in cloud_warnings(points):
        warn(f"{path}: {line}")
    return points


def default_model() -> Path:
    """``DEFAULT_MODEL``; InputError naming the fix when it is missing."""
    if DEFAULT_MODEL.is_file():
        return DEFAULT_MODEL
    name = DEFAULT_MODEL.relative_to(REPO)
    raise InputError(f"no default model: {name} is missing (`git checkout -- {name}` restores it; "
                     "or pass --model, release/README.md lists the shipped ones)")


def resolve_model(model_path: str | Path | None) -> Path:
    """The checkpoint to use: ``model_path``, or :func:`default_model`; InputError naming
    the fix when it does not exist."""
    if not model_path:
        return default_model()
    path = Path(model_path)
    if not path.is_file():
        raise InputError(f"{path}: no such checkpoint (a benchmark's models are models/<benchmark>/<run>_seed<k>.pt, "
                         "made by `dvc repro train_l2g@<run>-<k>` or `dvc repro train_gpnet@<run>-<k>`; the shipped ones "
                         "are in release/, see release/README.md)")
    return path


def load_predictor(model_path: str | Path | None = None):
    """(model in eval mode, extra, path) of a checkpoint (default: :func:`default_model`)."""
    from l2g.train import load_model

    path = resolve_model(model_path)
    try:
        model, extra = load_model(path)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    model.eval()
    return model, extra or {}, path


def predict_cloud(points: np.ndarray, model_path: str | Path | None = None, top_k: int | None = None,
                  n_points: int | None = None, seed: int = 0, model=None, extra: dict | None = None,
                  recentre: bool = True, warn=None) -> dict:
    """Grasps for one cloud with an L2G or GPNet checkpoint (default: :func:`default_model`)
    or an already loaded ``model`` (with its checkpoint's ``extra``), in the cloud's frame.

    The cloud is subsampled to the point count the model was trained with (recorded in
    the checkpoint; 1024 when it is not), so the neighbourhoods have the density it knows.
    An off-centre cloud (``recentre``, :func:`centring_offset`) is predicted moved onto the
    z axis and its grasps moved back; :func:`centring_line` goes to ``warn`` (default: a
    ``warning:`` line on stderr).
    """
    import torch

    from l2g.data.views import sample_points

    if model is None:
        model, extra, _ = load_predictor(model_path)
    n_points = n_points or (extra or {}).get("fingerprint", {}).get("n_points", 1024)
    model.eval()
    offset = centring_offset(points) if recentre else np.zeros(3)
    if offset.any():
        (warn or (lambda line: print(f"warning: {line}", file=sys.stderr)))(centring_line(offset))
        points = np.asarray(points, dtype=np.float64) - offset
    pts = sample_points(points, n_points, np.random.default_rng(seed)) if len(points) > n_points else points
    with torch.no_grad():
        grasps = model.predict(pts)
    if top_k is not None:
        grasps = {k: (v[:top_k] if isinstance(v, np.ndarray) and v.ndim else v) for k, v in grasps.items()}
    return shift_grasps(grasps, offset) if offset.any() else grasps


def no_grasp_reason(points: np.ndarray, model, extra: dict | None = None, top_k: int | None = None,
                    seed: int = 0) -> str:
    """One line saying why :func:`predict_cloud` gave no grasp for ``points`` with ``model``.

    A model keeps a grasp when its score reaches the model's threshold, its width fits the
    gripper and its centre lies above the table.  For L2G the cloud is predicted once more
    with no score threshold, so the line can give the best score its candidates reached.
    """
    if top_k is not None and top_k < 1:
        return f"no grasp: --top {top_k} keeps none"
    from l2g.models.l2g import L2G

    config = getattr(model, "config", {})
    threshold, max_width = config.get("score_threshold"), config.get("max_width")
    if threshold is None or not max_width:
        return "no grasp: none of the model's candidates passed its score, width and height checks"
    if isinstance(model, L2G):
        try:
            config["score_threshold"] = -np.inf
            fit = predict_cloud(points, model=model, extra=extra, seed=seed, warn=lambda line: None)
        finally:
            config["score_threshold"] = threshold
        if len(fit["scores"]):
            return (f"no grasp: none of the {len(fit['scores'])} candidates that fit the gripper above the table "
                    f"scored at least the model's threshold ({threshold:g}); the best scored "
                    f"{float(fit['scores'].max()):.3f} (a cloud unlike the training views? an untrained model?)")
        return ("no grasp: none of the sampled candidates fits the gripper (width under "
                f"{max_width * 1000:.0f} mm) with its centre above the table (z > 0)")
    return (f"no grasp: none of the model's candidates scored at least its threshold ({threshold:g}) with a "
            f"width under {max_width * 1000:.0f} mm and the centre above the table (z > 0)")


def save_grasps(grasps: dict, path: str | Path) -> None:
    keys = ("centers", "quaternions", "widths", "contacts", "scores")
    with atomic.atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez(f, **{k: np.asarray(grasps[k]) for k in keys})


def write_view(points: np.ndarray, grasps: dict, name: str, path: str | Path, title: str | None = None) -> Path:
    """A self-contained meshcat page of the cloud and its grasps."""
    from l2g.viz import write_meshcat_html
    return write_meshcat_html([{"name": name, "cloud": points, "centers": grasps["centers"],
                                "quats": grasps["quaternions"], "widths": grasps["widths"]}], path, title=title)


def _shown(path: Path) -> str:
    """``path`` relative to the working directory when it is below it."""
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def _warn_for(path):
    """A warn callback: one ``warning: PATH: ...`` line on stderr."""
    return lambda line: print(f"warning: {path}: {line}", file=sys.stderr)


def predict_main(args) -> int:
    """`python -m l2g predict ...` (arguments parsed by l2g.cli)."""
    points = load_cloud(args.cloud, remove_table=args.remove_table)
    model, extra, path = load_predictor(args.model)
    grasps = predict_cloud(points, top_k=args.top, model=model, extra=extra, warn=_warn_for(args.cloud))
    if len(grasps["scores"]) == 0:
        _warn_for(args.cloud)(no_grasp_reason(points, model, extra, top_k=args.top))
    save_grasps(grasps, args.out)
    print(f"{len(grasps['scores'])} grasps -> {args.out}  (model {_shown(path)})")
    if args.html:
        write_view(points, grasps, Path(args.cloud).stem, args.html)
        print(f"view -> {args.html}")
    return 0


def demo_main(args) -> int:
    """`python -m l2g demo`: predict on a shipped example cloud, write the grasps and a page."""
    t0 = time.perf_counter()
    cloud = Path(args.cloud) if args.cloud else DEMO_CLOUD
    points = load_cloud(cloud, remove_table=args.remove_table)
    model, extra, path = load_predictor(args.model)
    t1 = time.perf_counter()
    grasps = predict_cloud(points, top_k=args.top, model=model, extra=extra, warn=_warn_for(cloud))
    t2 = time.perf_counter()
    out = Path(args.out)
    save_grasps(grasps, out / "grasps.npz")
    n = len(grasps["scores"])
    if n == 0:
        _warn_for(cloud)(no_grasp_reason(points, model, extra, top_k=args.top))
    write_view(points, grasps, cloud.stem, out / "grasps.html",
               title=f"{path.name} on {cloud.name}: {n} grasps")
    t3 = time.perf_counter()
    print(f"model  {_shown(path)}\ncloud  {_shown(cloud)} ({len(points)} points)")
    print(f"{n} grasps -> {out / 'grasps.npz'}\nview   -> {out / 'grasps.html'} (open it in a browser)")
    print(f"done in {t3 - t0:.1f} s: model and cloud loaded {t1 - t0:.1f} s, grasps {t2 - t1:.2f} s, "
          f"page {t3 - t2:.1f} s")
    return 0


CLOUD_HELP = ("one partial view of one object: (N, 3) points in metres, z up with the table plane at "
              "z = 0, the object roughly centred in x, y (like examples/*.npy). A cloud spanning over 1 unit "
              "is refused (millimetres?); table points and points under the table get a warning; a "
              "centroid over 5 cm from the z axis is recentred (one warning line), the grasps moved back")
PREDICT_EPILOG = f"""\
what a cloud must be (the frame of the benchmark the models were trained in):
  units    metres; a cloud spanning more than 1 unit is refused (in millimetres? divide by 1000)
  frame    z up, the table plane at z = 0: the table's own points (z <= 2 mm) are dropped
           by --remove-table (a warning when over 5 % of the cloud is table); points
           more than 1 cm below z = 0 get a warning (a camera-frame cloud?)
  centring the object roughly centred in x, y (the networks were trained on objects at the
           origin): a cloud whose centroid lies more than 5 cm from the z axis is recentred,
           predicted moved onto the axis, and its grasps are moved back (one warning line)
  content  one partial view of a single object, at least 32 points
warnings go to stderr and the grasps are still computed; errors are one line, exit status 2.
No grasp at all (exit status 0) comes with one warning line saying why.

output (GRASPS.npz, sorted by score; everything in the cloud's frame, as given, even when
recentred; valid input to `l2g simulate`):
  centers      (N, 3) m, the contact midpoints
  quaternions  (N, 4) the gripper's orientation, in (w, x, y, z) order: its x axis is the
               closing axis, its palm along +z (it approaches along -z)
  widths       (N,) m, the opening at the contacts
  contacts     (N, 2, 3) m, c1 = centre - width/2 x, c2 = centre + width/2 x
  scores       (N,) the model's grasp scores (kept: at least its threshold, 0.5 for the shipped models)

default model: {DEFAULT_MODEL.relative_to(REPO)} (shipped with git), the shipped model that grasps real objects
best (`python benchmarks/predict_models.py` measures it); the others: release/README.md.
"""
MODEL_HELP = f"L2G or GPNet checkpoint (default: {DEFAULT_MODEL.relative_to(REPO)}, the shipped model that grasps best)"


def add_predict_parser(subparsers) -> None:
    import argparse

    p = subparsers.add_parser("predict", help="grasps for a point cloud with a trained model",
                              description="Grasps for a point cloud with a trained L2G or GPNet model.",
                              epilog=PREDICT_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--cloud", required=True, help=".npy / .ply / .pcd / .xyz: " + CLOUD_HELP)
    p.add_argument("--model", default=None,
                   help=MODEL_HELP)
    p.add_argument("--out", required=True,
                   help="output .npz in the cloud's frame: centers, quaternions (w, x, y, z), widths, contacts, "
                        "scores (below)")
    p.add_argument("--html", default=None, help="also write a self-contained meshcat page")
    p.add_argument("--top", type=int, default=None, help="keep the K best grasps")
    p.add_argument("--remove-table", action="store_true", help="drop points at z <= 2 mm first")
    p.set_defaults(func=predict_main)


def add_demo_parser(subparsers) -> None:
    import argparse

    p = subparsers.add_parser("demo", help="predict on a shipped example cloud (no dvc repro needed)",
                              description="Grasps for a shipped example cloud (examples/mug.npy) with the "
                                          "default model; writes DIR/grasps.npz and DIR/grasps.html.",
                              epilog=PREDICT_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--cloud", default=None, help=f"another cloud (default: examples/{DEMO_CLOUD.name}): " + CLOUD_HELP)
    p.add_argument("--model", default=None,
                   help=MODEL_HELP)
    p.add_argument("--out", default="demo", metavar="DIR", help="output folder (default: demo/)")
    p.add_argument("--top", type=int, default=None, help="keep the K best grasps")
    p.add_argument("--remove-table", action="store_true", help="drop points at z <= 2 mm first")
    p.set_defaults(func=demo_main)
