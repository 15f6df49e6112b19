"""Which shipped model grasps real objects best, as `l2g predict` runs it?  (its default ``--model``)

    python benchmarks/predict_models.py [MODEL ...] [--data data/gpnet/benchmark] [--views 5] [--workers 1]

The clouds are what a user's camera would give: the prepared depth views 0..views-1 of
GPNet's validation objects, the ``train.val_objects`` training objects that training holds
out (``l2g.train.split_validation``, seed 0) and no table reports.  Every checkpoint's
fingerprint is checked to have trained on none of them.  Each cloud goes through
``l2g predict``'s own path (``l2g.inference.predict_cloud``: its point sampling, seed and
recentring), every grasp it returns is simulated by the study's protocol
(``l2g.evaluate.simulate_records``), and one row per model is printed
(``l2g.evaluate.predict_summary``), best first (``l2g.evaluate.rank_models``): grasps per
view, the views and objects left without a grasp, simulation success at top 10 / 100 % as
the tables take it (views without a grasp left out) and counting such views as failures
(what a user gets; the ranking's).  The best is the one ``l2g predict`` should default to
(``l2g.inference.DEFAULT_MODEL``): its lead over each other model is printed with the
claims' 95 % bootstrap interval (objects resampled, paired), and the last line says
whether ``l2g predict`` defaults to it.  ``MODEL``: the checkpoints to compare (default:
every ``release/*/*.pt``).  Needs GPNet's objects
prepared (``dvc exp run -S benchmark=gpnet``'s ``prepare``, ``data/gpnet/benchmark``).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import pandas as pd
import torch

from l2g.claims import LEVEL, compare_runs
from l2g.config import load_params
from l2g.data.layout import GPNetData
from l2g.evaluate import predict_like_predict, predict_summary, protocol_rows, rank_models, simulate_records
from l2g.inference import DEFAULT_MODEL, REPO, load_predictor
from l2g.study import Study
from l2g.train import split_validation

COLUMNS = ("grasps per view", "views without a grasp", "objects without a grasp",
           "sim. success top 10 %", "top 100 %", "empty views as failures: top 10 %", "top 100 %")


def _name(path: Path) -> str:
    path = Path(path).resolve()
    return str(path.relative_to(REPO)) if path.is_relative_to(REPO) else str(path)


def table(rows: dict[str, dict]) -> str:
    """The Markdown table of :func:`l2g.evaluate.predict_summary` rows, best model first."""
    lines = ["| model | " + " | ".join(COLUMNS) + " |", "|:---|" + "---:|" * len(COLUMNS)]
    for name in rank_models(rows):
        r = rows[name]
        cells = [f"{r['grasps']:.1f}", f"{100 * r['empty_views']:.1f} %", f"{r['empty_objects']} of {r['objects']}",
                 *(f"{100 * r[k]:.1f}" for k in ("sim10", "sim100", "user10", "user100"))]
        lines.append(f"| `{name}` | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("models", nargs="*", type=Path, metavar="MODEL",
                    help="checkpoints (default: every release/*/*.pt)")
    ap.add_argument("--data", type=Path, default=Study("gpnet").data_root,
                    help="GPNet's objects prepared (default: data/gpnet/benchmark)")
    ap.add_argument("--views", type=int, default=5, help="views per object (default 5: views 0-4)")
    ap.add_argument("--workers", type=int, default=1, help="simulation processes")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    models = args.models or sorted((REPO / "release").glob("*/*.pt"))
    data = GPNetData(args.data)
    params = load_params(REPO / "params.yaml")
    _, held_out = split_validation(data.train_shapes, params.train.val_objects, seed=0)
    rows, per_view, t0 = {}, {}, time.perf_counter()
    for path in models:
        model, extra, _ = load_predictor(path)
        seen = sorted(set(held_out) & set(extra.get("fingerprint", {}).get("train_shapes", ())))
        if seen:
            raise SystemExit(f"{path}: trained on {len(seen)} of the held-out objects ({', '.join(seen[:3])} ...)")
        records = predict_like_predict(model, extra, data, held_out, args.views, desc=_name(path))
        simulate_records(records, data.root / "objects", workers=args.workers)
        rows[_name(path)] = predict_summary(records, data)
        per_view[_name(path)] = pd.DataFrame(protocol_rows(records, data, "user"))   # empty views score 0
    views = {r["views"] for r in rows.values()}
    recentred = sum(r["recentred"] for r in rows.values())
    print(f"\n{len(held_out)} held-out objects of {args.data} x {args.views} views ({'/'.join(map(str, views))} clouds "
          f"per model, {recentred} recentred), `l2g predict`'s path, simulated; {time.perf_counter() - t0:.0f} s\n")
    print(table(rows))
    winner, *others = rank_models(rows)
    default = _name(DEFAULT_MODEL)
    print(f"\nbest: {winner}; its lead, empty views as failures, with its {100 * LEVEL:.0f} % interval "
          "(the objects resampled, paired, as the claims draw it):")
    for other in others:
        lead = compare_runs(per_view[winner], per_view[other], seed=0, metrics=["simulation_success"],
                            columns=["top10", "top100"])
        print(f"  - {other}: " + ", ".join(
            f"top {r.column[3:]} % {100 * r.difference:+.1f} [{100 * r.low:+.1f}, {100 * r.high:+.1f}]"
            for r in lead.itertuples()))
    print(f"l2g predict's default: {default} ({'the best' if default == winner else 'NOT the best'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
