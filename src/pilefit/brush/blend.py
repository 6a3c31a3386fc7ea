"""The eight measured states blended by a stretch field, the appearance edits, the brush operation.

:func:`stack_states` and :func:`blend_states` (two states per texel, chosen by the stretch
angle, blended by :func:`pilefit.model.interpolate_params`), :func:`edit_params` (section 5's
edits), :func:`brush_states` (a stroke document applied to eight states) and
:func:`demo_states` (synthetic states for demos and tests).
"""

from __future__ import annotations

import numpy as np

from pilefit import model
from pilefit.params import TERM_KEYS as _TERM_KEYS
from pilefit.params import check_params
from pilefit.states import STATES, state_angle
from pilefit.terms import TERM_CHANNELS

from .stretch import StrokeError, _check_stretch, apply_strokes, initial_stretch, stretch_to_states
from .strokes import place_strokes, validate_strokes

__all__ = ["PARAM_KEYS", "TERM_KEYS", "stack_states", "blend_states", "edit_params", "brush_states", "demo_states"]

#: The parameters that brushing blends and the renderer needs.
PARAM_KEYS = ("kd", "ks", "basis", "sigma")

#: Optional per-texel channels of the light-transport terms (:mod:`pilefit.terms`) that brushing
#: carries when a state has them (:data:`pilefit.params.TERM_KEYS`): ``masking``,
#: ``multiscatter``, ``lobe2`` blended linearly, ``terms`` (bit mask) the OR of the states that
#: contribute.
TERM_KEYS = _TERM_KEYS


def stack_states(states):
    """Stack eight parameter sets into arrays ``(8, H, W, C)`` per key of :data:`PARAM_KEYS`.

    ``states`` is a sequence of params dicts in :data:`~pilefit.states.STATES` order.
    Where any state has a channel of :data:`TERM_KEYS` it is stacked too, ``(8, H, W)``, a state
    without it contributing 0 (absent means 0: eq. 5 alone).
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
    (hw,) = hw
    for key in TERM_KEYS:
        if not any(key in s for s in states):
            continue
        arrs = [np.asarray(s[key], dtype=np.float64) if key in s else np.zeros(hw) for s in states]
        bad = sorted({a.shape for a in arrs if a.shape != hw})
        if bad:
            raise ValueError(f"states disagree in the shape of {key!r}: {bad}, textures are {hw}")
        out[key] = np.stack(arrs)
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
    params : dict of ndarray (H, W, C), float64: ``kd``, ``ks``, ``basis``, ``sigma``; and, where
    ``stack`` has them, the light-transport channels (H, W): ``masking``, ``multiscatter`` and
    ``lobe2`` interpolated linearly with the same weight as ks, kd and sigma (so the blend's
    ``s``, ``m`` and ``w`` stay in their ranges), ``terms`` the bitwise OR of the masks of the states with a non-zero
    weight (a term is on where a contributing state has it on; at a weight of exactly 0 or 1 the
    texel is the one state's, mask included).
    """
    V = _check_stretch(V)
    H, W = stack["kd"].shape[1:3]
    if V.shape[:2] != (H, W):
        raise ValueError(f"stretch field is {V.shape[:2]}, textures are {(H, W)}")
    k0, k1, t = stretch_to_states(V)
    rows, cols = np.indices((H, W))
    a = {key: stack[key][k0, rows, cols] for key in PARAM_KEYS}
    b = {key: stack[key][k1, rows, cols] for key in PARAM_KEYS}
    out = model.interpolate_params(a, b, t)
    t = np.asarray(t, dtype=np.float64)
    for key in TERM_CHANNELS.values():
        if key in stack:
            out[key] = (1 - t) * stack[key][k0, rows, cols] + t * stack[key][k1, rows, cols]
    if "terms" in stack:
        ma = np.where(t < 1, stack["terms"][k0, rows, cols], 0).astype(np.int64)
        mb = np.where(t > 0, stack["terms"][k1, rows, cols], 0).astype(np.int64)
        out["terms"] = (ma | mb).astype(np.float64)
    return out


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


def brush_states(states, doc):
    """Apply a stroke document to eight states: returns ``(params, V)``.

    ``states``: eight params dicts in state order; ``doc``: a stroke document (dict, see the
    module docstring; the strokes of a ``field`` are wrapped onto the texture, strokes that miss
    the field, or all of which miss the texture, are a StrokeError: :func:`.strokes.place_strokes`).
    ``params`` holds ``kd``, ``ks``, ``basis``, ``sigma`` (H, W, C) float64
    after the blend and the edits (and the light-transport channels of :data:`TERM_KEYS` where a
    state has them, see :func:`blend_states`); ``V`` is the final stretch field (H, W, 2).
    StrokeError where the edited parameters would not store as a valid float32 texture.
    """
    doc = validate_strokes(doc)
    stack = stack_states(states)
    H, W = stack["kd"].shape[1:3]
    doc = place_strokes(doc, (H, W))  # a viewer field's strokes onto the texture (wrapped), or refused
    V = initial_stretch((H, W), doc["initial_state"])
    V = apply_strokes(V, doc["strokes"], doc["radius"], doc["strength"])
    params = blend_states(stack, V)
    e = doc["edit"]
    try:
        params = edit_params(params, e.get("kd_tint"), e.get("ks_tint"),
                             float(e.get("smoothness", 1.0)), float(e.get("anisotropy", 1.0)))
    except (TypeError, ValueError) as exc:
        raise StrokeError(f"edit: {exc}") from None
    _check_storable(params)
    return params, V


def _check_storable(params):
    """StrokeError unless ``params`` stored as float32 (the textures) pass :func:`pilefit.params.check_params`.

    The edits are bounded (:data:`pilefit.brush.strokes.EDIT_BOUNDS`), but a state's own values
    times a factor may still overflow float32 (kd -> Inf) or round to 0 (sigma): a texture that
    rendering and the exports would refuse is not written.
    """
    with np.errstate(over="ignore"):  # an overflow to Inf is what the check reports
        stored = {k: np.asarray(v, dtype=np.float32) for k, v in params.items() if k in PARAM_KEYS}
    try:
        check_params(stored, where="the brushed texture (float32)", valid_only=False)
    except ValueError as exc:
        raise StrokeError(f"edit: {exc}; use milder edits") from None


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
