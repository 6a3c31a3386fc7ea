"""Post-processing of fitted SGGX bases within and across brushing states (paper section 4.3, SPEC 5).

A per-texel fit cannot tell apart the bases that give the same SGGX matrix
``S = R diag(sx^2, sy^2, 1) R^T``: the four proper rotations ``R F`` with ``F`` the identity
or a 180-degree turn about ``t``, ``b`` or ``n`` (:func:`pilefit.model.symmetry_variants`),
the 90-degree turn about ``n`` with ``sx`` and ``sy`` exchanged, and ``q ~ -q`` for the
quaternion. Neighbouring texels therefore end up with tangents pointing in opposite
directions, and interpolating such bases (bilinear texture lookup, brushing between states)
sweeps the ellipsoid through wrong orientations. Every edit made here is one of those
symmetries, so ``S`` -- and the rendered appearance -- is unchanged.

Within a state (:func:`postprocess_state`):

0. Canonical unit axis (:func:`relabel_unit_axis`): eq. 5 depends on ``S`` only up to scale,
   so the fit may carry its unit standard deviation on any of the three axes; the basis is
   relabelled cyclically (a proper rotation) so that ``n`` is the axis nearest ``+z``.
1. ``n`` up: a texel whose ``n`` points below the surface is turned 180 degrees about ``t``
   (``b, n -> -b, -n``). ``n ~ -n`` is a symmetry of ``S``; keeping ``n.z >= 0`` makes the
   quaternions of neighbouring texels comparable.
2. :func:`sort_basis`: ``sx <= sy`` by a 90-degree turn about ``n`` (``t, b -> b, -t``).
3. Orientation of the tangent field (``t, b -> -t, -b``, a 180-degree turn about ``n``), by
   one of three methods (``method=``; ``"tree"``, the default, is a spanning-tree propagation,
   :func:`orient_spanning_tree`, which beat the other two in our measurements), or:

   * ``"regions"`` (the paper's): mark texels on a disagreement boundary
     (:func:`tangent_disagreement`), label the unmarked rest (:func:`label_regions`), take the
     mean tangent of the largest region as the dominant direction ``d``, flip every region
     whose summed tangent has a negative dot with ``d``, then give each marked texel the
     orientation of the majority of its already-decided neighbours (grown layer by layer).
   * ``"dominant"``: the same ``d``, then every texel's tangent is turned toward it
     (``t -> -t`` where ``t.d < 0``).

   See :func:`postprocess_state` for which is the default and why.
4. Optionally the whole field is turned so that ``d`` points along a preferred 2D direction
   (the state's brushing direction, :func:`pilefit.states.brushing_direction`, or
   :func:`normal_tilt_direction`).
5. Quaternion signs: ``q -> -q`` where ``q`` has a negative dot with the field's mean rotation,
   so neighbouring quaternions have non-negative dots and linear / bilinear blending of the
   stored components takes the short way.

Across states (:func:`align_states`): each state along ``order`` turns its whole tangent field
(180 degrees about ``n``) to agree with the previous state, and each texel's quaternion sign
is chosen to have a non-negative dot with the same texel in the previous state.

All functions are pure: they take params dicts (keys of ``docs/developing.md``) of ``(H, W, ...)``
arrays and return new dicts; arrays not touched are passed through unchanged (not copied).
"""

from __future__ import annotations

import numpy as np
from skimage.measure import label as _sk_label

from pilefit.model import align_quaternion, normalize, quat_multiply, quat_to_matrix, symmetry_variants
from pilefit.params import check_params
from pilefit.states import STATES

__all__ = [
    "CYCLE",
    "relabel_unit_axis",
    "canonical_form",
    "TURN_T",
    "TURN_N",
    "QUARTER_N",
    "is_canonical",
    "normal_up",
    "sort_basis",
    "tangents",
    "tangent_disagreement",
    "label_regions",
    "dominant_direction",
    "orient_regions",
    "orient_spanning_tree",
    "orient_dominant",
    "align_direction",
    "normal_tilt_direction",
    "mean_quaternion",
    "align_signs",
    "postprocess_state",
    "align_states",
    "state_alignment",
    "postprocess_states",
    "POST_DEFAULTS",
    "tangent_smoothness",
]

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


# --------------------------------------------------------------------------- validation


def _check_params(params, where="params"):
    """Validate ``basis`` (H, W, 4) and ``sigma`` (H, W, 2); return them as float64 copies.

    :func:`pilefit.params.check_params` on every texel (the symmetries need finite, non-zero
    quaternions and positive sigmas even where a fit failed), plus the grid shape.
    """
    shape = check_params(params, where=where, require=("basis", "sigma"), valid_only=False, unit_basis=False)
    if len(shape) != 2:
        raise ValueError(f"{where}: 'basis' must have shape (H, W, 4), got {np.shape(params['basis'])}")
    return np.array(params["basis"], dtype=np.float64), np.array(params["sigma"], dtype=np.float64)


def _valid_mask(params, shape):
    """Texels whose parameters take part in the orientation (``valid`` != 0 if present)."""
    v = params.get("valid")
    if v is None:
        return np.ones(shape, dtype=bool)
    v = np.asarray(v)
    if v.shape != shape:
        raise ValueError(f"params: 'valid' must have shape {shape}, got {v.shape}")
    return v != 0


def _apply(q, factor, where):
    """``q * factor`` at the texels ``where`` (bool, q.shape[:-1]), ``q`` elsewhere."""
    return np.where(where[..., None], quat_multiply(q, factor), q)


def _out(params, q, sigma=None):
    """A new params dict with ``basis`` (and ``sigma``) replaced, in the input's dtypes."""
    out = dict(params)
    out["basis"] = q.astype(np.asarray(params["basis"]).dtype, copy=False)  # symmetries keep |q|
    if sigma is not None:
        out["sigma"] = sigma.astype(np.asarray(params["sigma"]).dtype, copy=False)
    return out


# --------------------------------------------------------------------------- single steps


def normal_up(params):
    """Turn bases whose ``n`` points below the surface 180 degrees about ``t``.

    ``(t, b, n) -> (t, -b, -n)``; ``S`` is unchanged. Returns a new params dict.
    """
    q, _ = _check_params(params)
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
    _, s_new, k = relabel_unit_axis(quat_to_matrix(q), s, np.array([0.0, 0.0, 1.0]))
    inverse = CYCLE * np.array([-1.0, -1.0, -1.0, 1.0])
    q = _apply(_apply(q, CYCLE, k == 1), inverse, k == 2)
    s = np.where((k > 0)[..., None], s_new, s)
    return q, s, k > 0


def canonical_form(params):
    """The canonical basis of every texel, without the orientation of the field.

    ``n`` is the axis nearest ``+z`` (:func:`relabel_unit_axis`), ``n.z >= 0``
    (:func:`normal_up`), ``sx <= sy`` (:func:`sort_basis`). ``S`` is unchanged up to the
    scale eq. 5 does not see. Returns a new params dict.
    """
    q, s = _check_params(params)
    q, s, _ = _relabel_up(q, s)
    q, _ = _normal_up(q)
    q, s, _ = _sort(q, s)
    return _out(params, q, s)


def is_canonical(params, atol=1e-5):
    """Boolean (H, W): the texel's basis is in the canonical form of :func:`canonical_form`.

    ``atol`` absorbs float32 storage: ``sx <= sy + atol``, ``n.z >= -atol`` and no other axis
    is nearer ``+z`` than ``n`` by more than ``atol``.
    """
    q, s = _check_params(params)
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
    dict : a new params dict (other keys passed through).
    """
    q, s = _check_params(params)
    q, s, _ = _sort(q, s)
    return _out(params, q, s)


def _sort(q, s):
    """Array step of :func:`sort_basis`: (q, sigma, the mask of swapped texels)."""
    swap = s[..., 0] > s[..., 1]
    return _apply(q, QUARTER_N, swap), np.where(swap[..., None], s[..., ::-1], s), swap


def tangents(basis):
    """Unit fiber tangents ``t`` (first column of ``R``), shape ``(H, W, 4) -> (H, W, 3)``."""
    return quat_to_matrix(np.asarray(basis, dtype=np.float64))[..., :, 0]


def _pair_dots(v):
    """Dots of 4-neighbour pairs of a vector field (H, W, 3): (horizontal (H, W-1), vertical (H-1, W))."""
    return (np.sum(v[:, 1:] * v[:, :-1], axis=-1), np.sum(v[1:] * v[:-1], axis=-1))


def tangent_disagreement(basis, valid=None):
    """Neighbour pairs whose tangents point in opposite directions (negative dot).

    Parameters
    ----------
    basis : array_like, shape (H, W, 4)
        Quaternions (x, y, z, w).
    valid : array_like of bool, shape (H, W), optional
        Texels to consider; a pair with an invalid texel is never a disagreement.

    Returns
    -------
    dict with
        ``horizontal`` : bool (H, W-1), pair ``(i, j)-(i, j+1)`` disagrees;
        ``vertical`` : bool (H-1, W), pair ``(i, j)-(i+1, j)`` disagrees;
        ``texels`` : bool (H, W), the texel is an end of a disagreeing pair (the boundary marks).
    """
    t = tangents(basis)
    dh, dv = _pair_dots(t)
    eh, ev = dh < 0, dv < 0
    if valid is not None:
        valid = np.asarray(valid, dtype=bool)
        eh &= valid[:, 1:] & valid[:, :-1]
        ev &= valid[1:] & valid[:-1]
    marks = np.zeros(t.shape[:2], dtype=bool)
    marks[:, 1:] |= eh
    marks[:, :-1] |= eh
    marks[1:] |= ev
    marks[:-1] |= ev
    return {"horizontal": eh, "vertical": ev, "texels": marks}


def label_regions(marks):
    """Label the 4-connected regions of unmarked texels (scikit-image).

    Parameters
    ----------
    marks : array_like of bool, shape (H, W)
        True on disagreement boundaries (and on invalid texels).

    Returns
    -------
    labels : int ndarray, shape (H, W); 0 on marked texels, 1..K on the regions.
    count : int, K.
    """
    labels, count = _sk_label(~np.asarray(marks, dtype=bool), background=0, connectivity=1,
                              return_num=True)
    return labels, int(count)


def dominant_direction(t, labels):
    """Unit mean tangent of the largest labelled region (the paper's dominant direction).

    ``t`` (H, W, 3), ``labels`` (H, W) from :func:`label_regions`. Guard: with no region at all
    (every texel marked) the principal axis of all tangents is used, oriented toward the
    majority; a zero mean falls back to the principal axis too. Returns shape (3,).
    """
    sizes = np.bincount(labels.ravel())
    sizes[0] = 0
    if sizes.size > 1 and sizes.max() > 0:
        m = t[labels == np.argmax(sizes)].sum(axis=0)
        if np.linalg.norm(m) > 0:
            return m / np.linalg.norm(m)
    tt = t.reshape(-1, 3)
    w, v = np.linalg.eigh(tt.T @ tt)
    d = v[:, -1]
    return d if np.sum(tt @ d > 0) >= tt.shape[0] / 2 else -d


_NEIGHBOURS = ((0, 1), (0, -1), (1, 0), (-1, 0))


def _shift(a, di, dj, fill):
    """``out[i, j] = a[i + di, j + dj]``, ``fill`` outside."""
    out = np.full_like(a, fill)
    H, W = a.shape[:2]
    src = a[max(di, 0):H + min(di, 0), max(dj, 0):W + min(dj, 0)]
    out[max(-di, 0):H + min(-di, 0), max(-dj, 0):W + min(-dj, 0)] = src
    return out


def orient_regions(t, marks, labels, d):
    """Orientation signs of the paper's region method; returns ``s`` (H, W) in {-1, +1}.

    Regions (``labels`` > 0) whose summed tangent has a negative dot with ``d`` get ``-1``.
    Marked texels (``labels`` == 0) then take, layer by layer from the regions outward, the
    sign that agrees with the majority of their decided 4-neighbours (the sign of the sum of
    ``t_i . s_j t_j``). Guard: marked texels that never touch a decided one (a fully marked
    field) are oriented toward ``d``.
    """
    H, W = labels.shape
    k = labels.max()
    dots = (t @ d).ravel()
    region_dot = np.bincount(labels.ravel(), weights=dots, minlength=k + 1)
    region_sign = np.where(region_dot < 0, -1.0, 1.0)
    s = region_sign[labels]
    decided = labels > 0
    while not decided.all():
        vote = np.zeros((H, W))
        touch = np.zeros((H, W), dtype=bool)
        st = s[..., None] * t
        for di, dj in _NEIGHBOURS:
            nd = _shift(decided, di, dj, False)
            nt = _shift(st, di, dj, 0.0)
            vote += np.where(nd, np.sum(nt * t, axis=-1), 0.0)
            touch |= nd
        new = touch & ~decided
        if not new.any():
            rest = ~decided
            s[rest] = np.where(dots.reshape(H, W)[rest] < 0, -1.0, 1.0)
            break
        s[new] = np.where(vote[new] < 0, -1.0, 1.0)
        decided |= new
    return s


def orient_spanning_tree(t, valid=None):
    """Orientation signs propagated along a maximum-agreement spanning tree of the texel grid.

    The 4-neighbour grid is weighted by ``1 - |t_i . t_j|`` (0 for parallel axes); along its
    minimum spanning tree, from the texel whose tangent agrees best with its neighbours, each
    texel takes the sign that makes ``s_i t_i . s_j t_j >= 0`` with its parent (the normal
    orientation of Hoppe et al. 1992 applied to tangent axes). ``t`` (H, W, 3), ``valid``
    bool (H, W) or None. Texels are thus oriented through
    the most confident links first, so a smoothly curving field (turning by more than 90
    degrees) and isolated noisy texels are both handled. Links touching an invalid texel
    (``valid`` False) are taken last, so invalid texels follow their valid neighbours.
    Returns ``s`` (H, W) in {-1, +1}, up to one global sign.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import breadth_first_order, connected_components, minimum_spanning_tree

    H, W = t.shape[:2]
    idx = np.arange(H * W).reshape(H, W)
    dh, dv = _pair_dots(t)
    a = np.concatenate([idx[:, :-1].ravel(), idx[:-1].ravel()])
    b = np.concatenate([idx[:, 1:].ravel(), idx[1:].ravel()])
    dots = np.concatenate([dh.ravel(), dv.ravel()])
    # Guard: MST drops zero weights as "no edge", so offset every weight by a small positive.
    w = 1.0 - np.abs(dots) + 1e-9
    if valid is not None:
        # links touching an invalid texel weigh more than any valid link: such texels join
        # the tree last, as leaves of their valid neighbours, and never carry a sign across
        bad = ~(valid.ravel()[a] & valid.ravel()[b])
        w = w + 2.0 * bad
        dots = np.where(bad, 0.0, dots)
    g = coo_matrix((w, (a, b)), shape=(H * W, H * W)).tocsr()
    tree = minimum_spanning_tree(g)
    tree = tree + tree.T
    s = np.ones(H * W)
    tf = t.reshape(-1, 3)
    ncomp, comp = connected_components(tree, directed=False)
    # root of each part: its texel with the largest summed |dot| to its neighbours
    conf = np.bincount(a, np.abs(dots), H * W) + np.bincount(b, np.abs(dots), H * W)
    for c in range(ncomp):
        members = np.flatnonzero(comp == c)
        root = members[np.argmax(conf[members])]
        order, pred = breadth_first_order(tree, root, directed=False, return_predecessors=True)
        child = order[1:]
        parent = pred[child]
        e = np.where(np.sum(tf[child] * tf[parent], axis=-1) < 0, -1.0, 1.0)
        # s[child] = s[parent] * e, in BFS order (parents come before children)
        sl = s.tolist()
        for ch, pa, ee in zip(child.tolist(), parent.tolist(), e.tolist()):
            sl[ch] = sl[pa] * ee
        s = np.asarray(sl)
    return s.reshape(H, W)


def orient_dominant(t, d):
    """Orientation signs turning every tangent toward ``d``: ``-1`` where ``t.d < 0``."""
    return np.where(t @ d < 0, -1.0, 1.0)


def normal_tilt_direction(params):
    """Unit 2D direction ``(x, y)`` of the mean tilt of the normals ``n`` (texture frame).

    Uses ``n`` with ``n.z >= 0`` (``n ~ -n``). On the real Alcantara fits the normals lean
    *against* the named brushing direction (``pilefit.states``), so pass the negative of this
    to :func:`postprocess_state` to orient tangents along the brushing. Raises ValueError when
    the normals have no mean tilt (all exactly along z).
    """
    q, _ = _check_params(params)
    n = quat_to_matrix(q)[..., :, 2]
    n = n * np.where(n[..., 2:3] < 0, -1.0, 1.0)
    m = n[..., :2].reshape(-1, 2).mean(axis=0)
    if not np.linalg.norm(m) > 1e-12:
        raise ValueError("params: the normals have no mean tilt; no preferred direction")
    return m / np.linalg.norm(m)


def align_direction(d, preferred):
    """``-1.0`` if the 2D projection of ``d`` (3,) points away from ``preferred`` (2,), else ``1.0``.

    A zero dot (perpendicular, or a vertical ``d``) keeps the orientation.
    """
    p = np.asarray(preferred, dtype=np.float64).ravel()
    if p.shape != (2,) or not np.all(np.isfinite(p)) or not np.linalg.norm(p) > 0:
        raise ValueError(f"preferred_direction must be a finite non-zero 2-vector, got {preferred!r}")
    return -1.0 if float(d[:2] @ p) < 0 else 1.0


def mean_quaternion(q, weights=None):
    """Sign-invariant mean rotation: the principal eigenvector of ``sum w q q^T``, shape (4,).

    ``q`` (..., 4). This is the chordal L2 mean of the rotations; it does not depend on the
    signs of the inputs.
    """
    qq = np.asarray(q, dtype=np.float64).reshape(-1, 4)
    w = np.ones(len(qq)) if weights is None else np.asarray(weights, dtype=np.float64).ravel()
    M = (qq * w[:, None]).T @ qq
    return np.linalg.eigh(M)[1][:, -1]


def align_signs(q, ref):
    """``q -> -q`` where ``q . ref < 0``; ``ref`` is (4,) or the same shape as ``q``."""
    q = np.asarray(q, dtype=np.float64)
    return q * np.where(np.sum(q * ref, axis=-1, keepdims=True) < 0, -1.0, 1.0)


# --------------------------------------------------------------------------- measures


def tangent_smoothness(basis, valid=None):
    """Smoothness of a tangent field over its 4-neighbour pairs.

    Parameters
    ----------
    basis : array_like, shape (H, W, 4)
    valid : bool (H, W), optional -- pairs touching an invalid texel are left out.

    Returns
    -------
    dict
        ``disagree_share`` : share of pairs whose tangents have a negative dot;
        ``mean_angle_deg`` : mean angle between the oriented tangents of a pair, degrees
        (a flipped neighbour counts ~180);
        ``mean_axis_angle_deg`` : the same with ``t ~ -t`` (unchanged by the flips of the
        orientation step; the sort does change it, as it changes which axis is ``t``);
        ``quat_negative_share`` : share of pairs whose quaternions have a negative dot;
        ``pairs`` : number of pairs.
    """
    q = np.asarray(basis, dtype=np.float64)
    if q.ndim != 3 or q.shape[-1] != 4:
        raise ValueError(f"basis must have shape (H, W, 4), got {q.shape}")
    t = tangents(q)
    dh, dv = _pair_dots(t)
    qh, qv = np.sum(q[:, 1:] * q[:, :-1], -1), np.sum(q[1:] * q[:-1], -1)
    if valid is not None:
        valid = np.asarray(valid, dtype=bool)
        mh, mv = valid[:, 1:] & valid[:, :-1], valid[1:] & valid[:-1]
    else:
        mh, mv = np.ones(dh.shape, bool), np.ones(dv.shape, bool)
    d = np.concatenate([dh[mh], dv[mv]])
    qd = np.concatenate([qh[mh], qv[mv]])
    if d.size == 0:  # guard: a single texel / nothing valid has no pairs
        return {"disagree_share": 0.0, "mean_angle_deg": 0.0, "mean_axis_angle_deg": 0.0,
                "quat_negative_share": 0.0, "pairs": 0}
    d = np.clip(d, -1.0, 1.0)
    return {
        "disagree_share": float(np.mean(d < 0)),
        "mean_angle_deg": float(np.degrees(np.mean(np.arccos(d)))),
        "mean_axis_angle_deg": float(np.degrees(np.mean(np.arccos(np.abs(d))))),
        "quat_negative_share": float(np.mean(qd < 0)),
        "pairs": int(d.size),
    }


# --------------------------------------------------------------------------- pipeline


def postprocess_state(params, preferred_direction=None, method="tree"):
    """Post-process the fitted bases of one brushing state (paper section 4.3, SPEC 5).

    Steps: the unit axis nearest ``+z`` (:func:`relabel_unit_axis`), ``n`` up, :func:`sort_basis`, orientation of the tangent field (``method``), optional
    turn of the whole field toward ``preferred_direction``, quaternion signs toward the mean
    rotation. Only symmetries of ``S`` are applied: ``sigma`` changes only by the exchange of
    the sort, ``kd``/``ks``/everything else is passed through.

    Parameters
    ----------
    params : dict with ``basis`` (H, W, 4), ``sigma`` (H, W, 2), optionally ``valid`` (H, W)
        (invalid texels do not take part in finding the regions or the dominant direction;
        they are oriented like their neighbours).
    preferred_direction : array_like (2,), optional
        2D direction ``(x, y)`` in the texture frame (x right, y up) toward which the dominant
        tangent is turned, e.g. ``pilefit.states.brushing_direction(state)``.
    method : {"tree", "regions", "dominant"}
        How the tangent field is oriented (all three use the same dominant direction ``d`` of
        the largest region for the global sign):

        * ``"tree"`` (default): :func:`orient_spanning_tree`, signs propagated along the
          maximum-agreement spanning tree of the grid;
        * ``"regions"``: the paper's method, :func:`orient_regions`;
        * ``"dominant"``: every tangent toward ``d``, :func:`orient_dominant`.

        Measured on 64x64 synthetic fields with injected flips (6 discs + 5% single texels),
        30% swaps, 20% flipped normals, 0-20 degrees of per-texel angle noise, the field turning
        by +-25 or +-60 degrees (18 cases): ``"tree"`` recovered the true orientation at 100% of
        the texels in all 18 and left exactly the truth's own share of disagreeing pairs;
        ``"regions"`` and ``"dominant"`` fell to 88-99% where the field turns by more than 90
        degrees from ``d`` (a region's or texel's dot with ``d`` is then the wrong test), up to
        3% / 12% disagreeing pairs. On the real Alcantara fits ``"tree"`` leaves the fewest
        disagreeing pairs (top_left with injected flips: 2.8% against 3.7% / 3.1%; the file as
        published has 4.3%) and gives the same result with and without injected flips, since it
        only looks at the axes. ``benchmarks/bench_post.py`` prints these figures.

    Returns
    -------
    params : dict, the post-processed parameters (same dtypes).
    report : dict with ``before`` / ``after`` (:func:`tangent_smoothness`), ``method``,
        ``relabelled``, ``normals_flipped``, ``swapped``, ``flipped`` (shares of texels), ``regions`` (count),
        ``dominant`` (3-vector, after orientation), ``preferred`` (2-vector or None).
    """
    if method not in ("dominant", "regions", "tree"):
        raise ValueError(f"unknown orientation method {method!r}; expected 'tree', 'regions' or 'dominant'")
    q, s = _check_params(params)
    valid = _valid_mask(params, q.shape[:2])
    before = tangent_smoothness(q, valid)

    q, s, relabelled = _relabel_up(q, s)
    q, down = _normal_up(q)
    q, s, swap = _sort(q, s)

    t = tangents(q)
    marks = tangent_disagreement(q, valid)["texels"] | ~valid
    labels, count = label_regions(marks)
    d = dominant_direction(t, labels)
    if method == "regions":
        sign = orient_regions(t, marks, labels, d)
    elif method == "tree":
        sign = orient_spanning_tree(t, valid)
        # one global sign: the tree's orientation of the largest region toward d
        sizes = np.bincount(labels.ravel())
        sizes[0] = 0
        big = (labels == np.argmax(sizes)) if count else np.ones_like(valid)
        sign = sign * (1.0 if np.sum((t[big] @ d) * sign[big]) >= 0 else -1.0)
    else:
        sign = orient_dominant(t, d)
    if preferred_direction is not None:
        g = align_direction(d, preferred_direction)
        sign = sign * g
        d = d * g
    flip = sign < 0
    q = _apply(q, TURN_N, flip)
    q = align_signs(q, mean_quaternion(q[valid] if valid.any() else q))

    out = _out(params, q, s)
    report = {
        "method": method,
        "before": before,
        "after": tangent_smoothness(out["basis"], valid),
        "relabelled": float(relabelled.mean()),
        "normals_flipped": float(down.mean()),
        "swapped": float(swap.mean()),
        "flipped": float(flip.mean()),
        "regions": count,
        "dominant": [float(x) for x in d],
        "preferred": None if preferred_direction is None
        else [float(x) for x in np.asarray(preferred_direction, dtype=np.float64).ravel()],
    }
    return out, report


def _ordered(params_by_state, order):
    unknown = [k for k in params_by_state if k not in order]
    if unknown:
        raise ValueError(f"states {unknown} are not in the order {tuple(order)}")
    names = [k for k in order if k in params_by_state]
    if not names:
        raise ValueError("align_states: no states given")
    shape = None
    for k in names:
        q, _ = _check_params(params_by_state[k], where=f"state {k!r}")
        if shape is None:
            shape = q.shape
        elif q.shape != shape:
            raise ValueError(f"state {k!r}: basis shape {q.shape} differs from {shape} of {names[0]!r}")
    return names


def align_states(params_by_state, order=STATES):
    """Align the bases of the brushing states with each other (paper section 4.3, SPEC 5-6).

    Along ``order`` (states missing from the dict are skipped), each state's whole tangent
    field is turned 180 degrees about ``n`` when its tangents disagree with those of the
    previous state (sign of the summed per-texel dot), so the spatial consistency inside a
    state is kept; then each texel's quaternion sign is chosen so that its dot with the same
    texel of the previous state is ``>= 0`` (the first state's signs follow its mean rotation).
    Slerp / linear blending between neighbouring states then takes the short way. ``S`` is
    never changed (no sort, no per-texel turn here: run :func:`postprocess_state` first).

    Note: when a texel's tangent turns once around the circle over the eight states, the
    pair last -> first of the cycle necessarily has a negative quaternion dot (a full turn
    is ``q -> -q``); :func:`pilefit.model.slerp` handles that pair by its own sign test.
    :func:`state_alignment` reports it.

    Parameters
    ----------
    params_by_state : dict state -> params (``basis`` (H, W, 4), ``sigma`` (H, W, 2), ...)
    order : sequence of state names, default :data:`pilefit.states.STATES`

    Returns
    -------
    dict state -> params (new dicts, same dtypes), in ``order``.
    """
    names = _ordered(params_by_state, order)
    out = {}
    prev_q = prev_t = None
    for k in names:
        p = params_by_state[k]
        q, _ = _check_params(p, where=f"state {k!r}")
        t = tangents(q)
        if prev_q is None:
            q = align_signs(q, mean_quaternion(q))
        else:
            if np.sum(t * prev_t) < 0:
                q = quat_multiply(q, TURN_N)
                t = -t
            q = align_signs(q, prev_q)
        out[k] = _out(p, q)
        prev_q, prev_t = q, t
    return out


def state_alignment(params_by_state, order=STATES):
    """How well neighbouring states are aligned, for the report.

    Returns a dict with, for each consecutive pair ``"a->b"`` along ``order`` and for the
    closing pair of the cycle: ``tangent_disagree_share`` (texels whose tangents have a
    negative dot), ``quat_negative_share`` (texels whose quaternions have a negative dot),
    ``nearest_variant_share`` (texels where the stored ``b`` is, up to sign, the symmetry
    variant nearest to ``a`` that :func:`pilefit.model.align_quaternion` -- and so
    :func:`pilefit.model.interpolate_params` -- picks), ``mean_angle_deg`` (mean rotation angle
    between the two stored bases, degrees).
    """
    names = _ordered(params_by_state, order)
    res = {}
    pairs = list(zip(names[:-1], names[1:]))
    if len(names) > 2:
        pairs.append((names[-1], names[0]))
    for a, b in pairs:
        qa = np.asarray(params_by_state[a]["basis"], dtype=np.float64)
        qb = np.asarray(params_by_state[b]["basis"], dtype=np.float64)
        qa, qb = normalize(qa), normalize(qb)
        dq = np.sum(qa * qb, axis=-1)
        dt = np.sum(tangents(qa) * tangents(qb), axis=-1)
        near = np.abs(np.sum(align_quaternion(qb, qa) * qb, axis=-1)) > 1 - 1e-9
        res[f"{a}->{b}"] = {
            "tangent_disagree_share": float(np.mean(dt < 0)),
            "quat_negative_share": float(np.mean(dq < 0)),
            "nearest_variant_share": float(np.mean(near)),
            "mean_angle_deg": float(np.degrees(np.mean(2 * np.arccos(np.clip(np.abs(dq), 0, 1))))),
        }
    return res


#: Options of :func:`postprocess_states` (the pipeline's ``post:`` config section).
POST_DEFAULTS = {"method": "tree", "preferred_direction": True, "align_states": True}


def postprocess_states(params_by_state, directions=None, options=None, order=STATES):
    """Section 4.3 for a set of states: :func:`postprocess_state` each, then :func:`align_states`.

    The one entry point of the pipeline's ``postprocess`` rule and of ``pilefit post`` /
    ``pilefit fit``, so every texture pilefit writes has the same canonical form.

    Parameters
    ----------
    params_by_state : dict state name -> params (``basis`` (H, W, 4), ``sigma`` (H, W, 2), ...)
    directions : dict state name -> 2D brushing direction ``(x, y)`` (texture frame), optional;
        used when ``options["preferred_direction"]`` is true (a state without one keeps the
        orientation of its largest region).
    options : dict, optional
        ``method`` ({"tree", "regions", "dominant"}), ``preferred_direction`` (bool),
        ``align_states`` (bool); defaults :data:`POST_DEFAULTS`.
    order : sequence of state names for the alignment across states. States not in ``order``
        are post-processed but not aligned.

    Returns
    -------
    done : dict state -> params; reports : dict state -> report of :func:`postprocess_state`.
    """
    opts = dict(POST_DEFAULTS)
    unknown = set(options or {}) - set(opts)
    if unknown:
        raise ValueError(f"unknown post-processing options {sorted(unknown)}; expected {sorted(opts)}")
    opts.update(options or {})
    directions = directions or {}
    done, reports = {}, {}
    for state, params in params_by_state.items():
        preferred = directions.get(state) if opts["preferred_direction"] else None
        done[state], reports[state] = postprocess_state(params, preferred_direction=preferred,
                                                        method=opts["method"])
    aligned = [s for s in order if s in done]
    if opts["align_states"] and len(aligned) > 1:
        done.update(align_states({s: done[s] for s in aligned}, order=aligned))
    return done, reports
