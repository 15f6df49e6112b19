"""Simulation backends at paper density: the local pool against Ray, and what the thesis'
full annotation would take on a cluster.

    python benchmarks/backends.py [--objects 4] [--pairs 7500] [--workers 2] [--rounds 1]
                                  [--ray-address ADDRESS] [--seed 0]

The slice: ``--objects`` procedural objects (categories in turn, their V-HACD parts), each
with the candidates ``prepare`` draws from ``--pairs`` antipodal pairs (x 9-18 pitches:
~100k grasps per object at the paper's 7500, the thesis' density), simulated by
:func:`l2g.sim.simulate_shapes` on the ``local`` backend (a pool of ``--workers``
processes) and on ``ray`` (the cluster at ``--ray-address`` / ``$RAY_ADDRESS``, else a
local Ray instance of ``--workers`` CPUs), ``--rounds`` times each, interleaved.  Both
must give the same verdicts (checked).

Speeds are grasps per second per core: wall seconds x cores (the pool's ``--workers``,
the Ray cluster's CPUs), the pool's start-up included; Ray's start-up (or joining) is
timed apart and left out, as a cluster runs before and after a job.  Beside them, grasps
per CPU second: the CPU time of every process of the backend (this one, the pool's
workers; Ray's workers, raylet, GCS and agents on this machine), which a machine shared
with other work does not distort as it does wall seconds.  The projections are the
paper scale's simulation alone (``PAPER_GRASPS``: 226 objects x ~100k candidates) on 64
cores at each speed; decomposition and rendering come on top.
"""
from __future__ import annotations

import argparse
import os
import resource
import time

import numpy as np

from simulator import build_mix

from l2g.sim import backend, simulate_shapes

PAPER_GRASPS = 22.6e6
CORES = 64


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _ray_cpu() -> float:
    """CPU seconds so far of this machine's Ray processes (workers, raylet, GCS, agents)."""
    import psutil
    total = 0.0
    for proc in psutil.process_iter(["name", "cmdline"]):
        try:
            cmd = " ".join(proc.info["cmdline"] or [])
            if ((proc.info["name"] or "").startswith("ray::") or "ray/core/src/ray" in cmd
                    or "ray/_private/workers" in cmd):
                t = proc.cpu_times()
                total += t.user + t.system
        except psutil.Error:
            pass
    return total


def _cpu(name: str) -> float:
    return time.process_time() + (_children_cpu() if name == "local" else _ray_cpu())


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", type=int, default=4)
    ap.add_argument("--pairs", type=int, default=7500, help="antipodal pairs per object (paper: 7500)")
    ap.add_argument("--workers", type=int, default=2, help="pool processes; a local Ray instance's CPUs")
    ap.add_argument("--rounds", type=int, default=1, help="runs of each backend, interleaved")
    ap.add_argument("--ray-address", default=None, help="a Ray cluster (default: $RAY_ADDRESS, else local)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    t0 = time.perf_counter()
    meshes, parts, shapes, centers, quats = build_mix(args.objects, args.pairs, args.seed)
    n = len(centers)
    print(f"{n} candidates on {len(meshes)} objects ({n / len(meshes):.0f} per object; built in "
          f"{time.perf_counter() - t0:.0f} s)")

    t0 = time.perf_counter()
    ray = backend.connect(args.workers, args.ray_address or os.environ.get("RAY_ADDRESS"))
    ray_cores = int(ray.cluster_resources().get("CPU", args.workers))
    print(f"Ray: {ray_cores} CPUs, ready in {time.perf_counter() - t0:.1f} s")

    runs, reference = [], None
    for r in range(args.rounds):
        for name, cores in (("local", args.workers), ("ray", ray_cores)):
            t0, c0 = time.perf_counter(), _cpu(name)
            status = simulate_shapes(meshes, shapes, centers, quats, parts=parts, workers=args.workers,
                                     progress=False, backend=name, ray_address=args.ray_address)
            wall, cpu = time.perf_counter() - t0, _cpu(name) - c0
            if reference is None:
                reference = status
            assert np.array_equal(status, reference), f"{name} gave other verdicts"
            runs.append((r + 1, name, cores, wall, cpu, n / (wall * cores), n / cpu))
            print(f"round {r + 1}, {name}: {wall:.1f} s, {cpu:.1f} CPU s", flush=True)

    hours = lambda rate: PAPER_GRASPS / (rate * CORES) / 3600  # noqa: E731
    print(f"\n{'round':>5}  {'backend':<7}  {'cores':>5}  {'wall s':>8}  {'CPU s':>7}  {'grasps/s/core':>13}  "
          f"{'grasps/CPU s':>12}  {'paper-scale simulation, h per 64 cores: by wall, by CPU':>56}")
    for r, name, cores, wall, cpu, rate, per_cpu in runs:
        print(f"{r:>5}  {name:<7}  {cores:>5}  {wall:>8.1f}  {cpu:>7.1f}  {rate:>13.0f}  {per_cpu:>12.0f}  "
              f"{hours(rate):>47.2f}  {hours(per_cpu):>7.2f}")
    mean = {name: [np.mean([run[k] for run in runs if run[1] == name]) for k in (5, 6)] for name in ("local", "ray")}
    print(f"\nray / local throughput: {mean['ray'][0] / mean['local'][0]:.1%} by wall seconds x cores, "
          f"{mean['ray'][1] / mean['local'][1]:.1%} by CPU seconds (goal: at least 85 % at 2 workers); "
          "same verdicts on both: yes")
    backend.shutdown()


if __name__ == "__main__":
    main()
