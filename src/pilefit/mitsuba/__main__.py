"""``python -m pilefit.mitsuba SCENE.xml -o OUT.exr|OUT.png``: render a scene that uses ``pilefit_sggx``.

Sets the Mitsuba variant, registers the plugin, loads the scene (``-D name=value`` overrides its
``<default>`` parameters), renders and writes linear float32 OpenEXR (``.exr``) or tone-mapped
8-bit sRGB (``.png``, :func:`pilefit.render.tonemap`), atomically. Prints the render time.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
import numpy as np

from ..atomic import atomic_path
from . import register


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m pilefit.mitsuba", description=__doc__.split("\n\n")[0])
    p.add_argument("scene", help="Mitsuba 3 scene XML (e.g. from pilefit export --to mitsuba)")
    p.add_argument("-o", "--output", required=True, help="output image, .exr (linear) or .png (sRGB)")
    p.add_argument("--variant", default="llvm_ad_rgb", help="Mitsuba variant (default llvm_ad_rgb)")
    p.add_argument("--spp", type=int, help="samples per pixel (the scene's 'spp' parameter)")
    p.add_argument("-D", dest="defines", action="append", default=[], metavar="NAME=VALUE",
                   help="set a scene parameter (<default name=...>), repeatable")
    p.add_argument("--exposure", type=float, default=0.0, help="PNG exposure in stops (default 0)")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    try:
        return _run(args)
    except (ValueError, OSError, RuntimeError) as exc:  # Mitsuba reports scene errors as RuntimeError
        msg = str(exc).strip().splitlines()
        print(f"python -m pilefit.mitsuba: error: {msg[-1] if msg else exc}", file=sys.stderr)
        return 2


def _run(args):
    # deferred: pilefit.render loads numba; --help and argument errors answer without it
    from ..render import tonemap, write_png

    scene_path, out = Path(args.scene), Path(args.output)
    if not scene_path.is_file():
        raise ValueError(f"{scene_path}: no such scene file")
    if out.suffix.lower() not in (".exr", ".png"):
        raise ValueError(f"{out}: output must end in .exr or .png")
    params = {}
    for d in args.defines:
        name, sep, value = d.partition("=")
        if not sep or not name:
            raise ValueError(f"-D expects NAME=VALUE, got {d!r}")
        params[name] = value
    if args.spp is not None:
        params["spp"] = str(int(args.spp))
    # optional dependency: Mitsuba 3 / Dr.Jit (pip install pilefit[mitsuba])
    import mitsuba as mi

    if args.variant not in mi.variants():
        raise ValueError(f"unknown Mitsuba variant {args.variant!r}; available: {', '.join(mi.variants())}")
    mi.set_variant(args.variant)

    register()
    scene = mi.load_file(str(scene_path), **params)
    t0 = time.perf_counter()
    img = mi.render(scene, seed=args.seed)
    arr = np.array(img, dtype=np.float32)  # forces evaluation in the JIT variants
    dt = time.perf_counter() - t0
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{scene_path}: render produced NaN or Inf")
    if out.suffix.lower() == ".exr":
        with atomic_path(out) as tmp:
            mi.Bitmap(arr[..., :3]).write(str(tmp))
    else:
        write_png(out, tonemap(arr[..., :3], args.exposure))
    h, w = arr.shape[:2]
    print(f"{scene_path} -> {out}: {w} x {h} pixels, {args.variant}, {dt:.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
