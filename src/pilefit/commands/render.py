"""Render an SVBRDF texture to a PNG: the flat patch as the BTF saw it (one texel per pixel), a
sphere or a UV-mapped mesh, under a directional or point light and an optional environment map.
With --btf the PNG shows the render, the measured BTF image and their difference side by side.

``pilefit render``; the first paragraph above is its ``--help`` description. By default the
flat patch as the BTF saw it (orthographic, one texel per pixel), radiance ``f cos_i`` for a
unit-irradiance directional light. With ``--btf``: the fitted render, the measured BTF image and
an error image side by side (figures 8, 9).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..scene_defaults import (DIRECTIONS, SPHERE_SIZE, SPHERE_TILES, default_directions, format_angles,
                              parse_angles)


def _defaults_text(which):
    """``--help`` text of the per-geometry defaults of ``--light`` (which=0) / ``--view`` (1)."""
    return "; ".join(f"{g} {format_angles(d[which])}" for g, d in DIRECTIONS.items())


def directions(args):
    """``(light, view)`` as ``(theta, phi)`` degrees: the options, else the geometry's defaults
    (:mod:`pilefit.scene_defaults`; ``--btf`` compares the flat patch: the plane's)."""
    light, view = default_directions("plane" if args.btf else args.geometry)
    if args.light is not None:
        light = parse_angles(args.light, "--light")
    if args.view is not None:
        view = parse_angles(args.view, "--view")
    return light, view


def _check_args(args):
    """Everything that can be refused before reading a texture (see :mod:`._guards`)."""
    # deferred: the library loads when the command runs (pilefit --help and the parser stay fast)
    from ..render import MAX_EXPOSURE, render_memory
    from ._guards import check_finite_range, check_memory, check_suffix, check_writable, refuse_overwrite

    check_finite_range(args.exposure, "--exposure", -MAX_EXPOSURE, MAX_EXPOSURE)
    check_finite_range(args.intensity, "--intensity", 0.0, 1e30)
    if args.size is not None and args.size < 1:
        raise ValueError(f"--size must be >= 1, got {args.size}")
    directions(args)  # a bad --light / --view before reading anything
    if args.geometry != "plane" and not args.btf:
        size = SPHERE_SIZE if args.size is None else args.size
        check_memory(render_memory(size, args.filter), f"--size {size}")
    refuse_overwrite(args.output, [args.texture, args.btf, args.environment, args.mesh])
    check_writable(args.output)
    check_suffix(args.output, (".png",), "a PNG image")


def register(sub):
    p = sub.add_parser("render", help="render an SVBRDF texture (and compare it with a measured BTF)",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("texture", help="SVBRDF texture (.exr written by pilefit)")
    p.add_argument("-o", "--output", required=True, help="output PNG")
    p.add_argument("--light", default=None, metavar="THETA,PHI",
                   help=f"direction to the light, degrees (default {_defaults_text(0)}; the same as "
                        f"pilefit export --to mitsuba)")
    p.add_argument("--view", default=None, metavar="THETA,PHI",
                   help=f"direction to the camera, degrees (default {_defaults_text(1)})")
    p.add_argument("--btf", help="measured BTF: write rendered | measured | error; directions are "
                                 "snapped to the nearest measured ones")
    p.add_argument("--interpolate", action="store_true",
                   help="with --btf: interpolate the measurement at the exact directions (BTFInterpolator) "
                        "instead of snapping both to the nearest measured ones")
    p.add_argument("--geometry", choices=("plane", "sphere", "mesh"), default="plane",
                   help="plane: the flat patch, one texel per pixel (default); sphere; mesh: --mesh FILE")
    p.add_argument("--mesh", help="UV-mapped mesh file readable by PyVista (with --geometry mesh)")
    p.add_argument("--point-light", metavar="X,Y,Z", help="point light position instead of --light "
                                                          "(sphere / mesh; intensity --intensity)")
    p.add_argument("--intensity", type=float, default=1.0,
                   help="intensity of the --point-light (default 1)")
    p.add_argument("--environment", help="lat-long environment map (.exr with R, G, B or .npy (H, W, 3))")
    p.add_argument("--size", type=int, default=None,
                   help=f"image side for sphere / mesh (default {SPHERE_SIZE}); plane: image width (default: the texture's, "
                        "one texel per pixel)")
    p.add_argument("--filter", choices=("nearest", "trilinear"), default="trilinear",
                   help="texture lookup: trilinear in the SGGX level-of-detail pyramid (default: no aliasing where "
                        "a pixel covers many texels; the same image as nearest at one texel per pixel) or nearest "
                        "(the texel under the pixel's centre)")
    p.add_argument("--pyramid", choices=("fit", "sggx"), default="fit",
                   help="with --filter trilinear: fit (default: each level's lobe refitted to the footprint it "
                        "covers, the closest one lobe) or sggx (the averaged SGGX matrices, faster to build)")
    p.add_argument("--exposure", type=float, default=0.0, help="exposure in stops, -64 to 64 (default 0)")
    p.add_argument("--tonemap", choices=("clamp", "reinhard"), default="clamp",
                   help="radiance to 8 bits: clamp at 1 (default) or reinhard x / (1 + x), then sRGB")
    p.set_defaults(func=run)


def _environment(path):
    path = Path(path)
    if path.suffix == ".npy":
        try:
            return np.load(path)
        except (OSError, ValueError) as exc:
            raise ValueError(f"{path}: not a readable .npy environment map ({exc})") from None
    # deferred: the library loads when the command runs (pilefit --help and the parser stay fast)
    from ..textures import read_texture

    ch = read_texture(path, require=())
    ch.pop("_attributes", None)
    if all(k in ch for k in "RGB"):
        return np.stack([ch["R"], ch["G"], ch["B"]], -1)
    for v in ch.values():
        if v.ndim == 3 and v.shape[-1] >= 3:
            return v[..., :3]
    raise ValueError(f"{path}: environment map needs R, G, B channels")


def run(args):
    # deferred: the library loads when the command runs (pilefit --help and the parser stay fast)
    from .. import render
    from ..textures import read_texture

    _check_args(args)
    params = read_texture(args.texture, require=("kd", "ks", "basis", "sigma"))
    light_angles, view_angles = directions(args)
    wi = render.direction(*light_angles)
    wo = render.direction(*view_angles)
    if args.btf:
        # deferred: the library loads when the command runs (pilefit --help and the parser stay fast)
        from ..btf import read_btf

        with read_btf(args.btf) as btf:
            res = render.render_comparison(params, btf, wi, wo, interpolate=args.interpolate)
        render.write_png(args.output, render.comparison_image(res, args.exposure))
        print(f"light #{res['light_index']} view #{res['view_index']}: rmse {res['rmse']:.5g} "
              f"-> {args.output}")
        return 0
    if args.geometry == "plane":
        img = render.render_flat(params, wi, wo, size=args.size, filter=args.filter, pyramid=args.pyramid)
    else:
        light = wi
        if args.point_light:
            try:
                pos = [float(v) for v in args.point_light.split(",")]
            except ValueError:
                raise ValueError(f"--point-light expects X,Y,Z, got {args.point_light!r}") from None
            light = {"position": pos, "intensity": args.intensity}
        env = _environment(args.environment) if args.environment else None
        size = SPHERE_SIZE if args.size is None else args.size
        if args.geometry == "sphere":  # texture repeats as the exported sphere.xml
            img, _ = render.render_sphere(params, light, wo, size, env, tiles=SPHERE_TILES, filter=args.filter,
                                          pyramid=args.pyramid)
        else:
            if not args.mesh:
                raise ValueError("--geometry mesh needs --mesh FILE")
            # deferred: PyVista (VTK, ~1 s to import) only for --geometry mesh
            import pyvista as pv

            try:
                mesh = pv.read(args.mesh)
            except Exception as exc:  # PyVista raises many types for unreadable files
                raise ValueError(f"{args.mesh}: not a readable mesh ({exc})") from None
            img, _ = render.render_mesh(params, mesh, light, wo, size, env, filter=args.filter, pyramid=args.pyramid)
    render.write_png(args.output, render.tonemap(img, args.exposure, args.tonemap))
    print(f"{args.output}: {img.shape[1]}x{img.shape[0]}, max radiance {float(img.max()):.4g}")
    return 0
