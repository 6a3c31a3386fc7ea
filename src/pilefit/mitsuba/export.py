"""``pilefit export TEX.exr --to mitsuba -o DIR``: a ready Mitsuba 3 scene folder.

What the folder holds
---------------------
``plane.xml``
    The flat patch as the BTF saw it -- one texel per pixel, orthographic, the rectangle
    ``W x H`` units in the ``z = 0`` plane with row 0 toward ``+y`` (the plugin's ``to_uv``
    flips Mitsuba's ``v`` so the texture frame is right-handed: x = +x, y = +y, z = +z), a
    directional light of unit irradiance. The camera's ``to_world`` is sheared so that every
    pixel sees exactly one texel also for an oblique view, as :func:`pilefit.render.render_flat`
    does; the picture then equals ``pilefit render TEX.exr --light ... --view ...``.
``sphere.xml``
    A unit sphere (Mitsuba's ``sphere``: u = longitude, v = colatitude from +z, row 0 at the
    north pole, as :func:`pilefit.render.render_sphere`), texture repeated twice around,
    orthographic camera, directional light.
``kd.exr``, ``ks.exr``, ``sigma.exr``, ``basis.exr``
    The maps of :func:`pilefit.mitsuba.encode_maps`, linear float32 RGB OpenEXR.
``terms.exr``
    Only when the texture has any of the light-transport channels ``masking`` /
    ``multiscatter`` / ``lobe2`` (:func:`pilefit.terms.has_terms`): R = masking, G =
    multiscatter, B = lobe2 (an absent channel is 0); the plugin's ``terms`` texture. Without
    them the folder is exactly what it was before these terms existed.
``README.md``, ``pilefit-scene.json``
    How to render; provenance (source texture, size, light and view directions).

The light and camera directions default to those of ``pilefit render`` for the same geometry
(:mod:`pilefit.scene_defaults`); ``pilefit export --light / --view`` set both scenes'
(:func:`scene_options`). Both scenes take ``spp`` (samples per pixel, default 64), and
``sphere.xml`` also ``resolution`` (default 512, ``pilefit export --size``), as Mitsuba
``<default>`` parameters:
``mi.load_file("sphere.xml", spp=256)``. They use the ``path`` integrator with
``max_depth = 2`` (direct light only, as pilefit's renderer); raise it for interreflections.

The folder is assembled under a temporary name beside ``DIR`` and renamed when complete; bad
input (a missing or unreadable file, missing channels, NaN/Inf or non-positive sigma, a folder
without ``*.exr`` textures) raises :class:`ValueError` before anything is written. A folder
given as the texture exports every ``*.exr`` in it to ``DIR/<name>/``.
"""

from __future__ import annotations

import glob
import json
import math
import os
import shutil
from pathlib import Path

import numpy as np
import OpenEXR

from ..scene_defaults import PLANE_LIGHT, PLANE_VIEW, SPHERE_LIGHT, SPHERE_SIZE, SPHERE_TILES, SPHERE_VIEW, parse_angles
from ..atomic import make_parents, remove_folders
from ..terms import LOBE2_EXPONENT, MASKING_MU0, MULTISCATTER_MAX, has_terms
from ..textures import read_texture
from . import MAPS, PLUGIN, TERMS_MAP, check_params, encode_maps

__all__ = ["export_command", "export_scene", "write_scene", "plane_camera", "sphere_camera", "MARKER"]

#: File that marks a folder written by this exporter (a later export may replace such a folder).
MARKER = "pilefit-scene.json"
#: Subfolder of the pyramid's levels above 0 (``NAME_L.exr``), for sphere.xml's trilinear filter.
PYRAMID_DIR = "pyramid"
# The default directions, sphere size and repeats are those of ``pilefit render``
# (:mod:`pilefit.scene_defaults`, the one place they are written).


def _dir(d):
    """A unit 3-vector from ``(theta, phi)`` degrees or a 3-vector."""
    # deferred: pilefit.render loads numba (~0.4 s), which writing a scene does not need otherwise
    from ..render import _unit, direction

    d = np.asarray(d, dtype=np.float64)
    if d.shape == (2,):
        return direction(*d)
    return _unit(d, "direction")


def plane_camera(view, width, height):
    """``to_world`` (4, 4) of Mitsuba's ``orthographic`` sensor for the flat patch.

    The rectangle spans ``x in [-W/2, W/2]``, ``y in [-H/2, H/2]`` (one unit per texel); the
    camera looks along ``-view`` and ray ``(x, y)`` of the film starts at ``x e_x + y e_y +
    d view``, so it hits texel ``(x, y)`` whatever the view (a sheared, not rigid, transform).
    Mitsuba's film x runs along ``-camera x`` and its camera space is isotropic (y spans
    ``H / W`` of x), hence the columns ``-W/2 e_x`` and ``W/2 e_y``.
    """
    v = _dir(view)
    if not v[2] > 1e-6:
        raise ValueError(f"plane view direction must be above the surface (z > 0), got {v.tolist()}")
    d = 2.0 * max(width, height)
    M = np.eye(4)
    M[:3, 0] = [-width / 2.0, 0.0, 0.0]
    M[:3, 1] = [0.0, width / 2.0, 0.0]
    M[:3, 2] = -v
    M[:3, 3] = d * v
    return M


def sphere_camera(view, distance=3.0):
    """``to_world`` (4, 4) of an orthographic sensor framing the unit sphere like
    :func:`pilefit.render.render_sphere` (same ``right`` / ``up`` image axes)."""
    # deferred: pilefit.render loads numba (~0.4 s), which writing a scene does not need otherwise
    from ..render import _camera

    v, right, up = _camera(_dir(view), 1)
    M = np.eye(4)
    M[:3, 0] = -right
    M[:3, 1] = up
    M[:3, 2] = -v
    M[:3, 3] = distance * v
    return M


def _matrix(M):
    return " ".join(f"{x:.9g}" for x in np.asarray(M, dtype=np.float64).ravel())


def _el(tag, *children, **attrs):
    """An XML element ``(tag, attrs, children)`` for :func:`_xml`; ``attrs`` keep their order
    (``type_`` is written ``type``), values are strings or numbers written with ``.9g``."""
    return tag, {k.rstrip("_"): v if isinstance(v, str) else f"{v:.9g}" for k, v in attrs.items()}, children


def _xml(el, depth=0):
    """Text of an element tree: one element per line, 4 spaces per level, ``<tag .../>`` when empty."""
    tag, attrs, children = el
    pad = "    " * depth
    head = f"<{tag}" + "".join(f' {k}="{v}"' for k, v in attrs.items())
    if not children:
        return f"{pad}{head}/>"
    inner = "\n".join(_xml(c, depth + 1) for c in children)
    return f"{pad}{head}>\n{inner}\n{pad}</{tag}>"


def _value(tag, name, value):
    """A Mitsuba property ``<tag name="name" value="value"/>``."""
    return _el(tag, name=name, value=value)


def _vec(tag, name, v):
    return _el(tag, name=name, x=v[0], y=v[1], z=v[2])


def _bsdf(to_uv, maps=MAPS, filter="nearest", levels=0, film=None):
    """The eq. 5 BSDF with its nearest-neighbour raw maps (``maps``: the four of :data:`MAPS`,
    and ``terms`` where the texture has the light-transport terms); ``to_uv``: transform elements;
    ``filter``: the plugin's texel filter (``nearest``, ``bilinear``, ``trilinear`` or a ``$name``
    parameter); ``levels``: pyramid levels above 0 (maps ``pyramid/NAME_L.exr``) and ``film``: the
    orthographic film's width and height vectors (world), for ``trilinear``."""
    def tex(m, folder=""):
        return _el("texture", _value("string", "filename", f"{folder}{m}.exr"), _value("boolean", "raw", "true"),
                   _value("string", "filter_type", "nearest"), type_="bitmap", name=m)
    pyr = [tex(f"{m}_{lv}", f"{PYRAMID_DIR}/") for lv in range(1, levels + 1) for m in maps]
    if film is not None:
        pyr += [_value("integer", "levels", str(levels)), _vec("vector", "film_x", film[0]),
                _vec("vector", "film_y", film[1]), _value("integer", "resolution", "$resolution"),
                _value("integer", "spp", "$spp")]
    return _el("bsdf", *(tex(m) for m in maps), *pyr, _value("string", "filter", filter),
               _el("transform", *to_uv, name="to_uv"), type_=PLUGIN, id="fabric")


def _scene_xml(comment, sensor_matrix, far, width, height, light_dir, bsdf, shape, defaults=()):
    """A scene file: ``<default>`` parameters spp, ``defaults`` ((name, value) pairs) and max_depth,
    a path tracer, an orthographic camera, a directional light of unit irradiance, ``bsdf``, ``shape``."""
    params = [("spp", "64"), *defaults, ("max_depth", "2")]
    scene = _el(
        "scene",
        *(_value("default", k, v) for k, v in params),
        _el("integrator", _value("integer", "max_depth", "$max_depth"), type_="path"),
        _el("sensor",
            _value("float", "near_clip", "0.001"), _value("float", "far_clip", far),
            _el("transform", _el("matrix", value=_matrix(sensor_matrix)), name="to_world"),
            _el("sampler", _value("integer", "sample_count", "$spp"), type_="independent"),
            _el("film", _value("integer", "width", str(width)), _value("integer", "height", str(height)),
                _value("string", "pixel_format", "rgb"), _el("rfilter", type_="box"), type_="hdrfilm"),
            type_="orthographic"),
        _el("emitter", _vec("vector", "direction", -np.asarray(light_dir)), _value("rgb", "irradiance", "1.0"),
            type_="directional"),
        bsdf, shape, version="3.0.0")
    return ('<?xml version="1.0" encoding="utf-8"?>\n'
            f"<!-- {comment}\n"
            "     Needs the pilefit_sggx plugin: see README.md (python -m pilefit.mitsuba THIS.xml -o OUT.exr). -->\n"
            f"{_xml(scene)}\n")


def _write_rgb_exr(path, rgb):
    """Write an (H, W, 3) map as RGB OpenEXR; OSError naming ``path`` when the write fails."""
    rgb = np.asarray(rgb, dtype=np.float32)
    channels = {c: np.ascontiguousarray(rgb[..., i]) for i, c in enumerate("RGB")}
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File(header, channels) as f:
        try:
            f.write(str(path))
        except RuntimeError as exc:  # the OpenEXR bindings report I/O failures (a full disk) so
            raise OSError(f"{Path(path).name}: {exc}") from None


def write_scene(params, directory, plane_light=PLANE_LIGHT, plane_view=PLANE_VIEW,
                sphere_light=SPHERE_LIGHT, sphere_view=SPHERE_VIEW, pyramid="fit", source=None,
                sphere_resolution=SPHERE_SIZE):
    """Write the scene files and maps of a params dict into ``directory`` (created).

    Parameters
    ----------
    params : dict
        ``kd``, ``ks`` (H, W, 3), ``basis`` (H, W, 4), ``sigma`` (H, W, 2); optional
        ``masking``, ``multiscatter``, ``lobe2`` (H, W) (with any of them ``terms.exr`` is
        written too).
    directory : str or Path
        Target folder; files in it are overwritten (use :func:`export_scene` for the atomic,
        checked version).
    plane_light, plane_view : (theta, phi) degrees or 3-vectors in the texture frame.
    sphere_light, sphere_view : (theta, phi) degrees or 3-vectors in the world frame (z up).
    pyramid : {"fit", "sggx"}   the level-of-detail pyramid of sphere.xml's trilinear filter
        (:func:`pilefit.lod_fit.pyramid`'s ``method``).
    source : str, optional   recorded in ``pilefit-scene.json``.
    sphere_resolution : int   default image side of ``sphere.xml`` (its ``resolution`` parameter).

    Returns
    -------
    dict : the provenance record written to ``pilefit-scene.json``.
    """
    H, W = check_params(params)
    maps = encode_maps(params)
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    names = MAPS + ((TERMS_MAP,) if has_terms(params) else ())
    for name in names:
        _write_rgb_exr(d / f"{name}.exr", maps[name])
    # sphere.xml's trilinear filter: the fitted SGGX pyramid, each level encoded as level 0
    # deferred: the refit's imports (the fit's solver) only where a scene is written
    from ..lod_fit import pyramid as build_pyramid
    from ..render.lookup import PYRAMIDS

    if pyramid not in PYRAMIDS:
        raise ValueError(f"pyramid must be one of {PYRAMIDS}, got {pyramid!r}")
    levels = build_pyramid(params, pyramid)[1:]
    (d / PYRAMID_DIR).mkdir(exist_ok=True)
    for lv, level in enumerate(levels, start=1):
        level_maps = encode_maps({k: v for k, v in level.items() if k != "valid"})
        for name in names:
            _write_rgb_exr(d / PYRAMID_DIR / f"{name}_{lv}.exr", level_maps[name])
    pl, pv = _dir(plane_light), _dir(plane_view)
    sl, sv = _dir(sphere_light), _dir(sphere_view)
    fabric = _el("ref", id="fabric")
    flip = (_el("scale", x="1", y="-1"), _el("translate", x="0", y="1"))
    plane = _scene_xml(
        f"pilefit texture {W} x {H} texels: the flat patch, one texel per pixel (as pilefit render).",
        plane_camera(pv, W, H), 8.0 * max(W, H), W, H, pl, _bsdf(flip, names),
        _el("shape", _el("transform", _el("scale", x=W / 2, y=H / 2, z="1"), name="to_world"), fabric,
            type_="rectangle"))
    tiles = (_el("scale", x=str(SPHERE_TILES[0]), y=str(SPHERE_TILES[1])),)
    cam = sphere_camera(sv)
    film = (-2.0 * cam[:3, 0], 2.0 * cam[:3, 1])  # the film spans [-1, 1] of the camera's x and y
    sphere = _scene_xml(
        f"pilefit texture {W} x {H} texels on a unit sphere, repeated {SPHERE_TILES[0]} x {SPHERE_TILES[1]}.",
        cam, 10.0, "$resolution", "$resolution", sl, _bsdf(tiles, names, "$filter", len(levels), film),
        _el("shape", fabric, type_="sphere"),
        defaults=[("resolution", str(int(sphere_resolution))), ("filter", "trilinear")])
    (d / "plane.xml").write_text(plane)
    (d / "sphere.xml").write_text(sphere)
    record = {
        "format": "pilefit Mitsuba 3 scene", "plugin": PLUGIN, "source": None if source is None else str(source),
        "width": W, "height": H, "maps": [f"{m}.exr" for m in names],
        "pyramid": {"method": pyramid, "levels": len(levels), "folder": PYRAMID_DIR},
        "plane": {"light": pl.tolist(), "view": pv.tolist()},
        "sphere": {"light": sl.tolist(), "view": sv.tolist(), "tiles": list(SPHERE_TILES)},
    }
    (d / MARKER).write_text(json.dumps(record, indent=2) + "\n")
    (d / "README.md").write_text(_readme(record))
    return record


def _readme(rec):
    def ang(v):
        v = np.asarray(v)
        return f"theta {math.degrees(math.acos(np.clip(v[2], -1, 1))):.1f}, phi {math.degrees(math.atan2(v[1], v[0])):.1f} deg"

    return f"""# Mitsuba 3 scene of a pilefit texture

Source: `{rec['source']}` ({rec['width']} x {rec['height']} texels). The material is the exact
eq. 5 SVBRDF (SGGX microflakes + Lambert) as the Python BSDF plugin `{PLUGIN}` of pilefit.

## Render

```
pip install ".[mitsuba]"                # in a pilefit checkout: pilefit with Mitsuba 3
python -m pilefit.mitsuba plane.xml -o plane.exr              # llvm_ad_rgb, 64 spp
python -m pilefit.mitsuba sphere.xml -o sphere.png --spp 256 -D resolution=768
```

In Python (the plugin must be registered in the same process; Mitsuba's own `mitsuba`
command cannot load Python plugins):

```python
import mitsuba as mi
mi.set_variant("llvm_ad_rgb")           # or scalar_rgb (slow: Python runs per sample)
import pilefit.mitsuba
pilefit.mitsuba.register()
image = mi.render(mi.load_file("sphere.xml", spp=128))
```

## Scenes

- `plane.xml`: the flat patch, orthographic, one texel per pixel, row 0 at the top of the
  image; light {ang(rec['plane']['light'])}, view {ang(rec['plane']['view'])} (texture frame:
  x along the columns, y toward row 0, z out). Equals `pilefit render` of the same texture,
  light and view.
- `sphere.xml`: unit sphere, texture repeated {rec['sphere']['tiles'][0]} x {rec['sphere']['tiles'][1]}, orthographic camera;
  light {ang(rec['sphere']['light'])}, view {ang(rec['sphere']['view'])} (world, z up). Its texels are filtered trilinearly
  (the plugin's `filter` parameter: one of the two levels of the fitted SGGX pyramid around the
  pixel's footprint and one of the four nearest texels of it, each drawn with its linear weight,
  averaged by the samples per pixel); `-D filter=bilinear` uses level 0 alone (then texels
  smaller than a pixel need the samples to average them), `-D filter=nearest` shades the
  nearest texel.

Both use a directional light of unit irradiance and the `path` integrator with `max_depth` 2
(direct light only); pass `-D max_depth=8` for interreflections.

## Maps (linear float32 RGB OpenEXR, looked up with `nearest`)

`pyramid/NAME_L.exr` ({rec['pyramid']['levels']} levels, L = 1, 2, ...) are level L of the SGGX
pyramid (each side halved, rounding up; `{rec['pyramid']['method']}`: {"each level's lobe refitted to its footprint" if rec['pyramid']['method'] == "fit" else "the averaged SGGX matrices"}),
encoded as level 0; `sphere.xml`'s trilinear filter reads them.

- `kd.exr`, `ks.exr`: diffuse and specular albedo.
- `sigma.exr`: R, G = SGGX standard deviations along the tangent and bitangent (B = 1, unused).
- `basis.exr`: R, G, B = x, y, z of the unit quaternion of the basis [t b n]; w =
  sqrt(1 - x^2 - y^2 - z^2) >= 0.5 (of the equivalent quaternions the one with the largest w
  is stored). Keep this map at `nearest`: neighbouring texels may store different equivalent
  quaternions.
""" + ("" if "terms.exr" not in rec["maps"] else f"""- `terms.exr`: the light-transport terms of the fit, R = masking s (grazing shadowing and
  masking, in [0, 1]), G = multiscatter m (multiple-scattering fill, in [0, {MULTISCATTER_MAX:g}]), B =
  lobe2 w (weight of a second, broader specular lobe, in [0, 1]). The material is then
  f = g(cos_i) g(cos_o) ((1 - w) f_eq5(sigma) + w f_eq5(sigma2)) + m ks (1 + wi.wo) / (2 pi)
  with g(mu) = 1 - s exp(-mu / {MASKING_MU0:g}) and sigma2 = sigma ^ {LOBE2_EXPONENT:g} per axis
  (same basis).
""")


def _check_output(out):
    if out.exists() and not out.is_dir():
        raise ValueError(f"{out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not (out / MARKER).is_file():
        raise ValueError(f"{out}: folder exists, is not empty and was not written by pilefit export "
                         f"(no {MARKER}); choose another -o")


def _load(path):
    params = read_texture(path, require=("kd", "ks", "basis", "sigma"))
    check_params(params, name=str(path))
    return params


#: Infix of the folders an export assembles its scene in (and moves a replaced scene to):
#: ``.<output>.pilefit-tmp-<pid>`` and ``.<output>.pilefit-old-<pid>`` beside the output.
TMP_INFIX, OLD_INFIX = ".pilefit-tmp-", ".pilefit-old-"


def _pid_alive(pid):
    """True if a process ``pid`` runs (on this machine)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):  # someone else's process (or no such number): keep
        return True
    return True


def clean_stale(output):
    """Remove the temporary folders a killed export of ``output`` left beside it.

    They are ``.<name>.pilefit-tmp-<pid>`` / ``.<name>.pilefit-old-<pid>`` (:data:`TMP_INFIX`)
    whose process ``pid`` no longer runs (SIGKILL, a power cut); those of a running export are
    kept. Returns the folders removed.
    """
    out = Path(output)
    removed = []
    if not out.parent.is_dir():
        return removed
    for infix in (TMP_INFIX, OLD_INFIX):
        for p in out.parent.glob(f".{glob.escape(out.name)}{infix}*"):
            pid = p.name[len(f".{out.name}{infix}"):]
            if pid.isdigit() and p.is_dir() and not p.is_symlink() and not _pid_alive(int(pid)):
                shutil.rmtree(p, ignore_errors=True)
                removed.append(p)
    return removed


def export_scene(texture, output, **kw):
    """Read, check and export a texture (or every ``*.exr`` of a folder) to a scene folder.

    Everything is read and checked first, written into ``.<output>.pilefit-tmp-<pid>`` beside
    ``output`` and renamed into place (a previous export at ``output`` is replaced; any
    other existing non-empty folder is an error). Such folders left by a killed export are
    removed first (:func:`clean_stale`). A failed write (a full disk) raises :class:`OSError`
    naming ``output`` and leaves nothing. ``kw`` go to :func:`write_scene`.

    Returns
    -------
    list of (Path texture, Path folder) : what was written.
    """
    texture, out = Path(texture), Path(output)
    if texture.is_dir():
        sources = sorted(texture.glob("*.exr"))
        if not sources:
            raise ValueError(f"{texture}: folder holds no textures (*.exr)")
        targets = [s.stem for s in sources]
    elif texture.exists():
        sources, targets = [texture], [""]
    else:
        raise ValueError(f"{texture}: no such texture file")
    _check_output(out)
    loaded = [_load(s) for s in sources]  # every check before any write
    clean_stale(out)
    created = make_parents(out.parent)  # removed again if the export fails
    tmp = out.with_name(f".{out.name}{TMP_INFIX}{os.getpid()}")
    old = out.with_name(f".{out.name}{OLD_INFIX}{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        for src, sub, params in zip(sources, targets, loaded):
            write_scene(params, tmp / sub if sub else tmp, source=src.resolve(), **kw)
        if sources and targets[0]:  # folder export: mark the parent too
            (tmp / MARKER).write_text(json.dumps({"format": "pilefit Mitsuba 3 scenes",
                                                  "scenes": targets}, indent=2) + "\n")
        if out.exists():
            os.replace(out, old)
        os.replace(tmp, out)
    except BaseException as exc:  # a full disk, Ctrl-C: nothing of this export stays
        shutil.rmtree(tmp, ignore_errors=True)
        if old.exists() and not out.exists():  # the last rename failed: put the previous scene back
            os.replace(old, out)
        remove_folders(created)
        if isinstance(exc, OSError):
            reason = exc.strerror or str(exc)
            raise OSError(f"{out}: cannot write the scene ({reason}); nothing was written") from None
        raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.rmtree(old, ignore_errors=True)
    return [(s, out / t if t else out) for s, t in zip(sources, targets)]


def scene_options(args):
    """:func:`write_scene` keywords from ``pilefit export``'s ``--light``, ``--view``, ``--size`` and ``--pyramid``.

    A given ``--light`` / ``--view`` (``THETA,PHI`` degrees, parsed as ``pilefit render`` does)
    sets both scenes (texture frame for the plane, world frame for the sphere, as ``pilefit
    render --geometry plane|sphere``); an absent one leaves each scene its default, the same as
    ``pilefit render``'s (:mod:`pilefit.scene_defaults`). ``ValueError`` naming the option for a
    bad value, a plane view at or below the horizon, or ``--size`` < 1.
    """
    kw = {}
    light, view, size = (getattr(args, k, None) for k in ("light", "view", "size"))
    if light is not None:
        kw["plane_light"] = kw["sphere_light"] = parse_angles(light, "--light")
    if view is not None:
        kw["plane_view"] = kw["sphere_view"] = v = parse_angles(view, "--view")
        if not _dir(v)[2] > 1e-6:
            raise ValueError(f"--view {view}: the plane.xml camera must be above the surface (theta < 90)")
    if size is not None:
        if size < 1:
            raise ValueError(f"--size must be >= 1, got {size}")
        kw["sphere_resolution"] = int(size)
    if getattr(args, "pyramid", None) is not None:
        kw["pyramid"] = args.pyramid
    return kw


def export_command(texture_path, output, args):
    """Entry point of ``pilefit export --to mitsuba`` (see :mod:`pilefit.commands.export`)."""
    done = export_scene(texture_path, output, **scene_options(args))
    if not getattr(args, "quiet", False):
        for src, folder in done:
            rec = json.loads((folder / MARKER).read_text())
            print(f"{src} -> {folder}/ (plane.xml, sphere.xml, {', '.join(rec['maps'])}, "
                  f"{PYRAMID_DIR}/ with {rec['pyramid']['levels']} levels)")
        print(f"render: python -m pilefit.mitsuba {done[0][1]}/sphere.xml -o sphere.png")
    return 0
