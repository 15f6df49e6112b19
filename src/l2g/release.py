"""The shipped checkpoints: ``release/<benchmark>/<run>.pt``, git-tracked copies of what `dvc repro` trains.

A fresh clone has no ``models/`` (they are DVC outputs, and there is no DVC remote), so
the ``release@<run>`` stages copy a benchmark's L2G-DeCo model (its first seed's) to
``release/<benchmark>/`` (``cache: false``: git holds them) and ``l2g predict`` /
``l2g demo`` fall back to the procedural benchmark's.  A released checkpoint is an ordinary l2g checkpoint
(``l2g.train.load_model`` and ``torch.load(weights_only=True)`` read it) holding

* the source's ``kind``, ``version``, ``config`` and ``state_dict``: every weight as
  it was trained (float32, bit for bit: the same predictions, nothing to measure);
* its ``extra`` without the training state: ``history`` (the per-epoch losses, which are
  ``reports/<benchmark>/train/<method>/<run>_seed<k>.csv``, and their wall-clock ``seconds``, which differ on
  every run) and whatever resume state a file may carry (``optimizer``, ``scheduler``,
  ``rng_state``); ``fingerprint`` (the run's settings: the point count ``predict`` samples
  to), ``epoch`` and ``method`` stay, and ``released_from`` names the source file;
* written as a zip whose entries are deflated, in torch's order, with fixed timestamps
  and an archive name that does not depend on the file name: the same weights give the
  same bytes (``torch.save`` names its archive after the file, and ``checkpoint.save``
  writes through a randomly named temporary file, so ``models/*.pt`` differ in their
  bytes on every run even when their weights are equal).  Deflating is lossless; it
  saves the weights that ``flush_tiny_`` set to zero.

``--half`` stores the floating-point weights in float16 (half the size; loading casts them
back to float32): for a model over the 30 MB a git-tracked file may have, shipped only
where its Table 5.1 is shown unchanged (``benchmarks/half_precision.py``).
``extra["weights"]`` then says ``float16``, and :func:`check_release` compares each
weight with its float16 rounding.

``check_release(src, dst)`` lists every difference between a release and its source
(an empty list: the same model).  The ``release@<run>`` stages' ``dvc.lock`` entries tie
the shipped files to the trained ones (``tests/test_release.py`` checks them)::

    python -m l2g.release models/procedural/l2g_deco_seed0.pt --out release/procedural --name l2g_deco
    python -m l2g.release --check models/procedural/l2g_deco_seed0.pt release/procedural/l2g_deco.pt
"""
from __future__ import annotations

import argparse
import io
import os
import sys
import zipfile
from pathlib import Path

import torch

from l2g import atomic
from l2g.models import checkpoint as ckpt

#: ``extra`` entries a release leaves out: the training curves and any resume state.
DROPPED_EXTRA = ("history", "optimizer", "scheduler", "rng_state")
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)


def _half(t: torch.Tensor) -> torch.Tensor:
    return t.half() if t.is_floating_point() else t


def release_payload(payload: dict, source_name: str, half: bool = False) -> dict:
    """The payload a release holds: ``payload`` less the training state of its ``extra``
    (``half``: floating-point weights in float16)."""
    extra = {k: v for k, v in dict(payload.get("extra") or {}).items() if k not in DROPPED_EXTRA}
    extra["released_from"] = str(source_name)
    if half:
        extra["weights"] = "float16"
    out = {k: v for k, v in payload.items() if k != "extra"}
    out["state_dict"] = {k: (_half(v) if half else v).detach().cpu().contiguous()
                         for k, v in payload["state_dict"].items()}
    out["extra"] = extra
    return out


def _deterministic_zip(raw: bytes) -> bytes:
    """``torch.save``'s zip rewritten with deflated entries and fixed metadata."""
    out = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(raw)) as src, zipfile.ZipFile(out, "w") as dst:
        for info in src.infolist():
            entry = zipfile.ZipInfo(info.filename, date_time=_ZIP_TIME)
            entry.compress_type = zipfile.ZIP_DEFLATED
            entry.create_system = 3
            entry.external_attr = 0o644 << 16
            dst.writestr(entry, src.read(info), compresslevel=9)
    return out.getvalue()


def release_bytes(src: str | os.PathLike, half: bool = False) -> bytes:
    """The bytes :func:`release_checkpoint` writes for the checkpoint ``src``."""
    src = Path(src)
    payload = ckpt.read(src)
    if "state_dict" not in payload:
        raise ValueError(f"{src}: checkpoint without state_dict")
    buffer = io.BytesIO()   # a file-less save: torch names the archive "archive"
    torch.save(release_payload(payload, src.name, half), buffer)
    return _deterministic_zip(buffer.getvalue())


def release_checkpoint(src: str | os.PathLike, dst: str | os.PathLike, half: bool = False) -> Path:
    """Write the release of checkpoint ``src`` to ``dst`` (atomically); returns ``dst``."""
    data = release_bytes(src, half)
    return atomic.write_bytes(dst, data)


def _same_tensor(a: torch.Tensor, b: torch.Tensor) -> bool:
    """Bit for bit (NaN payloads and signed zeros included)."""
    if a.dtype != b.dtype or a.shape != b.shape:
        return False
    a, b = a.detach().cpu().contiguous(), b.detach().cpu().contiguous()
    return a.numel() == 0 or bool(torch.equal(a.reshape(-1).view(torch.uint8), b.reshape(-1).view(torch.uint8)))


def check_release(src: str | os.PathLike, dst: str | os.PathLike) -> list[str]:
    """Differences between the release ``dst`` and the checkpoint ``src`` ([] : the same model).

    Compared: ``kind``, ``version``, ``config``, every tensor of ``state_dict`` (dtype,
    shape and bits; of the float16 rounding for a ``--half`` release) and every ``extra``
    entry a release keeps.
    """
    a, b = ckpt.read(src), ckpt.read(dst)
    half = dict(b.get("extra") or {}).get("weights") == "float16"
    problems = []
    for key in ("kind", "version", "config"):
        if a.get(key) != b.get(key):
            problems.append(f"{key} differs: {a.get(key)!r} in {src}, {b.get(key)!r} in {dst}")
    sa, sb = a.get("state_dict") or {}, b.get("state_dict") or {}
    if set(sa) != set(sb):
        missing, added = sorted(set(sa) - set(sb)), sorted(set(sb) - set(sa))
        problems.append(f"state_dict keys differ: {len(missing)} missing (e.g. {missing[:1]}), "
                        f"{len(added)} extra (e.g. {added[:1]})")
    changed = [k for k in sorted(set(sa) & set(sb)) if not _same_tensor(_half(sa[k]) if half else sa[k], sb[k])]
    if changed:
        problems.append(f"{len(changed)} of {len(sa)} weight tensors differ (first: {changed[0]})")
    want = release_payload(a, Path(src).name, half)["extra"]
    want.pop("released_from")
    got = {k: v for k, v in dict(b.get("extra") or {}).items() if k != "released_from"}
    if want != got:
        keys = sorted(k for k in set(want) | set(got) if want.get(k) != got.get(k))
        problems.append(f"extra differs on {keys}")
    return problems


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m l2g.release", description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoints", nargs="+", type=Path,
                        help="checkpoints to release (or, with --check, SOURCE RELEASE)")
    parser.add_argument("--out", type=Path, default=Path("release"),
                        help="folder of the releases (default release/)")
    parser.add_argument("--name",
                        help="the release's file name without .pt (one checkpoint; default: its own name)")
    parser.add_argument("--half", action="store_true",
                        help="float16 weights (see the module's docstring)")
    parser.add_argument("--check", action="store_true",
                        help="compare SOURCE and RELEASE instead of writing")
    args = parser.parse_args(argv)
    try:
        if args.check:
            if len(args.checkpoints) != 2:
                parser.error("--check takes SOURCE RELEASE")
            problems = check_release(*args.checkpoints)
            for p in problems:
                print(f"differs: {p}", file=sys.stderr)
            print(f"{args.checkpoints[1]}: {'the same model as' if not problems else 'NOT the model of'} "
                  f"{args.checkpoints[0]}")
            return 1 if problems else 0
        if args.name and len(args.checkpoints) != 1:
            parser.error("--name takes one checkpoint")
        for src in args.checkpoints:
            dst = release_checkpoint(src, args.out / (f"{args.name}.pt" if args.name else src.name), args.half)
            problems = check_release(src, dst)
            if problems:
                raise ValueError(f"{dst} does not reproduce {src}: {problems[0]}")
            n = sum(t.numel() for t in ckpt.read(dst)["state_dict"].values())
            how = "rounded to float16" if args.half else "bit for bit"
            print(f"{src} ({src.stat().st_size / 1e6:.1f} MB) -> {dst} ({dst.stat().st_size / 1e6:.1f} MB, "
                  f"{n:,} weights {how})")
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
