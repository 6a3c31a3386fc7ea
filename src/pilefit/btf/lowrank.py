"""Low-rank factorisations of matrices seen block by block (the DFMF writer's SVDs).

Each channel ``c`` of a BTF is a matrix ``B_c`` of shape (cols, rows) = (texels, light-view
pairs). The functions here never need ``B_c`` whole unless said so: they read it through

* ``passes()``: a callable returning an iterable of ``(t, blk)``, where ``t`` indexes texels
  (a slice or an int array) and ``blk`` (C, n, rows) float32 holds ``B_c[t]`` of every
  channel; together the blocks cover every texel once, and each call of ``passes`` must give
  the same numbers (the multi-pass algorithm reads the matrix several times);
* or one iterable of such blocks (the one-pass sketch).

Memory is the factors' (cols x l and rows x l per channel, l = K + oversampling) plus one
block. Results are lists over channels of ``(s (k,), U (rows, k), SxV (cols, k))`` with
``B_c ~= SxV U^T`` (S folded into SxV), k <= K; an all-zero channel gives ``k = 1`` zeros.

* :func:`randomized_svd`: Halko, Martinsson & Tropp (2011), alg. 4.4 (range finder with
  ``q`` subspace iterations), then each texel projected on the pair basis
  (:func:`project_texels`), 3 + 2 q passes;
* :func:`one_pass_svd`: Tropp, Yurtsever, Udell & Cevher (2017), one pass, less accurate;
* :func:`exact_svd`: the full-rank SVD of one dense matrix through its small Gram matrix;
* :func:`orth`, :func:`svd_wide`: the Gram-matrix kernels these use.
"""

from __future__ import annotations

import numpy as np

__all__ = ["orth", "svd_wide", "randomized_svd", "project_texels", "one_pass_svd", "exact_svd", "zero_factors"]


def orth(a, rtol=1e-10):
    """Orthonormal basis of the range of ``a`` (n x l), float64, shape (n, r), r <= l.

    Gram-matrix eigendecomposition, done twice (as CholeskyQR2, but rank-revealing):
    directions with eigenvalue below ``rtol * max`` are dropped, so a rank-deficient
    sketch (e.g. all-zero data) gives fewer columns instead of NaN (none for a zero or
    empty ``a``). Only GEMMs and a small ``l x l`` eigenproblem: much faster than LAPACK's
    QR of a tall matrix here.
    """
    q = np.asarray(a, dtype=np.float64)
    for _ in range(2):
        if q.shape[1] == 0:
            return np.zeros((q.shape[0], 0))
        g = q.T @ q
        lam, vec = np.linalg.eigh(g)
        keep = lam > rtol * max(lam.max(), 1e-300)
        if not np.any(keep):
            return np.zeros((q.shape[0], 0))
        q = (q @ vec[:, keep]) / np.sqrt(lam[keep])
    return q


def svd_wide(z):
    """SVD of a short, wide matrix ``z`` (l x rows) through its ``l x l`` Gram matrix.

    Returns ``ub (l, r), s (r,), vt (r, rows)`` with the singular values descending and
    only the ``r`` values above ``1e-7 s_max`` (the Gram route loses the smaller ones);
    ``r = 0`` for a zero (or empty) ``z``.
    """
    z = np.asarray(z)
    if z.shape[0] == 0:
        return np.zeros((0, 0)), np.zeros(0), np.zeros((0, z.shape[1]))
    g = z @ z.T
    lam, vec = np.linalg.eigh(g)
    order = np.argsort(lam)[::-1]
    lam, vec = lam[order], vec[:, order]
    s = np.sqrt(np.clip(lam, 0, None))
    keep = s > 1e-7 * max(s[0], 1e-300)
    ub, s = vec[:, keep], s[keep]
    if len(s) == 0:
        return ub, s, np.zeros((0, z.shape[1]))
    vt = (ub.T @ z) / s[:, None]
    # one re-orthogonalisation of the right vectors for accuracy
    vq = orth(vt.T)
    if vq.shape[1] == vt.shape[0]:
        m = z @ vq  # (l, r): z = m vq^T exactly within the range
        u2, s2, w2 = np.linalg.svd(m, full_matrices=False)
        return u2, s2, (vq @ w2.T).T
    return ub, s, vt


def zero_factors(rows, cols):
    """The factors of an all-zero channel: one zero component keeps the DFMF layout valid."""
    return np.zeros(1), np.zeros((rows, 1)), np.zeros((cols, 1))


def randomized_svd(passes, C, rows, cols, K, oversample, power_iterations, rng):
    """Rank-``K`` randomised SVD of every ``B_c`` (cols x rows) (Halko et al. 2011, alg. 4.4).

    Parameters
    ----------
    passes : callable -> iterable of ``(t, blk (C, n, rows) float32)`` (module docstring);
        called ``3 + 2 power_iterations`` times.
    C, rows, cols : int   channels and the matrix shape.
    K : int               components kept (fewer if the matrix has lower numerical rank).
    oversample : int      extra sketch columns, ``l = min(K + oversample, rows, cols)``.
    power_iterations : int   subspace iterations ``q``.
    rng : numpy.random.Generator   draws the (rows, l) Gaussian test matrix of each channel.

    Returns
    -------
    list of C tuples ``(s (k,), U (rows, k), SxV (cols, k))``, float64.

    Memory: ``Y`` (C x cols x l, float32), ``Q`` (C x cols x l, float64) and the Gram
    temporaries of :func:`orth` on one channel: about ``52 cols l`` bytes for C = 3 (the
    final coefficients, C x cols x K float64, replace ``Q``).
    """
    ell = min(K + oversample, rows, cols)

    def right(M):  # orth(B M), M: list of (rows, l_c)
        Y = [np.zeros((cols, M[c].shape[1]), np.float32) for c in range(C)]
        M32 = [M[c].astype(np.float32) for c in range(C)]
        for t, blk in passes():
            for c in range(C):
                Y[c][t] = blk[c] @ M32[c]
        return [orth(Y[c]) for c in range(C)]

    def left(Q):  # Q^T B  (l_c x rows)
        Z = [np.zeros((Q[c].shape[1], rows), np.float64) for c in range(C)]
        for t, blk in passes():
            for c in range(C):
                Z[c] += Q[c][t].T.astype(np.float32) @ blk[c]
        return Z

    Q = right([rng.standard_normal((rows, ell)) for _ in range(C)])
    for _ in range(power_iterations):
        Z = left(Q)
        Q = right([orth(Z[c].T) for c in range(C)])
    Z = left(Q)
    out = []
    for c in range(C):
        ub, s, vt = svd_wide(Z[c])
        k = min(K, len(s))
        if k == 0:  # all-zero channel
            out.append(zero_factors(rows, cols))
            continue
        out.append((s[:k], vt[:k].T, None))
    del Q, Z  # the texel basis is not needed any more: the projection's coefficients replace it
    return project_texels(passes, out, cols)


def project_texels(passes, factors, cols):
    """Each texel's coefficients as its own values projected on the pair basis: ``SxV_c = B_c U_c``.

    One pass over the matrix. ``factors``: a list over channels of ``(s, U (rows, k), SxV)``;
    a channel whose ``SxV`` is None gets it (the others are kept). The sketch's own
    coefficients, ``Q Q^T B_c U_c`` with the range finder's texel basis ``Q``, mix every
    texel's values with the others' (on a 32 x 32 state with a pile height field, 4.5 % of
    the values: what a texel shows would then partly be its neighbours' and far texels'
    appearance); ``B_c U_c`` is the closest approximation with the row space of ``U_c``,
    texel by texel, as an exact truncated SVD is.
    """
    todo = [c for c, f in enumerate(factors) if f[2] is None]
    if not todo:
        return factors
    sxv = {c: np.zeros((cols, factors[c][1].shape[1])) for c in todo}
    for t, blk in passes():
        for c in todo:
            sxv[c][t] = blk[c].astype(np.float64) @ factors[c][1]
    return [(f[0], f[1], sxv[c]) if c in sxv else f for c, f in enumerate(factors)]


def one_pass_svd(blocks, C, rows, cols, K, rng):
    """Rank-``K`` SVD from one pass over ``blocks`` (Tropp, Yurtsever, Udell & Cevher 2017).

    ``blocks``: an iterable of ``(t, blk (C, n, rows) float32)`` read once (the caller
    checks that it covers every texel once). Sketch sizes ``k = 2K + 1``, ``l = 2k + 1``.
    Less accurate than :func:`randomized_svd` (no subspace iteration); memory
    ``C cols (k + l) 4`` bytes for the sketches. Returns as :func:`randomized_svd`.
    """
    k = min(2 * K + 1, rows, cols)
    ell = min(2 * k + 1, cols)
    omega = rng.standard_normal((C, rows, k)).astype(np.float32)
    psi = rng.standard_normal((C, ell, cols)).astype(np.float32)
    Y = np.zeros((C, cols, k), np.float32)
    Wm = np.zeros((C, ell, rows), np.float64)
    for t, e in blocks:
        for c in range(C):
            Y[c, t] = e[c] @ omega[c]
            Wm[c] += (psi[c][:, t] @ e[c]).astype(np.float64)
    out = []
    for c in range(C):
        Q = orth(Y[c].astype(np.float64))
        if Q.shape[1] == 0:  # all-zero channel
            out.append(zero_factors(rows, cols))
            continue
        X = np.linalg.lstsq(psi[c].astype(np.float64) @ Q, Wm[c], rcond=None)[0]
        ux, s, vt = svd_wide(X)
        kk = min(K, len(s))
        if kk == 0:
            out.append(zero_factors(rows, cols))
            continue
        out.append((s[:kk], vt[:kk].T, (Q @ ux[:, :kk]) * s[:kk]))
    return out


def exact_svd(B):
    """Full-rank SVD of one dense matrix ``B`` (cols x rows) through the smaller Gram matrix.

    Components with a singular value below ``1e-7 s_max`` are dropped (float32 storage
    cannot hold them anyway), so a rank-deficient matrix gets fewer components. Memory:
    a few copies of ``B``; time ``O(cols rows min(cols, rows))``.

    Returns
    -------
    ``(s (r,), U (rows, r), SxV (cols, r))`` with ``B ~= SxV U^T``; :func:`zero_factors`
    for a zero matrix.
    """
    cols, rows = B.shape
    if cols <= rows:
        ub, s, vt = svd_wide(B)  # B = ub s vt: SxV = ub s, U = vt^T
        sxv, u = ub * s, vt.T
    else:
        ub, s, vt = svd_wide(B.T)  # B^T = ub s vt: U = ub, SxV = vt^T s
        sxv, u = vt.T * s, ub
    if len(s) == 0:  # all-zero channel
        return zero_factors(rows, cols)
    return s, u, sxv
