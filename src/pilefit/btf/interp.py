"""Barycentric interpolation of a BTF at arbitrary directions (SPEC section 3, for eq. 7).

The measured directions are triangulated (Delaunay) in stereographic coordinates
``(x, y) / (1 + z)``. A direction inside the hull gets the barycentric weights of its
triangle; outside the hull (below the lowest ring, or below the horizon) it is clamped to
the rim: the nearest point of the hull's boundary, i.e. linear interpolation along the
nearest rim edge. The BTF value at ``(wi, wo)`` is the sum of the 9 products
``w_view[a] w_light[b] value[view a, light b]``.

Interpolate ``f`` (``BTF.block(..., brdf=True)``) rather than ``f cos_i`` when the
cosine should not be interpolated with the data.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from importlib.metadata import version

import numpy as np
from numba import njit, prange

from .._numba_cache import cache_root
from .directions import stereographic

__all__ = ["Triangulation", "BTFInterpolator", "interpolate_values", "delaunay_arrays"]


def _triangulation_cache():
    """Folder of cached triangulations: ``$XDG_CACHE_HOME/pilefit/triangulations``."""
    return cache_root().parent / "triangulations"


def _scipy_delaunay(points):
    from scipy.spatial import Delaunay  # deferred: SciPy's spatial module costs 0.4 s to import

    try:
        tri = Delaunay(points)
    except Exception as exc:  # scipy raises QhullError for degenerate point sets
        raise ValueError(f"cannot triangulate the directions ({exc})") from exc
    return tri


def delaunay_arrays(points):
    """SciPy's Delaunay triangulation of 2-D points, as plain arrays, cached on disk.

    Every BTF of one dome has the same directions, so the triangulation is computed once per
    machine and read back afterwards (a process that only fits does not import
    ``scipy.spatial``). The cache is keyed by the points' bytes and the SciPy version; an
    unreadable or damaged entry is recomputed, and a cache that cannot be written is skipped.

    Parameters
    ----------
    points : ndarray (n, 2) float64

    Returns
    -------
    simplices : ndarray (T, 3) int64    vertex indices of each triangle
    transform : ndarray (T, 3, 2) float64  ``scipy.spatial.Delaunay.transform``
    hull : ndarray (E, 2) int64          vertex indices of the boundary edges
    """
    points = np.ascontiguousarray(points, dtype=np.float64)
    key = hashlib.sha256(points.tobytes() + str(points.shape).encode() + version("scipy").encode()).hexdigest()[:24]
    path = _triangulation_cache() / f"{key}.npz"
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = z["simplices"], z["transform"], z["hull"]
        if arrays[0].ndim == 2 and arrays[0].shape[1] == 3 and arrays[1].shape == (len(arrays[0]), 3, 2):
            return arrays
    except Exception:  # guard: no entry yet, or a damaged one (OSError, BadZipFile, KeyError, ...)
        pass
    tri = _scipy_delaunay(points)
    arrays = (tri.simplices.astype(np.int64), np.ascontiguousarray(tri.transform, dtype=np.float64),
              tri.convex_hull.astype(np.int64))
    try:  # written to a temporary name and renamed: a reader never sees half a file
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=".npz")
        with os.fdopen(fd, "wb") as f:
            np.savez(f, simplices=arrays[0], transform=arrays[1], hull=arrays[2])
        os.replace(tmp, path)
    except OSError:  # guard: read-only or full cache; the triangulation is still correct
        pass
    return arrays


class Triangulation:
    """Delaunay triangulation of unit directions in stereographic coordinates.

    Parameters
    ----------
    dirs : array_like (n, 3)   unit directions, upper hemisphere, at least 3 not collinear.
    """

    def __init__(self, dirs):
        dirs = np.asarray(dirs, dtype=np.float64)
        if dirs.ndim != 2 or dirs.shape[1] != 3 or len(dirs) < 3 or not np.all(np.isfinite(dirs)):
            raise ValueError(f"need an (n >= 3, 3) array of finite directions, got shape {dirs.shape}")
        self.dirs = dirs
        self.points = stereographic(dirs)
        self.simplices, self.transform, edges = delaunay_arrays(self.points)
        self.hull_edges = edges  # (E, 2) vertex indices of the boundary edges
        self._a = self.points[edges[:, 0]]
        self._d = self.points[edges[:, 1]] - self._a
        self._dd = np.maximum(np.sum(self._d ** 2, axis=1), 1e-300)  # guard: repeated points
        self._grid = None

    def weights(self, w):
        """Indices and barycentric weights of directions ``w`` (..., 3).

        A compiled point location: a uniform grid over the unit disk lists, per cell, the
        triangles whose bounding box meets it; the first candidate with all barycentric
        coordinates ``>= -1e-12`` wins. No candidate: the point is outside the hull and
        is clamped to the nearest rim edge.

        Returns
        -------
        idx : ndarray (..., 3) int64   vertices (rows of ``dirs``)
        wts : ndarray (..., 3) float64 non-negative, summing to 1. Outside the hull the
            third weight is 0 and the first two interpolate along the nearest rim edge.
        """
        w = np.asarray(w, dtype=np.float64)
        if w.shape[-1:] != (3,):
            raise ValueError(f"directions must have a last axis of 3, got shape {w.shape}")
        if not np.all(np.isfinite(w)):
            raise ValueError("a direction contains NaN or Inf")
        lead = w.shape[:-1]
        p = stereographic(w.reshape(-1, 3))
        if self._grid is None:
            self._build_grid()
        idx, wts = _locate(p, self.points, self.simplices, self._bary,
                           self._cell_start, self._cell_tris, self._grid_n, self._grid_lo,
                           self._grid_h, self.hull_edges, self._a, self._d, self._dd)
        return idx.reshape(lead + (3,)), wts.reshape(lead + (3,))

    def weights_scipy(self, w):
        """:meth:`weights` through ``scipy.spatial.Delaunay.find_simplex`` (the test oracle)."""
        w = np.asarray(w, dtype=np.float64)
        lead = w.shape[:-1]
        p = stereographic(w.reshape(-1, 3))
        tri = _scipy_delaunay(self.points)
        s = tri.find_simplex(p)
        idx = np.empty((len(p), 3), np.int64)
        wts = np.empty((len(p), 3), np.float64)
        inside = s >= 0
        si = s[inside]
        T = tri.transform[si]
        b = np.einsum("nij,nj->ni", T[:, :2], p[inside] - T[:, 2])
        bary = np.concatenate([b, 1.0 - b.sum(axis=1, keepdims=True)], axis=1)
        bary = np.clip(bary, 0.0, None)  # guard: round-off on an edge
        wts[inside] = bary / bary.sum(axis=1, keepdims=True)
        idx[inside] = tri.simplices[si]
        out = ~inside
        if np.any(out):
            q = p[out]
            t = np.einsum("mek,ek->me", q[:, None, :] - self._a[None], self._d) / self._dd
            t = np.clip(t, 0.0, 1.0)
            near = self._a[None] + t[..., None] * self._d[None]
            e = np.argmin(np.sum((near - q[:, None, :]) ** 2, axis=-1), axis=1)
            te = t[np.arange(len(q)), e]
            ed = self.hull_edges[e]
            idx[out] = np.stack([ed[:, 0], ed[:, 1], ed[:, 0]], axis=1)
            wts[out] = np.stack([1.0 - te, te, np.zeros_like(te)], axis=1)
        return idx.reshape(lead + (3,)), wts.reshape(lead + (3,))

    def _build_grid(self, n=64):
        """Cell -> candidate triangles (CSR), over the bounding box of the points."""
        lo = self.points.min(axis=0) - 1e-9
        hi = self.points.max(axis=0) + 1e-9
        h = (hi - lo) / n
        tri = self.simplices
        pts = self.points[tri]  # (T, 3, 2)
        bmin = np.floor((pts.min(axis=1) - lo) / h).astype(int).clip(0, n - 1)
        bmax = np.floor((pts.max(axis=1) - lo) / h).astype(int).clip(0, n - 1)
        lists = [[] for _ in range(n * n)]
        for t in range(len(tri)):
            for i in range(bmin[t, 0], bmax[t, 0] + 1):
                for j in range(bmin[t, 1], bmax[t, 1] + 1):
                    lists[i * n + j].append(t)
        self._cell_start = np.zeros(n * n + 1, np.int64)
        self._cell_start[1:] = np.cumsum([len(x) for x in lists])
        self._cell_tris = np.array([t for x in lists for t in x], np.int64)
        self._grid_n, self._grid_lo, self._grid_h = n, lo, h
        self._grid = True
        self._bary = self.transform  # (T, 3, 2)


@njit(cache=True, parallel=True)
def _locate(p, points, simplices, bary, cell_start, cell_tris, n, lo, h, edges, ea, ed, edd):
    M = p.shape[0]
    idx = np.empty((M, 3), np.int64)
    wts = np.empty((M, 3), np.float64)
    for m in prange(M):
        x, y = p[m, 0], p[m, 1]
        found = False
        i = int(np.floor((x - lo[0]) / h[0]))
        j = int(np.floor((y - lo[1]) / h[1]))
        if 0 <= i < n and 0 <= j < n:
            c = i * n + j
            for q in range(cell_start[c], cell_start[c + 1]):
                t = cell_tris[q]
                dx = x - bary[t, 2, 0]
                dy = y - bary[t, 2, 1]
                b0 = bary[t, 0, 0] * dx + bary[t, 0, 1] * dy
                b1 = bary[t, 1, 0] * dx + bary[t, 1, 1] * dy
                b2 = 1.0 - b0 - b1
                if b0 >= -1e-12 and b1 >= -1e-12 and b2 >= -1e-12:
                    b0, b1, b2 = max(b0, 0.0), max(b1, 0.0), max(b2, 0.0)  # guard: round-off
                    s = b0 + b1 + b2
                    idx[m, 0], idx[m, 1], idx[m, 2] = simplices[t, 0], simplices[t, 1], simplices[t, 2]
                    wts[m, 0], wts[m, 1], wts[m, 2] = b0 / s, b1 / s, b2 / s
                    found = True
                    break
        if not found:  # outside the hull: nearest point of the rim
            best = 1e300
            be = 0
            bt = 0.0
            for e in range(edges.shape[0]):
                t = ((x - ea[e, 0]) * ed[e, 0] + (y - ea[e, 1]) * ed[e, 1]) / edd[e]
                t = min(max(t, 0.0), 1.0)
                qx = ea[e, 0] + t * ed[e, 0] - x
                qy = ea[e, 1] + t * ed[e, 1] - y
                d2 = qx * qx + qy * qy
                if d2 < best:
                    best, be, bt = d2, e, t
            idx[m, 0], idx[m, 1], idx[m, 2] = edges[be, 0], edges[be, 1], edges[be, 0]
            wts[m, 0], wts[m, 1], wts[m, 2] = 1.0 - bt, bt, 0.0
    return idx, wts


class BTFInterpolator:
    """Light x view barycentric interpolation on the measured directions.

    Parameters
    ----------
    lights : array_like (L, 3)   the BTF's light directions (``BTF.lights``)
    views : array_like (V, 3)    the BTF's view directions (``BTF.views``)

    Examples
    --------
    >>> ip = BTFInterpolator(btf.lights, btf.views)          # doctest: +SKIP
    >>> vi, li, w = ip.weights(wi, wo)                        # (..., 9) each
    >>> f = interpolate_values(btf.block(0, 0, 8, 8, brdf=True).reshape(64, V, L, 3),
    ...                        vi, li, w)                     # (64, P, 3)
    """

    def __init__(self, lights, views):
        self.lights = np.asarray(lights, dtype=np.float64)
        self.views = np.asarray(views, dtype=np.float64)
        self.light_tri = Triangulation(self.lights)
        if self.views.shape == self.lights.shape and np.array_equal(self.views, self.lights):
            self.view_tri = self.light_tri
        else:
            self.view_tri = Triangulation(self.views)

    @property
    def n_lights(self):
        return len(self.lights)

    @property
    def n_views(self):
        return len(self.views)

    def weights(self, wi, wo):
        """The 9 (view, light) index pairs and weights for directions ``wi``, ``wo``.

        Parameters
        ----------
        wi, wo : array_like (..., 3)   light and view directions (same leading shape).

        Returns
        -------
        view_idx, light_idx : ndarray (..., 9) int32
        weights : ndarray (..., 9) float32, ``w_view[a] * w_light[b]``, summing to 1;
            term ``3 a + b`` pairs view vertex ``a`` with light vertex ``b``.
        """
        wi = np.asarray(wi)
        wo = np.asarray(wo)
        if wi.shape != wo.shape:
            raise ValueError(f"wi and wo must have the same shape, got {wi.shape} and {wo.shape}")
        li, lw = self.light_tri.weights(wi)
        vi, vw = self.view_tri.weights(wo)
        lead = wi.shape[:-1]
        view_idx = np.repeat(vi, 3, axis=-1).astype(np.int32)
        light_idx = np.tile(li, 3).astype(np.int32) if li.ndim == 1 else \
            np.concatenate([li, li, li], axis=-1).astype(np.int32)
        w = (vw[..., :, None] * lw[..., None, :]).reshape(lead + (9,)).astype(np.float32)
        return view_idx, light_idx, w

    def rows(self, wi, wo):
        """As :meth:`weights`, with the DFMF row index ``v L + l`` instead of two indices."""
        vi, li, w = self.weights(wi, wo)
        return vi.astype(np.int64) * self.n_lights + li, w

    def __call__(self, values, wi, wo):
        """Interpolate ``values`` (N, V, L, C) at ``wi``, ``wo`` ((P, 3) shared or (N, P, 3))."""
        vi, li, w = self.weights(wi, wo)
        return interpolate_values(values, vi, li, w)


@njit(cache=True, parallel=True)
def _interp_kernel(values, vi, li, w, step):
    N, V, L, C = values.shape
    P = vi.shape[1]
    out = np.zeros((N, P, C), np.float32)
    for n in prange(N):
        m = n * step  # step 0: weights shared by all texels
        for p in range(P):
            for j in range(9):
                a = vi[m, p, j]
                b = li[m, p, j]
                wt = w[m, p, j]
                if wt != 0.0:
                    for c in range(C):
                        out[n, p, c] += wt * values[n, a, b, c]
    return out


def interpolate_values(values, view_idx, light_idx, weights):
    """Apply 9-term interpolation weights to per-texel BTF values.

    Parameters
    ----------
    values : ndarray (N, V, L, C) or (V, L, C)   e.g. ``BTF.block(...).reshape(N, V, L, C)``.
    view_idx, light_idx : ndarray (P, 9) (shared by all texels) or (N, P, 9) int
    weights : ndarray, same shape as the indices

    Returns
    -------
    out : ndarray (N, P, C) float32 (or (P, C) for (V, L, C) values).
    """
    values = np.asarray(values, dtype=np.float32)
    single = values.ndim == 3
    if single:
        values = values[None]
    if values.ndim != 4:
        raise ValueError(f"values must be (N, V, L, C) or (V, L, C), got shape {values.shape}")
    vi = np.asarray(view_idx)
    li = np.asarray(light_idx)
    w = np.asarray(weights, dtype=np.float32)
    if not (vi.shape == li.shape == w.shape) or vi.shape[-1] != 9 or vi.ndim not in (2, 3):
        raise ValueError(f"indices and weights must all be (P, 9) or (N, P, 9), got {vi.shape}, "
                         f"{li.shape}, {w.shape}")
    shared = vi.ndim == 2
    if not shared and vi.shape[0] != values.shape[0]:
        raise ValueError(f"{vi.shape[0]} texels of weights for {values.shape[0]} texels of values")
    N, V, L, _ = values.shape
    if vi.size and (vi.min() < 0 or vi.max() >= V or li.min() < 0 or li.max() >= L):
        raise ValueError(f"interpolation indices outside {V} views x {L} lights")
    if shared:
        vi, li, w = vi[None], li[None], w[None]
    out = _interp_kernel(np.ascontiguousarray(values), np.ascontiguousarray(vi, dtype=np.int32),
                         np.ascontiguousarray(li, dtype=np.int32), np.ascontiguousarray(w),
                         0 if shared else 1)
    return out[0] if single else out
