"""The one atomic-write helper: a failed write keeps the old file and leaves nothing behind."""
import os

import pytest

from l2g.atomic import atomic_path, write_bytes, write_text


def test_write_replaces_the_file_and_makes_its_folders(tmp_path):
    path = tmp_path / "a" / "b" / "out.txt"
    write_text(path, "first")
    write_text(path, "second")
    assert path.read_text() == "second"
    assert sorted(p.name for p in path.parent.iterdir()) == ["out.txt"]
    assert (os.stat(path).st_mode & 0o777) == 0o644   # readable by all, as open() makes it


def test_interrupted_write_keeps_the_old_content_and_no_temporary(tmp_path):
    path = write_bytes(tmp_path / "model.pt", b"old")
    with pytest.raises(KeyboardInterrupt):
        with atomic_path(path) as tmp:
            tmp.write_bytes(b"half")
            raise KeyboardInterrupt
    assert path.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["model.pt"]


def test_the_temporary_lies_beside_the_target_until_the_end(tmp_path):
    path = tmp_path / "table.csv"
    with atomic_path(path) as tmp:
        assert tmp.parent == path.parent and tmp != path
        tmp.write_text("x")
        assert not path.exists()          # nobody sees the file before it is whole
    assert path.read_text() == "x"


def test_csv_and_figure_writers_put_whole_files_in_place(tmp_path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pandas as pd

    from l2g.atomic import save_figure, write_csv

    frame = pd.DataFrame({"a": [0.123456789, 2.0], "b": ["x", "y"]})
    path = write_csv(frame, tmp_path / "t" / "table.csv", float_format="%.5g")
    assert path.read_text() == "a,b\n0.12346,x\n2,y\n"           # no index, the format as given
    fig, _ = plt.subplots()
    png = save_figure(fig, tmp_path / "t" / "figure.png", dpi=20)
    plt.close(fig)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"            # the format from the extension
    assert sorted(p.name for p in (tmp_path / "t").iterdir()) == ["figure.png", "table.csv"]
