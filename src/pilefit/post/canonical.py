"""The symmetries of the SGGX matrix and the canonical form of a basis (paper section 4.3).

``S = R diag(sx^2, sy^2, 1) R^T`` is unchanged by ``R -> R F`` with ``F`` a 180-degree turn
about an axis (:data:`TURN_T`, :data:`TURN_N`), by the 90-degree turn :data:`QUARTER_N` with
``sx`` and ``sy`` exchanged, and -- up to the scale eq. 5 does not see -- by the cyclic
relabelling :data:`CYCLE` of the axes. The canonical form of a texel (:func:`canonical_form`)
fixes these choices: ``n`` is the axis nearest ``+z``, ``n.z >= 0``, ``sx <= sy``.

The standard errors (``stderr_sigma``, ``stderr_angle``) follow the axes they belong to
(:func:`_carry_stderr`). Every function validates its params dict with
:func:`pilefit.params.check_params` on every texel (the symmetries need finite, non-zero quaternions and positive sigmas even where a fit
failed) on an ``(H, W)`` grid, and returns new dicts (untouched arrays passed through).
"""

from __future__ import annotations

import numpy as np

from pilefit.model import quat_multiply, quat_to_matrix, symmetry_variants
from pilefit.params import check_params

__all__ = ["CYCLE", "TURN_T", "TURN_N", "QUARTER_N", "relabel_unit_axis", "canonical_form", "is_canonical",
           "normal_up", "sort_basis"]

#: Right factors (x, y, z, w) of the symmetries used here, ``q' = q * F``, taken from
#: :func:`pilefit.model.symmetry_variants` of the identity.
#: 180 degrees about t: (t, b, n) -> (t, -b, -n). Exact (a signed permutation of q).
TURN_T = symmetry_variants(np.array([0.0, 0.0, 0.0, 1.0]))[1]
#: 180 degrees about n: (t, b, n) -> (-t, -b, n). Exact (a signed permutation of q).
TURN_N = symmetry_variants(np.array([0.0, 0.0, 0.0, 1.0]))[3]
#: 90 degrees about n: (t, b, n) -> (b, -t, n); used with sx <-> sy exchanged.
QUARTER_N = np.array([0.0, 0.0, np.sqrt(0.5), np.sqrt(0.5)])
#: 120 degrees about (1, 1, 1): (t, b, n) -> (b, n, t), a cyclic (proper) relabelling of the axes.
CYCLE = np.array([0.5, 0.5, 0.5, 0.5])


# --------------------------------------------------------------------------- helpers


def _arrays(params, where="params", unit_basis=False):
    """``basis`` (H, W, 4) and ``sigma`` (H, W, 2) as float64 copies, after the one check.

    :func:`pilefit.params.check_params` on every texel (``valid`` is not an exemption here),
    ``basis`` and ``sigma`` required, any non-zero quaternion (``unit_basis``: unit ones;
    ``"valid"``: unit ones on the valid texels, the texture contract), an ``(H, W)`` grid.
    ``where`` is named in the errors.
    """
    check_params(params, where=where, require=("basis", "sigma"), valid_only=False, unit_basis=unit_basis,
                 grid=True)
    return np.array(params["basis"], dtype=np.float64), np.array(params["sigma"], dtype=np.float64)


def _apply(q, factor, where):
    """``q * factor`` at the texels ``where`` (bool, q.shape[:-1]), ``q`` elsewhere."""
    return np.where(where[..., None], quat_multiply(q, factor), q)


def _out(params, q, sigma=None, stderr=None):
    """A new params dict with ``basis`` (and ``sigma``, the standard errors ``stderr``, a dict from
    :func:`_carry_stderr`) replaced, in the input's dtypes."""
    out = dict(params)
    out["basis"] = q.astype(np.asarray(params["basis"]).dtype, copy=False)  # symmetries keep |q|
    if sigma is not None:
        out["sigma"] = sigma.astype(np.asarray(params["sigma"]).dtype, copy=False)
    for key, e in (stderr or {}).items():
        out[key] = e.astype(np.asarray(params[key]).dtype, copy=False)
    return out


#: Where each axis of the new basis comes from, by the relabelling ``k`` of :func:`relabel_unit_axis`
#: (0 ``[t b n]``, 1 ``[b n t]``, 2 ``[n t b]``) and for the 90-degree turn of :func:`sort_basis`
#: (``(t, b, n) -> (b, -t, n)``); 180-degree turns only change signs.
_RELABEL_AXES = (np.array([0, 1, 2]), np.array([1, 2, 0]), np.array([2, 0, 1]))
_SWAP_AXES = np.array([1, 0, 2])


def _carry_stderr(params, s, k, swap):
    """The standard errors of ``params`` carried through the relabelling ``k`` and the swap ``swap``.

    ``stderr_angle`` (t, b, n) is permuted with the axes (the error of the rotation about an
    axis follows that axis; a sign flip leaves it). ``stderr_sigma`` follows the swap of ``sx``
    and ``sy``; where the unit axis is relabelled the sigmas are rescaled, ``[b n t]``:
    ``(sy / sx, 1 / sx)``, ``[n t b]``: ``(1 / sy, sx / sy)``, and the error of a reciprocal is
    propagated to first order (``stderr(1 / sx) = stderr(sx) / sx^2``) while that of a ratio is
    NaN: it needs the covariance of ``sx`` and ``sy``, which the fit does not store.

    Parameters
    ----------
    params : dict   may hold ``stderr_angle`` (H, W, 3) and ``stderr_sigma`` (H, W, 2)
    s : (H, W, 2) the sigmas before the relabelling; k : (H, W) int; swap : (H, W) bool

    Returns
    -------
    dict of the keys present, float64.
    """
    out = {}
    if "stderr_angle" in params:
        e = np.array(params["stderr_angle"], dtype=np.float64)
        e = np.choose(k[..., None], [e[..., a] for a in _RELABEL_AXES])
        out["stderr_angle"] = np.where(swap[..., None], e[..., _SWAP_AXES], e)
    if "stderr_sigma" in params:
        e = np.array(params["stderr_sigma"], dtype=np.float64)
        nan = np.full(e.shape[:-1], np.nan)
        with np.errstate(divide="ignore", invalid="ignore"):
            relabelled = (e, np.stack([nan, e[..., 0] / s[..., 0] ** 2], -1),
                          np.stack([e[..., 1] / s[..., 1] ** 2, nan], -1))
        e = np.choose(k[..., None], relabelled)
        out["stderr_sigma"] = np.where(swap[..., None], e[..., ::-1], e)
    return out


# --------------------------------------------------------------------------- single steps


def normal_up(params):
    """Turn bases whose ``n`` points below the surface 180 degrees about ``t``.

    ``(t, b, n) -> (t, -b, -n)``; ``S`` is unchanged. Returns a new params dict.
    """
    q, _ = _arrays(params)
    return _out(params, _normal_up(q)[0])


def _normal_up(q):
    """Array step of :func:`normal_up`: (q, the mask of turned texels)."""
    down = quat_to_matrix(q)[..., 2, 2] < 0
    return _apply(q, TURN_T, down), down


def relabel_unit_axis(R, sigma, n_ref):
    """Equivalent basis and sigmas of the same ``S`` (up to scale) whose unit axis is nearest ``n_ref``.

    ``S = R diag(sx^2, sy^2, 1) R^T`` divided by ``sx^2`` is ``[b n t] diag((sy/sx)^2, 1/sx^2, 1)
    [b n t]^T`` (a cyclic, hence proper, relabelling); divided by ``sy^2`` it is ``[n t b]
    diag(1/sy^2, (sx/sy)^2, 1) [n t b]^T``. Eq. 5 is scale invariant (``D(cS) = sqrt(c) D(S)``
    and ``sigma`` scales the same way), so all three describe the same BRDF with the same
    ``ks``. The candidate whose unit axis has the largest ``|n . n_ref|`` is returned; ties
    keep the input.

    Parameters
    ----------
    R : ndarray (..., 3, 3), columns ``t, b, n``
    sigma : ndarray (..., 2), standard deviations along ``t``, ``b``
    n_ref : array_like (3,) or (..., 3)

    Returns
    -------
    R_out (..., 3, 3), sigma_out (..., 2), k (...) int: 0 unchanged, 1 ``[b n t]``, 2 ``[n t b]``.

    Guard: a zero (or non-positive) sigma cannot carry the unit scale, so that relabelling is
    never chosen.
    """
    sx, sy = sigma[..., 0], sigma[..., 1]
    t, b, n = R[..., :, 0], R[..., :, 1], R[..., :, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        cands = [
            (R, sigma, np.abs(np.sum(n * n_ref, -1))),
            (np.stack([b, n, t], -1), np.stack([sy / sx, 1 / sx], -1),
             np.where(sx > 0, np.abs(np.sum(t * n_ref, -1)), -1.0)),
            (np.stack([n, t, b], -1), np.stack([1 / sy, sx / sy], -1),
             np.where(sy > 0, np.abs(np.sum(b * n_ref, -1)), -1.0)),
        ]
    k = np.argmax(np.stack([c[2] for c in cands], -1), axis=-1)
    R_out = np.choose(k[..., None, None], [c[0] for c in cands])
    s_out = np.choose(k[..., None], [c[1] for c in cands])
    return R_out, s_out, k


def _relabel_up(q, s):
    """Array step 0 of :func:`postprocess_state`: the unit axis nearest ``+z``.

    Works on quaternions: ``[b n t] = R P`` with ``P`` the 120-degree turn :data:`CYCLE`, so
    ``q' = q * CYCLE`` (or its inverse for ``[n t b]``); untouched texels keep their bits.
    Returns (q, sigma, the mask of relabelled texels).
    """
    q, s, k = _relabel_k(q, s)
    return q, s, k > 0


def _relabel_k(q, s):
    """:func:`_relabel_up` with the relabelling of each texel, ``k`` (:func:`relabel_unit_axis`)."""
    _, s_new, k = relabel_unit_axis(quat_to_matrix(q), s, np.array([0.0, 0.0, 1.0]))
    inverse = CYCLE * np.array([-1.0, -1.0, -1.0, 1.0])
    q = _apply(_apply(q, CYCLE, k == 1), inverse, k == 2)
    s = np.where((k > 0)[..., None], s_new, s)
    return q, s, k


def canonical_form(params):
    """The canonical basis of every texel, without the orientation of the field.

    ``n`` is the axis nearest ``+z`` (:func:`relabel_unit_axis`), ``n.z >= 0``
    (:func:`normal_up`), ``sx <= sy`` (:func:`sort_basis`). ``S`` is unchanged up to the
    scale eq. 5 does not see. The standard errors follow their axes (:func:`_carry_stderr`).
    Returns a new params dict.
    """
    q, s0 = _arrays(params)
    q, s, k = _relabel_k(q, s0)
    q, _ = _normal_up(q)
    q, s, swap = _sort(q, s)
    return _out(params, q, s, _carry_stderr(params, s0, k, swap))


def is_canonical(params, atol=1e-5):
    """Boolean (H, W): the texel's basis is in the canonical form of :func:`canonical_form`.

    ``atol`` absorbs float32 storage: ``sx <= sy + atol``, ``n.z >= -atol`` and no other axis
    is nearer ``+z`` than ``n`` by more than ``atol``.
    """
    q, s = _arrays(params)
    R = quat_to_matrix(q)
    z = np.abs(R[..., 2, :])
    return ((s[..., 0] <= s[..., 1] + atol) & (R[..., 2, 2] >= -atol)
            & (z[..., 2] + atol >= np.maximum(z[..., 0], z[..., 1])))


def sort_basis(params):
    """Sort each basis so that ``sx <= sy`` (SPEC 5, first step of paper section 4.3).

    Where ``sx > sy`` the basis is turned 90 degrees about ``n``, ``(t, b, n) -> (b, -t, n)``
    (``R`` stays a proper rotation), and the two standard deviations are exchanged, so
    ``S = R diag(sx^2, sy^2, 1) R^T`` is unchanged. Ties (``sx == sy``) are left as they are.

    Parameters
    ----------
    params : dict with ``basis`` (H, W, 4) and ``sigma`` (H, W, 2)

    Returns
    -------
    dict : a new params dict (``stderr_sigma`` and ``stderr_angle`` exchanged with their axes,
    other keys passed through).
    """
    q, s = _arrays(params)
    q, s, swap = _sort(q, s)
    return _out(params, q, s, _carry_stderr(params, s, np.zeros(swap.shape, dtype=np.int64), swap))


def _sort(q, s):
    """Array step of :func:`sort_basis`: (q, sigma, the mask of swapped texels)."""
    swap = s[..., 0] > s[..., 1]
    return _apply(q, QUARTER_N, swap), np.where(swap[..., None], s[..., ::-1], s), swap
