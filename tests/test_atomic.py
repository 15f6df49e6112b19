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
