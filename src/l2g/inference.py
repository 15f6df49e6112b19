"""The trained model as a tool: a point cloud file in, a grasp list out (`l2g predict`).

Clouds are in metres, z up, the table at z = 0 and the object roughly centred in x, y
(the frame of the benchmark).  The output is in the input's frame and directly usable
by `python -m l2g simulate`.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

# The default run's L2G-DeCo checkpoint: a DVC output of `train_l2g@l2g_deco` (`dvc repro`
# or `dvc pull`), not held in git.
DEFAULT_MODEL = Path(__file__).resolve().parents[2] / "models" / "l2g_deco.pt"
CLOUD_EXTENSIONS = (".npy", ".ply", ".pcd", ".xyz")
MAX_EXTENT = 1.0   # m: a cloud wider than this is almost surely not in metres


class InputError(ValueError):
    """Bad user input, reported as one line."""


def load_cloud(path: str | Path, remove_table: bool = False) -> np.ndarray:
    """Read a (P, 3) cloud from .npy / .ply / .pcd / .xyz and check it is usable."""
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
        points = points[points[:, 2] > 0.002]
        if len(points) == 0:
            raise InputError(f"{path}: nothing is left above the table (z > 2 mm)")
    extent = float(np.ptp(points, axis=0).max())
    if extent > MAX_EXTENT:
        raise InputError(f"{path}: the cloud spans {extent:.1f} units; it must be in metres "
                         "(a cloud in millimetres? divide by 1000)")
    if len(points) < 32:
        raise InputError(f"{path}: only {len(points)} points; at least 32 are needed")
    return points


def predict_cloud(points: np.ndarray, model_path: str | Path | None = None, top_k: int | None = None,
                  n_points: int | None = None, seed: int = 0) -> dict:
    """Grasps for one cloud with an L2G or GPNet checkpoint (default: models/l2g_deco.pt,
    which `dvc repro` trains).

    The cloud is subsampled to the point count the model was trained with (recorded in
    the checkpoint; 1024 when it is not), so the neighbourhoods have the density it knows.
    """
    import torch

    from l2g.data.views import sample_points
    from l2g.train import load_model

    model_path = Path(model_path) if model_path else DEFAULT_MODEL
    try:
        model, extra = load_model(model_path)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    n_points = n_points or (extra or {}).get("fingerprint", {}).get("n_points", 1024)
    model.eval()
    pts = sample_points(points, n_points, np.random.default_rng(seed)) if len(points) > n_points else points
    with torch.no_grad():
        grasps = model.predict(pts)
    if top_k is not None:
        grasps = {k: (v[:top_k] if isinstance(v, np.ndarray) and v.ndim else v) for k, v in grasps.items()}
    return grasps


def save_grasps(grasps: dict, path: str | Path) -> None:
    keys = ("centers", "quaternions", "widths", "contacts", "scores")
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, **{k: np.asarray(grasps[k]) for k in keys})


def predict_main(args) -> int:
    """`python -m l2g predict ...` (arguments parsed by l2g.cli)."""
    points = load_cloud(args.cloud, remove_table=args.remove_table)
    grasps = predict_cloud(points, args.model, top_k=args.top)
    save_grasps(grasps, args.out)
    print(f"{len(grasps['scores'])} grasps -> {args.out}")
    if args.html:
        from l2g.viz import write_meshcat_html
        write_meshcat_html([{"name": Path(args.cloud).stem, "cloud": points, "centers": grasps["centers"],
                             "quats": grasps["quaternions"], "widths": grasps["widths"]}], args.html)
        print(f"view -> {args.html}")
    return 0


def add_predict_parser(subparsers) -> None:
    p = subparsers.add_parser("predict", help="grasps for a point cloud with a trained model")
    p.add_argument("--cloud", required=True, help=".npy / .ply / .pcd / .xyz, metres, z up, table at z = 0")
    p.add_argument("--model", default=None, help="L2G or GPNet checkpoint (default: models/l2g_deco.pt, which `dvc repro` trains)")
    p.add_argument("--out", required=True, help="output .npz (centers, quaternions, widths, contacts, scores)")
    p.add_argument("--html", default=None, help="also write a self-contained meshcat page")
    p.add_argument("--top", type=int, default=None, help="keep the K best grasps")
    p.add_argument("--remove-table", action="store_true", help="drop points at z <= 2 mm first")
    p.set_defaults(func=predict_main)
