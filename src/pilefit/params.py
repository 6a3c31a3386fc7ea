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

:func:`check_params` is the one validation every consumer of fitted textures runs (brushing,
the viewer, rendering, export): it names the file and the first problem.
"""

from __future__ import annotations

import numpy as np

__all__ = ["COMPONENT_COUNTS", "MODEL_KEYS", "check_params"]

#: Number of components of each key of the model (scalars: absent).
COMPONENT_COUNTS = {"kd": 3, "ks": 3, "basis": 4, "sigma": 2}

#: The keys eq. 5 needs.
MODEL_KEYS = ("kd", "ks", "basis", "sigma")

#: Tolerance on the quaternion norm (float32 storage, half precision excluded).
_NORM_TOL = 1e-3


def check_params(params, where="params", require=MODEL_KEYS, valid_only=True, unit_basis=True):
    """Validate a parameter set of shape ``(H, W, ...)`` (or ``(N, ...)``); return the texel shape.

    Checks, for every key of ``require`` and every other key of :data:`COMPONENT_COUNTS`
    present: the key exists, the trailing component count, one texel shape for all keys,
    finite values, ``kd, ks >= 0``, ``sigma > 0`` and unit quaternions (to 1e-3; with
    ``unit_basis=False`` only non-zero ones, for consumers that normalise), at least one
    texel. Texels with ``valid == 0`` (the fit's documented fallback) are exempt from the value
    checks when ``valid_only``.

    Parameters
    ----------
    params : dict of array_like
    where : str
        Named in the error (a file name).
    require : iterable of str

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
    if 0 in shape:
        raise ValueError(f"{where}: empty texture ({' x '.join(map(str, shape))} texels)")
    use = np.ones(shape, dtype=bool)
    if valid_only and "valid" in params:
        v = np.asarray(params["valid"])
        if v.shape != shape:
            raise ValueError(f"{where}: 'valid' covers {v.shape} texels, the parameters {shape}")
        use = v != 0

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
            if unit_basis:
                bad(~(np.abs(norm - 1) <= _NORM_TOL), "is not a unit quaternion", key)
            else:
                bad(~(norm > 0), "is a zero quaternion", key)
    return shape
