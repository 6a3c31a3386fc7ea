"""Where numba keeps pilefit's compiled kernels: one cache folder per state of the sources.

Guard against stale machine code: numba's on-disk cache (``cache=True``) checks only the
source file of the function it compiled. A kernel that inlines or calls functions of another
file (every fit, render and synthesis kernel calls the SGGX core of :mod:`pilefit.kernels`)
keeps its old machine code when only that other file changes, and silently computes with the
old formulas. The folder chosen here is keyed by the contents of every pilefit ``.py`` file
that imports numba (every file with compiled code), so an edit of any compiled code (or an
upgrade) starts from an empty cache (one compilation, then cached again); edits elsewhere,
including files that only mention numba in their text, keep the cache.

A ``NUMBA_CACHE_DIR`` set by the user is respected as it is.
"""

from __future__ import annotations

import hashlib
import os
import re
import sys
from pathlib import Path

__all__ = ["source_key", "cache_root", "configure"]

#: A line that imports numba (``import numba``, ``from numba import ...``, ``from numba.x ...``).
_IMPORTS_NUMBA = re.compile(rb"^[ \t]*(import numba\b|from numba[ .])", re.M)


def source_key(package_dir):
    """A 16-hex-digit key of the ``.py`` files under ``package_dir`` that import numba
    (relative path and contents): it changes whenever compiled code is edited."""
    root = Path(package_dir)
    h = hashlib.sha256()
    for p in sorted(root.rglob("*.py")):
        data = p.read_bytes()
        if _IMPORTS_NUMBA.search(data):
            h.update(p.relative_to(root).as_posix().encode() + b"\0" + hashlib.sha256(data).digest())
    return h.hexdigest()[:16]


def cache_root():
    """``$XDG_CACHE_HOME/pilefit/numba`` (default ``~/.cache/pilefit/numba``)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "pilefit" / "numba"


def configure(package_dir):
    """Point numba's cache at ``cache_root() / source_key(package_dir)`` unless the user set
    ``NUMBA_CACHE_DIR``; returns the folder in use (None: the user's, or no writable place,
    in which case numba's default next to the sources applies)."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return None
    folder = cache_root() / source_key(package_dir)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:  # guard: read-only home; numba falls back to its own locations
        return None
    os.environ["NUMBA_CACHE_DIR"] = str(folder)  # read by numba at import, and by subprocesses
    numba = sys.modules.get("numba")
    if numba is not None:  # numba imported first: its config was read already
        numba.config.CACHE_DIR = str(folder)
    return folder
