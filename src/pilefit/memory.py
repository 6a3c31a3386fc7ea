"""How much memory a command may use, and how a byte count reads.

The one place behind every memory refusal (the command line's guards, the texture reader's
check of a declared size, the config's tile-job estimate).
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["available_memory", "format_bytes"]


def _cgroup_limit():
    """The memory limit of this process's cgroup (v2 or v1), bytes, or None."""
    for f in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            text = Path(f).read_text().strip()
        except OSError:
            continue
        if text.isdigit() and int(text) < 1 << 60:  # "max" or a huge number: no limit
            return int(text)
    return None


def available_memory():
    """Bytes of memory a command may use: ``MemAvailable`` of ``/proc/meminfo``.

    Falls back to the physical memory (``os.sysconf``) where ``/proc/meminfo`` is missing,
    and is capped by the cgroup limit (containers, SLURM jobs) when there is one.
    """
    avail = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                avail = int(line.split()[1]) * 1024
                break
    except (OSError, ValueError, IndexError):
        avail = None
    if avail is None:
        try:
            avail = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
        except (ValueError, OSError, AttributeError):
            avail = 1 << 62  # unknown: do not refuse
    limit = _cgroup_limit()
    return min(avail, limit) if limit else avail


def format_bytes(n):
    """``1.5e10`` -> ``'15 GB'`` (decimal units, two significant figures below 10)."""
    n = float(n)
    for unit, scale in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= scale:
            v = n / scale
            return f"{v:.1f} {unit}" if v < 10 else f"{v:.0f} {unit}"
    return f"{n:.0f} B"
