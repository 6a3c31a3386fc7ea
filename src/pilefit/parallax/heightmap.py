"""The ``register`` stage's height map files: read, check against their BTF, the source record."""

from __future__ import annotations

import hashlib
import os
import warnings
from pathlib import Path

import numpy as np

from ..textures import read_texture
from .taps import RegistrationError

__all__ = ["read_height_map", "check_height_map", "source_record", "height_bound", "HeightMapWarning",
           "SOURCE_HEAD_BYTES"]


#: Bytes at the start of the source BTF hashed into the height map's record (:func:`source_record`):
#: the header and the first factors, so that two files of one size differ.
SOURCE_HEAD_BYTES = 1 << 20


class HeightMapWarning(UserWarning):
    """A height map that cannot be checked against its BTF (written before maps recorded their source)."""


def read_height_map(path, btf=None):
    """The ``register`` stage's height map: ``(height (H, W) float64, view_offset (V, 2) float64, attributes)``.

    Reads the ``height`` channel and the ``pilefit.register.view_offsets`` attribute (``dcol
    drow`` per view, the BTF's view order) of :func:`pilefit.parallax.write_height_map`'s
    texture. RegistrationError naming the file where either is missing or not finite. With
    ``btf`` (a :class:`pilefit.btf.BTF`) the map is also checked against it
    (:func:`check_height_map`: its size, recorded source and bounds).
    """

    tex = read_texture(path, require=("height",))
    attrs = tex.get("_attributes", {})
    h = np.asarray(tex["height"], dtype=np.float64)
    if h.ndim != 2 or not np.all(np.isfinite(h)):
        raise RegistrationError(f"{path}: the height channel must be a finite (H, W) map, got shape {h.shape}")
    raw = attrs.get("pilefit.register.view_offsets")
    if raw is None:
        raise RegistrationError(f"{path}: no 'pilefit.register.view_offsets' attribute (not written by the "
                                "register stage?)")
    try:
        e = np.array([float(a) for a in raw.split()], dtype=np.float64)
    except ValueError:
        raise RegistrationError(f"{path}: 'pilefit.register.view_offsets' is not a list of numbers") from None
    if e.size % 2 or not np.all(np.isfinite(e)):
        raise RegistrationError(f"{path}: 'pilefit.register.view_offsets' must hold a finite (dcol, drow) per view, "
                                f"got {e.size} numbers")
    e = e.reshape(-1, 2)
    if btf is not None:
        check_height_map(path, h, e, attrs, btf)
    return h, e, attrs


def source_record(path):
    """What a height map records of its source BTF: ``{'name', 'size', 'sha256'}``.

    ``name`` is the file name (informative only: files are linked and renamed), ``size`` its
    bytes and ``sha256`` the SHA-256 of its first :data:`SOURCE_HEAD_BYTES` bytes (the header
    and the first factors); symbolic links are followed.
    """
    path = Path(path)
    with open(path, "rb") as f:
        head = f.read(SOURCE_HEAD_BYTES)
    return {"name": path.name, "size": os.stat(path).st_size, "sha256": hashlib.sha256(head).hexdigest()}


def height_bound(width, height):
    """Largest ``|height|`` and ``|view offset|`` (texels) a height map of a ``width x height`` BTF may hold.

    The image's longer side: a larger displacement looks up every view outside the image.
    """
    return float(max(width, height))


def _check_source(path, attrs, btf):
    """RegistrationError where the map's source record does not match ``btf``'s file; a warning without one."""
    size, sha = attrs.get("pilefit.register.source_size"), attrs.get("pilefit.register.source_sha256")
    if size is None or sha is None:
        warnings.warn(f"{path}: the height map does not record its source BTF (written by an older pilefit); "
                      f"cannot check that it belongs to {btf.path}", HeightMapWarning, stacklevel=3)
        return
    have = source_record(btf.path)
    if str(have["size"]) != size or have["sha256"] != sha:
        name = attrs.get("pilefit.register.source_name", "?")
        raise RegistrationError(f"{path}: the height map was estimated from another BTF ({name}, {size} bytes, "
                                f"SHA-256 {sha[:12]}...), not {btf.path} ({have['size']} bytes, SHA-256 "
                                f"{have['sha256'][:12]}...); run pilefit register on this BTF")


def check_height_map(path, height, view_offset, attrs, btf):
    """Refuse a height map that does not belong to ``btf`` or holds absurd values.

    Parameters
    ----------
    path : path   the map's file, for the messages
    height : (H, W) array; view_offset : (V, 2) array; attrs : dict   its header attributes
    btf : pilefit.btf.BTF   the BTF it is to be read with

    Raises
    ------
    RegistrationError
        Another size or view count than the BTF's; non-finite values; ``|height|`` or a view
        offset beyond :func:`height_bound`; a source record (:func:`source_record`) of another
        file. A map without a record is accepted with a :class:`HeightMapWarning`.
    """
    h, e = np.asarray(height, dtype=np.float64), np.asarray(view_offset, dtype=np.float64)
    if h.shape != (btf.height, btf.width) or e.shape != (len(btf.views), 2):
        raise RegistrationError(f"{path}: a {h.shape[-1]} x {h.shape[0]} height map with {len(e)} view offsets "
                                f"does not match {btf.path} ({btf.width} x {btf.height} texels, {len(btf.views)} views)")
    if not (np.all(np.isfinite(h)) and np.all(np.isfinite(e))):
        raise RegistrationError(f"{path}: the height map holds NaN or Inf")
    bound = height_bound(btf.width, btf.height)
    for what, a in (("height", h), ("view offset", e)):
        big = float(np.abs(a).max(initial=0.0))
        if big > bound:
            raise RegistrationError(f"{path}: a {what} of {big:g} texels, beyond the {bound:g} texels of the "
                                    f"{btf.width} x {btf.height} image (not a height map of this BTF?)")
    _check_source(path, attrs, btf)
