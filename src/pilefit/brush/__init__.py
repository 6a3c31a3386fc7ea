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
kd, ks and sigma; where the states carry the light-transport channels of :mod:`pilefit.terms`,
linear on ``masking`` and ``multiscatter`` and the OR of the contributing states' ``terms``
bit masks).

Modules by job: :mod:`~pilefit.brush.stretch` (the stretch field and the strokes that paint
it), :mod:`~pilefit.brush.strokes` (stroke files), :mod:`~pilefit.brush.blend` (the state
blend, the edits, :func:`brush_states`), :mod:`~pilefit.brush.load` (the state textures).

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
      },
      "field": {"size": [960, 960],        # optional (the viewer writes it): the stroke
                "repeats": [15, 15]}       # coordinates' extent and the texture repeats across it
    }

Without ``field``, ``x`` is the column, ``y`` the row (row 0 at the top), in texels of the
texture. Per-stroke ``radius`` and ``strength`` are optional and override the defaults.

With ``field`` the points are coordinates of the viewer's brushing field, ``size`` texels
across which the texture repeats ``repeats`` times (exports of the viewer: one field texel per
material texel, so ``size = repeats x texture size``). ``pilefit brush`` maps them onto the
texture (scaled by ``texture size x repeats / size``, the radius by the geometric mean of the
two scales) and wraps them around it like the repeats: every segment is painted with its
copies shifted by whole textures (:func:`~pilefit.brush.strokes.place_strokes`). A texel that
several repeats of the field cover gets every stroke that crossed any of them. A stroke that
misses the field is refused (StrokeError naming the stroke); so is a file without ``field``
whose strokes all miss the texture (such a file changes nothing: typically field coordinates
from an older viewer).
"""

from .blend import PARAM_KEYS, TERM_KEYS, blend_states, brush_states, demo_states, edit_params, stack_states
from .load import find_state_textures, load_some_states, load_states
from .stretch import (DEFAULT_RADIUS, StrokeError, apply_segment, apply_stroke, apply_strokes, initial_stretch,
                      stretch_to_states)
from .strokes import read_strokes, validate_strokes  # noqa: F401 (validate_strokes: public, as before)

__all__ = [
    "DEFAULT_RADIUS",
    "PARAM_KEYS",
    "TERM_KEYS",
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
    "load_some_states",
    "find_state_textures",
    "read_strokes",
    "brush_states",
    "demo_states",
]
