"""Atomic output: every file is written under a temporary name and renamed when complete.

One helper for the whole library, so an interrupted run (even SIGKILL) never leaves a
half-written file under its final name.
"""

from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path

__all__ = ["atomic_path", "write_text", "nearest_existing"]


@contextmanager
def atomic_path(path):
    """Yield a temporary path beside ``path``; rename it to ``path`` when the block succeeds.

    The temporary name keeps the extension (``.name.tmp-<pid>.ext``) so writers that choose a
    format from it (PNG, EXR) still work; it is removed if the block raises. The parent folder
    is created. Files are created with the ordinary permissions (umask), unlike ``mkstemp``.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except FileExistsError:  # a file stands where a parent folder should be
        raise NotADirectoryError(f"{path}: cannot create its folder {path.parent}: "
                                 f"a file is in the way") from None
    tmp = path.with_name(f".{path.stem}.tmp-{os.getpid()}{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_text(path, text):
    """Write ``text`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def nearest_existing(path):
    """``path`` or its nearest existing ancestor (absolute; the current folder for a relative
    leaf): where a file or folder about to be created will live, for free-space and
    permission checks before writing."""
    p = Path(os.path.abspath(path))
    while not p.exists() and p != p.parent:
        p = p.parent
    return p
