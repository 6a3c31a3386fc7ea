"""The seeded light-view pair subsets of a BTF: each texel's fit pairs and held-out pairs.

:class:`PairDraws` is the part of :class:`pilefit.btf.BTF` that draws the rows ``v L + l`` of a
texel's pairs (:mod:`pilefit.btf.draws`: keyed by the seed and the texel's position) and lays
the decoded pairs out per block (:meth:`PairDraws.pairs`, :meth:`PairDraws.holdout_pairs`);
the values come from the reader's ``_values_at`` (:mod:`pilefit.btf.dfmf_read`, or the
registered read of :class:`pilefit.parallax.RegisteredBTF`, which borrows these methods).
"""

from __future__ import annotations

import numpy as np

from . import draws
from .dfmf_decode import to_brdf

__all__ = ["PairDraws"]


class PairDraws:
    """The pair draws of a BTF reader (a mixin of :class:`pilefit.btf.BTF`; module docstring).

    Reads ``lights``, ``views``, ``width``, ``path``, ``n_channels``, ``cosine_divided`` and the
    reader's ``_check_block``, ``_texels`` and ``_values_at``.
    """

    def draw_rows(self, xy, n_pairs, seed, view_weights=None, n_holdout=0):
        """Rows ``v L + l`` of the fit pairs and held-out pairs of the texels ``xy`` (N, 2), sorted.

        Each texel's ``n_pairs`` distinct fit pairs and ``n_holdout`` held-out pairs (disjoint
        from them) come from a counter-based stream keyed by the seed and the texel's position
        (:mod:`pilefit.btf.draws`): they do not depend on the block, the tile or the machine,
        and the fit pairs are the same whatever ``n_holdout`` is. ``view_weights`` (V,)
        non-negative, optional: a fit pair is drawn with probability proportional to its view's
        weight (stratified, without replacement); None: uniformly. The held-out pairs are drawn
        uniformly from the rest. Views that leave the image for a texel (:meth:`_views_inside`,
        a registered read near the border) are not drawn from, unless too few pairs would remain.

        Returns ``fit (N, n_pairs)`` and ``held (N, n_holdout)`` int64. ValueError naming the
        file for ``n_pairs`` outside ``[1, L V)``, ``n_holdout`` outside ``[0, L V - n_pairs]``,
        a negative seed or bad weights.
        """
        L, V = len(self.lights), len(self.views)
        total = L * V
        if n_holdout and (n_pairs is None or n_pairs >= total):
            raise ValueError(f"{self.path}: n_pairs={n_pairs} uses all {total} pairs, none is left to hold out")
        if n_pairs is None or not 1 <= n_pairs < total:
            raise ValueError(f"{self.path}: n_pairs must be in [1, {total}), got {n_pairs}")
        if not 0 <= n_holdout <= total - n_pairs:
            raise ValueError(f"{self.path}: n_holdout must be in [0, {total - n_pairs}] (the pairs left after "
                             f"n_pairs={n_pairs} of {total}), got {n_holdout}")
        if seed < 0:
            raise ValueError(f"{self.path}: seed must be >= 0, got {seed}")
        xy = np.asarray(xy, dtype=np.int64).reshape(-1, 2)
        inside = self._views_inside(xy[:, 1] * self.width + xy[:, 0])
        return draws.draw_rows(xy, seed, int(n_pairs), L, V, view_weights, int(n_holdout), inside, str(self.path))

    def pair_indices(self, x, y, n_pairs, seed, view_weights=None):
        """Row indices ``v L + l`` of the light-view pairs of texel ``(x, y)``, sorted.

        The fit pairs of :meth:`draw_rows` for one texel; ``n_pairs`` None or ``>= L V``: all
        pairs in order.
        """
        total = len(self.lights) * len(self.views)
        if n_pairs is None or n_pairs >= total:
            return np.arange(total)
        return self.draw_rows([(x, y)], n_pairs, seed, view_weights)[0][0]

    def _strata(self, view_weights, n_pairs):
        """Strata of the weighted draw, ``(views, counts)`` (:func:`pilefit.btf.draws.strata`)."""
        V = len(self.views)
        w = np.asarray(view_weights, dtype=np.float64)
        if w.shape != (V,):
            raise ValueError(f"{self.path}: view_weights must be {V} finite numbers >= 0, got shape {w.shape}")
        return draws.strata(w, n_pairs, len(self.lights), str(self.path))

    def pairs(self, x0, y0, w, h, n_pairs=4096, seed=0, brdf=False, view_weights=None):
        """A seeded random subset of light-view pairs for every texel of a block.

        Parameters
        ----------
        x0, y0, w, h : int   the block (columns x0..x0+w-1, rows y0..y0+h-1).
        n_pairs : int or None
            Pairs per texel; None or ``>= L V`` gives all pairs in the fixed order
            ``v L + l`` (and ``wi``, ``wo`` are then read-only broadcast views).
        seed : int >= 0
            Each texel's subset is keyed by the seed and the texel's position
            (:meth:`draw_rows`): it does not depend on the block.
        brdf : bool   return ``f`` instead of the stored values.
        view_weights : (V,) array, optional   draw pairs by their view's weight (:meth:`pair_indices`)

        Returns
        -------
        wi : ndarray (h, w, P, 3)   light directions, float32
        wo : ndarray (h, w, P, 3)   view directions, float32
        values : ndarray (h, w, P, C) float32
        """
        self._check_block(x0, y0, w, h)
        L, V = len(self.lights), len(self.views)
        t = self._texels(x0, y0, w, h)
        full = n_pairs is None or n_pairs >= L * V
        if full:
            rows = np.broadcast_to(np.arange(L * V), (len(t), L * V))
        else:
            rows = self.draw_rows(self._block_xy(x0, y0, w, h), n_pairs, seed, view_weights)[0]
        return self._pairs_at(t, rows, h, w, full, brdf, f"pairs of block x0={x0} y0={y0}")

    def _views_inside(self, texels):
        """The views whose values the texels ``texels`` (N,) read from inside the image, (N, V)
        bool, or None: all of them.

        Always None for a file read as it is; a registered read (:class:`pilefit.parallax.RegisteredBTF`)
        looks views up at displaced texels, which near the border can leave the image.
        """
        return None

    def holdout_indices(self, x, y, n_pairs, n_holdout, seed, view_weights=None):
        """Row indices ``v L + l`` of ``n_holdout`` held-out pairs of texel ``(x, y)``, sorted.

        The held-out pairs of :meth:`draw_rows` for one texel: disjoint from the fit pairs of
        :meth:`pair_indices` ``(x, y, n_pairs, seed, view_weights)``. ValueError when ``n_pairs``
        covers all pairs (None or ``>= L V``: nothing is left to hold out) or when fewer than
        ``n_holdout`` pairs remain.
        """
        return self.draw_rows([(x, y)], n_pairs, seed, view_weights, n_holdout)[1][0]

    def _block_xy(self, x0, y0, w, h):
        """Columns and rows (N, 2) of the texels of a block, row by row."""
        yy, xx = np.mgrid[y0:y0 + h, x0:x0 + w]
        return np.stack([xx.ravel(), yy.ravel()], axis=1)

    def holdout_pairs(self, x0, y0, w, h, n_pairs, n_holdout, seed=0, brdf=False, view_weights=None):
        """The held-out light-view pairs of every texel of a block (:meth:`holdout_indices`).

        Same layout as :meth:`pairs`: ``wi, wo (h, w, n_holdout, 3)``, ``values (h, w,
        n_holdout, C)``, float32. They are disjoint from the pairs ``pairs(x0, y0, w, h,
        n_pairs, seed)`` gives for the same texels and do not depend on the block.
        """
        self._check_block(x0, y0, w, h)
        t = self._texels(x0, y0, w, h)
        rows = self.draw_rows(self._block_xy(x0, y0, w, h), n_pairs, seed, view_weights, n_holdout)[1]
        return self._pairs_at(t, rows, h, w, False, brdf, f"held-out pairs of block x0={x0} y0={y0}")

    def _pairs_at(self, t, rows, h, w, full, brdf, what):
        """Decode texels ``t`` at the rows ``rows`` (N, P); directions and values (h, w, P, .)."""
        L, V = len(self.lights), len(self.views)
        rows = np.ascontiguousarray(rows, dtype=np.int64)
        P = rows.shape[1]
        if P:
            vals = self._values_at(t, rows, what)
        else:
            vals = np.empty((len(t), 0, self.n_channels), np.float32)
        l32 = self.lights.astype(np.float32)
        v32 = self.views.astype(np.float32)
        if full:
            wi = np.broadcast_to(np.tile(l32, (V, 1)), (h, w, P, 3))
            wo = np.broadcast_to(np.repeat(v32, L, axis=0), (h, w, P, 3))
        else:
            wi = l32[rows % L].reshape(h, w, P, 3)
            wo = v32[rows // L].reshape(h, w, P, 3)
        vals = vals.reshape(h, w, P, self.n_channels)
        if brdf:
            vals = to_brdf(vals, wi, self.cosine_divided)
        return wi, wo, vals
