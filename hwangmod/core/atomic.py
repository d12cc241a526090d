"""Atomic file writes: content goes to a temporary file beside the target, then ``os.replace`` renames it.

A reader, a resumed job or a concurrent writer of the same content never sees a half-written file. The
temporary name ``.<name>.tmp-<pid>`` carries the process id, so two processes writing the same target
never share a temporary file. Standard library only: every layer may use it.
"""

from __future__ import annotations

import os
import shutil
from contextlib import contextmanager
from pathlib import Path


def temp_path(path) -> Path:
    """The temporary name this process uses for ``path`` (same folder, so the rename is atomic)."""
    path = Path(path)
    return path.with_name(f".{path.name}.tmp-{os.getpid()}")


@contextmanager
def atomic_path(path):
    """Yield a temporary path to write; on success it is renamed onto ``path``, on error removed.

    For writers that take a file name and do not infer the format from its suffix (``torch.save``,
    ``np.save`` to a file object); the temporary name ends in ``.tmp-<pid>``. Creates the parent folder.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_path(path)
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_bytes_atomic(path, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def write_text_atomic(path, text: str, encoding: str = "utf-8") -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding=encoding)


def copy_atomic(src, dst) -> None:
    with atomic_path(dst) as tmp:
        shutil.copyfile(src, tmp)
