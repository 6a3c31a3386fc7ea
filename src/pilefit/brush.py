"""Tactile interaction: brushing the fabric and editing its appearance (paper section 5, SPEC 6).

The brushing model
------------------
Every texel keeps a unit 2-D *stretch* vector ``V`` (shape ``(H, W, 2)``, components
``(x, y)`` in the texture tangent frame: ``x`` along the columns, ``y`` toward row 0).
A stroke is a polyline of cursor positions in *texel coordinates* ``(col, row)``: the
centre of texel ``[r, c]`` is the point ``(c, r)`` (fractions allowed). Each segment
``p0 -> p1`` paints a capsule of radius ``radius`` texels with a linear fall-off::

    d = distance(texel centre, segment p0 p1)
    w = strength * max(0, 1 - d / radius)
    V <- normalize((1 - w) V + w u)          u = unit stroke direction in the texture frame

so the vector turns toward the stroke direction (fully, on the stroke's axis when
``strength = 1``). A zero-length segment (a click without motion) has no direction and
changes nothing. If the blend cancels exactly (``V = -u`` and ``w = 1/2``) the texel takes
``u`` (documented guard, no NaN).

The angle ``a`` of ``V`` (counter-clockwise from +x) selects the measured states: state
``k`` (:data:`pilefit.states.STATES`) was brushed toward ``180 + 45 k`` degrees, so with
``s = ((a - 180) mod 360) / 45`` the texel lies between state ``floor(s)`` and the next one
(cyclically), at the fraction ``s - floor(s)``; :func:`pilefit.model.interpolate_params`
blends the two (slerp on the basis after choosing the nearest symmetry variant, linear on
kd, ks and sigma).

The same arithmetic runs in the web viewer (``viewer/viewer.js``, float64); the two are
tested to agree.

Stroke files (``pilefit brush --strokes STROKES.json``)
------------------------------------------------------
A JSON object::

    {
      "initial_state": "center_left",      # state name or index 0-7 (default 0): V at start
      "radius": 15.0,                      # default capsule radius, texels
      "strength": 1.0,                     # default strength in [0, 1]
      "strokes": [                         # applied in order
        {"points": [[x0, y0], [x1, y1], ...], "radius": 10, "strength": 0.8},
        ...
      ],
      "edit": {                            # optional, applied after the blend
        "kd_tint": [1, 1, 1], "ks_tint": [1, 1, 1],
        "smoothness": 1.0, "anisotropy": 1.0
      }
    }

``x`` is the column, ``y`` the row (row 0 at the top), in texels. Per-stroke ``radius``
and ``strength`` are optional and override the defaults.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from numba import njit

from . import model
from .params import check_params
from .states import STATES, state_angle, state_index
from .textures import read_texture

__all__ = [
    "DEFAULT_RADIUS",
    "PARAM_KEYS",
    "StrokeError",
    "initial_stretch",
    "apply_segment",
    "apply_stroke",
    "apply_strokes",
    "stretch_to_states",
    "blend_states",
    "edit_params",
    "stack_states",
    "load_states",
    "find_state_textures",
    "read_strokes",
    "brush_states",
    "demo_states",
]

#: Default capsule radius of a stroke, texels (the authors used about 15).
DEFAULT_RADIUS = 15.0

#: The parameters that brushing blends and the renderer needs.
PARAM_KEYS = ("kd", "ks", "basis", "sigma")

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


# --------------------------------------------------------------------------- states and blending


def stack_states(states):
    """Stack eight parameter sets into arrays ``(8, H, W, C)`` per key of :data:`PARAM_KEYS`.

    ``states`` is a sequence of params dicts in :data:`~pilefit.states.STATES` order.
    """
    if len(states) != len(STATES):
        raise ValueError(f"brushing needs the {len(STATES)} states in order {', '.join(STATES)}; "
                         f"got {len(states)}")
    out = {}
    for key in PARAM_KEYS:
        try:
            arrs = [np.asarray(s[key], dtype=np.float64) for s in states]
        except KeyError:
            raise ValueError(f"a state lacks the parameter {key!r}") from None
        shapes = {a.shape for a in arrs}
        if len(shapes) != 1:
            raise ValueError(f"states disagree in the shape of {key!r}: {sorted(shapes)}")
        out[key] = np.stack(arrs)
    hw = {out[k].shape[1:3] for k in PARAM_KEYS}
    if len(hw) != 1:
        raise ValueError(f"state parameters have different texture sizes: {sorted(hw)}")
    return out


def blend_states(stack, V):
    """Per-texel blend of the two states neighbouring the stretch direction (SPEC 6).

    Parameters
    ----------
    stack : dict
        From :func:`stack_states`: ``kd``, ``ks`` (8, H, W, 3), ``basis`` (8, H, W, 4),
        ``sigma`` (8, H, W, 2).
    V : array_like, shape (H, W, 2)
        Stretch field.

    Returns
    -------
    params : dict of ndarray (H, W, C), float64: ``kd``, ``ks``, ``basis``, ``sigma``.
    """
    V = _check_stretch(V)
    H, W = stack["kd"].shape[1:3]
    if V.shape[:2] != (H, W):
        raise ValueError(f"stretch field is {V.shape[:2]}, textures are {(H, W)}")
    k0, k1, t = stretch_to_states(V)
    rows, cols = np.indices((H, W))
    a = {key: stack[key][k0, rows, cols] for key in PARAM_KEYS}
    b = {key: stack[key][k1, rows, cols] for key in PARAM_KEYS}
    return model.interpolate_params(a, b, t)


def edit_params(params, kd_tint=None, ks_tint=None, smoothness=1.0, anisotropy=1.0):
    """Appearance edits of section 5; returns a new params dict.

    Parameters
    ----------
    params : dict with ``kd``, ``ks`` (..., 3), ``sigma`` (..., 2) (other keys copied).
    kd_tint, ks_tint : array_like (3,), optional
        Recolouring: multiply the diffuse / specular albedo per RGB channel.
    smoothness : float > 0
        Scales both sigmas: below 1 the microflakes align with ``n`` -- a smoother, shinier fabric.
    anisotropy : float in (0, 1]
        Multiplies the *smaller* of the two sigmas (per texel): below 1 it boosts the anisotropy.
    """
    if not (np.isfinite(smoothness) and smoothness > 0):
        raise ValueError(f"smoothness must be a positive factor, got {smoothness!r}")
    if not (np.isfinite(anisotropy) and 0 < anisotropy <= 1):
        raise ValueError(f"anisotropy must lie in (0, 1], got {anisotropy!r}")
    out = dict(params)
    for key, tint in (("kd", kd_tint), ("ks", ks_tint)):
        if tint is not None:
            tint = np.asarray(tint, dtype=np.float64)
            if tint.shape != (3,) or np.any(~np.isfinite(tint)) or np.any(tint < 0):
                raise ValueError(f"{key}_tint must be three non-negative numbers, got {tint!r}")
            out[key] = np.asarray(params[key]) * tint
    sigma = np.asarray(params["sigma"], dtype=np.float64) * smoothness
    if anisotropy != 1:
        small = sigma[..., 0] <= sigma[..., 1]  # ties: shrink x (consistent with the viewer)
        sigma = sigma.copy()
        sigma[..., 0] = np.where(small, sigma[..., 0] * anisotropy, sigma[..., 0])
        sigma[..., 1] = np.where(small, sigma[..., 1], sigma[..., 1] * anisotropy)
    out["sigma"] = sigma
    return out


# --------------------------------------------------------------------------- files


def _complete(d):
    """The eight ``<state>.exr`` of folder ``d`` (directly or in ``svbrdf/``), or None."""
    for cand in (d, d / "svbrdf"):
        files = [cand / f"{s}.exr" for s in STATES]
        if all(f.is_file() for f in files):
            return files
    return None


def find_state_textures(folder, dataset=None):
    """The eight state textures under a folder, in :data:`~pilefit.states.STATES` order.

    ``folder`` may hold ``<state>.exr`` itself, an ``svbrdf/`` folder, or be the ``results/``
    folder of the pipeline (``results/<dataset>/svbrdf/<state>.exr``): with one complete
    dataset there it is used, with several ``dataset`` must name one.

    Raises ValueError naming the folder, what is missing and which datasets exist.
    """
    d = Path(folder)
    if not d.is_dir():
        raise ValueError(f"{d}: no such results directory")
    if dataset is not None:
        files = _complete(d / dataset)
        if files is None:
            have = sorted(p.name for p in d.iterdir() if p.is_dir() and _complete(p))
            raise ValueError(f"{d}: dataset {dataset!r} has no complete set of state textures "
                             f"(complete: {', '.join(have) or 'none'})")
        return files
    files = _complete(d)
    if files is not None:
        return files
    datasets = sorted(p.name for p in d.iterdir() if p.is_dir() and _complete(p))
    if len(datasets) == 1:
        return _complete(d / datasets[0])
    if len(datasets) > 1:
        raise ValueError(f"{d}: several datasets ({', '.join(datasets)}); pick one with --dataset")
    missing = [s for s in STATES if not (d / f"{s}.exr").is_file() and not (d / "svbrdf" / f"{s}.exr").is_file()]
    raise ValueError(f"{d}: no complete set of state textures (<state>.exr here, in svbrdf/ or in "
                     f"<dataset>/svbrdf/); missing {', '.join(missing)}")


def _state_files(sources, dataset=None):
    sources = [Path(s) for s in sources]
    if len(sources) == 1 and sources[0].is_dir():
        return find_state_textures(sources[0], dataset)
    if len(sources) == 1 and not sources[0].exists():
        raise ValueError(f"{sources[0]}: no such results directory or texture")
    missing = [str(s) for s in sources if not s.is_file()] if len(sources) == len(STATES) else []
    if missing:
        raise ValueError(f"state textures missing: {', '.join(missing)}")
    if len(sources) != len(STATES):
        raise ValueError(f"expected {len(STATES)} state textures in the order {', '.join(STATES)} "
                         f"or one results directory, got {len(sources)} paths")
    return sources


def load_states(sources, dataset=None):
    """Read and validate the eight state textures.

    ``sources`` is either a single directory (see :func:`find_state_textures`: ``<state>.exr``
    directly, under ``svbrdf/``, or the pipeline's ``results/`` folder with ``dataset``) or
    eight ``.exr`` paths in :data:`~pilefit.states.STATES` order. Every texture is checked
    with :func:`pilefit.params.check_params` (NaN, negative albedo, non-unit quaternion, ...)
    and must have the size of the others. Returns ``(params_list, paths)``.
    """
    paths = _state_files(sources, dataset)
    states = [read_texture(p, require=PARAM_KEYS) for p in paths]
    for p, s in zip(paths, states):
        check_params(s, where=str(p), require=PARAM_KEYS)
    shapes = {s["kd"].shape[:2] for s in states}
    if len(shapes) != 1:
        raise ValueError(f"state textures have different sizes: "
                         + ", ".join(f"{p.name} {s['kd'].shape[:2]}" for p, s in zip(paths, states)))
    return states, paths


def read_strokes(path):
    """Parse a stroke file (format in the module docstring); :class:`StrokeError` names the file."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise StrokeError(f"{path}: no such stroke file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise StrokeError(f"{path}: not a readable JSON stroke file ({exc})") from None
    except RecursionError:  # the parser recurses once per nesting level
        raise StrokeError(f"{path}: not a stroke file (JSON nested too deeply)") from None
    try:
        return validate_strokes(doc)
    except StrokeError as exc:
        raise StrokeError(f"{path}: {exc}") from None
    except RecursionError:
        raise StrokeError(f"{path}: not a stroke file (JSON nested too deeply)") from None


def validate_strokes(doc):
    """Check a stroke document (dict) and fill the defaults; returns a new dict."""
    if not isinstance(doc, dict):
        raise StrokeError("a stroke file holds a JSON object")
    known = {"initial_state", "radius", "strength", "strokes", "edit"}
    extra = set(doc) - known
    if extra:
        raise StrokeError(f"unknown keys {sorted(extra)}; expected {sorted(known)}")
    init = doc.get("initial_state", 0)
    if isinstance(init, str):
        try:
            state_index(init)
        except ValueError as exc:
            raise StrokeError(f"initial_state: {exc}") from None
    elif not (isinstance(init, int) and 0 <= init < len(STATES)):
        raise StrokeError(f"initial_state must be a state name or 0-{len(STATES) - 1}, got {init!r}")
    radius = doc.get("radius", DEFAULT_RADIUS)
    strength = doc.get("strength", 1.0)
    try:
        _check_radius_strength(float(radius), float(strength))
    except (TypeError, ValueError) as exc:
        raise StrokeError(str(exc)) from None
    strokes = doc.get("strokes", [])
    if not isinstance(strokes, list):
        raise StrokeError("'strokes' must be a list")
    for i, s in enumerate(strokes):
        if not isinstance(s, dict) or not isinstance(s.get("points"), list):
            raise StrokeError(f"stroke {i} must be an object with a 'points' list")
        pts = s["points"]
        if not all(isinstance(p, (list, tuple)) and len(p) == 2
                   and all(isinstance(v, (int, float)) and math.isfinite(v) for v in p) for p in pts):
            raise StrokeError(f"stroke {i}: every point must be [x, y] with finite numbers")
        try:
            _check_radius_strength(float(s.get("radius", radius)), float(s.get("strength", strength)))
        except (TypeError, ValueError) as exc:
            raise StrokeError(f"stroke {i}: {exc}") from None
    edit = doc.get("edit", {}) or {}
    if not isinstance(edit, dict) or set(edit) - {"kd_tint", "ks_tint", "smoothness", "anisotropy"}:
        raise StrokeError("'edit' may hold only kd_tint, ks_tint, smoothness, anisotropy")
    return {"initial_state": init, "radius": float(radius), "strength": float(strength),
            "strokes": strokes, "edit": dict(edit)}


def brush_states(states, doc):
    """Apply a stroke document to eight states: returns ``(params, V)``.

    ``states``: eight params dicts in state order; ``doc``: a stroke document (dict, see the
    module docstring). ``params`` holds ``kd``, ``ks``, ``basis``, ``sigma`` (H, W, C) float64
    after the blend and the edits; ``V`` is the final stretch field (H, W, 2).
    """
    doc = validate_strokes(doc)
    stack = stack_states(states)
    H, W = stack["kd"].shape[1:3]
    V = initial_stretch((H, W), doc["initial_state"])
    V = apply_strokes(V, doc["strokes"], doc["radius"], doc["strength"])
    params = blend_states(stack, V)
    e = doc["edit"]
    try:
        params = edit_params(params, e.get("kd_tint"), e.get("ks_tint"),
                             float(e.get("smoothness", 1.0)), float(e.get("anisotropy", 1.0)))
    except (TypeError, ValueError) as exc:
        raise StrokeError(f"edit: {exc}") from None
    return params, V


def demo_states(shape=(64, 64), seed=0):
    """Eight synthetic, plausible state textures (for demos and tests; not measured data).

    State ``k``'s microflake normal ``n`` leans about 12 degrees *against* its brushing
    direction (as in the real Alcantara fits, :mod:`pilefit.states`), with the fiber tangent
    ``t`` along the brushing direction, plus per-texel noise in the angles (about 3 degrees),
    kd (luminance ~0.01-0.05), ks (0.2-0.5) and sigma (sx 0.2-0.4 <= sy 0.5-1.0).
    Returns a list of eight params dicts (H, W, C) float64 in :data:`STATES` order.
    """
    rng = np.random.default_rng(seed)
    H, W = shape
    colour = np.array([0.9, 0.55, 0.35])
    out = []
    for s in STATES:
        a = state_angle(s)
        # basis [t b n] = Rz(a) Ry(-tilt): t along the brushing direction, n leaning against it
        tilt = np.radians(12.0) + np.radians(3.0) * rng.standard_normal((H, W))
        spin = a + np.radians(3.0) * rng.standard_normal((H, W))
        qz = np.stack([np.zeros_like(spin), np.zeros_like(spin), np.sin(spin / 2), np.cos(spin / 2)], -1)
        qy = np.stack([np.zeros_like(tilt), np.sin(-tilt / 2), np.zeros_like(tilt), np.cos(-tilt / 2)], -1)
        basis = model.normalize(model.quat_multiply(qz, qy))
        lum_d = 0.01 + 0.04 * rng.random((H, W, 1))
        lum_s = 0.2 + 0.3 * rng.random((H, W, 1))
        sx = 0.2 + 0.2 * rng.random((H, W))
        sy = 0.5 + 0.5 * rng.random((H, W))
        out.append({"kd": lum_d * colour, "ks": lum_s * colour, "basis": basis,
                    "sigma": np.stack([sx, sy], -1), "psnr": np.full((H, W), 30.0)})
    return out
