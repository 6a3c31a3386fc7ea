"""The default light, camera and sphere of ``pilefit render`` and ``pilefit export --to mitsuba``.

One place for both commands (and :mod:`pilefit.mitsuba.export`, whose ``DEFAULT_*`` names are
these values), so that the two pictures of a texture agree when each command runs with its
defaults: ``pilefit render TEX.exr --geometry sphere`` and the exported ``sphere.xml`` rendered
by Mitsuba 3 show the same sphere, the same highlight; ``pilefit render TEX.exr`` and
``plane.xml`` the same flat patch. Directions are ``(theta, phi)`` in degrees toward the light /
the camera (``theta`` from the surface normal for the plane, from world ``+z`` for the sphere).

Light module (no NumPy, no numba): the command-line parsers import it at start-up.
"""

from __future__ import annotations

import math

__all__ = ["PLANE_LIGHT", "PLANE_VIEW", "SPHERE_LIGHT", "SPHERE_VIEW", "SPHERE_SIZE", "SPHERE_TILES",
           "MESH_LIGHT", "MESH_VIEW", "DIRECTIONS", "default_directions", "parse_angles", "format_angles"]

#: The flat patch, texture frame (x along the columns, y toward row 0, z out of the surface):
#: light and camera straight above, as the BTF saw it from its top view.
PLANE_LIGHT = (0.0, 0.0)
PLANE_VIEW = (0.0, 0.0)
#: The unit sphere, world frame (z up): seen from 20 degrees above the equator, from -y (image
#: right = +x), lit from 40 degrees above the horizon, from +x -y.
SPHERE_LIGHT = (50.0, -45.0)
SPHERE_VIEW = (70.0, -90.0)
#: Image side of the sphere, pixels (``pilefit render --size``, ``sphere.xml``'s ``resolution``).
SPHERE_SIZE = 512
#: Texture repeats on the sphere (around, pole to pole): square texels at the equator.
SPHERE_TILES = (2, 1)
#: A UV-mapped mesh (``pilefit render --geometry mesh``), world frame.
MESH_LIGHT = (0.0, 0.0)
MESH_VIEW = (0.0, 0.0)
#: geometry -> (light, view) defaults.
DIRECTIONS = {"plane": (PLANE_LIGHT, PLANE_VIEW), "sphere": (SPHERE_LIGHT, SPHERE_VIEW),
              "mesh": (MESH_LIGHT, MESH_VIEW)}


def default_directions(geometry):
    """``(light, view)`` defaults, ``(theta, phi)`` degrees, of ``geometry`` (plane, sphere, mesh)."""
    return DIRECTIONS[geometry]


def format_angles(angles):
    """``(theta, phi)`` as the command line writes it: ``50,-45``."""
    return ",".join(f"{a:g}" for a in angles)


def parse_angles(text, option=None):
    """``"THETA,PHI"`` (degrees) -> ``(theta, phi)`` floats; :class:`ValueError` naming ``option``
    (e.g. ``--light``) for anything else (one number, three, a word, NaN or Inf)."""
    head = f"{option}: " if option else ""
    try:
        t, p = (float(v) for v in str(text).split(","))
    except ValueError:
        raise ValueError(f"{head}expected THETA,PHI in degrees, got {text!r}") from None
    if not (math.isfinite(t) and math.isfinite(p)):
        raise ValueError(f"{head}expected finite THETA,PHI in degrees, got {text!r}")
    return t, p
