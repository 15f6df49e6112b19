"""Cost of one training step of each run, split into data / forward / backward + Adam.

    python benchmarks/training.py --data /tmp/bench [--steps 10] [--threads 2] [--points 1024]
                                  [--runs l2g_deco,l2g_deco_variant,gpnet_pointnet2,gpnet_deco]

Builds a benchmark first with `l2g.data.prepare` (a few objects are enough; the step cost
does not depend on the object count).  The models are untrained (the step cost does not
depend on the weights; a DeCo encoder is built fresh in place of the pretrained one).
Uses the `train:`, `l2g:` and `gpnet:` sections of params.yaml (``--scale``), prints one
row per run: seconds per step (median of ``--steps`` after ``--warmup`` steps, and the
fastest step: the machine is shared, the minimum is the least disturbed figure; ``cpu s``
is the process CPU time of a step, all threads together) and the
projected training time of ``epochs x views_per_epoch`` steps at the median (L2G:
``l2g.epochs_factor`` times the epochs, as the pipeline trains it).

    python benchmarks/training.py --state models/procedural/variants/x4/l2g_deco_seed0.pt.resume [--steps 100]

Instead times training steps from a long run's resume state (the weights and Adam's
moments as saved, nothing flushed at load) under each rule for tiny weights, applied
after every step (``l2g.models.checkpoint.flush_tiny_``): none, the subnormal ones only
(|w| < 1.2e-38, the rule before eb461e7) and |w| < 1e-30 (the training loop's rule).  A
resume file stays beside the checkpoint while a run is unfinished (and is deleted when it
finishes): stop a learning-curve point of budget 4 (``dvc exp run -S 'curve.budgets=[4]'``,
144 L2G epochs) after epoch ~100 and copy it.

    python benchmarks/training.py --throughput --data data/gpnet/benchmark \
        --encoder models/gpnet/deco_pretrained.pt [--runs l2g_deco,gpnet_pointnet2] [--views 40]

Before and after, in one run: training views per second of the pipeline's own loop
(``l2g.train.run_configuration``, no validation) with one process of ``--threads``
threads against ``--threads`` single-threaded data-parallel processes (``train.processes``,
``l2g.parallel``), from the second of two epochs of ``--views`` views each (the first
warms up).

    python benchmarks/training.py --to-target reports/gpnet/train/l2g/l2g_deco_seed0.csv ... \
        [--bce 0.196] [--centre 0.052] [--views-per-epoch 100]

Views each training history needs before the means of five consecutive epochs reach the
10x L2G-DeCo run's final classifier BCE and centre loss (its last five epochs': 0.196 and
0.052), and the minutes that took (the history's own ``seconds``).
"""
from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np
import torch

from l2g.config import load_params
from l2g.data.dataset import ViewDataset
from l2g.data.layout import GPNetData
from l2g.models import checkpoint
from l2g.train import build_model, epochs_factor, resolve_device


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="data/procedural/benchmark")
    ap.add_argument("--scale", default=None)
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--warmup", type=int, default=3, help="untimed steps per run first")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--points", type=int, default=None, help="override train.n_points")
    ap.add_argument("--proposals", type=int, default=None, help="override gpnet.max_proposals_train")
    ap.add_argument("--device", default=None, help="override train.device (auto, cpu, cuda)")
    ap.add_argument("--runs", default="l2g_deco,l2g_deco_variant,gpnet_pointnet2,gpnet_deco")
    ap.add_argument("--profile", action="store_true", help="also print the top operators per run")
    ap.add_argument("--state", default=None, help="an L2G resume file: time the tiny-weight rules from it")
    ap.add_argument("--throughput", action="store_true", help="views/s: one process against data-parallel ones")
    ap.add_argument("--encoder", default=None, help="the pretrained DeCo encoder (--throughput)")
    ap.add_argument("--views", type=int, default=40, help="views per timed epoch (--throughput)")
    ap.add_argument("--to-target", nargs="+", default=None, metavar="CSV", help="training histories")
    ap.add_argument("--bce", type=float, default=0.196)
    ap.add_argument("--centre", type=float, default=0.052)
    ap.add_argument("--views-per-epoch", type=int, default=100)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    if args.state:
        return compare_flush_rules(args)
    if args.throughput:
        return compare_throughput(args)
    if args.to_target:
        return views_to_target(args)
    params = load_params(scale=args.scale)
    if args.proposals:
        params = dataclasses.replace(params, gpnet=dataclasses.replace(
            params.gpnet, max_proposals_train=args.proposals))
    t = params.train
    n_points = args.points or t.n_points
    device = resolve_device(args.device or t.device)
    data = GPNetData(args.data)
    ds = ViewDataset(data, data.train_shapes, n_points=n_points, cls_grasps=t.cls_grasps,
                     cls_positive_ratio=t.cls_positive_ratio, progress=False)
    steps = t.epochs * t.views_per_epoch          # x epochs_factor per method (below)
    print(f"scale {params.scale}, {n_points} points, {args.threads} threads, device {device}, "
          f"{len(ds)} views; projected time = {t.epochs} epochs x {t.views_per_epoch} views "
          f"(L2G: x {params.l2g.epochs_factor})")
    print(f"{'run':<18} {'data s':>7} {'fwd s':>7} {'bwd+opt s':>9} {'step s':>7} {'min s':>6} {'cpu s':>6} {'projected min':>13}")
    for run in args.runs.split(","):
        conf = dict(t.configurations[run], pretrained=False)
        torch.manual_seed(0)
        model = build_model(conf, params).to(device)
        opt = torch.optim.Adam(model.parameters(), lr=1e-4)
        rng = np.random.default_rng(0)
        rows = []
        for s in range(args.steps + args.warmup):
            c0, t0 = time.process_time(), time.perf_counter()
            batch = ds.example(s % len(ds), rng)
            t1 = time.perf_counter()
            out = model.loss(batch)
            _sync(device)
            t2 = time.perf_counter()
            opt.zero_grad(set_to_none=True)
            out["total"].backward()
            opt.step()
            _sync(device)
            t3 = time.perf_counter()
            if s >= args.warmup:
                rows.append((t1 - t0, t2 - t1, t3 - t2, t3 - t0, time.process_time() - c0))
        d, f, b, total, cpu = np.median(np.asarray(rows), axis=0)
        fastest = np.asarray(rows)[:, 3].min()
        print(f"{run:<18} {d:7.3f} {f:7.3f} {b:9.3f} {total:7.3f} {fastest:6.3f} {cpu:6.3f} "
              f"{total * steps * epochs_factor(params, conf['method']) / 60:13.1f}")
        if args.profile:
            from torch.profiler import profile
            with profile() as prof:
                out = model.loss(ds.example(0, rng))
                out["total"].backward()
            print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=12))


FLUSH_RULES = {"none": 0.0, "subnormal (|w| < 1.2e-38)": float(torch.finfo(torch.float32).tiny),
               "tiny (|w| < 1e-30)": checkpoint.TINY_WEIGHT}


def compare_flush_rules(args) -> None:
    """Seconds per training step from a resume state under each rule of FLUSH_RULES."""
    from l2g.models.l2g import L2G
    from l2g.train import _optimizer

    payload = checkpoint.read(args.state)
    if payload.get("kind") != "l2g" or "optimizer" not in (payload.get("extra") or {}):
        raise SystemExit(f"{args.state}: not an L2G resume file (an unfinished run's <model>.pt.resume)")
    extra = payload["extra"]
    fp = extra["fingerprint"]
    data = GPNetData(args.data)
    ds = ViewDataset(data, fp.get("train_shapes", data.train_shapes), n_points=int(fp["n_points"]),
                     cls_grasps=int(fp["cls_grasps"]), cls_positive_ratio=float(fp["cls_positive_ratio"]),
                     progress=False)
    print(f"{args.state}: epoch {extra['epoch']}, {args.steps} steps per rule after {args.warmup} untimed, "
          f"{args.threads} threads")
    print(f"{'rule (after every step)':<28} {'s/step':>7} {'min s':>6} {'weights in (0, 1e-30) at the end':>33}")
    for rule, below in FLUSH_RULES.items():
        model = L2G(**payload["config"])
        model.load_state_dict(payload["state_dict"])        # as saved: no flush at load
        model.train()
        opt, _ = _optimizer(model, fp["lr"], fp["weight_decay"], fp.get("temperature_lr"))
        opt.load_state_dict(extra["optimizer"])
        rng, times = np.random.default_rng(0), []
        for s in range(args.steps + args.warmup):
            batch = ds.example(int(rng.integers(len(ds))), rng)
            t0 = time.perf_counter()
            out = model.loss(batch)
            opt.zero_grad(set_to_none=True)
            out["total"].backward()
            opt.step()
            if below:
                checkpoint.flush_tiny_(model, below)
            if s >= args.warmup:
                times.append(time.perf_counter() - t0)
        tiny = sum(int(((p != 0) & (p.abs() < checkpoint.TINY_WEIGHT)).sum()) for p in model.parameters())
        print(f"{rule:<28} {np.median(times):7.3f} {min(times):6.3f} {tiny:33d}")


def compare_throughput(args) -> None:
    """Views per second of the pipeline's training loop, one process against replicas."""
    import tempfile
    from pathlib import Path

    from l2g.train import run_configuration

    base = load_params(scale=args.scale)
    setups = [(1, args.threads), (args.threads, args.threads)]       # (processes, threads in all)
    print(f"{args.views} views per timed epoch, {args.threads} cores; views/s of the second epoch")
    print(f"{'run':<18} {'processes x threads':>20} {'s/epoch':>8} {'views/s':>8} {'vs one process':>15}")
    for run in args.runs.split(","):
        first = None
        for processes, threads in setups:
            train = dataclasses.replace(base.train, epochs=2, views_per_epoch=args.views, val_objects=0,
                                        processes=processes, threads=threads)
            params = dataclasses.replace(base, train=train)
            with tempfile.TemporaryDirectory() as tmp:
                _, history = run_configuration(params, run, args.data, args.encoder, Path(tmp) / "m.pt",
                                               progress=False)
            seconds = float(history["seconds"].iloc[-1])
            rate = args.views / seconds
            first = first or rate
            print(f"{run:<18} {f'{processes} x {threads // processes}':>20} {seconds:8.1f} {rate:8.2f} "
                  f"{rate / first:14.2f}x")


def views_to_target(args) -> None:
    """Views (and minutes) each history needs to reach the targets, 5-epoch means."""
    import pandas as pd

    print(f"targets: classifier BCE <= {args.bce}, centre loss <= {args.centre} (means of 5 epochs)")
    print(f"{'history':<60} {'epochs':>6} {'views to BCE':>12} {'views to centre':>15} {'min to both':>11}")
    for path in args.to_target:
        h = pd.read_csv(path)
        smooth = h[["train_bce", "train_centre"]].rolling(5).mean()
        both = (smooth["train_bce"] <= args.bce) & (smooth["train_centre"] <= args.centre)

        def first(mask):
            hit = np.flatnonzero(mask.to_numpy())
            return int(hit[0]) + 1 if len(hit) else None

        e_bce, e_centre, e_both = first(smooth["train_bce"] <= args.bce), first(smooth["train_centre"] <= args.centre), first(both)
        views = lambda e: f"{e * args.views_per_epoch:,}" if e else "not reached"
        minutes = f"{h['seconds'].iloc[:e_both].sum() / 60:.0f}" if e_both else "-"
        print(f"{str(path):<60} {len(h):6d} {views(e_bce):>12} {views(e_centre):>15} {minutes:>11}")


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize()


if __name__ == "__main__":
    main()
