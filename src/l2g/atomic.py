"""Atomic file writes: a reader (or a resumed run) sees a file's old content or its new
content, never a half-written one, whatever interrupts the writer.

Every pipeline output and checkpoint is written through :func:`atomic_path`: the data go to
a temporary file in the same folder, which one ``os.replace`` then puts in place (the same
file system, so the rename is atomic).  A failed write leaves the old file as it was and no
temporary behind.  Folders are put in place by a directory rename where that is the right
tool (``data/prepare.py``'s resumable store); that is not this module's job.
"""
from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

FILE_MODE = 0o644   # what a plain open() gives under the usual umask; mkstemp would give 0o600


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, mode: int = FILE_MODE) -> Iterator[Path]:
    """A temporary path beside ``path`` to write to; on a clean exit it replaces ``path``
    (made with its parents if need be), on an exception it is removed and ``path`` kept."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # the temporary keeps the target's extension: np.save, np.savez and savefig read it
    fd, name = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=f".tmp{path.suffix}", dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically; returns ``path``."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def write_csv(frame, path: str | os.PathLike, **to_csv) -> Path:
    """``frame.to_csv(path, index=False, **to_csv)`` (a pandas DataFrame), atomically."""
    with atomic_path(path) as tmp:
        frame.to_csv(tmp, index=False, **to_csv)
    return Path(path)


def save_figure(fig, path: str | os.PathLike, **savefig) -> Path:
    """``fig.savefig(path, **savefig)`` (a matplotlib figure), atomically; the format is
    ``path``'s extension."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, **savefig)
    return Path(path)


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8, its line ends as given: ``\\n`` on every platform) to ``path``
    atomically; returns ``path``."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(text.encode("utf-8"))
    return Path(path)
