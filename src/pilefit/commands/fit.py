"""``pilefit fit IN.btf -o OUT.exr [--preset NAME] [--set key=value ...]``: fit a BTF to a texture.

NDF (eq. 7-8), initial guess (eq. 9-12) and least squares (eq. 13-15) tile by tile, with
the library code the pipeline's rules use (:func:`pilefit.fit.fit_btf`); the texture is
written atomically in the layout of SPEC section 2 plus the extra channels (rmse,
iterations, converged, valid, model, stderr_*).
"""

from __future__ import annotations

import sys
import time


def register(sub):
    p = sub.add_parser("fit", help="fit the eq. 5 SVBRDF to a BTF file and write an EXR texture")
    p.add_argument("btf", help="input .btf (DFMF)")
    p.add_argument("-o", "--output", required=True, help="output .exr")
    p.add_argument("--preset", default=None, help="fast | balanced (default) | accurate")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override one option (repeatable), e.g. --set n_pairs=1024")
    p.add_argument("--tile", type=int, default=32, help="tile size in texels (default 32)")
    p.add_argument("--region", type=int, nargs=4, default=None, metavar=("X0", "Y0", "W", "H"),
                   help="fit only this block")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=run)


def run(args):
    import numpy as np

    from ..btf import read_btf
    from ..fit import fit_btf, resolve_options
    from ..textures import write_texture

    opts = resolve_options(args.preset, args.overrides)
    if args.tile < 1:
        raise ValueError(f"--tile must be >= 1, got {args.tile}")
    btf = read_btf(args.btf)
    region = tuple(args.region) if args.region else None
    if region is not None:
        x0, y0, w, h = region
        if w < 1 or h < 1 or x0 < 0 or y0 < 0 or x0 + w > btf.width or y0 + h > btf.height:
            raise ValueError(f"{args.btf}: region {region} outside the {btf.width} x {btf.height} image")
    t0 = time.perf_counter()

    def progress(done, total):
        if not args.quiet:
            el = time.perf_counter() - t0
            print(f"\rfit {args.btf}: {done}/{total} texels, {el:.1f} s, "
                  f"{done / max(el, 1e-9):.0f} texels/s", end="", file=sys.stderr, flush=True)

    params, timings = fit_btf(btf, opts, tile=args.tile, progress=progress, region=region)
    if not args.quiet:
        print(file=sys.stderr)
    attrs = {"pilefit.options": repr(sorted(opts.items())), "pilefit.source": str(args.btf)}
    write_texture(args.output, params, attributes=attrs)
    v = params["valid"] > 0
    med = float(np.median(params["psnr"][v])) if v.any() else float("nan")
    print(f"wrote {args.output}: {v.sum()}/{v.size} valid texels, median PSNR {med:.2f} dB, "
          f"ndf {timings['ndf']:.1f} s, pairs {timings['pairs']:.1f} s, init {timings['init']:.1f} s, "
          f"fit {timings['fit']:.1f} s")
    return 0
