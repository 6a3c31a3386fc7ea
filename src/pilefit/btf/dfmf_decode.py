"""The decoding of DFMF factors: the numba kernels of the one decode order, and ``f`` from stored values.

* :func:`_gather_pairs` -- values at (texel, row) pairs (:meth:`pilefit.btf.BTF.decode_at`: the
  pairs and the registered reads of :class:`pilefit.parallax.RegisteredBTF`);
* :func:`_decode_dense` -- every row of every texel (blocks, images), the same values bit for bit;
* :func:`_dot_rows64` -- fixed-order float64 dot products (:meth:`pilefit.btf.BTF.view_means`);
* :func:`to_brdf` -- ``f`` from stored ``f cos_i`` values.

The reader is :mod:`pilefit.btf.dfmf_read`.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

__all__ = ["to_brdf"]


# The one decode order. Every value of a DFMF file is a dot product of a texel's coefficients
# (a row of SxV) with a row of U. All readers (pairs, blocks, images, registered reads) compute it
# here, as ``acc = 0; acc += u[k] * s[k]`` for k = 0, 1, ..., K-1 in float32, each product and each
# sum rounded (no fastmath: LLVM may neither reassociate nor fuse into FMA). The value of a texel
# therefore depends only on its own coefficients and the row, never on how many texels or rows are
# decoded together, the thread count or the vector width of the CPU (docs/developing.md).


@njit(cache=True, fastmath=False, parallel=True)
def _gather_pairs(U, S, rows, src):
    """``out[n, p, c] = sum_k U[c, rows[n, p], k] S[c, src[n, p], k]``; U (C, R, K), S (C, M, K) float32.

    ``src`` (N, P) indexes the texels of ``S`` (a texel's own row of ``S`` for a plain read,
    the source texel of a registered read, :class:`pilefit.parallax.RegisteredBTF`).
    Each sum in the fixed order k = 0..K-1 (the module's decode order); four pairs at a time,
    each with its own accumulator, so the additions overlap without being reordered.
    """
    C, _, K = U.shape
    N, P = rows.shape
    out = np.empty((N, P, C), np.float32)
    P4 = P - P % 4
    for n in prange(N):
        for c in range(C):
            for p in range(0, P4, 4):
                u0, u1, u2, u3 = U[c, rows[n, p]], U[c, rows[n, p + 1]], U[c, rows[n, p + 2]], U[c, rows[n, p + 3]]
                s0, s1, s2, s3 = S[c, src[n, p]], S[c, src[n, p + 1]], S[c, src[n, p + 2]], S[c, src[n, p + 3]]
                a0 = np.float32(0.0)
                a1 = np.float32(0.0)
                a2 = np.float32(0.0)
                a3 = np.float32(0.0)
                for k in range(K):
                    a0 += u0[k] * s0[k]
                    a1 += u1[k] * s1[k]
                    a2 += u2[k] * s2[k]
                    a3 += u3[k] * s3[k]
                out[n, p, c] = a0
                out[n, p + 1, c] = a1
                out[n, p + 2, c] = a2
                out[n, p + 3, c] = a3
            for p in range(P4, P):
                u = U[c, rows[n, p]]
                s = S[c, src[n, p]]
                acc = np.float32(0.0)
                for k in range(K):
                    acc += u[k] * s[k]
                out[n, p, c] = acc
    return out


@njit(cache=True, fastmath=False, parallel=True)
def _decode_dense(UT, S):
    """``out[m, r, c] = sum_k UT[c, k, r] S[c, m, k]``; UT (C, K, R) (U transposed), S (C, M, K) float32.

    Every row of every texel, in the module's decode order (k = 0..K-1 per value: the loop over
    rows is the vectorised one, so no sum is reordered); the same values as :func:`_gather_pairs`,
    bit for bit. Rows in chunks of 1024 keep a texel's partial sums in the cache.
    """
    C, K, R = UT.shape
    M = S.shape[1]
    out = np.empty((M, R, C), np.float32)
    for m in prange(M):
        acc = np.empty(1024, np.float32)
        for c in range(C):
            s = S[c, m]
            for r0 in range(0, R, 1024):
                r1 = min(R, r0 + 1024)
                n = r1 - r0
                for j in range(n):
                    acc[j] = np.float32(0.0)
                for k in range(K):
                    sk = s[k]
                    u = UT[c, k]
                    for j in range(n):
                        acc[j] += u[r0 + j] * sk
                for j in range(n):
                    out[m, r0 + j, c] = acc[j]
    return out


@njit(cache=True, fastmath=False, parallel=True)
def _dot_rows64(A, B):
    """``out[m, r] = sum_k A[m, k] B[r, k]`` in float64, k = 0..K-1 in order; A (M, K), B (R, K)."""
    M, K = A.shape
    R = B.shape[0]
    out = np.empty((M, R), np.float64)
    for m in prange(M):
        for r in range(R):
            acc = 0.0
            for k in range(K):
                acc += np.float64(A[m, k]) * B[r, k]
            out[m, r] = acc
    return out


def to_brdf(values, wi, cosine_divided):
    """BRDF values ``f`` from stored BTF values.

    Parameters
    ----------
    values : ndarray, shape (..., C)
    wi : ndarray, shape (..., 3), broadcasting against ``values[..., 0]``; light directions.
    cosine_divided : bool
        The file's convention. False: ``values = f cos_i`` and ``f = values / cos_i``;
        True: the values already are ``f``.

    Returns
    -------
    f : ndarray (..., C), float32; exactly 0 where ``cos_i <= 0`` (no irradiance, guard).
    """
    values = np.asarray(values)
    if cosine_divided:
        return values
    ci = np.asarray(wi)[..., 2].astype(np.float32)
    inv = np.where(ci > 0, 1.0 / np.where(ci > 0, ci, 1.0), 0.0).astype(np.float32)
    return values * inv[..., None]
