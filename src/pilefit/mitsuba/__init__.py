"""The fitted SVBRDF in Mitsuba 3, exactly: the BSDF plugin ``pilefit_sggx`` and its maps.

``pilefit_sggx`` evaluates eq. 5,

    f(wi, wo) = ks D(h) / (4 (sigma(wo) cos_i + sigma(wi) cos_o)) + kd / pi,

(with the optional light-transport terms of :mod:`pilefit.terms` where the texture has them)

with the SGGX matrix ``S = R diag(sx^2, sy^2, 1) R^T`` of every texel, importance-samples the
SGGX visible normals (the algorithm of :func:`pilefit.model.sample_visible_normal`, ported to
Dr.Jit) mixed with cosine sampling of the diffuse lobe, and works in Mitsuba's RGB variants
(``scalar_rgb``, ``llvm_ad_rgb``, ``cuda_ad_rgb``). Usage::

    import mitsuba as mi
    mi.set_variant("llvm_ad_rgb")
    import pilefit.mitsuba
    pilefit.mitsuba.register()            # once per variant, before loading a scene
    scene = mi.load_file("scene/plane.xml")

Maps (what :func:`encode_maps` makes and :mod:`pilefit.mitsuba.export` writes)
--------------------------------------------------------------------------------
Mitsuba's ``bitmap`` texture reads only Y / RGB / XYZ (+A) images, so the texture is split into
four linear float32 RGB OpenEXR images, each a nested ``bitmap`` texture of the plugin (load
them with ``raw=true`` and ``filter_type=nearest``):

==========  ====================================================================
``kd``      diffuse albedo, linear RGB
``ks``      specular albedo, linear RGB (may exceed 1)
``sigma``   R = sx, G = sy (SGGX standard deviations along t and b), B = 1 (unused)
``basis``   R, G, B = x, y, z of the basis quaternion; w = sqrt(1 - x^2 - y^2 - z^2) >= 0.5
``terms``   only for textures with the light-transport channels (:mod:`pilefit.terms`):
            R = ``masking`` s, G = ``multiscatter`` m, B = ``lobe2`` w (absent: 0)
==========  ====================================================================

Without the ``terms`` map the plugin evaluates eq. 5 alone (``s = m = w = 0``); with it,
``eval`` is :func:`pilefit.terms.apply_terms` of eq. 5 with the second specular lobe
(``ks ((1 - w) D-term(sigma) + w D-term(sigma2))``, ``sigma2 = sigma ** LOBE2_EXPONENT`` per
axis, :func:`pilefit.terms.lobe2_sigma`), the specular branch samples the two lobes' visible
normals in the proportions ``1 - w`` and ``w``, and the cosine lobe also samples the fill. A
``terms`` map written before the second lobe existed has B = 0: one lobe, as then.

The basis encoding uses that ``q`` and ``-q`` are the same rotation and that the 180-degree
turns about t, b and n leave ``S`` unchanged (:func:`pilefit.model.symmetry_variants`): of the
eight quaternions giving the texel's ``S``, the one with the largest ``w`` is stored, and its
``w >= 1/2``, so dropping it loses no precision. Because neighbouring texels may store different
(equivalent) variants, the basis map must be looked up with ``nearest``; the other maps may be
switched to ``bilinear`` in the XML (the plugin re-normalises whatever it reads). To filter the
material itself, the plugin's ``filter=bilinear`` draws one of the four nearest texels with its
bilinear weight, and ``filter=trilinear`` (sphere.xml's default) does so in one of the two levels
of the fitted SGGX pyramid around the pixel's footprint (:mod:`pilefit.mitsuba.bsdf`).

Frames
------
The texture's per-texel frame is x along the columns, y toward row 0, z out of the surface
(the layout of :mod:`pilefit.textures`), and the quaternion gives ``R = [t b n]`` in it. On a
shape the plugin builds that frame from the UV parameterisation: with ``(u', v') = to_uv(u, v)``
(the plugin's ``to_uv`` transform, default identity; Mitsuba's bitmap puts row 0 at ``v' = 0``),
x is ``dp/du'`` projected into the tangent plane of the shading normal and y is the unit vector
perpendicular to x in that plane on the side of ``-dp/dv'`` (toward row 0). A UV map that is
mirrored on the surface therefore gives a left-handed frame -- the mirrored material, as the
mirrored image. Where ``dp/du'`` vanishes (a degenerate point, or an interaction without
derivatives) x falls back to the shading frame's ``s``.
"""

from __future__ import annotations

import numpy as np

from ..model import normalize, symmetry_variants
from ..params import check_params as _check
from ..terms import has_terms, terms_of
from .bsdf import register as _register

__all__ = ["MAPS", "TERMS_MAP", "encode_maps", "decode_maps", "check_params", "register", "PLUGIN"]

#: The plugin's name in scene files.
PLUGIN = "pilefit_sggx"

#: Map names, in the order the plugin reads them (file ``<name>.exr`` in an exported scene).
MAPS = ("kd", "ks", "sigma", "basis")

#: The optional fifth map (``terms.exr``): R = masking, G = multiscatter, B = lobe2.
TERMS_MAP = "terms"


def check_params(params, name="texture"):
    """Check a params dict for export (:func:`pilefit.params.check_params`, any non-zero quaternion).

    The optional light-transport channels (``masking``, ``multiscatter``, ``lobe2``, ``terms``) are checked
    there too (one value per texel, finite, in range).
    Raises :class:`ValueError` naming ``name``, the key and how many texels are bad.
    Returns ``(H, W)``.
    """
    return _check(params, where=name, valid_only=False, unit_basis=False)


def encode_maps(params):
    """The four RGB maps of the plugin from a params dict.

    Parameters
    ----------
    params : dict
        ``kd``, ``ks`` (H, W, 3), ``basis`` (H, W, 4) quaternion ``(x, y, z, w)``,
        ``sigma`` (H, W, 2); checked with :func:`check_params`.

    Returns
    -------
    dict of (H, W, 3) float32 arrays ``kd``, ``ks``, ``sigma`` (sx, sy, 1) and ``basis``
    (x, y, z of the equivalent quaternion with the largest ``w``, see the module docstring),
    and ``terms`` (s, m, w) only when ``params`` has a ``masking``, ``multiscatter`` or
    ``lobe2`` channel (:func:`pilefit.terms.has_terms`; absent ones are 0,
    :func:`pilefit.terms.terms_of`).
    """
    check_params(params)
    q = normalize(np.asarray(params["basis"], dtype=np.float64))
    var = symmetry_variants(q)  # (H, W, 4, 4): same S for every variant
    k = np.argmax(np.abs(var[..., 3]), axis=-1)
    best = np.take_along_axis(var, k[..., None, None], axis=-2)[..., 0, :]
    best = best * np.where(best[..., 3:4] < 0, -1.0, 1.0)
    sig = np.asarray(params["sigma"], dtype=np.float32)
    maps = {
        "kd": np.asarray(params["kd"], dtype=np.float32),
        "ks": np.asarray(params["ks"], dtype=np.float32),
        "sigma": np.concatenate([sig, np.ones(sig.shape[:-1] + (1,), np.float32)], axis=-1),
        "basis": best[..., :3].astype(np.float32),
    }
    if has_terms(params):
        s, m, w = terms_of(params)
        maps[TERMS_MAP] = np.stack([s, m, w], axis=-1).astype(np.float32)
    return maps


def decode_maps(maps):
    """Inverse of :func:`encode_maps` (what the plugin computes per texel): a params dict.

    The quaternion is ``(x, y, z, sqrt(max(0, 1 - x^2 - y^2 - z^2)))``, normalised; a ``terms``
    map gives ``masking``, ``multiscatter`` and ``lobe2``.
    """
    xyz = np.asarray(maps["basis"], dtype=np.float64)
    w = np.sqrt(np.maximum(0.0, 1.0 - np.sum(xyz * xyz, axis=-1, keepdims=True)))
    out = {
        "kd": np.asarray(maps["kd"], dtype=np.float32),
        "ks": np.asarray(maps["ks"], dtype=np.float32),
        "sigma": np.asarray(maps["sigma"], dtype=np.float32)[..., :2],
        "basis": normalize(np.concatenate([xyz, w], axis=-1)).astype(np.float32),
    }
    if TERMS_MAP in maps:
        tm = np.asarray(maps[TERMS_MAP], dtype=np.float32)
        out["masking"], out["multiscatter"], out["lobe2"] = tm[..., 0], tm[..., 1], tm[..., 2]
    return out


def register():
    """Register ``pilefit_sggx`` for Mitsuba's current variant (call after ``mi.set_variant``).

    Calling it again (same or another variant) is harmless. Raises :class:`ValueError` if no
    variant is set or the variant is not an RGB one. Returns the plugin class.
    """
    return _register()
