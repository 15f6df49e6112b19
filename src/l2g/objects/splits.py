"""Split files: their names and reader, and GPNet's train / test split for a
GPNet-simulator ``gpnet_data/`` folder.

A split file (``train_set.csv``, ``test_set.csv``, our ``shift_set.csv``) lists one shape
name per line, no header (GPNet's format; docs/data.md).  :func:`read_split` reads one
wherever it lies: in GPNet-simulator's folder (:func:`l2g.objects.catalog.gpnet_objects`)
or in a benchmark's root (:class:`l2g.data.layout.GPNetData`, whose writer is
:func:`l2g.data.layout.write_splits`).

GPNet-simulator ships its objects (``urdf/``, ``processed/``) but no split files; the
``gpnet`` benchmark reads ``train_set.csv`` and ``test_set.csv`` (one shape name per
line).  GPNet's 30 test objects, the ones the thesis' Tables 5.1 and 5.4 are measured
on, are the shapes of GPNet's released test-set predictions
(``gpnet_data/prediction/nms_poses_view0.txt``); their names are
``gpnet_test_shapes.txt`` beside this file.  Every other object is a training object.

    python -m l2g gpnet-splits data/external/gpnet_data
"""
from __future__ import annotations

from pathlib import Path

from l2g import atomic

TEST_SHAPES_FILE = Path(__file__).with_name("gpnet_test_shapes.txt")
#: Each split's file name.
SPLIT_FILES = {"train": "train_set.csv", "test": "test_set.csv", "shift": "shift_set.csv"}
#: Shapes GPNet's own loader skips (listed in its train_set.csv, broken annotations).
EXCLUDED_SHAPES = ("4eefe941048189bdb8046e84ebdc62d2",)


def read_split(path) -> list[str]:
    """Shape names of a split file (GPNet: one per line, extension dropped)."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"missing split file: {path}")
    names = []
    for line in path.read_text(encoding="utf-8").splitlines():
        name = line.strip().split(",")[0].strip().split(".")[0]
        if name and name not in EXCLUDED_SHAPES:
            names.append(name)
    return names


def gpnet_test_shapes() -> list[str]:
    return [line.strip() for line in TEST_SHAPES_FILE.read_text().splitlines() if line.strip()]


def write_gpnet_splits(folder: str | Path, overwrite: bool = False) -> tuple[int, int]:
    """Write ``folder``/train_set.csv and test_set.csv from the shapes of ``folder``/urdf;
    returns (train, test) counts.  Existing split files are kept unless ``overwrite``."""
    folder = Path(folder)
    urdf = folder / "urdf"
    if not urdf.is_dir():
        raise ValueError(f"{folder}: expected GPNet-simulator's gpnet_data/ folder with urdf/<shape>.urdf "
                         "(git clone https://github.com/mrudorfer/GPNet-simulator; its gpnet_data/)")
    shapes = sorted(p.stem for p in urdf.glob("*.urdf"))
    test = gpnet_test_shapes()
    missing = [s for s in test if s not in shapes]
    if missing:
        raise ValueError(f"{urdf}: {len(missing)} of GPNet's {len(test)} test objects have no URDF "
                         f"(first: {missing[0]}); is this GPNet-simulator's gpnet_data/?")
    train = [s for s in shapes if s not in set(test)]
    for split in ("train", "test"):
        path = folder / SPLIT_FILES[split]
        if path.is_file() and not overwrite:
            raise ValueError(f"{path}: exists; pass --overwrite to replace it")
    for split, names in (("train", train), ("test", test)):
        atomic.write_text(folder / SPLIT_FILES[split], "\n".join(names) + "\n")
    return len(train), len(test)
