"""Which views see a texel's surface point: occlusion by taller pile and foreshortening.

Surface point ``X`` stands ``h(X)`` texels above the plane; the ray toward view ``v`` leaves it
along ``t_v`` (:func:`pilefit.parallax.view_shifts`), so at height ``z`` above the plane it is
over the position ``P(z) = X + (z - h(X)) t_v`` (the inverse of ``x = X - h(X) t_v``). The
point is *hidden* in view ``v`` where pile rises above the ray on its way up,
``h(P(z)) > z + eps`` for some ``z`` in ``(h(X), max h]``: the rectified texel at
``X - h(X) t_v`` then shows the taller pile, not ``X``, and a read of ``X`` there is another
texel's appearance.

A visible point can still be badly read: where the pile slopes away from the viewer, the
map ``X -> x`` compresses the surface (its Jacobian determinant along the ray is the
*stretch* ``1 - grad h(X) . t_v``; below 0 the surface folds over itself), so one rectified
texel blends the appearance of several surface texels. Views with a stretch below
``min_stretch`` are counted as hidden too.

:func:`visible_views` is what a registered read (:class:`pilefit.parallax.RegisteredBTF`) and
the height estimate use to keep hidden views out of the fit and out of the vote.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .sampling import _tap
from .taps import RegistrationError

__all__ = ["visible_views", "OCCLUSION_EPS", "MIN_STRETCH"]


#: Height (texels) the pile must rise above a ray before the ray counts as blocked.
OCCLUSION_EPS = 0.02

#: Views whose stretch ``1 - grad h . t_v`` is below this count as hidden (foreshortened).
MIN_STRETCH = 0.3


def visible_views(height, t, texels=None, mode="nearest", eps=OCCLUSION_EPS, min_stretch=MIN_STRETCH, step=0.25):
    """Whether each texel's surface point is seen, unfolded, in each view: (N, V) bool.

    Parameters
    ----------
    height : (H, W) float   the pile's height above the plane, texels (finite).
    t : (V, 2) float   the view shifts ``tan(theta_o) (cos phi_o, -sin phi_o)``
        (:func:`pilefit.parallax.view_shifts`), texels per texel of height.
    texels : (N,) int, optional   flat texel indices ``row W + col`` (default: every texel).
    mode : ``'nearest'`` (heights clamped at the border) or ``'wrap'`` (periodic).
    eps : float >= 0   the pile must rise this many texels above the ray to block it.
    min_stretch : float   views whose stretch ``1 - grad h(X) . t_v`` (central differences)
        is below this count as hidden; ``-inf``: occlusion only.
    step : float > 0   the march's step along the image, texels (at most 0.1 texel in height).

    Returns
    -------
    (N, V) bool   True where the ray from ``X`` toward view ``v`` is clear up to ``max h`` and
    the stretch is at least ``min_stretch``. A constant height (the whole-texel model) is
    visible everywhere. Views below the horizon do not occur in a BTF; for ``t = 0`` (the
    zenith) every texel is visible.
    """
    h = np.asarray(height, dtype=np.float64)
    if h.ndim != 2 or not np.all(np.isfinite(h)):
        raise RegistrationError(f"height map must be a finite (H, W) array, got shape {h.shape}")
    t = np.ascontiguousarray(t, dtype=np.float64).reshape(-1, 2)
    if not np.all(np.isfinite(t)):
        raise RegistrationError("view shifts must be finite")
    if mode not in ("nearest", "wrap"):
        raise RegistrationError(f"mode must be one of ('nearest', 'wrap'), got {mode!r}")
    if not (eps >= 0 and math.isfinite(eps)):
        raise RegistrationError(f"eps must be a finite number >= 0, got {eps}")
    H, W = h.shape
    tex = np.arange(H * W, dtype=np.int64) if texels is None else np.asarray(texels, dtype=np.int64).ravel()
    if tex.size and (tex.min() < 0 or tex.max() >= H * W):
        raise RegistrationError(f"texel indices must be in [0, {H * W}), got {tex.min()}..{tex.max()}")
    if not (step > 0 and math.isfinite(step)):
        raise RegistrationError(f"step must be a finite number > 0, got {step}")
    gy, gx = _gradient(h, mode == "wrap")
    return _visible(h, gx, gy, t, tex, mode == "wrap", float(eps), float(min_stretch), float(step))


def _gradient(h, wrap):
    """Central differences of ``h`` along rows and columns ((H, W) each; one-sided at a clamped border)."""
    if wrap:
        gx = 0.5 * (np.roll(h, -1, axis=1) - np.roll(h, 1, axis=1))
        gy = 0.5 * (np.roll(h, -1, axis=0) - np.roll(h, 1, axis=0))
        return gy, gx
    # guard: a map one texel wide or high has no difference along that axis
    gy = np.gradient(h, axis=0) if h.shape[0] > 1 else np.zeros_like(h)
    gx = np.gradient(h, axis=1) if h.shape[1] > 1 else np.zeros_like(h)
    return gy, gx


@njit(cache=True, parallel=True)
def _visible(h, gx, gy, t, texels, wrap, eps, min_stretch, step):
    """The march of :func:`visible_views` (module docstring), one texel per iteration."""
    H, W = h.shape
    N, V = len(texels), len(t)
    hmax = h.max()
    out = np.empty((N, V), np.bool_)
    for n in prange(N):
        r = texels[n] // W
        c = texels[n] % W
        h0 = h[r, c]
        for v in range(V):
            tx, ty = t[v, 0], t[v, 1]
            stretch = 1.0 - (gx[r, c] * tx + gy[r, c] * ty)
            seen = stretch >= min_stretch
            tan = math.sqrt(tx * tx + ty * ty)
            if seen and tan > 0.0 and hmax > h0 + eps:
                dz = min(0.1, step / tan)  # at most `step` texels along the image, 0.1 in height
                steps = int(math.ceil((hmax - h0) / dz))
                for i in range(1, steps + 1):
                    z = min(h0 + i * dz, hmax)
                    if _tap(h, c + (z - h0) * tx, r + (z - h0) * ty, wrap) > z + eps:
                        seen = False
                        break
            out[n, v] = seen
    return out
