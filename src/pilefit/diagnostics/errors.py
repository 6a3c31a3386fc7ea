"""Parameter errors against a ground truth, modulo the symmetries of eq. 5 (numbers behind the error maps)."""

from __future__ import annotations

import numpy as np

from pilefit.post import relabel_unit_axis
from ._common import _frames, _get, _texel_shape


def parameter_errors(params, truth, floor=1e-6):
    """Per-texel errors of fitted parameters against a ground truth, modulo the model's symmetries.

    The SGGX matrix ``S = R diag(sx^2, sy^2, 1) R^T`` (eq. 5) does not change under ``t ~ -t``,
    ``n ~ -n``, and the exchange of ``t`` and ``b`` together with ``sx`` and ``sy``; and eq. 5
    depends on ``S`` only up to scale, so the fit may carry its unit standard deviation on any
    axis: the fit is first rewritten with the unit axis nearest the true normal
    (:func:`pilefit.post.relabel_unit_axis`, ``S`` and the BRDF unchanged). The fit's
    axes are paired with the truth's by the order of the standard deviations: where
    ``(sx - sy)`` and ``(sx_true - sy_true)`` have opposite signs the fit's ``b`` and swapped
    sigma are compared with the truth's ``t`` and sigma (``swapped`` is True there). For a
    nearly isotropic texel the tangent error is therefore not meaningful.

    Parameters
    ----------
    params, truth : dict with ``basis`` (H, W, 4), ``sigma`` (H, W, 2), ``ks``, ``kd`` (H, W, 3)
    floor : float
        Guard of the relative errors: the denominator is ``max(|truth|, floor)``, so a zero
        true value gives ``|fit| / floor`` instead of a division by zero.

    Returns
    -------
    dict of (H, W) arrays
        ``tangent_deg`` : angle between the paired tangent axes, degrees in [0, 90];
        ``normal_deg`` : angle between the normals modulo ``n ~ -n``, degrees in [0, 90];
        ``sigma_rel`` : ``|sigma' - sigma_true| / |sigma_true|`` (2-vectors, after pairing);
        ``ks_rel``, ``kd_rel`` : ``|k - k_true| / |k_true|`` (RGB vector norms);
        ``swapped`` : bool, the fit's axes were exchanged for the comparison.
    """
    shape = _texel_shape(params, "params")
    if _texel_shape(truth, "truth") != shape:
        raise ValueError(f"truth: texel shape {_texel_shape(truth, 'truth')} differs from params' {shape}")
    R, Rt = _frames(params, "params"), _frames(truth, "truth")
    s = _get(params, "sigma", shape, 2)
    st = _get(truth, "sigma", shape, 2, "truth")
    R, s, _ = relabel_unit_axis(R, s, Rt[..., :, 2])
    swapped = (s[..., 0] - s[..., 1]) * (st[..., 0] - st[..., 1]) < 0
    axis = np.where(swapped[..., None], R[..., :, 1], R[..., :, 0])
    s_pair = np.where(swapped[..., None], s[..., ::-1], s)

    def angle(u, v):
        # atan2(|u x v|, |u . v|): accurate near 0 (arccos is not), modulo u ~ -u
        return np.degrees(np.arctan2(np.linalg.norm(np.cross(u, v), axis=-1), np.abs(np.sum(u * v, axis=-1))))

    def rel(a, b):
        return np.linalg.norm(a - b, axis=-1) / np.maximum(np.linalg.norm(b, axis=-1), floor)

    return {
        "tangent_deg": angle(axis, Rt[..., :, 0]),
        "normal_deg": angle(R[..., :, 2], Rt[..., :, 2]),
        "sigma_rel": rel(s_pair, st),
        "ks_rel": rel(_get(params, "ks", shape, 3), _get(truth, "ks", shape, 3, "truth")),
        "kd_rel": rel(_get(params, "kd", shape, 3), _get(truth, "kd", shape, 3, "truth")),
        "swapped": swapped,
    }


def error_summary(errors, mask=None):
    """Median, 95th percentile and max of each float map of :func:`parameter_errors`.

    ``mask`` (H, W) bool selects texels (e.g. ``valid`` or anisotropic ones). Returns
    ``{key: {"median": .., "p95": .., "max": ..}}``.
    """
    out = {}
    for k, v in errors.items():
        if v.dtype == bool:
            continue
        x = v[mask] if mask is not None else v.ravel()
        if x.size == 0:
            out[k] = {"median": float("nan"), "p95": float("nan"), "max": float("nan")}
            continue
        out[k] = {"median": float(np.median(x)), "p95": float(np.percentile(x, 95)), "max": float(x.max())}
    return out
