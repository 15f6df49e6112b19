"""Encoder speed and memory on this machine: forward and training step, B = 1.

    python benchmarks/encoders.py                       # all encoders, 1024/2048/4096
    python benchmarks/encoders.py --encoders deco-static pointnet2 --sizes 2048 --threads 1

Every (encoder, size, mode) runs in its own subprocess, so that the peak resident
memory (``resource.getrusage(RUSAGE_SELF).ru_maxrss``, which does see torch's
allocations, unlike tracemalloc) can be reported as the increase over the process
after the model and input were built.  Times are medians over ``--reps`` runs after
one warm-up run.  A training step is forward + ``(point.mean() + global.mean())``
backward + Adam step.  The load average is printed: on a shared machine the numbers
move a lot, and with more threads than free cores torch slows down sharply, so use
``--threads 1`` there.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time

PROFILES = {
    "pointnet": ("pointnet", {}),
    "pointnet2": ("pointnet2", {}),
    "deco": ("deco", {}),  # dynamic graphs and GPDNet's local convolution, as published
    "deco-mean": ("deco", {"local_conv": "mean_edgeconv"}),  # dynamic graphs, the light local conv
    "deco-static": ("deco", {"dynamic_graph": False, "local_conv": "mean_edgeconv"}),  # the CPU profile
    "deco-static-gpdnet": ("deco", {"dynamic_graph": False}),  # xyz graphs, GPDNet's local conv
}


def _maxrss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux


def child(profile: str, n: int, mode: str, threads: int, reps: int, width: float) -> dict:
    import torch

    from l2g.models.encoders import build_encoder

    if threads > 0:
        torch.set_num_threads(threads)
    torch.manual_seed(0)
    name, kw = PROFILES[profile]
    enc = build_encoder(name, width=width, **kw)
    g = torch.Generator().manual_seed(0)
    x = torch.rand(1, n, 3, generator=g) * torch.tensor([0.6, 0.6, 0.8]) - torch.tensor([0.3, 0.3, 0.0])
    if mode == "forward":
        enc.eval()

        def run():
            with torch.no_grad():
                enc(x)
    else:
        enc.train()
        opt = torch.optim.Adam(enc.parameters(), lr=1e-3)

        def run():
            opt.zero_grad(set_to_none=True)
            p, gl = enc(x)
            (p.mean() + gl.mean()).backward()
            opt.step()
    base = _maxrss_mb()
    run()  # warm-up (its peak memory counts)
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        run()
        times.append(time.perf_counter() - t)
    return {"ms": 1e3 * statistics.median(times), "peak_mb": _maxrss_mb() - base,
            "threads": torch.get_num_threads()}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--encoders", nargs="+", default=list(PROFILES), choices=list(PROFILES))
    ap.add_argument("--sizes", nargs="+", type=int, default=[1024, 2048, 4096])
    ap.add_argument("--modes", nargs="+", default=["forward", "train"], choices=["forward", "train"])
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--width", type=float, default=1.0)
    ap.add_argument("--child", nargs=3, metavar=("PROFILE", "N", "MODE"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)

    if args.child:
        prof, n, mode = args.child
        print(json.dumps(child(prof, int(n), mode, args.threads, args.reps, args.width)))
        return

    print(f"# load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs, "
          f"threads={args.threads or 'default'}, width={args.width}, reps={args.reps}")
    rows = []
    for prof in args.encoders:
        for n in args.sizes:
            row = {"encoder": prof, "N": n}
            for mode in args.modes:
                cmd = [sys.executable, __file__, "--child", prof, str(n), mode,
                       "--threads", str(args.threads), "--reps", str(args.reps),
                       "--width", str(args.width)]
                out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
                res = json.loads(out.strip().splitlines()[-1])
                row[mode] = res
                row["threads"] = res["threads"]
            rows.append(row)
            _print_row(row, args.modes, header=len(rows) == 1)


def _print_row(row, modes, header=False):
    cols = ["encoder", "N", "threads"]
    for m in modes:
        cols += [f"{m} ms", f"{m} peak MB"]
    if header:
        print("| " + " | ".join(cols) + " |")
        print("|" + "|".join("---" for _ in cols) + "|")
    vals = [row["encoder"], str(row["N"]), str(row["threads"])]
    for m in modes:
        vals += [f"{row[m]['ms']:.1f}", f"{row[m]['peak_mb']:.0f}"]
    print("| " + " | ".join(vals) + " |", flush=True)


if __name__ == "__main__":
    main()
