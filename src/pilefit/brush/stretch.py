"""The brushing operator: a stretch field painted by strokes (paper section 5).

The model -- capsules with a linear fall-off turning each texel's unit stretch vector ``V``
toward the stroke direction, and the map from ``V`` to the two neighbouring measured states --
is described in :mod:`pilefit.brush`. Here: :func:`initial_stretch`, the numba kernel of one
segment and the stroke loops (:func:`apply_segment`, :func:`apply_stroke`,
:func:`apply_strokes`), and :func:`stretch_to_states`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pilefit.states import STATES, state_angle

__all__ = ["DEFAULT_RADIUS", "StrokeError", "initial_stretch", "apply_segment", "apply_stroke", "apply_strokes",
           "stretch_to_states"]

#: Default capsule radius of a stroke, texels (the authors used about 15).
DEFAULT_RADIUS = 15.0

#: Below this norm a blended stretch vector is considered cancelled (guard).
_CANCEL = 1e-12


class StrokeError(ValueError):
    """A stroke file or stroke list that does not follow the documented format."""


# --------------------------------------------------------------------------- stretch field


def initial_stretch(shape, state=0):
    """Stretch field of a fabric brushed uniformly into one state.

    Parameters
    ----------
    shape : (int, int)
        ``(H, W)`` texels.
    state : str or int
        Name in :data:`~pilefit.states.STATES` or index 0-7.

    Returns
    -------
    V : ndarray, shape (H, W, 2), float64, unit vectors ``(cos a, sin a)``.
    """
    if isinstance(state, str):
        a = state_angle(state)
    else:
        k = int(state)
        if not 0 <= k < len(STATES):
            raise ValueError(f"state index {state} out of range 0-{len(STATES) - 1}")
        a = state_angle(STATES[k])
    V = np.empty(tuple(shape) + (2,))
    V[..., 0] = math.cos(a)
    V[..., 1] = math.sin(a)
    return V


@njit(cache=True, fastmath=False)
def _apply_segment(V, x0, y0, x1, y1, radius, strength):
    """In place: paint one capsule segment into ``V`` (H, W, 2), float64. See module doc."""
    H, W = V.shape[0], V.shape[1]
    dx = x1 - x0
    dy = y1 - y0
    L2 = dx * dx + dy * dy
    if not L2 > 1e-18:  # guard: no motion, no direction
        return
    L = math.sqrt(L2)
    ux = dx / L
    uy = -dy / L  # rows grow downward, the texture frame's y points up
    c0 = max(0, int(math.floor(min(x0, x1) - radius)))
    c1 = min(W - 1, int(math.ceil(max(x0, x1) + radius)))
    r0 = max(0, int(math.floor(min(y0, y1) - radius)))
    r1 = min(H - 1, int(math.ceil(max(y0, y1) + radius)))
    for r in range(r0, r1 + 1):
        for c in range(c0, c1 + 1):
            px = c - x0
            py = r - y0
            t = (px * dx + py * dy) / L2
            if t < 0.0:
                t = 0.0
            elif t > 1.0:
                t = 1.0
            ex = px - t * dx
            ey = py - t * dy
            d = math.sqrt(ex * ex + ey * ey)
            w = 1.0 - d / radius
            if not w > 0.0:
                continue
            w = w * strength
            vx = (1.0 - w) * V[r, c, 0] + w * ux
            vy = (1.0 - w) * V[r, c, 1] + w * uy
            n = math.sqrt(vx * vx + vy * vy)
            if n > _CANCEL:
                V[r, c, 0] = vx / n
                V[r, c, 1] = vy / n
            else:  # guard: exact cancellation, the stroke wins
                V[r, c, 0] = ux
                V[r, c, 1] = uy


def _check_stretch(V):
    V = np.asarray(V)
    if V.ndim != 3 or V.shape[-1] != 2:
        raise ValueError(f"stretch field must have shape (H, W, 2), got {V.shape}")
    return V


def _check_radius_strength(radius, strength):
    if not (math.isfinite(radius) and radius > 0):
        raise StrokeError(f"stroke radius must be a positive number of texels, got {radius!r}")
    if not (math.isfinite(strength) and 0.0 <= strength <= 1.0):
        raise StrokeError(f"stroke strength must lie in [0, 1], got {strength!r}")


def apply_segment(V, p0, p1, radius=DEFAULT_RADIUS, strength=1.0):
    """Paint one capsule from ``p0`` to ``p1`` (texel coordinates ``(col, row)``).

    ``V`` (H, W, 2) is not modified; returns the new stretch field (float64).
    """
    V = np.array(_check_stretch(V), dtype=np.float64, order="C")
    _check_radius_strength(float(radius), float(strength))
    _apply_segment(V, float(p0[0]), float(p0[1]), float(p1[0]), float(p1[1]), float(radius), float(strength))
    return V


def apply_stroke(V, points, radius=DEFAULT_RADIUS, strength=1.0):
    """Paint a polyline of cursor positions ``points`` (K, 2) segment by segment; returns new ``V``."""
    V = np.array(_check_stretch(V), dtype=np.float64, order="C")
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2 or not np.all(np.isfinite(pts)):
        raise StrokeError(f"stroke points must be a finite (K, 2) list of [x, y], got shape {pts.shape}")
    _check_radius_strength(float(radius), float(strength))
    for k in range(len(pts) - 1):
        _apply_segment(V, pts[k, 0], pts[k, 1], pts[k + 1, 0], pts[k + 1, 1], float(radius), float(strength))
    return V


def apply_strokes(V, strokes, radius=DEFAULT_RADIUS, strength=1.0):
    """Apply a list of stroke dicts (``points`` and optional ``radius``, ``strength``) in order."""
    for i, s in enumerate(strokes):
        if not isinstance(s, dict) or "points" not in s:
            raise StrokeError(f"stroke {i} must be an object with a 'points' list")
        V = apply_stroke(V, s["points"], float(s.get("radius", radius)), float(s.get("strength", strength)))
    return V


def stretch_to_states(V):
    """Neighbouring states and blend fraction of each texel's stretch vector.

    Parameters
    ----------
    V : array_like, shape (..., 2)

    Returns
    -------
    k0, k1 : ndarray of int, shape (...)
        Indices into :data:`~pilefit.states.STATES`, ``k1 = (k0 + 1) mod 8``.
    t : ndarray, shape (...), in [0, 1)
        Weight of ``k1``. A zero vector has angle 0 (``atan2(0, 0) = 0``): state 4, t = 0.
    """
    V = np.asarray(V, dtype=np.float64)
    n = len(STATES)
    step = 360.0 / n
    a = np.degrees(np.arctan2(V[..., 1], V[..., 0]))
    s = np.mod(a - 180.0, 360.0) / step
    k0 = np.floor(s).astype(np.int64)
    t = s - k0
    k0 = np.mod(k0, n)  # guard: mod may round to exactly 360
    return k0, (k0 + 1) % n, t
