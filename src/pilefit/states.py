"""The eight brushing states and their brushing directions (SPEC section 6).

Texture tangent frame: ``x`` points along the columns (to the right), ``y`` toward the
top of the image (row 0), ``z`` out of the surface, so rows run top to bottom as in the
BTF's images and the frame is right-handed.

The state names give the brushing direction in that frame: ``center_right`` is +x (0 deg),
angles increase counter-clockwise in steps of 45 deg in the authors' order starting at
``center_left`` (180 deg). In the real Alcantara fits (``shared/data/alcantara-fits``) the
median microflake normal of ``top_left`` tilts toward azimuth about -32 deg and that of
``bottom_right`` toward about 133 deg: the normals lean *against* the named direction,
by 10-14 deg.
"""

from __future__ import annotations

import numpy as np

__all__ = ["STATES", "state_angle", "brushing_direction", "state_index"]

#: The authors' order of the eight measured states.
STATES = (
    "center_left",
    "bottom_left",
    "bottom_center",
    "bottom_right",
    "center_right",
    "top_right",
    "top_center",
    "top_left",
)


def state_index(state):
    """Position of ``state`` in :data:`STATES`; ``ValueError`` naming it if unknown."""
    try:
        return STATES.index(state)
    except ValueError:
        raise ValueError(f"unknown brushing state {state!r}; expected one of {', '.join(STATES)}") from None


def state_angle(state):
    """Brushing angle of a state, radians, counter-clockwise from +x (the texture's columns)."""
    return np.radians((180.0 + 45.0 * state_index(state)) % 360.0)


def brushing_direction(state):
    """Unit 2-vector ``(x, y)`` of a state's brushing direction in the texture frame."""
    a = state_angle(state)
    return np.array([np.cos(a), np.sin(a)])
