"""Tiles of a texture: the grid the pipeline fits as separate jobs, and the seam-free merge.

A tile is ``(x0, y0, w, h)``: column and row of its top-left texel and its size in texels,
rows top to bottom as in the BTF's images. Its name (used in file names) is
``x<x0:04d>y<y0:04d>w<w>h<h>``. Because every texel is fitted on its own (randomness seeded
from the texel's position, never the tile), merging is a placement: the merged texture does
not depend on the tile size.
"""

from __future__ import annotations

import re

import numpy as np

from .params import unflatten

__all__ = ["tile_grid", "tile_name", "parse_tile", "overlapping", "merge_tiles", "crop_region"]

_NAME = re.compile(r"^x(\d+)y(\d+)w(\d+)h(\d+)$")


def tile_grid(width, height, size):
    """Tiles covering a ``width`` x ``height`` texture row by row; edge tiles are clipped.

    Returns a list of ``(x0, y0, w, h)``. ``ValueError`` for a non-positive size.
    """
    from .fit.pairs import tile_grid as blocks  # the fitter's own grid: one definition (no numba)

    width, height, size = int(width), int(height), int(size)
    if width < 1 or height < 1:
        raise ValueError(f"texture size must be positive, got {width}x{height}")
    if size < 1:
        raise ValueError(f"tile size must be >= 1, got {size}")
    return blocks(width, height, size)


def tile_name(tile):
    """File-name form of ``(x0, y0, w, h)``, e.g. ``x0016y0000w16h16``."""
    x0, y0, w, h = (int(v) for v in tile)
    return f"x{x0:04d}y{y0:04d}w{w}h{h}"


def parse_tile(name):
    """``(x0, y0, w, h)`` from a tile (or region) name; ``ValueError`` if malformed."""
    m = _NAME.match(str(name))
    if not m:
        raise ValueError(f"not a tile name: {name!r} (expected x<col>y<row>w<width>h<height>)")
    x0, y0, w, h = (int(v) for v in m.groups())
    if w < 1 or h < 1:
        raise ValueError(f"tile {name!r} is empty")
    return x0, y0, w, h


def overlapping(tiles, region):
    """The tiles of ``tiles`` that share at least one texel with ``region`` (both ``(x0, y0, w, h)``)."""
    rx, ry, rw, rh = region
    return [t for t in tiles if t[0] < rx + rw and rx < t[0] + t[2] and t[1] < ry + rh and ry < t[1] + t[3]]


def _as_grid(key, arr, w, h, where):
    """A tile's array as ``(h, w, ...)``: accepts ``(h, w, ...)`` or flattened ``(h*w, ...)``."""
    arr = np.asarray(arr)
    if arr.ndim >= 2 and arr.shape[:2] == (h, w):
        return arr
    if arr.ndim >= 1 and arr.shape[0] == h * w:
        return unflatten({key: arr}, (h, w))[key]
    raise ValueError(f"{where}: parameter {key!r} of a {w}x{h} tile has shape {arr.shape}")


def _place(parts, x0, y0, width, height, where):
    """Copy the texels of ``parts`` that fall into the window ``(x0, y0, width, height)``."""
    if not parts:
        raise ValueError(f"{where}: no tiles to merge")
    keys = set(parts[0][1])
    out, filled = {}, np.zeros((height, width), dtype=np.int32)
    for tile, params in parts:
        tx, ty, tw, th = tile
        if set(params) != keys:
            raise ValueError(f"{where}: tile {tile_name(tile)} has keys {sorted(params)}, others {sorted(keys)}")
        # intersection of the tile with the window, in window coordinates
        ax, ay = max(tx, x0), max(ty, y0)
        bx, by = min(tx + tw, x0 + width), min(ty + th, y0 + height)
        if ax >= bx or ay >= by:
            continue
        for key in keys:
            arr = _as_grid(key, params[key], tw, th, f"{where}: tile {tile_name(tile)}")
            if key not in out:
                out[key] = np.full((height, width) + arr.shape[2:], np.nan, dtype=arr.dtype) \
                    if np.issubdtype(arr.dtype, np.floating) else np.zeros((height, width) + arr.shape[2:], arr.dtype)
            elif out[key].shape[2:] != arr.shape[2:]:
                raise ValueError(f"{where}: parameter {key!r} has shape {arr.shape} in tile {tile_name(tile)}")
            out[key][ay - y0:by - y0, ax - x0:bx - x0] = arr[ay - ty:by - ty, ax - tx:bx - tx]
        filled[ay - y0:by - y0, ax - x0:bx - x0] += 1
    if (filled != 1).any():
        holes, twice = int((filled == 0).sum()), int((filled > 1).sum())
        raise ValueError(f"{where}: tiles leave {holes} texels uncovered and cover {twice} texels twice")
    return out


def merge_tiles(parts, width, height, where="merge"):
    """Merge fitted tiles into full ``(height, width, ...)`` parameter arrays.

    Parameters
    ----------
    parts : list of ((x0, y0, w, h), dict of ndarray)
        Each tile with its parameter set, arrays ``(h, w, ...)`` or ``(h*w, ...)``.
    width, height : int
        Texture size in texels.
    where : str
        Named in error messages (the output file).

    Returns
    -------
    dict of ndarray, ``(height, width, ...)``.

    Raises
    ------
    ValueError
        Tiles with different keys or shapes, or that do not cover every texel exactly once.
    """
    return _place(parts, 0, 0, int(width), int(height), where)


def crop_region(parts, region, where="region"):
    """The texels of ``region = (x0, y0, w, h)`` from the tiles ``parts`` that cover it.

    Same conventions as :func:`merge_tiles`; returns arrays ``(h, w, ...)``.
    """
    x0, y0, w, h = (int(v) for v in region)
    return _place(parts, x0, y0, w, h, where)
