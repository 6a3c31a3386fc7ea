"""A BTF read through its parallax registration, without rewriting it.

The ``register`` stage (:func:`pilefit.parallax.write_height_map`) estimates a state's height
field ``h`` and each view's own translation ``e_v``; the registered appearance of texel ``X`` in
view ``v`` is the source's at ``X - h(X) t_v - e_v`` (bilinear, clamped at the border;
:func:`pilefit.parallax.view_shifts`)::

    registered(X, v, l) = sum_k w_k(X, v) source(x_k(X, v), v, l)

:class:`RegisteredBTF` answers the reads the fit makes (:meth:`~RegisteredBTF.pairs`,
:meth:`~RegisteredBTF.holdout_pairs`, :meth:`~RegisteredBTF.block`, :meth:`~RegisteredBTF.image`)
from the source file through that map: the pairs are drawn exactly as from the source (the same
seeds, rows and directions) and only their values are looked up at the displaced texels, so a
registered read costs one to four decodes of a pair instead of a decoded, resampled and
recompressed copy of the whole state. Views whose displacement is a whole number of texels
everywhere (:func:`pilefit.parallax.whole_views`: the default synthetic parallax) are copied from
one texel, not blended.

:func:`open_fitted` opens what a fit reads: the BTF alone, or the BTF through a height map.
"""

from __future__ import annotations

import numpy as np

from ..btf.dfmf_read import BTF, read_btf
from .heightmap import read_height_map
from .taps import RegistrationError, registration_positions, registration_taps, view_shifts, whole_views
from .visibility import visible_views

__all__ = ["RegisteredBTF", "open_fitted", "TEXELS_PER_READ"]


#: Registered texels read at a time (bounds the memory of the taps of their pairs).
TEXELS_PER_READ = 64


class RegisteredBTF:
    """A :class:`pilefit.btf.BTF` seen through a height map and per-view offsets (module docstring).

    Parameters
    ----------
    source : pilefit.btf.BTF
    height : (H, W) height map, texels (the source's size).
    view_offset : (V, 2) texels (dcol, drow) added to ``height t_v``, or None (zeros).
    mode : ``'nearest'`` (measured images: clamped at the border) or ``'wrap'`` (periodic).
    hidden : ``'drop'`` (default) or ``'keep'``   whether the views in which a texel's surface
        point is hidden by taller pile or folded away (:func:`pilefit.parallax.visible_views`)
        are kept out of its pairs: the rectified texel there shows another surface point. A
        constant height (the whole-texel model) hides nothing.

    Every attribute the fit reads (``width``, ``lights``, ``views``, ``cosine_divided``,
    ``path``, ``to_brdf`` ...) is the source's; the pairs, blocks and images are registered.
    """

    # the draw and the layout of the pairs are the source's: only _values_at differs, and the
    # views a texel near the border draws from (_views_inside, which the draws consult)
    pairs = BTF.pairs
    holdout_pairs = BTF.holdout_pairs
    draw_rows = BTF.draw_rows
    pair_indices = BTF.pair_indices
    holdout_indices = BTF.holdout_indices
    _block_xy = BTF._block_xy
    _pairs_at = BTF._pairs_at

    def __init__(self, source, height, view_offset=None, mode="nearest", hidden="drop"):
        if mode not in ("nearest", "wrap"):
            raise RegistrationError(f"mode must be one of ('nearest', 'wrap'), got {mode!r}")
        if hidden not in ("drop", "keep"):
            raise RegistrationError(f"hidden must be one of ('drop', 'keep'), got {hidden!r}")
        H, W, V = source.height, source.width, len(source.views)
        h = np.asarray(height, dtype=np.float64)
        if h.shape != (H, W) or not np.all(np.isfinite(h)):
            raise RegistrationError(f"{source.path}: the height map must be a finite ({H}, {W}) array to match "
                                    f"the BTF, got shape {h.shape}")
        e = np.zeros((V, 2)) if view_offset is None else np.asarray(view_offset, dtype=np.float64)
        if e.shape != (V, 2) or not np.all(np.isfinite(e)):
            raise RegistrationError(f"{source.path}: view offsets must be a finite ({V}, 2) array (one per view of "
                                    f"the BTF), got shape {e.shape}")
        self.source, self.height_map, self.view_offset, self.mode = source, h, e, mode
        # guard: a constant height (whole-texel model, plane offset) occludes nothing
        self.hidden = hidden if np.ptp(h) > 0 else "keep"
        self._t = view_shifts(source.views)
        self._whole = whole_views(h, self._t, e)  # copied, not blended

    def __getattr__(self, name):  # everything but the registered reads is the source's
        if name == "source":
            raise AttributeError(name)
        return getattr(self.source, name)

    def __repr__(self):
        return (f"RegisteredBTF({self.source!r}, height {self.height_map.min():.3f}..{self.height_map.max():.3f} "
                f"texels, {int(self._whole.sum())} of {len(self._whole)} views copied)")

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.source.close()

    def taps(self, texels, views=None):
        """Source texels and weights of the registered texels ``texels`` (N,) in ``views`` (V',).

        Returns ``idx (N, V', 4)`` int64 flat source texels and ``w (N, V', 4)`` float64
        (bilinear, sum 1; a copied view has weights ``(1, 0, 0, 0)``).
        """
        vs = np.arange(len(self._t)) if views is None else views
        return registration_taps(self.height_map, self._t, self.view_offset, texels, vs, self._whole, self.mode)

    def _views_inside(self, texels):
        """Views a texel's pairs may come from, (N, V) bool for the texels ``texels`` (N,); None:
        all of them, for every texel.

        Clamped (``'nearest'``) reads: a texel near the border reads a grazing view at a
        displaced position that can leave the image, where the clamp would give it the edge
        texel's appearance instead of its own. With ``hidden='drop'``: the views in which the
        texel's surface point is hidden or folded away (:func:`pilefit.parallax.visible_views`).
        """
        texels = np.asarray(texels, np.int64)
        inside = None
        if self.mode != "wrap":
            W, H = self.source.width, self.source.height
            px, py = registration_positions(self.height_map, self._t, self.view_offset, texels,
                                            np.arange(len(self._t)), self._whole)
            inside = (px >= 0) & (px <= W - 1) & (py >= 0) & (py <= H - 1)
        if self.hidden == "drop":
            seen = visible_views(self.height_map, self._t, texels, self.mode)
            inside = seen if inside is None else inside & seen
        return None if inside is None or inside.all() else inside

    def _values_at(self, t, rows, what):
        """Registered RGB values of texels ``t`` (N,) at the rows ``rows`` (N, P): (N, P, C) float32.

        ``sum_k w_k source(x_k, row)`` over the taps of each pair's view, :data:`TEXELS_PER_READ`
        texels at a time (the taps' indices and weights cost about 60 bytes per pair).
        """
        src = self.source
        out = np.empty(rows.shape + (src.n_channels,), np.float32)
        for i in range(0, len(t), TEXELS_PER_READ):
            sl = slice(i, i + TEXELS_PER_READ)
            out[sl] = self._values_of(t[sl], rows[sl], what)
        return out

    def _values_of(self, t, rows, what):
        src = self.source
        L, V = len(src.lights), len(src.views)
        v = rows // L
        n = np.arange(len(t))[:, None]
        if src.colour_model == 0 and self._whole.all():
            # every view copied (weights 1, 0, 0, 0): each pair's value is its tap texel's own, the
            # same dot product as through blended_coefficients (1 x SxV is SxV exactly), without
            # gathering the (texel, view) coefficient vectors first
            idx, _ = self.taps(t)
            used, local = np.unique(idx[..., 0], return_inverse=True)
            raw = src.decode_at(used, local.reshape(idx.shape[:2])[n, v], rows)
            return src.finish(raw, f"{what} (registered)")
        if src.colour_model == 0:  # linear: blend the coefficients per (texel, view), then one dot per pair
            raw = src.decode_at(None, n * V + v, rows, coefficients=self.blended_coefficients(t))
            return src.finish(raw, f"{what} (registered)")
        idx, w = self.taps(t)  # (N, V, 4); otherwise each tap decoded, then blended
        used, local = np.unique(idx, return_inverse=True)
        local = local.reshape(idx.shape)
        acc = np.zeros(rows.shape + (src.n_channels,), np.float64)
        for k in range(4):
            wk = w[n, v, k]  # (N, P)
            if not np.any(wk):
                continue  # copied views and whole texels: one tap
            acc += wk[..., None] * src.finish(src.decode_at(used, local[n, v, k], rows), f"{what} (registered)")
        return acc.astype(np.float32)

    def blended_coefficients(self, texels):
        """The registered texels' coefficients per view: (C', N V, Kmax) float32, row ``n V + v``.

        ``sum_k w_k SxV[x_k(n, v)]`` over the taps (:meth:`taps`): for the linear colour model a
        registered value is this vector's dot product with the row of ``U``
        (:meth:`pilefit.btf.BTF.decode_at`). A copied view's vector is its source texel's, exactly.
        """
        src = self.source
        idx, w = self.taps(texels)  # (N, V, 4)
        used, local = np.unique(idx, return_inverse=True)
        local = local.reshape(idx.shape)
        S = src.coefficients(used)  # (C', M, K)
        out = S[:, local[..., 0]] * w[None, ..., 0, None].astype(np.float32)
        for k in range(1, 4):
            if np.any(w[..., k]):
                out += S[:, local[..., k]] * w[None, ..., k, None].astype(np.float32)
        return out.reshape(S.shape[0], -1, S.shape[2])

    def block(self, x0, y0, w, h, brdf=False):
        """Every registered light-view value of a block: (h, w, V, L, C) float32 (:meth:`pilefit.btf.BTF.block`)."""
        src = self.source
        src._check_block(x0, y0, w, h)
        V, L, C = len(src.views), len(src.lights), src.n_channels
        what = f"block x0={x0} y0={y0} w={w} h={h} (registered)"
        texels = src._texels(x0, y0, w, h)
        out = np.zeros((h * w, V, L, C), np.float32)
        if src.colour_model == 0:  # linear: each view's rows decoded from the blended coefficients
            for i in range(0, h * w, TEXELS_PER_READ):  # a group of texels at a time: bounded memory
                t = texels[i:i + TEXELS_PER_READ]
                S = self.blended_coefficients(t).reshape(-1, len(t), V, max(src.components))
                for v in range(V):
                    out[i:i + len(t), v] = src.finish(src.decode_rows(S[:, :, v], v * L + np.arange(L)), what)
        else:  # each view's rows decoded at its taps' texels, then blended (as :meth:`_values_of`)
            idx, wt = self.taps(texels)  # (n, V, 4)
            for v in range(V):
                rows = v * L + np.arange(L)
                acc = np.zeros((len(texels), L, C), np.float64)
                for k in range(1 if self._whole[v] else 4):  # a copied view has one tap
                    if np.any(wt[:, v, k]):
                        acc += wt[:, v, k, None, None] * src.texel_values(idx[:, v, k], what, rows)
                out[:, v] = acc
        out = out.reshape(h, w, V, L, C)
        if brdf:
            out = src.to_brdf(out, src.lights[None, :, :])
        return out

    def block_rows(self, x0, y0, w, h, rows):
        """Registered values of a block at the rows ``rows`` (R,) only: (h w, R, C) float32
        (:meth:`pilefit.btf.BTF.block_rows`; the pairs' read, the same values as :meth:`block`)."""
        src = self.source
        src._check_block(x0, y0, w, h)
        t = src._texels(x0, y0, w, h)
        rows = np.broadcast_to(np.asarray(rows, dtype=np.int64), (len(t), len(rows)))
        return self._values_at(t, np.ascontiguousarray(rows), f"block x0={x0} y0={y0} w={w} h={h} (registered)")

    def image(self, view_index, light_index, brdf=False):
        """One registered image, (H, W, C) float32 (:meth:`pilefit.btf.BTF.image`)."""
        src = self.source
        img = src.image(view_index, light_index).reshape(src.height * src.width, -1)
        idx, w = self.taps(np.arange(src.height * src.width), [view_index])
        acc = np.zeros(img.shape, np.float64)
        for k in range(idx.shape[-1]):  # the taps in order, as every registered read blends them
            acc += w[:, 0, k, None] * img[idx[:, 0, k]]
        out = acc.astype(np.float32)
        out = out.reshape(src.height, src.width, -1)
        if brdf:
            out = src.to_brdf(out, src.lights[light_index])
        return out


def open_fitted(btf, height=None, hidden="drop"):
    """What a fit reads: the BTF (a path or :class:`pilefit.btf.BTF`), or the BTF through a height map.

    ``height``: None, or the ``register`` stage's height map file (:func:`read_height_map`);
    a map whose heights and offsets are all 0 (no parallax found) gives the BTF itself.
    ``hidden``: :class:`RegisteredBTF`'s (``'drop'``: hidden views are not fitted).
    """
    src = read_btf(btf) if not hasattr(btf, "pairs") else btf
    if height is None:
        return src
    h, e, _ = read_height_map(height, src)  # checked: its size, recorded source, finite and bounded values
    if not np.any(h) and not np.any(e):
        return src
    return RegisteredBTF(src, h, e, hidden=hidden)
