"""Simulator benchmark: speed of the fast path vs GPNet's reference protocol, and how
often they agree, on a fixed mix of annotation candidates.

    python benchmarks/simulator.py [--objects 8] [--pairs 20] [--reference 300] [--workers 1]
                                   [--jitter 0.01]

Objects are procedural (``l2g.objects.procedural.make_object``, categories in turn),
simulated as their V-HACD decompositions (``l2g.objects.decompose``) as in prepare;
candidates come from ``l2g.data.annotation.sample_antipodal`` (seeded, so the mix is
the same every run) and are simulated at GPNet's protocol pose (+15 mm).  The last
line prints the speed ratio, fast path / reference protocol (the goal: >= 10x).  Speeds are grasps per second per core: CPU seconds of this
process with ``--workers 1``, wall seconds x workers otherwise (pool start-up
included, so small runs understate them).  The reference protocol
is run on a sample of the candidates, half of it among the grasps the fast path's
pre-check decides without stepping and half among those that need physics; its
speed and the overall agreement weigh the two halves by their share of all
candidates.
``--jitter`` perturbs the candidates (like a network's predictions) so that misses,
drops and near-collisions show up too.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from l2g.data.annotation import sample_antipodal
from l2g.objects.procedural import CATEGORIES, make_object
from l2g.objects.decompose import decompose
from l2g.sim import Status, protocol_pose, simulate_shapes
from l2g.sim.protocol import placement_collision, sweep_misses_object
from l2g.sim.world import World, object_spec

CODES = [int(s) for s in Status]


def jitter(centers, quats, sigma: float, rng):
    """Predicted-like grasps: centres moved by N(0, sigma) metres, orientations turned
    about a random axis by N(0, 10 sigma) radians (sigma = 0.01: ~6 degrees)."""
    from l2g.geometry import normalize, quat_multiply
    angle = rng.normal(0, 10 * sigma, len(quats))
    axis = normalize(rng.normal(size=(len(quats), 3)))
    turn = np.column_stack([np.cos(angle / 2), np.sin(angle / 2)[:, None] * axis])
    return centers + rng.normal(0, sigma, centers.shape), normalize(quat_multiply(turn, quats))


def build_mix(n_objects: int, n_pairs: int, seed: int):
    meshes, parts, shapes, centers, quats = {}, {}, [], [], []
    for i in range(n_objects):
        cat = CATEGORIES[i % len(CATEGORIES)]
        name = f"{cat}_{i:02d}"
        meshes[name] = make_object(cat, np.random.default_rng(seed + i))
        parts[name] = decompose(meshes[name])
        cand = sample_antipodal(meshes[name], seed + i, n_pairs)
        shapes += [name] * len(cand["centers"])
        centers.append(cand["centers"])
        quats.append(cand["quats"])
    return meshes, parts, np.array(shapes), np.concatenate(centers), np.concatenate(quats)


def precheck_decided(meshes, parts, shapes, centers, quats) -> np.ndarray:
    """True where the fast path decides without stepping (collision or missed object)."""
    out = np.zeros(len(centers), bool)
    posed = protocol_pose(centers, quats)
    for name, mesh in meshes.items():
        with World(object_spec(mesh, parts=parts[name])) as world:
            for i in np.flatnonzero(shapes == name):
                world.reset()
                world.gripper.place(posed[i], quats[i, [1, 2, 3, 0]])
                out[i] = (placement_collision(world, True) is not None
                          or sweep_misses_object(world))
    return out


def timed(fn, workers: int):
    """(result, seconds per core)."""
    wall, cpu = time.perf_counter(), time.process_time()
    result = fn()
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    return result, (cpu if workers == 1 else wall * workers)


def confusion(ref: np.ndarray, fast: np.ndarray) -> str:
    codes = [c for c in CODES if (ref == c).any() or (fast == c).any()]
    lines = ["reference \\ fast " + " ".join(f"{c:>5d}" for c in codes)]
    for r in codes:
        row = [int(((ref == r) & (fast == f)).sum()) for f in codes]
        lines.append(f"{r:>16d} " + " ".join(f"{v:>5d}" for v in row))
    return "\n".join(lines)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", type=int, default=8)
    ap.add_argument("--pairs", type=int, default=20, help="contact pairs per object")
    ap.add_argument("--reference", type=int, default=300,
                    help="grasps to run through the reference protocol (0: skip)")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jitter", type=float, default=0.0,
                    help="perturb the candidates like predictions (centre sigma, metres)")
    args = ap.parse_args(argv)

    meshes, parts, shapes, centers, quats = build_mix(args.objects, args.pairs, args.seed)
    if args.jitter > 0:
        centers, quats = jitter(centers, quats, args.jitter, np.random.default_rng(args.seed))
    n = len(centers)
    print(f"{n} candidates on {len(meshes)} objects ({', '.join(meshes)})")

    fast, fast_s = timed(lambda: simulate_shapes(meshes, shapes, centers, quats, parts=parts,
                                                 workers=args.workers, progress=False),
                         args.workers)
    decided = precheck_decided(meshes, parts, shapes, centers, quats)
    rows = [("grasps/s/core, fast path", f"{n / fast_s:.0f}"),
            ("share decided by the pre-check", f"{decided.mean():.1%}")]

    if args.reference > 0:
        rng = np.random.default_rng(args.seed)
        half = args.reference // 2
        pre = rng.permutation(np.flatnonzero(decided))[:half]
        phys = rng.permutation(np.flatnonzero(~decided))[:args.reference - len(pre)]
        idx = np.concatenate([pre, phys])

        def reference(part):
            return timed(lambda: simulate_shapes(meshes, shapes[part], centers[part], quats[part],
                                                 parts=parts, workers=args.workers,
                                                 progress=False, mode="reference"), args.workers)

        (ref_pre, s_pre), (ref_phys, s_phys) = reference(pre), reference(phys)
        ref = np.concatenate([ref_pre, ref_phys])
        share = decided.mean()
        # seconds per grasp of the reference on the whole mix, from the two halves
        ref_per_grasp = (share * s_pre / max(len(pre), 1)
                         + (1 - share) * s_phys / max(len(phys), 1))

        def agreement(same):
            """(pre-check half, physics half, all candidates weighted by share)."""
            a_pre = same[:len(pre)].mean() if len(pre) else 1.0
            a_phys = same[len(pre):].mean() if len(phys) else 1.0
            return a_pre, a_phys, share * a_pre + (1 - share) * a_phys

        agree_pre, agree_phys, overall = agreement(ref == fast[idx])
        _, success_phys, success_all = agreement((ref == 0) == (fast[idx] == 0))
        rows += [("grasps/s/core, reference protocol", f"{1 / ref_per_grasp:.0f}"),
                 ("speedup", f"{(n / fast_s) * ref_per_grasp:.1f}x"),
                 ("agreement, pre-check decided", f"{agree_pre:.1%} of {len(pre)}"),
                 ("agreement, physics decided", f"{agree_phys:.1%} of {len(phys)}"),
                 ("agreement, all (weighted)", f"{overall:.1%}"),
                 ("success/failure agreement, physics decided", f"{success_phys:.1%}"),
                 ("success/failure agreement, all (weighted)", f"{success_all:.1%}")]

    width = max(len(k) for k, _ in rows)
    print()
    for key, value in rows:
        print(f"{key:<{width}}  {value}")
    counts = {int(c): int((fast == c).sum()) for c in CODES}
    print("\nstatus histogram (fast path, all candidates): "
          + ", ".join(f"{Status(c).name.lower()} {v} ({v / n:.1%})" for c, v in counts.items()))
    if args.reference > 0:
        print("\nconfusion on the reference sample (rows reference, columns fast):")
        print(confusion(ref, fast[idx]))
        print(f"\nspeed ratio fast / reference: {(n / fast_s) * ref_per_grasp:.1f}x")


if __name__ == "__main__":
    main()
