"""`l2g gpnet-splits`: GPNet's train / test split written into a gpnet_data/ folder."""
import os
from pathlib import Path

import pytest

from l2g.cli import main
from l2g.objects.splits import gpnet_test_shapes, write_gpnet_splits

ROOT = Path(__file__).resolve().parents[1]
GPNET = Path(os.environ.get("L2G_SHARED", ROOT.parent / "shared")) / "datasets" / "gpnet_objects"


def _folder(tmp_path, shapes):
    (tmp_path / "urdf").mkdir(parents=True)
    for s in shapes:
        (tmp_path / "urdf" / f"{s}.urdf").write_text("")
    return tmp_path


def test_thirty_test_shapes_and_the_rest_for_training(tmp_path):
    test = gpnet_test_shapes()
    assert len(test) == len(set(test)) == 30
    folder = _folder(tmp_path / "gpnet_data", [*test, "box000", "cylinder003"])
    assert main(["gpnet-splits", str(folder)]) == 0
    assert (folder / "test_set.csv").read_text().split() == test
    assert (folder / "train_set.csv").read_text().split() == ["box000", "cylinder003"]
    assert main(["gpnet-splits", str(folder)]) == 2                 # kept unless --overwrite
    assert main(["gpnet-splits", str(folder), "--overwrite"]) == 0


@pytest.mark.skipif(not GPNET.is_dir(), reason=f"{GPNET} (GPNet's objects) not available")
def test_the_split_of_gpnets_own_folder(tmp_path):
    folder = _folder(tmp_path, [p.stem for p in (GPNET / "urdf").glob("*.urdf")])
    assert write_gpnet_splits(folder) == (196, 30)
    for name in ("train_set.csv", "test_set.csv"):
        assert set((folder / name).read_text().split()) == set((GPNET / name).read_text().split())


def test_a_folder_that_is_not_gpnet_data_is_one_error_line(tmp_path, capsys):
    assert main(["gpnet-splits", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "urdf/" in err and str(tmp_path) in err
    _folder(tmp_path / "x", ["box000"])
    with pytest.raises(ValueError, match="30 test objects have no URDF"):
        write_gpnet_splits(tmp_path / "x")
