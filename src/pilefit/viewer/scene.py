"""Objects and sky of the web viewer (paper section 5, figures 7 and 8).

Every object carries a *chart*: surface coordinates ``(s, t)`` in ``[0, 1)^2`` with ``s`` along
the texture's columns and ``t`` along its rows (``t = 0`` is row 0, the top). The viewer keeps
the brushing (stretch) field on this chart, at ``field = round(extent_cm * texels_per_cm)``
texels per axis, and repeats the measured textures across it (material texel = field texel
modulo the texture size). The texture tangent frame at a surface point is ``x`` = the surface
direction of increasing ``s``, ``z`` = the outward normal and ``y = z x x`` (toward row 0) -- the
frame of :func:`pilefit.render.render_sphere` and :func:`pilefit.render.render_mesh`.

Meshes go to the browser as one little-endian binary blob (:func:`pack_mesh`): float32
positions, normals, chart tangents ``dP/ds`` (each (N, 3)), chart coordinates (N, 2), then
uint32 triangle indices (M, 3). The sphere is not a mesh: the viewer ray-casts the exact unit
sphere (longitude -> ``s``, colatitude -> ``t``, as :func:`pilefit.render.render_sphere`).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

__all__ = ["OBJECTS", "plane_mesh", "cloth_mesh", "read_obj", "mesh_from_arrays", "pack_mesh",
           "sky_map", "sky_samples", "MeshError"]

#: Built-in objects: kind, world size (units) and physical extent of the chart, cm (s, t).
OBJECTS = {
    "plane": {"kind": "mesh", "extent_cm": [10.0, 10.0]},
    "sphere": {"kind": "sphere", "extent_cm": [2 * math.pi * 3.0, math.pi * 3.0]},  # radius 3 cm
    "cloth": {"kind": "mesh", "extent_cm": [12.0, 12.0]},
}

#: Largest stretch field per axis, texels (memory and brushing cost stay small).
MAX_FIELD = 2048

#: Largest OBJ file :func:`read_obj` reads, bytes (a few million triangles; ``/dev/zero`` or a
#: FIFO that never ends is refused at this size instead of filling the memory).
MAX_OBJ_BYTES = 256 * 1024 * 1024


class MeshError(ValueError):
    """A mesh file the viewer cannot use (names the file and the problem)."""


def mesh_from_arrays(positions, st, triangles, normals=None, wrap=(False, False)):
    """Build a viewer mesh: per-vertex normals (if not given) and chart tangents ``dP/ds``.

    Parameters
    ----------
    positions : (N, 3) world positions (z up).
    st : (N, 2) chart coordinates ``(s, t)`` (``t`` grows toward the texture's last row).
    triangles : (M, 3) vertex indices, counter-clockwise seen from outside.
    normals : (N, 3), optional; else area-weighted face normals.
    wrap : (bool, bool) whether the chart is periodic in ``s`` / ``t`` (brush strokes that jump
        across a periodic edge are split there).

    Returns
    -------
    dict with ``positions``, ``normals``, ``tangents`` (N, 3) float64 (tangents: area-weighted
    ``dP/ds`` of the triangles around each vertex; zero where the chart is degenerate),
    ``st`` (N, 2), ``triangles`` (M, 3) int64, ``extent`` (2,) mean ``|dP/ds|``, ``|dP/dt|``
    (world units per chart unit), ``wrap``.
    """
    P = np.asarray(positions, dtype=np.float64)
    st = np.asarray(st, dtype=np.float64)
    tri = np.asarray(triangles, dtype=np.int64)
    if P.ndim != 2 or P.shape[1] != 3 or st.shape != (len(P), 2) or tri.ndim != 2 or tri.shape[1] != 3:
        raise MeshError(f"mesh arrays have bad shapes: positions {P.shape}, st {st.shape}, triangles {tri.shape}")
    if len(tri) == 0 or tri.min() < 0 or tri.max() >= len(P):
        raise MeshError("mesh has no triangles or indices out of range")
    if not (np.all(np.isfinite(P)) and np.all(np.isfinite(st))):
        raise MeshError("mesh positions or texture coordinates contain NaN or Inf")
    e1 = P[tri[:, 1]] - P[tri[:, 0]]
    e2 = P[tri[:, 2]] - P[tri[:, 0]]
    fn = np.cross(e1, e2)  # |fn| = 2 area
    if normals is None:
        N = np.zeros_like(P)
        for k in range(3):
            np.add.at(N, tri[:, k], fn)
    else:
        N = np.asarray(normals, dtype=np.float64)
        if N.shape != P.shape or not np.all(np.isfinite(N)):
            raise MeshError("mesh normals have a bad shape or contain NaN")
    nl = np.linalg.norm(N, axis=1, keepdims=True)
    N = np.where(nl > 1e-20, N / np.maximum(nl, 1e-30), [[0.0, 0.0, 1.0]])  # guard: isolated vertex
    d1 = st[tri[:, 1]] - st[tri[:, 0]]
    d2 = st[tri[:, 2]] - st[tri[:, 0]]
    det = d1[:, 0] * d2[:, 1] - d2[:, 0] * d1[:, 1]
    ok = np.abs(det) > 1e-20
    safe = np.where(ok, det, 1.0)  # guard: chart-degenerate triangle contributes nothing
    dpds = np.where(ok[:, None], (e1 * d2[:, 1:2] - e2 * d1[:, 1:2]) / safe[:, None], 0.0)
    dpdt = np.where(ok[:, None], (e2 * d1[:, 0:1] - e1 * d2[:, 0:1]) / safe[:, None], 0.0)
    area = 0.5 * np.linalg.norm(fn, axis=1)
    T = np.zeros_like(P)
    for k in range(3):
        np.add.at(T, tri[:, k], dpds * area[:, None])
    wsum = max(float(area[ok].sum()), 1e-30)
    extent = np.array([np.sum(np.linalg.norm(dpds, axis=1) * area) / wsum,
                       np.sum(np.linalg.norm(dpdt, axis=1) * area) / wsum])
    return {"positions": P, "normals": N, "tangents": T, "st": st, "triangles": tri,
            "extent": extent, "wrap": [bool(wrap[0]), bool(wrap[1])]}


def _grid(n):
    """Vertices of an (n+1) x (n+1) grid over [-1, 1]^2 and its triangles (CCW seen from +z)."""
    g = np.linspace(-1.0, 1.0, n + 1)
    X, Y = np.meshgrid(g, -g)  # row 0 at y = +1 (the far edge = the texture's top row)
    i = np.arange((n + 1) * (n + 1)).reshape(n + 1, n + 1)
    a, b, c, d = i[:-1, :-1], i[:-1, 1:], i[1:, :-1], i[1:, 1:]
    tri = np.concatenate([np.stack([c, b, a], -1).reshape(-1, 3), np.stack([c, d, b], -1).reshape(-1, 3)])
    st = np.stack([(X + 1) / 2, (1 - Y) / 2], -1).reshape(-1, 2)
    return X, Y, st, tri


def plane_mesh():
    """The flat patch: the square [-1, 1]^2 in the xy plane, normal +z, ``s`` along +x."""
    X, Y, st, tri = _grid(1)
    P = np.stack([X, Y, np.zeros_like(X)], -1).reshape(-1, 3)
    return mesh_from_arrays(P, st, tri, normals=np.tile([0.0, 0.0, 1.0], (len(P), 1)))


def cloth_mesh(n=96):
    """A cloth draped over a ball: a height field over [-1, 1]^2 with a dome and radial folds.

    ``z = 0.55 exp(-(r / 0.5)^2) + 0.035 r sin(7 atan2(y, x)) smoothstep(0.25, 0.9, r)``;
    normals from the triangles; chart as :func:`plane_mesh`.
    """
    X, Y, st, tri = _grid(int(n))
    r = np.hypot(X, Y)
    u = np.clip((r - 0.25) / 0.65, 0, 1)
    Z = 0.55 * np.exp(-(r / 0.5) ** 2) + 0.035 * r * np.sin(7 * np.arctan2(Y, X)) * u * u * (3 - 2 * u)
    P = np.stack([X, Y, Z], -1).reshape(-1, 3)
    return mesh_from_arrays(P, st, tri)


def read_obj(path):
    """Read a Wavefront OBJ with texture coordinates (``v``, ``vt``, optional ``vn``, ``f``).

    Faces with more than three corners are fanned into triangles. A vertex is one distinct
    ``v/vt/vn`` triple. ``vt`` (u, v) maps to the chart as ``s = u``, ``t = 1 - v`` (v grows
    upward in the image, as in :func:`pilefit.render.render_mesh`). Raises :class:`MeshError`
    naming the file and line for anything else it cannot use, and for a file larger than
    :data:`MAX_OBJ_BYTES` (read no further).
    """
    path = Path(path)
    try:
        with open(path, "rb") as f:
            data = f.read(MAX_OBJ_BYTES + 1)
        if len(data) > MAX_OBJ_BYTES:
            raise MeshError(f"{path}: larger than {MAX_OBJ_BYTES // 2**20} MiB, the most an OBJ "
                            "mesh may have here")
        text = data.decode("utf-8")
    except FileNotFoundError:
        raise MeshError(f"{path}: no such mesh file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise MeshError(f"{path}: not a readable OBJ text file ({exc})") from None
    v, vt, vn, corners, tris = [], [], [], {}, []
    out_p, out_t, out_n = [], [], []
    for ln, line in enumerate(text.splitlines(), 1):
        parts = line.split()
        if not parts or parts[0].startswith("#"):
            continue
        try:
            if parts[0] == "v":
                v.append([float(x) for x in parts[1:4]])
            elif parts[0] == "vt":
                vt.append([float(x) for x in parts[1:3]])
            elif parts[0] == "vn":
                vn.append([float(x) for x in parts[1:4]])
            elif parts[0] == "f":
                ids = []
                for c in parts[1:]:
                    f = (c.split("/") + ["", ""])[:3]
                    iv = int(f[0])
                    it = int(f[1]) if f[1] else None
                    inn = int(f[2]) if f[2] else None
                    if it is None:
                        raise MeshError(f"{path}:{ln}: face corner {c!r} has no texture coordinate")
                    key = (iv if iv > 0 else len(v) + iv + 1, it if it > 0 else len(vt) + it + 1,
                           None if inn is None else (inn if inn > 0 else len(vn) + inn + 1))
                    if not (1 <= key[0] <= len(v) and 1 <= key[1] <= len(vt)
                            and (key[2] is None or 1 <= key[2] <= len(vn))):
                        raise MeshError(f"{path}:{ln}: face index out of range in {c!r}")
                    if key not in corners:
                        corners[key] = len(out_p)
                        out_p.append(v[key[0] - 1])
                        out_t.append(vt[key[1] - 1])
                        out_n.append(vn[key[2] - 1] if key[2] is not None else None)
                    ids.append(corners[key])
                if len(ids) < 3:
                    raise MeshError(f"{path}:{ln}: a face needs at least three corners")
                tris.extend([ids[0], ids[k], ids[k + 1]] for k in range(1, len(ids) - 1))
        except (ValueError, IndexError) as exc:
            if isinstance(exc, MeshError):
                raise
            raise MeshError(f"{path}:{ln}: cannot parse {parts[0]!r} line ({exc})") from None
        if len(out_p) > 2_000_000 or len(tris) > 4_000_000:
            raise MeshError(f"{path}: more than 2 million vertices or 4 million triangles")
    if not tris:
        raise MeshError(f"{path}: no faces (f lines)" if v else f"{path}: not an OBJ mesh (no v lines)")
    if len(vt) == 0:
        raise MeshError(f"{path}: no texture coordinates (vt lines)")
    if any(len(p) != 3 for p in out_p) or any(len(t) != 2 for t in out_t):
        raise MeshError(f"{path}: v lines need x y z and vt lines u v")
    uv = np.asarray(out_t, dtype=np.float64)
    st = np.stack([uv[:, 0], 1.0 - uv[:, 1]], -1)
    normals = None
    if all(n is not None for n in out_n):
        normals = np.asarray(out_n, dtype=np.float64)
    P = np.asarray(out_p, dtype=np.float64)
    # centre and scale to the unit cube [-1, 1]^3 (largest side), z stays up
    lo, hi = P.min(0), P.max(0)
    P = (P - 0.5 * (lo + hi)) / max(float(np.max(hi - lo)) / 2, 1e-12)
    try:
        return mesh_from_arrays(P, st, np.asarray(tris), normals)
    except MeshError as exc:
        raise MeshError(f"{path}: {exc}") from None


def pack_mesh(mesh):
    """Binary blob of a mesh for ``/api/mesh/<name>.bin`` and its JSON description."""
    N, M = len(mesh["positions"]), len(mesh["triangles"])
    blob = b"".join([np.asarray(mesh[k], "<f4").tobytes() for k in ("positions", "normals", "tangents", "st")]
                    + [np.asarray(mesh["triangles"], "<u4").tobytes()])
    return blob, {"vertices": N, "triangles": M, "wrap": mesh["wrap"]}


def sky_map(shape=(2, 8), zenith=(0.35, 0.45, 0.65), horizon=(0.75, 0.75, 0.72), ground=(0.06, 0.05, 0.04)):
    """A procedural sky: latitude-longitude radiance map ``(He, We, 3)`` (row 0 = zenith).

    Upper hemisphere: ``mix(horizon, zenith, cos(theta))`` at each row's centre; lower
    hemisphere: a constant dark ground. The viewer lights with :func:`sky_samples` of this map,
    so ``pilefit.render.render_sphere(..., environment=sky_map())`` renders the same sky.
    """
    He, We = shape
    th = (np.arange(He) + 0.5) / He * np.pi
    c = np.cos(th)[:, None]
    up = (1 - c) * np.asarray(horizon) + c * np.asarray(zenith)
    rows = np.where(c > 0, up, np.asarray(ground))
    return np.ascontiguousarray(np.broadcast_to(rows[:, None, :], (He, We, 3)))


def sky_samples(env=None):
    """Directions (M, 3) and radiance x solid angle (M, 3) of the sky (render.environment_samples)."""
    # deferred: pilefit.render loads numba (~0.4 s), which the viewer's scene without a sky does not need otherwise
    from ..render import environment_samples

    return environment_samples(sky_map() if env is None else env)
