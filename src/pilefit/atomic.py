"""Atomic output: every file is written under a temporary name and renamed when complete.

One helper for the whole library, so an interrupted run (even SIGKILL) never leaves a
half-written file under its final name. :func:`atomic_paths` does the same for an output of
several files (a glTF and its side files): all are written under temporary names and renamed
at the end, so the output is complete or absent. Folders created for an output that then
fails are removed again.
"""

from __future__ import annotations

import os
import stat
from contextlib import contextmanager
from pathlib import Path

__all__ = ["atomic_path", "atomic_paths", "write_text", "nearest_existing", "OutputError",
           "check_replaceable", "temporary_name", "make_parents", "remove_folders", "final_names"]


class OutputError(ValueError):
    """An output path that cannot be written (names the file and the problem)."""


def check_replaceable(path):
    """Refuse ``path`` when it exists and is not a regular file or folder.

    A device (``/dev/null``), FIFO or socket would be swapped out by the final rename (as root,
    ``/dev/null`` would become a regular file), so it is never an output.

    Raises
    ------
    OutputError
        ``path`` is a device, FIFO or socket.
    """
    try:
        mode = os.stat(path).st_mode
    except OSError:  # missing (or unreadable: the write reports it)
        return
    if not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
        raise OutputError(f"{path}: exists and is not a regular file (a device, FIFO or socket); "
                          "refusing to replace it (give a file name)")


def make_parents(folder):
    """Create ``folder`` and its missing ancestors; returns the ones created, deepest first."""
    folder = Path(folder)
    missing = []
    p = folder
    while not p.exists() and p != p.parent:
        missing.append(p)
        p = p.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except FileExistsError:  # a file stands where a parent folder should be
        remove_folders(missing)
        raise NotADirectoryError(f"{folder}: cannot create this folder: a file is in the way") from None
    except BaseException:
        remove_folders(missing)
        raise
    return missing


def remove_folders(folders):
    """Remove the (empty) ``folders``, deepest first; folders that are not empty stay."""
    for f in folders:
        try:
            os.rmdir(f)
        except OSError:
            pass


def temporary_name(path):
    """The temporary name of ``path`` while it is written: ``.<stem>.tmp-<pid><suffix>`` beside it
    (the extension is kept, so writers that choose a format from it still work)."""
    path = Path(path)
    return path.with_name(f".{path.stem}.tmp-{os.getpid()}{path.suffix}")


@contextmanager
def atomic_path(path):
    """Yield a temporary path beside ``path``; rename it to ``path`` when the block succeeds.

    The temporary name is :func:`temporary_name`; it is removed if the block raises, and so are
    the parent folders this call created. Files are created with the ordinary permissions
    (umask), unlike ``mkstemp``. An existing device, FIFO or socket at ``path`` is refused
    (:func:`check_replaceable`).
    """
    with atomic_paths([path]) as (tmp,):
        yield tmp


@contextmanager
def atomic_paths(paths):
    """Yield temporary paths for several outputs; rename them all when the block succeeds.

    Parameters
    ----------
    paths : sequence of str or Path
        The final names (distinct).

    Yields
    ------
    list of Path
        One :func:`temporary_name` per path, in the same order. When the block raises (a full
        disk, Ctrl-C), every temporary file is removed and no final name is touched; when a
        rename fails, the outputs already renamed are removed too, so the output is complete or
        absent. Parent folders created here are removed again on failure.
    """
    paths = [Path(p) for p in paths]
    for p in paths:
        check_replaceable(p)
    created = []
    try:
        for p in paths:
            created = make_parents(p.parent) + created  # deepest first
        tmps = [temporary_name(p) for p in paths]
        done = []
        try:
            yield tmps
            for tmp, p in zip(tmps, paths):
                os.replace(tmp, p)
                done.append(p)
        except BaseException:
            for p in done:  # a later rename failed: the set would be incomplete
                _unlink(p)
            raise
        finally:
            for tmp in tmps:
                _unlink(tmp)
    except BaseException:
        remove_folders(created)
        raise


def _unlink(path):
    """Remove ``path`` if it is there."""
    try:
        os.unlink(path)
    except FileNotFoundError:
        pass


def final_names(text, tmps, paths):
    """``text`` (an error message) with each temporary name of :func:`atomic_paths` replaced by
    its final name, so a failed write names the file the user asked for."""
    text = str(text)
    for tmp, path in zip(tmps, paths):
        text = text.replace(str(tmp), str(path))
    return text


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
