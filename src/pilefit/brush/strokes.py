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

from pilefit.states import STATES, state_index

from .stretch import DEFAULT_RADIUS, StrokeError, _check_radius_strength

__all__ = ["read_strokes", "validate_strokes", "MAX_FILE_BYTES", "COORD_MAX", "EDIT_BOUNDS"]

#: Largest stroke file read (bytes, 64 MiB, the limit ``pilefit brush --strokes`` checks first): a
#: hand-drawn or scripted document is far smaller.
MAX_FILE_BYTES = 64 << 20

#: Largest stroke coordinate or radius, texels (the painting kernel converts them to integers).
COORD_MAX = 1e9

#: Bounds of the appearance edits (inclusive; the anisotropy's lower bound is exclusive): the
#: tints multiply kd / ks per channel, the smoothness both sigmas. Beyond them the edited
#: texture no longer stores as float32 (an infinite kd, a sigma rounded to 0).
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
    known = {"initial_state", "radius", "strength", "strokes", "edit"}
    extra = set(doc) - known
    if extra:
        raise StrokeError(f"unknown keys {sorted(extra)}; expected {sorted(known)}")
    init = _initial_state(doc.get("initial_state", 0))
    radius, strength = _radius_strength(doc, "", DEFAULT_RADIUS, 1.0)
    strokes = doc.get("strokes", [])
    if not isinstance(strokes, list):
        raise StrokeError("'strokes' must be a list")
    strokes = [_stroke(i, s, radius, strength) for i, s in enumerate(strokes)]
    return {"initial_state": init, "radius": radius, "strength": strength, "strokes": strokes,
            "edit": _edit(doc.get("edit", {}))}
