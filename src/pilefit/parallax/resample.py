"""Registration applied: resample a block's views by a height map, estimate and write a state's map.

:func:`register_block` resamples every view of a block of values by a height map and the
per-view offsets (the exact inverse of the parallax model, bilinear); :func:`write_height_map`
estimates a BTF's height map and writes it with the record of its source
(:func:`pilefit.parallax.heightmap.source_record`); :func:`register_btf_file` writes a
registered copy of the BTF.
"""

from __future__ import annotations

import math

import numpy as np

from ..btf.dfmf_read import read_btf
from ..btf.dfmf_write import write_btf
from ..textures import write_texture
from .estimate import estimate_height
from .heightmap import source_record
from .read import RegisteredBTF, open_fitted
from .sampling import _check_height, view_images
from .taps import RegistrationError, registration_taps, view_shifts, whole_views

__all__ = ["register_values", "register_block", "btf_view_images", "write_height_map", "save_height_map", "register_btf_file"]


def register_block(values, views, height, mode="nearest", out=None, view_offset=None):
    """Resample every view of a block so that texel ``X`` shows surface point ``X``.

    ``registered[X, v] = values[X - height(X) t_v - view_offset_v, v]`` (bilinear,
    :func:`view_shifts`): the inverse of the rectification model of the module docstring,
    with the per-view translation of :func:`refine_view_shifts`. Where a view's displacement
    is a whole number of texels everywhere (:func:`pilefit.parallax.whole_views`), its texels
    are copied, not blended; the taps are :func:`pilefit.parallax.registration_taps`, those a
    registered read of a file takes (:class:`pilefit.parallax.RegisteredBTF`).

    Parameters
    ----------
    values : (h, w, V, L, C) float array.
    views : (V, 3) view directions.
    height : (h, w) height map, texels (e.g. ``estimate_height(...)["height"]``).
    mode : ``'nearest'`` or ``'wrap'``.
    out : optional (h, w, V, L, C) float32 array to write into.
    view_offset : optional (V, 2) texels (dcol, drow), e.g. ``estimate_height(...)["view_offset"]``.

    Returns
    -------
    ndarray (h, w, V, L, C) float32.
    """
    vals = np.asarray(values)
    if vals.ndim != 5:
        raise RegistrationError(f"values must be (h, w, V, L, C), got shape {vals.shape}")
    H, W, V, L, C = vals.shape
    t = view_shifts(views)
    if len(t) != V:
        raise RegistrationError(f"values have {V} views but {len(t)} view directions were given")
    h = _check_height(height, (H, W))
    e = np.zeros((V, 2)) if view_offset is None else np.asarray(view_offset, dtype=np.float64)
    if e.shape != (V, 2) or not np.all(np.isfinite(e)):
        raise RegistrationError(f"view_offset must be a finite ({V}, 2) array, got shape {e.shape}")
    if out is None:
        out = np.empty(vals.shape, np.float32)
    whole = whole_views(h, t, e)
    texels = np.arange(H * W)
    for v in range(V):
        idx, w = registration_taps(h, t, e, texels, [v], whole, mode)
        src = vals[:, :, v].reshape(H * W, L * C)
        if whole[v]:  # whole texels: a copy
            out[:, :, v] = src[idx[:, 0, 0]].reshape(H, W, L, C)
        else:
            out[:, :, v] = np.einsum("nk,nkc->nc", w[:, 0], src[idx[:, 0]]).reshape(H, W, L, C)
    return out


def register_values(values, views, mode="nearest", **estimate_kw):
    """Estimate the height of a block (:func:`estimate_height`) and resample it by it (:func:`register_block`).

    Parameters
    ----------
    values : (h, w, V, L, C) BTF values; views : (V, 3).
    mode : ``'nearest'`` or ``'wrap'``, for both steps; ``estimate_kw``: :func:`estimate_height`'s options.

    Returns
    -------
    (registered, estimate) : (h, w, V, L, C) float32 values and :func:`estimate_height`'s dict.
        Where the height is 0 (flat images, or no parallax found) the values come back
        unchanged (as float32).
    """
    est = estimate_height(view_images(values), views, mode=mode, **estimate_kw)
    if not np.any(est["height"]) and not np.any(est["view_offset"]):  # flat, or no parallax: nothing to resample
        return np.asarray(values, dtype=np.float32).copy(), est
    return register_block(values, views, est["height"], mode=mode, view_offset=est["view_offset"]), est


def btf_view_images(btf):
    """One image per view of a BTF file: the mean over lights and channels, (V, H, W) float64.

    As :func:`view_images` of the whole decoded BTF, computed on the factors where the colour
    model is linear (:meth:`pilefit.btf.BTF.view_means`), so the state is never decoded whole.
    """
    img = np.moveaxis(np.asarray(btf.view_means(), dtype=np.float64), -1, 0)
    return np.where(np.isfinite(img), img, 0.0)


def write_height_map(btf, out_height, progress=None, select=None, **estimate_kw):
    """The pipeline's ``register`` stage: a BTF file in, its height map out (a texture).

    Estimates the height (:func:`estimate_height`, ``mode='nearest'``: measured images are not
    periodic) from the per-view images (:func:`btf_view_images`) and writes it as an OpenEXR
    texture, atomically: channels ``height``, ``relative``, ``confidence``; header attributes
    ``pilefit.register.*``: offset, tilt, note, views_used, model, view_offsets (the per-view
    displacements, ``dcol drow`` per view in the file's view order) and the record of the
    source BTF, ``source_name``, ``source_size``, ``source_sha256`` (:func:`pilefit.parallax.source_record`).
    The fit reads the BTF through it (:func:`pilefit.parallax.open_fitted`, the map checked
    against the BTF by :func:`pilefit.parallax.read_height_map`); nothing is resampled or rewritten.

    Parameters
    ----------
    btf : pilefit.btf.BTF or path
    out_height : path
    progress : callable(str), optional   one line per step.
    select : callable, optional   as :func:`detect_parallax`'s (a declined estimate is written
        as height 0, model ``'none'``, with its note).
    estimate_kw : options of :func:`estimate_height` (``mode`` is ``'nearest'``).

    Returns
    -------
    dict  :func:`estimate_height`'s result (``height``, ``view_offset`` and the scalars).
    """

    src = read_btf(btf) if not hasattr(btf, "block") else btf
    _, est = detect_parallax(src, select=select, **estimate_kw)
    (progress or (lambda s: None))(
        f"height: median {np.median(est['height']):.3f} texels, plane offset {est['offset']:.3f}, "
        f"tilt {est['tilt'][0]:+.4f} {est['tilt'][1]:+.4f}; {est['note']}")
    save_height_map(out_height, est, source_record(src.path))
    return est


def save_height_map(path, est, source, extra=None):
    """Write a height map in the ``register`` stage's layout (:func:`write_height_map`), atomically.

    Parameters
    ----------
    path : path             the OpenEXR texture.
    est : dict              ``height``, ``relative``, ``confidence`` (H, W) float; ``offset``
        (texels) and ``tilt`` (2,) of the plane; ``note``, ``model``, ``view_offset`` (V, 2)
        texels and, optionally, ``views_used`` (as :func:`estimate_height` returns them).
    source : dict           the source BTF's record (:func:`pilefit.parallax.source_record`).
    extra : dict, optional  further header attributes.
    """
    attrs = {f"pilefit.register.source_{k}": str(v) for k, v in source.items()}
    attrs.update({"pilefit.register.offset": repr(float(est["offset"])),
                  "pilefit.register.tilt": " ".join(repr(float(a)) for a in est["tilt"]),
                  "pilefit.register.note": est["note"]})
    if "views_used" in est:  # the estimate's count; a map refined from one without it has none
        attrs["pilefit.register.views_used"] = str(est["views_used"])
    attrs.update({"pilefit.register.model": est["model"],
                  "pilefit.register.view_offsets": " ".join(repr(round(float(a), 9))
                                                            for a in np.ravel(est["view_offset"]))})
    attrs.update(extra or {})
    write_texture(path, {k: np.asarray(est[k]).astype(np.float32) for k in ("height", "relative", "confidence")},
                  attributes=attrs, require=())


def describe_registration(model, note, median_height=None):
    """One line saying what the registration switched on and why.

    Parameters
    ----------
    model : str   ``'none'`` | ``'height'`` | ``'whole-texel'`` (:func:`estimate_height`)
    note : str    the estimate's note (why)
    median_height : float, optional   median height, texels
    """
    if model == "none":
        return f"registration declined (the BTF is fitted as it is): {note}"
    h = f", median height {median_height:.2f} texels" if median_height is not None else ""
    return f"registration switched on (model {model}{h}): {note}"


def detect_parallax(btf, select=None, **estimate_kw):
    """Estimate the parallax of a BTF in memory and give back what a fit should read.

    The ``register`` stage without the file (:func:`write_height_map`'s estimate, borders
    clamped): where the estimate declines (model ``'none'``: no parallax, height 0) the BTF
    itself, else the BTF through the estimated height map (:class:`pilefit.parallax.RegisteredBTF`).

    Parameters
    ----------
    btf : pilefit.btf.BTF
    select : callable(btf, registered, est) -> est, optional   the second opinion on an
        estimate that found parallax (:func:`pilefit.fit.register_check.check_registration`:
        does a fit through it gain?); its model ``'none'`` declines.
    estimate_kw : options of :func:`estimate_height` (``mode`` is ``'nearest'``)

    Returns
    -------
    (fitted, est): ``fitted`` the BTF or its registered view, ``est`` :func:`estimate_height`'s result.
    """
    est = estimate_height(btf_view_images(btf), btf.views, mode="nearest", **estimate_kw)
    if est["model"] == "none" or not (np.any(est["height"]) or np.any(est["view_offset"])):
        return btf, est
    reg = RegisteredBTF(btf, est["height"], est["view_offset"])
    if select is not None:
        est = select(btf, reg, est)
        if est["model"] == "none":
            return btf, est
    return reg, est


def register_btf_file(btf, out_btf, out_height, block=32, progress=None, **estimate_kw):
    """A registered copy of a BTF file: its height map (:func:`write_height_map`) and the resampled BTF.

    The pipeline does not write the copy (the fit reads through the height map,
    :class:`pilefit.parallax.RegisteredBTF`); this is for tools that need the registered
    values as a file. They are read block by block through the height map as written (its
    float32 channels) and written as a DFMF file with the source's K, colour model, scalar and
    cosine convention, atomically, so memory stays at a block.

    Parameters
    ----------
    btf : pilefit.btf.BTF or path
    out_btf, out_height : paths   written atomically (temporary name, then renamed).
    block : int   texels per side of the blocks.
    progress : callable(str), optional   one line per step.
    estimate_kw : options of :func:`estimate_height` (``mode`` is ``'nearest'``).

    Returns
    -------
    dict  :func:`estimate_height`'s result (without the maps) plus ``halo`` (the largest
        displacement, texels, rounded up, plus 1) and the writer's dict.
    """

    src = read_btf(btf) if not hasattr(btf, "block") else btf
    W, H = src.width, src.height
    say = progress or (lambda s: None)
    est = write_height_map(src, out_height, progress=say, **estimate_kw)
    reg = open_fitted(src, out_height)
    t = view_shifts(src.views)
    halo = int(math.ceil(float(np.max(np.abs(est["height"]).max() * np.hypot(t[:, 0], t[:, 1])
                                      + np.abs(est["view_offset"]).max(axis=1))))) + 1
    rows, texels = len(src.views) * len(src.lights), W * H
    k = max(src.components)
    lossless = k >= min(rows, texels)
    scalar = {2: "half", 4: "float", 8: "double"}[src.scalar_size]
    res = write_btf(out_btf, reg.block, src.lights, src.views, n_components=None if lossless else k,
                    colour_model=src.colour_model, scalar=scalar, cosine_divided=src.cosine_divided,
                    width=W, height=H, block_size=block)
    say(f"registered BTF: {W} x {H} texels, K = {'lossless' if lossless else k}, halo {halo} texels")
    return dict({k_: v for k_, v in est.items() if k_ not in ("height", "relative", "confidence")},
                halo=halo, write=res)
