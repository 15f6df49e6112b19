"""GPNet's train / test split for a GPNet-simulator ``gpnet_data/`` folder.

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

TEST_SHAPES_FILE = Path(__file__).with_name("gpnet_test_shapes.txt")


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
    for name, names in (("train_set.csv", train), ("test_set.csv", test)):
        path = folder / name
        if path.is_file() and not overwrite:
            raise ValueError(f"{path}: exists; pass --overwrite to replace it")
    for name, names in (("train_set.csv", train), ("test_set.csv", test)):
        (folder / name).write_text("\n".join(names) + "\n")
    return len(train), len(test)
