"""Checks of params dicts and atomic figure output shared by the diagnostics modules."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pilefit.atomic import atomic_path
from pilefit.model import luminance, quat_to_matrix


#: The before/after and tangent-field legends (one wording for every figure).
_RED_TINT = (1.0, 0.0, 0.0, 0.3)
_RED_TINT_TEXT = "red tint: texel with a neighbour whose tangent points the opposite way (negative dot)"
_AZIMUTH_TEXT = "arrow colour: azimuth of t (deg, counter-clockwise from +x; 90 = +y = up)"


def _named(state, title):
    """A figure's ``title`` with the state's name in front (``state`` None: the title as it is)."""
    return f"{state}: {title}" if state else title


def _texel_shape(params, where="params"):
    """(H, W) of a params dict, from ``basis``; ValueError naming the problem."""
    if "basis" not in params:
        raise ValueError(f"{where}: missing key 'basis'")
    q = np.asarray(params["basis"])
    if q.ndim != 3 or q.shape[-1] != 4:
        raise ValueError(f"{where}: 'basis' must have shape (H, W, 4), got {q.shape}")
    return q.shape[:2]


def _get(params, key, shape, channels=None, where="params", allow_nan=False):
    """``params[key]`` as float64, checked to be (H, W) or (H, W, channels) and finite
    (``allow_nan``: non-finite values are allowed, for maps where they mean "no data")."""
    if key not in params:
        raise ValueError(f"{where}: missing key {key!r}")
    a = np.asarray(params[key], dtype=np.float64)
    want = tuple(shape) + ((channels,) if channels else ())
    if a.shape != want:
        raise ValueError(f"{where}: {key!r} must have shape {want}, got {a.shape}")
    if not allow_nan and not np.all(np.isfinite(a)):
        raise ValueError(f"{where}: {key!r} contains NaN or Inf")
    return a


def _psnr(params, shape):
    """The PSNR map (H, W) with non-finite texels (no data) as NaN; ValueError if none is finite."""
    p = _get(params, "psnr", shape, allow_nan=True)
    p = np.where(np.isfinite(p), p, np.nan)
    if not np.isfinite(p).any():
        raise ValueError("params: 'psnr' has no finite value")
    return p


def _frames(params, where="params"):
    """Rotation matrices (H, W, 3, 3) of ``basis``."""
    _texel_shape(params, where)
    q = np.asarray(params["basis"], dtype=np.float64)
    if not np.all(np.isfinite(q)):
        raise ValueError(f"{where}: 'basis' contains NaN or Inf")
    try:
        return quat_to_matrix(q)
    except ValueError as e:
        raise ValueError(f"{where}: 'basis': {e}") from None


def _atomic_write(path, write):
    """Call ``write(tmp_path)`` then rename to ``path``; the temporary is removed on failure."""
    path = Path(path)
    with atomic_path(path) as tmp:
        write(str(tmp))
    return path


def _figure(ncols, nrows=1, size=3.6, height=None):
    """A matplotlib Figure on the Agg canvas (no pyplot state) and its (nrows, ncols) axes;
    ``height`` in inches (default ``0.92 size nrows``)."""
    # deferred: matplotlib (~0.3 s to import) only when a figure is drawn
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(size * ncols, size * nrows * 0.92 if height is None else height), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False)
    return fig, axes


def _save(fig, path, dpi=100):
    return _atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=dpi, format="png"))


def _luminance_image(params, key, shape):
    """A (H, W) grey background from a params key ('ks', 'kd', 'psnr', ...) or an array."""
    if key is None:
        return None
    if isinstance(key, str):
        a = _get(params, key, shape, 3 if key in ("ks", "kd") else None)
    else:
        a = np.asarray(key, dtype=np.float64)
        if a.shape[:2] != tuple(shape) or a.ndim not in (2, 3):
            raise ValueError(f"background must have shape {tuple(shape)} or {tuple(shape) + (3,)}, got {a.shape}")
    if a.ndim == 3:
        a = luminance(a)
    lo, hi = np.percentile(a, [1, 99])
    return np.clip((a - lo) / (hi - lo if hi > lo else 1.0), 0, 1)


def _arrow_stride(shape, stride):
    """Texels between arrows: about 32 arrows across by default."""
    return max(1, max(shape) // 32) if stride is None else max(1, int(stride))
