"""Blocks of texels computed once and kept on disk for a writer that reads its values several
times (:class:`KeptBlocks`, used by :func:`pilefit.btf.dfmf_write.write_btf` for block callables)."""

from __future__ import annotations

import mmap
import os
import shutil
import tempfile

import numpy as np

from ..atomic import nearest_existing

__all__ = ["KeptBlocks"]


def _nearest_dir(path):
    """The nearest existing folder at or above ``path``'s folder (where the file will go)."""
    return nearest_existing(os.path.dirname(os.path.abspath(path)))


class KeptBlocks:
    """A block callable ``values(x0, y0, w, h)`` whose blocks are computed once and kept.

    The first call for a block calls ``values`` and appends the block's bytes to an unnamed
    temporary file in ``path``'s folder (``tempfile.TemporaryFile``: it has no name, so it
    disappears when closed, when the process dies, or on any error); later calls for the same
    block map it back read-only (``mmap``, no copy: the page cache holds the file, the
    process only the block in use). The block comes back bit for bit, in the memory layout it
    had (a channel-major view stays one), so the writer computes the same numbers as when it
    called ``values`` again.

    Disk space is never taken from the output: a block is kept only while the folder's free
    space stays above ``reserve`` bytes after it, and a failed write (a full disk, an
    unwritable folder) only stops the keeping; blocks not kept are computed again when asked
    for (the previous behaviour). Memory: one block, as without keeping.

    Attributes ``kept``, ``computed``, ``read`` (block counts) and ``kept_bytes`` report what happened.
    """

    def __init__(self, values, path, reserve):
        self.values, self.where, self.reserve = values, _nearest_dir(path), int(reserve)
        self.index = {}
        self.file = None
        self.end = 0  # end of the file: blocks start at page boundaries (for mmap)
        self.full = False
        self.kept = self.computed = self.read = self.kept_bytes = 0

    def __call__(self, x0, y0, w, h):
        key = (int(x0), int(y0), int(w), int(h))
        hit = self.index.get(key)
        if hit is not None:
            self.read += 1
            return self._read(*hit)
        blk = self.values(x0, y0, w, h)
        self.computed += 1
        if not self.full:
            self._keep(key, blk)
        return blk

    def _keep(self, key, blk):
        if not isinstance(blk, np.ndarray) or blk.ndim != 5 or blk.dtype.kind != "f" or blk.size == 0:
            return  # the writer refuses it (shape) or converts it each pass: nothing to save
        cm = np.moveaxis(blk, -1, 0)
        channel_major = cm.flags.c_contiguous and not blk.flags.c_contiguous
        data = cm if channel_major else np.ascontiguousarray(blk)
        page = mmap.ALLOCATIONGRANULARITY
        start = -(-self.end // page) * page
        try:
            if shutil.disk_usage(self.where).free - data.nbytes < self.reserve:
                self.full = True
                return
            if self.file is None:
                self.file = tempfile.TemporaryFile(dir=self.where, prefix=".pilefit-blocks-")
            mv, off = memoryview(data).cast("B"), start
            while len(mv):
                k = os.pwrite(self.file.fileno(), mv, off)
                mv, off = mv[k:], off + k
        except OSError:  # full disk, unwritable folder: keep what is kept, compute the rest
            self.full = True
            if self.file is not None:
                try:
                    os.ftruncate(self.file.fileno(), self.end)
                except OSError:
                    pass
            return
        self.index[key] = (start, data.shape, data.dtype, channel_major)
        self.end = start + data.nbytes
        self.kept += 1
        self.kept_bytes += data.nbytes

    def _read(self, off, shape, dtype, channel_major):
        count = int(np.prod(shape))
        m = mmap.mmap(self.file.fileno(), count * dtype.itemsize, prot=mmap.PROT_READ, offset=off)
        buf = np.frombuffer(m, dtype=dtype, count=count).reshape(shape)  # unmapped with the array
        return np.moveaxis(buf, 0, -1) if channel_major else buf

    def close(self):
        """Delete the temporary file (blocks still mapped stay readable until released)."""
        if self.file is not None:
            self.file.close()
            self.file = None
        self.index.clear()
        self.full = True
