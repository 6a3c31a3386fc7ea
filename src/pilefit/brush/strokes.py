"""Stroke documents: the JSON stroke files of ``pilefit brush --strokes`` (format in :mod:`pilefit.brush`).

:func:`validate_strokes` checks a document and fills the defaults; :func:`read_strokes` reads
a file of at most :data:`MAX_FILE_BYTES`. Every number must be a JSON number (not a string or
``true``), finite and within its bounds: coordinates ``|x|, |y| <= COORD_MAX``, a radius in
``(0, COORD_MAX]``, a strength in [0, 1], the edits within :data:`EDIT_BOUNDS`. Errors are
:class:`~pilefit.brush.stretch.StrokeError` naming the file and the offending field.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from pilefit.states import STATES, state_index

from .stretch import DEFAULT_RADIUS, StrokeError, _check_radius_strength

__all__ = ["read_strokes", "validate_strokes", "place_strokes", "MAX_FILE_BYTES", "COORD_MAX", "EDIT_BOUNDS",
           "MAX_SEGMENT_COPIES"]

#: Largest stroke file read (bytes, 64 MiB, the limit ``pilefit brush --strokes`` checks first): a
#: hand-drawn or scripted document is far smaller.
MAX_FILE_BYTES = 64 << 20

#: Largest stroke coordinate or radius, texels (the painting kernel converts them to integers).
COORD_MAX = 1e9

#: Bounds of the appearance edits (inclusive; the anisotropy's lower bound is exclusive): the
#: tints multiply kd / ks per channel, the smoothness both sigmas. Beyond them the edited
#: texture no longer stores as float32 (an infinite kd, a sigma rounded to 0).
#: Most segment copies :func:`place_strokes` paints when it wraps a field's strokes onto the
#: texture (a segment crossing n repeats in x and m in y has about n m copies).
MAX_SEGMENT_COPIES = 4_000_000

EDIT_BOUNDS = {"kd_tint": (0.0, 1e3), "ks_tint": (0.0, 1e3), "smoothness": (1e-3, 1e3), "anisotropy": (0.0, 1.0)}


def read_strokes(path):
    """Parse a stroke file (format in the module docstring); :class:`StrokeError` names the file."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            raw = f.read(MAX_FILE_BYTES + 1)
        if len(raw) > MAX_FILE_BYTES:
            raise StrokeError(f"{path}: a stroke file is at most {MAX_FILE_BYTES >> 20} MiB; this one is larger")
        doc = json.loads(raw.decode("utf-8"))
    except FileNotFoundError:
        raise StrokeError(f"{path}: no such stroke file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise StrokeError(f"{path}: not a readable JSON stroke file ({exc})") from None
    except (RecursionError, ValueError) as exc:  # nesting (the parser recurses), an integer of > 4300 digits
        raise StrokeError(f"{path}: not a stroke file ({'JSON nested too deeply' if isinstance(exc, RecursionError) else exc})") from None
    try:
        return validate_strokes(doc)
    except StrokeError as exc:
        raise StrokeError(f"{path}: {exc}") from None
    except RecursionError:
        raise StrokeError(f"{path}: not a stroke file (JSON nested too deeply)") from None


def _number(value, field, lo=-math.inf, hi=math.inf):
    """``value`` as a float: a JSON number (not a bool or string), finite, in ``[lo, hi]``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise StrokeError(f"{field} must be a number, got {json.dumps(value)[:40]}")
    try:
        v = float(value)
    except OverflowError:  # an integer with hundreds of digits
        v = math.inf
    if not (math.isfinite(v) and lo <= v <= hi):
        text = repr(value) if len(repr(value)) <= 40 else f"{repr(value)[:20]}... ({len(repr(value))} digits)"
        raise StrokeError(f"{field} must be a finite number in [{lo:g}, {hi:g}], got {text}")
    return v


def _radius_strength(obj, where, radius, strength):
    """The radius and strength of a document or stroke (``obj``'s or the defaults), checked."""
    r = _number(obj.get("radius", radius), f"{where}'radius'", 0.0, COORD_MAX)
    s = _number(obj.get("strength", strength), f"{where}'strength'", 0.0, 1.0)
    try:
        _check_radius_strength(r, s)
    except StrokeError as exc:
        raise StrokeError(f"{where}{exc}") from None
    return r, s


def _initial_state(init):
    """``initial_state``: a state name or an index 0-7 (not a bool)."""
    if isinstance(init, str):
        try:
            state_index(init)
        except ValueError as exc:
            raise StrokeError(f"'initial_state': {exc}") from None
    elif isinstance(init, bool) or not (isinstance(init, int) and 0 <= init < len(STATES)):
        raise StrokeError(f"'initial_state' must be a state name or 0-{len(STATES) - 1}, got {json.dumps(init)[:40]}")
    return init


def _stroke(i, s, radius, strength):
    """Stroke ``i`` checked: an object with a ``points`` list of ``[x, y]`` numbers."""
    if not isinstance(s, dict) or not isinstance(s.get("points"), list):
        raise StrokeError(f"stroke {i} must be an object with a 'points' list")
    extra = set(s) - {"points", "radius", "strength"}
    if extra:
        raise StrokeError(f"stroke {i}: unknown keys {sorted(extra)}; expected points, radius, strength")
    for j, p in enumerate(s["points"]):
        if not (isinstance(p, (list, tuple)) and len(p) == 2):
            raise StrokeError(f"stroke {i}: point {j} must be [x, y], got {json.dumps(p)[:40]}")
        for v, axis in zip(p, "xy"):
            _number(v, f"stroke {i}: point {j} {axis}", -COORD_MAX, COORD_MAX)
    _radius_strength(s, f"stroke {i}: ", radius, strength)
    return s


def _edit(edit):
    """The ``edit`` object checked against :data:`EDIT_BOUNDS`; returns a new dict."""
    if edit is None:
        return {}
    if not isinstance(edit, dict) or set(edit) - set(EDIT_BOUNDS):
        raise StrokeError("'edit' may hold only kd_tint, ks_tint, smoothness, anisotropy")
    out = {}
    for key, value in edit.items():
        lo, hi = EDIT_BOUNDS[key]
        if key.endswith("_tint"):
            if not (isinstance(value, (list, tuple)) and len(value) == 3):
                raise StrokeError(f"'edit.{key}' must be three numbers [r, g, b], got {json.dumps(value)[:40]}")
            out[key] = [_number(v, f"'edit.{key}'[{c}]", lo, hi) for c, v in enumerate(value)]
        else:
            out[key] = _number(value, f"'edit.{key}'", lo, hi)
    if out.get("anisotropy", 1.0) == 0:
        raise StrokeError("'edit.anisotropy' must lie in (0, 1], got 0")
    return out


def validate_strokes(doc):
    """Check a stroke document (dict) and fill the defaults; returns a new dict.

    StrokeError naming the offending field (module docstring: types and bounds).
    """
    if not isinstance(doc, dict):
        raise StrokeError("a stroke file holds a JSON object")
    known = {"initial_state", "radius", "strength", "strokes", "edit", "field"}
    extra = set(doc) - known
    if extra:
        raise StrokeError(f"unknown keys {sorted(extra)}; expected {sorted(known)}")
    init = _initial_state(doc.get("initial_state", 0))
    radius, strength = _radius_strength(doc, "", DEFAULT_RADIUS, 1.0)
    strokes = doc.get("strokes", [])
    if not isinstance(strokes, list):
        raise StrokeError("'strokes' must be a list")
    strokes = [_stroke(i, s, radius, strength) for i, s in enumerate(strokes)]
    out = {"initial_state": init, "radius": radius, "strength": strength, "strokes": strokes,
           "edit": _edit(doc.get("edit", {}))}
    if doc.get("field") is not None:
        out["field"] = _field(doc["field"])
    return out


def _field(field):
    """``field``: ``{"size": [width, height], "repeats": [rx, ry]}``, positive numbers."""
    if not isinstance(field, dict) or set(field) != {"size", "repeats"}:
        raise StrokeError(f"'field' must be an object with 'size' [width, height] (stroke coordinates) and "
                          f"'repeats' [rx, ry] (texture repeats across it), got {json.dumps(field)[:60]}")
    out = {}
    for key in ("size", "repeats"):
        v = field[key]
        if not (isinstance(v, (list, tuple)) and len(v) == 2):
            raise StrokeError(f"'field.{key}' must be two numbers, got {json.dumps(v)[:40]}")
        out[key] = [_number(x, f"'field.{key}'[{i}]", 0.0, COORD_MAX) for i, x in enumerate(v)]
        if min(out[key]) <= 0:
            raise StrokeError(f"'field.{key}' must be positive, got {json.dumps(v)[:40]}")
    return out


def _segment_rect_distance(p, q, lo, hi):
    """Distance of the segment ``p q`` to the rectangle ``[lo, hi]`` (2-vectors); 0 where they meet."""
    p, q = np.asarray(p, float), np.asarray(q, float)
    d = q - p
    t0, t1 = 0.0, 1.0  # Liang-Barsky: the part of the segment inside the rectangle
    for k in range(2):
        if d[k] == 0.0:
            if not lo[k] <= p[k] <= hi[k]:
                t0, t1 = 1.0, 0.0
        else:
            a, b = (lo[k] - p[k]) / d[k], (hi[k] - p[k]) / d[k]
            t0, t1 = max(t0, min(a, b)), min(t1, max(a, b))
    if t0 <= t1:
        return 0.0

    def point_rect(x):
        return float(np.hypot(*np.maximum(0.0, np.maximum(lo - x, x - hi))))

    def point_seg(x):
        L2 = float(d @ d)
        t = 0.0 if L2 == 0 else min(1.0, max(0.0, float((x - p) @ d) / L2))
        return float(np.hypot(*(x - (p + t * d))))

    corners = [np.array([x, y]) for x in (lo[0], hi[0]) for y in (lo[1], hi[1])]
    return min([point_rect(p), point_rect(q)] + [point_seg(c) for c in corners])


def _reaches(points, radius, lo, hi):
    """Whether a stroke's capsules (radius ``radius``) reach into the rectangle ``[lo, hi]``."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    pts = [np.asarray(p, float) for p in points] or []
    segs = list(zip(pts[:-1], pts[1:])) if len(pts) > 1 else [(p, p) for p in pts]
    return any(_segment_rect_distance(p, q, lo, hi) < radius for p, q in segs)


def place_strokes(doc, shape):
    """The strokes of a validated document in texel coordinates of a ``(H, W)`` texture.

    Without ``field`` the points are texel coordinates already (``x`` the column, ``y`` the row);
    StrokeError when every stroke misses the texture (no capsule reaches a texel centre), since
    such a file changes nothing. With ``field`` (what the viewer exports: ``size`` in stroke
    coordinates, the texture repeated ``repeats`` times across it) a point ``(x, y)`` maps to
    ``((x + 0.5) sx - 0.5, (y + 0.5) sy - 0.5)`` with ``s = texture size x repeats / field size``
    (the viewer's field texel centres onto the material texels, ``s = 1`` for its exports),
    radii scale by ``sqrt(sx sy)``, and the strokes wrap around the texture like the repeats: each
    segment is painted with its copies shifted by whole textures that reach it, for the repeats
    inside the field (a stroke at the field's outer edge does not wrap to the opposite edge, as
    in the viewer, whose field is not periodic). StrokeError when a
    stroke misses the field. Returns a new document without ``field``, whose strokes are the
    segments to paint in order (two points each).
    """
    H, W = (int(n) for n in shape[:2])
    field = doc.get("field")
    out = {k: v for k, v in doc.items() if k != "field"}
    strokes = [s for s in doc["strokes"] if s["points"]]  # an empty stroke paints nothing and misses nothing
    if field is None:
        if strokes and not any(_reaches(s["points"], s.get("radius", doc["radius"]), (0, 0), (W - 1, H - 1)) for s in strokes):
            raise StrokeError(f"every stroke misses the {W}x{H} texture (texel coordinates: x in 0-{W - 1}, "
                              f"y in 0-{H - 1}); strokes exported by the viewer record their 'field'")
        return out
    (FW, FH), (rx, ry) = field["size"], field["repeats"]
    sx, sy = W * rx / FW, H * ry / FH
    sr = math.sqrt(sx * sy)
    nx, ny = math.ceil(FW * sx / W - 1e-9), math.ceil(FH * sy / H - 1e-9)  # repeats, the last one maybe partial
    missed = [i for i, s in enumerate(strokes)
              if not _reaches(s["points"], s.get("radius", doc["radius"]), (-0.5, -0.5), (FW - 0.5, FH - 0.5))]
    if missed:
        raise StrokeError(f"{len(missed)} of {len(strokes)} strokes miss the field ({FW:g}x{FH:g} stroke "
                          f"coordinates; first: stroke {missed[0]})")
    segs, copies = [], 0
    for s in doc["strokes"]:
        r = s.get("radius", doc["radius"]) * sr
        pts = [((p[0] + 0.5) * sx - 0.5, (p[1] + 0.5) * sy - 0.5) for p in s["points"]]
        for (x0, y0), (x1, y1) in zip(pts[:-1], pts[1:]):
            if x0 == x1 and y0 == y1:
                continue  # no motion, no direction: paints nothing
            # shifts i W, j H whose copy of the segment's box reaches a texel centre 0..W-1, 0..H-1,
            # for the repeats the field holds (0..nx-1: its outer edges do not wrap, as in the viewer)
            i0 = max(0, math.ceil((min(x0, x1) - r - (W - 1)) / W))
            i1 = min(nx - 1, math.floor((max(x0, x1) + r) / W))
            j0 = max(0, math.ceil((min(y0, y1) - r - (H - 1)) / H))
            j1 = min(ny - 1, math.floor((max(y0, y1) + r) / H))
            copies += max(0, i1 - i0 + 1) * max(0, j1 - j0 + 1)
            if copies > MAX_SEGMENT_COPIES:
                raise StrokeError(f"the strokes wrap onto the {W}x{H} texture more than {MAX_SEGMENT_COPIES} "
                                  f"times (field {FW:g}x{FH:g}, repeats {rx:g}x{ry:g}); fewer repeats?")
            for j in range(j0, j1 + 1):
                for i in range(i0, i1 + 1):
                    segs.append({"points": [[x0 - i * W, y0 - j * H], [x1 - i * W, y1 - j * H]],
                                 "radius": r, "strength": s.get("strength", doc["strength"])})
    out["strokes"] = segs
    return out
