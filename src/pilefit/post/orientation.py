"""Orientation of the tangent field within one state (paper section 4.3, steps 3-4).

A fit's tangent ``t`` is defined up to sign (a 180-degree turn about ``n`` is a symmetry of
``S``); these functions find neighbour pairs that disagree, label the regions between them, and
return per-texel signs ``s`` in {-1, +1} (``t -> s t``) by three methods: the paper's regions
(:func:`orient_regions`), a maximum-agreement spanning tree (:func:`orient_spanning_tree`) and
the dominant direction (:func:`orient_dominant`). :func:`tangent_smoothness` measures a field.
Arrays are ``(H, W, ...)``; nothing here changes a params dict (that is
:func:`pilefit.post.postprocess_state`).
"""

from __future__ import annotations

import numpy as np

from pilefit.model import quat_to_matrix

from .canonical import _arrays

__all__ = ["tangents", "tangent_disagreement", "label_regions", "dominant_direction", "orient_regions",
           "orient_spanning_tree", "orient_dominant", "normal_tilt_direction", "align_direction",
           "tangent_smoothness"]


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
    from skimage.measure import label as _sk_label  # deferred: skimage and SciPy cost 0.3 s to import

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
    # deferred as skimage above: SciPy's sparse graphs only for orienting a field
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
    q, _ = _arrays(params)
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
