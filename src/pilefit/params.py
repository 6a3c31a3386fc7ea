"""The params contract: the keys of a parameter set, their shapes, and one check for all readers.

A parameter set ("params") is a dict of arrays over texels (``(H, W, ...)`` for textures,
``(N, ...)`` inside a solver); the keys, components and meanings are those of
``docs/textures.md``:

==========  ===========  ===============================================================
key         components   meaning
==========  ===========  ===============================================================
kd          3 (R, G, B)  diffuse albedo, linear RGB, >= 0
ks          3 (R, G, B)  specular albedo, linear RGB, >= 0
basis       4 (x,y,z,w)  unit Hamilton quaternion of R = [t b n]
sigma       2 (x, y)     SGGX standard deviations along t, b (1 along n), > 0
psnr        scalar       angular PSNR of the fit, dB
==========  ===========  ===============================================================

Optional scalar channels are not checked here (e.g. ``psnr_holdout``, the PSNR on held-out
pairs, NaN where not measured: a consumer must not require it to be finite), except the
light-transport terms of :mod:`pilefit.terms` when present (:data:`TERM_KEYS`): ``masking``
in [0, 1], ``multiscatter`` in [0, ``MULTISCATTER_MAX``], ``lobe2`` in [0, 1], ``terms`` a
whole-number bit mask in 0..63 (bits 1, 2, 4: the kept terms; 8, 16, 32: requested but not
identifiable; absent channels
mean 0: eq. 5 alone).

:func:`check_params` is the one validation every consumer of fitted textures runs (brushing,
the viewer, rendering, export): it names the file and the first problem. :func:`flatten` and
:func:`unflatten` move a set between the texel grid and one row per texel; :func:`predict` is
eq. 5 times ``cos_i`` from a flat set (what a fit's PSNR compares with the data), with the
light-transport terms when the set carries them.
"""

from __future__ import annotations

import numpy as np

from .rotations import quat_to_matrix
from .terms import TERM_CHANNELS, TERM_MAX, TERMS_MAX, terms_of

__all__ = ["COMPONENT_COUNTS", "MODEL_KEYS", "TERM_KEYS", "check_params", "valid_texels", "flatten", "unflatten",
           "predict"]

#: Number of components of each key of the model (scalars: absent).
COMPONENT_COUNTS = {"kd": 3, "ks": 3, "basis": 4, "sigma": 2}

#: The keys eq. 5 needs.
MODEL_KEYS = ("kd", "ks", "basis", "sigma")

#: The optional per-texel scalar channels of the light-transport terms (:mod:`pilefit.terms`).
TERM_KEYS = ("masking", "multiscatter", "lobe2", "terms")

#: Tolerance on the quaternion norm (float32 storage, half precision excluded).
_NORM_TOL = 1e-3


def valid_texels(params):
    """(H, W) bool: the texels a texture marks valid (``valid != 0``; every texel where it has no
    ``valid`` channel). ``H, W`` from ``kd``."""
    H, W = np.asarray(params["kd"]).shape[:2]
    if "valid" not in params:
        return np.ones((H, W), dtype=bool)
    return np.asarray(params["valid"]).reshape(H, W) != 0


def check_params(params, where="params", require=MODEL_KEYS, valid_only=True, unit_basis=True, grid=False):
    """Validate a parameter set of shape ``(H, W, ...)`` (or ``(N, ...)``); return the texel shape.

    Checks, for every key of ``require`` and every other key of :data:`COMPONENT_COUNTS`
    present: the key exists, the trailing component count, one texel shape for all keys,
    finite values, ``kd, ks >= 0``, ``sigma > 0``, the light-transport channels of
    :data:`TERM_KEYS` where present (one value per texel, ``masking`` in [0, 1],
    ``multiscatter`` in [0, MULTISCATTER_MAX], ``lobe2`` in [0, 1], ``terms`` a whole number in 0..63) and unit quaternions (to 1e-3; with
    ``unit_basis=False`` only non-zero ones, for consumers that normalise; with
    ``unit_basis="valid"`` unit ones on the texels with ``valid != 0`` and non-zero ones on the
    others, for consumers that compute on every texel but pass the valid ones on), at least one
    texel. Texels with ``valid == 0`` (the fit's documented fallback) are exempt from the value
    checks when ``valid_only``. With ``grid`` the texels must form an ``(H, W)`` grid (the
    consumers that look at neighbours: post-processing).

    Parameters
    ----------
    params : dict of array_like
    where : str
        Named in the error (a file name).
    require : iterable of str
    valid_only : bool
    unit_basis : bool or "valid"
        See above.
    grid : bool
        Require a texel shape ``(H, W)``.

    Returns
    -------
    tuple, the texel shape (``(H, W)`` or ``(N,)``).

    Raises
    ------
    ValueError naming ``where``, the key and the count of bad texels.
    """
    missing = [k for k in require if k not in params]
    if missing:
        raise ValueError(f"{where}: missing parameters {missing}")
    shape = None
    keys = [k for k in COMPONENT_COUNTS if k in params]
    for key in keys:
        a = np.asarray(params[key])
        if a.ndim < 2 or a.shape[-1] != COMPONENT_COUNTS[key]:
            raise ValueError(f"{where}: {key!r} must have {COMPONENT_COUNTS[key]} components per texel, "
                             f"got shape {a.shape}")
        if shape is None:
            shape = a.shape[:-1]
        elif a.shape[:-1] != shape:
            raise ValueError(f"{where}: {key!r} covers {a.shape[:-1]} texels, {keys[0]!r} {shape}")
    if shape is None:
        return None
    if grid and len(shape) != 2:
        key = next((k for k in require if k in COMPONENT_COUNTS), keys[0])
        raise ValueError(f"{where}: {key!r} must have shape (H, W, {COMPONENT_COUNTS[key]}), "
                         f"got {np.shape(params[key])}")
    if 0 in shape:
        raise ValueError(f"{where}: empty texture ({' x '.join(map(str, shape))} texels)")
    use = valid = np.ones(shape, dtype=bool)
    if (valid_only or unit_basis == "valid") and "valid" in params:
        v = np.asarray(params["valid"])
        if v.shape != shape:
            raise ValueError(f"{where}: 'valid' covers {v.shape} texels, the parameters {shape}")
        valid = v != 0
        use = valid if valid_only else use

    def bad(mask, what, key):
        n = int(np.count_nonzero(mask & use))
        if n:
            raise ValueError(f"{where}: {key!r} {what} in {n} of {mask.size} texels")

    for key in keys:
        a = np.asarray(params[key], dtype=np.float64)
        bad(~np.all(np.isfinite(a), axis=-1), "has NaN or Inf", key)
        if key in ("kd", "ks"):
            bad(np.any(a < 0, axis=-1), "is negative", key)
        elif key == "sigma":
            bad(np.any(~(a > 0), axis=-1), "is not positive", key)
        elif key == "basis":
            norm = np.linalg.norm(a, axis=-1)
            if unit_basis == "valid":
                bad(~(norm > 0), "is a zero quaternion", key)
                bad(~(np.abs(norm - 1) <= _NORM_TOL) & valid, "is not a unit quaternion", key)
            elif unit_basis:
                bad(~(np.abs(norm - 1) <= _NORM_TOL), "is not a unit quaternion", key)
            else:
                bad(~(norm > 0), "is a zero quaternion", key)
    _check_terms(params, shape, where, bad)
    return shape


def _check_terms(params, shape, where, bad):
    """The channels of :data:`TERM_KEYS` present in ``params``: shape ``shape``, finite, in range."""
    # the terms channel: bits of the kept terms (TERM_BITS) and of the requested but not
    # identifiable ones (UNIDENTIFIED_BITS)
    ranges = [(TERM_CHANNELS[t], 0.0, hi) for t, hi in TERM_MAX.items()] + [("terms", 0, TERMS_MAX)]
    for key, lo, hi in ranges:
        if key not in params:
            continue
        a = np.asarray(params[key])
        if a.shape != tuple(shape):
            raise ValueError(f"{where}: {key!r} must hold one value per texel, shape {tuple(shape)}, got {a.shape}")
        if a.dtype.kind not in "fiub":
            raise ValueError(f"{where}: {key!r} must be numeric, got {a.dtype}")
        a = a.astype(np.float64)
        bad(~np.isfinite(a), "has NaN or Inf", key)
        with np.errstate(invalid="ignore"):
            bad(~((a >= lo) & (a <= hi)) & np.isfinite(a), f"lies outside [{lo:g}, {hi:g}]", key)
            if key == "terms":
                bad((a != np.round(a)) & np.isfinite(a), "is not a whole-number bit mask", key)


def _texel_shape(params):
    """The texel shape of a params dict: that of its first component key, else of its first key."""
    for key in COMPONENT_COUNTS:
        if key in params:
            return tuple(np.shape(params[key])[:-1])
    for key in params:
        return tuple(np.shape(params[key]))
    raise ValueError("params: an empty parameter set has no texel shape")


def flatten(params, keys=None, dtype=None, texel_shape=None):
    """A params dict over a texel grid as one row per texel (the solvers' and kernels' layout).

    Parameters
    ----------
    params : dict of array_like
        Arrays ``texel_shape + (k,)`` (a key of :data:`COMPONENT_COUNTS`, or any other
        per-texel vector) or ``texel_shape`` (a scalar channel such as ``psnr``), with
        ``texel_shape`` e.g. ``(H, W)``; an already flat ``(N, ...)`` set passes through.
    keys : iterable of str, optional
        The keys to flatten (default: all).
    dtype : numpy dtype, optional
        Convert to it (e.g. ``np.float64`` for the kernels); default: keep the dtypes.
    texel_shape : tuple of int, optional
        Default: the leading shape of the first key of :data:`COMPONENT_COUNTS` present (its
        last axis is the components), else the full shape of the first key.

    Returns
    -------
    flat : dict of ndarray
        C-contiguous ``(N, k)`` arrays (``(N,)`` for a scalar channel), ``N = prod(texel_shape)``,
        texel ``(i, j)`` at row ``i * W + j``; views of the input where no copy is needed.
    texel_shape : tuple of int
        For :func:`unflatten`.

    Raises
    ------
    ValueError naming a key whose leading shape is not ``texel_shape``.
    """
    keys = list(params) if keys is None else list(keys)
    shape = _texel_shape({k: params[k] for k in keys}) if texel_shape is None else tuple(texel_shape)
    n = int(np.prod(shape, dtype=np.int64))
    flat = {}
    for key in keys:
        a = np.asarray(params[key], dtype=dtype)
        if a.shape[:len(shape)] != shape:
            raise ValueError(f"params: {key!r} covers {a.shape[:len(shape)]} texels, expected {shape}")
        flat[key] = np.ascontiguousarray(a.reshape((n,) + a.shape[len(shape):]))
    return flat, shape


def unflatten(flat, texel_shape):
    """Inverse of :func:`flatten`: ``(N, ...)`` arrays back onto the texel grid.

    Parameters
    ----------
    flat : dict of array_like
        Arrays ``(N, k)`` or ``(N,)``, ``N = prod(texel_shape)``.
    texel_shape : tuple of int
        E.g. ``(H, W)``.

    Returns
    -------
    dict of ndarray, ``texel_shape + (k,)`` or ``texel_shape`` (views where possible).

    Raises
    ------
    ValueError naming a key whose first axis is not ``N``.
    """
    shape = tuple(int(v) for v in texel_shape)
    n = int(np.prod(shape, dtype=np.int64))
    out = {}
    for key, a in flat.items():
        a = np.asarray(a)
        if a.ndim < 1 or a.shape[0] != n:
            raise ValueError(f"params: {key!r} has shape {a.shape}, expected {n} texels ({' x '.join(map(str, shape))})")
        out[key] = a.reshape(shape + a.shape[1:])
    return out


def predict(wi, wo, params):
    """The BTF values eq. 5 predicts, ``f cos_i`` (N, P, C), from a params dict over texels.

    ``wi, wo`` (N, P, 3) unit directions; ``params`` with ``basis`` (N, 4), ``sigma`` (N, 2),
    ``ks``, ``kd`` (N, C) (the RGB albedos a fit reports, also in luminance mode; the
    diffuse-only model is ``ks = 0``). Zero below the horizon. Numba:
    :func:`pilefit.kernels.eval_brdf_batch`.

    With ``masking``, ``multiscatter`` and / or ``lobe2`` (N,) in ``params``
    (:func:`pilefit.terms.terms_of`) ``f`` is the BRDF with the light-transport terms,
    ``g(cos_i) g(cos_o) ((1 - w) f_eq5(sigma) + w f_eq5(sigma2)) + m ks (1 + wi . wo) / (2 pi)``
    (:func:`pilefit.terms_kernels.eval_brdf_terms_batch`, twin of :mod:`pilefit.terms`); without
    those channels the eq. 5 path is untouched (and with all of them 0 the result is the same
    bit for bit).
    """
    # imported here: the kernels pull in numba, which readers of the contract alone never need
    from .terms_kernels import eval_brdf_terms_batch

    wi = np.ascontiguousarray(wi, dtype=np.float64)
    wo = np.ascontiguousarray(wo, dtype=np.float64)
    R = quat_to_matrix(np.asarray(params["basis"], dtype=np.float64))
    st = terms_of(params)
    s, m, w = (None, None, None) if st is None else (np.reshape(a, -1) for a in st)
    f = eval_brdf_terms_batch(wi, wo, np.ascontiguousarray(R),
                              np.ascontiguousarray(params["sigma"], dtype=np.float64),
                              np.ascontiguousarray(params["ks"], dtype=np.float64),
                              np.ascontiguousarray(params["kd"], dtype=np.float64), s, m, w)
    return f * np.clip(wi[..., 2], 0, None)[..., None]
