"""Stroke documents: the JSON stroke files of ``pilefit brush --strokes`` (format in :mod:`pilefit.brush`).

:func:`validate_strokes` checks a document and fills the defaults; :func:`read_strokes` reads
a file. Errors are :class:`~pilefit.brush.stretch.StrokeError` naming the file and the problem.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from pilefit.states import STATES, state_index

from .stretch import DEFAULT_RADIUS, StrokeError, _check_radius_strength

__all__ = ["read_strokes", "validate_strokes"]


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
