"""``pilefit fit IN.btf -o OUT.exr [--preset NAME] [--set key=value ...] [--height H.exr | --no-register]``: fit a BTF to a texture.

NDF (eq. 7-8), initial guess (eq. 9-12) and least squares (eq. 13-15) tile by tile, with
the library code the pipeline's rules use (:func:`pilefit.fit.fit_btf`), then the
post-processing of the pipeline unless ``--raw``. Like the pipeline, it detects what the data
need: without ``--height`` the parallax is estimated in memory
(:func:`pilefit.parallax.detect_parallax`, which declines on data without parallax), and
``terms`` and ``pair_weights`` are ``auto`` unless set (:data:`pilefit.fit.options.DETECT_DEFAULTS`:
the state's pooled subsample decides); the closing line says what was switched on and why. Then the
post-processing of the pipeline (:func:`pilefit.post.postprocess_states`, paper section 4.3)
unless ``--raw``; the texture is written atomically in the layout of ``docs/textures.md``
plus the extra channels (rmse, iterations, converged, valid, model, stderr_*).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from ..states import STATES, brushing_direction


def _state_of(path, state):
    """The state named on the command line, else by the file's stem, else None."""
    if state is not None:
        return state
    stem = Path(path).stem
    return stem if stem in STATES else None


def register(sub):
    p = sub.add_parser("fit", help="fit the eq. 5 SVBRDF to a BTF file and write an EXR texture",
                       description="Fit the eq. 5 SVBRDF (SGGX microflakes + Lambert) to a BTF, tile by tile, "
                                   "as the pipeline does: NDF, initial guess, least squares, then the "
                                   "post-processing of the pipeline unless --raw. Writes one OpenEXR texture "
                                   "(.exr) with the parameters and the fit's diagnostic channels.")
    p.add_argument("btf", help="input .btf (DFMF)")
    p.add_argument("-o", "--output", required=True, help="output .exr")
    p.add_argument("--preset", default=None, help="fast | balanced (default) | accurate")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override one option (repeatable), e.g. --set n_pairs=1024")
    p.add_argument("--tile", type=int, default=32, help="tile size in texels (default 32)")
    p.add_argument("--region", type=int, nargs=4, default=None, metavar=("X0", "Y0", "W", "H"),
                   help="fit only this block")
    p.add_argument("--state", choices=STATES, default=None,
                   help="brushing state of the sample: orient the tangents along its brushing direction "
                        "(default: the state named by the file name, if any)")
    p.add_argument("--height", default=None, metavar="HEIGHT.exr",
                   help="read the BTF through this parallax height map (from pilefit register or the pipeline's "
                        "register stage; recorded in the EXR header)")
    p.add_argument("--no-register", action="store_true",
                   help="do not estimate the parallax (by default, without --height, it is estimated in memory and "
                        "the BTF read through it where the estimate finds parallax)")
    p.add_argument("--raw", action="store_true",
                   help="keep the solver's bases (no post-processing; recorded in the EXR header)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=run)


def run(args):
    # deferred: the library loads when the command runs (pilefit --help and the parser stay fast)
    import numpy as np

    from ..fit import fit_btf, resolve_options
    from ..fit.options import DETECT_DEFAULTS, parse_override
    from ..fit.pairs import holdout_size
    from ..fit.pool import describe_auto, describe_pool, needs_pool, resolve_auto
    from ..fit.state import pool_state
    from ..fit.validity import validity_warning
    from ..fit.register_check import registration_steps
    from ..parallax import describe_registration, detect_parallax, open_fitted
    from .registration import KNOBS as REGISTER_KNOBS
    from ..terms import describe_terms
    from ..textures import write_texture

    from ._guards import check_fit_memory, check_register_memory, check_suffix, check_writable, refuse_overwrite

    if args.height and args.no_register:
        raise ValueError("--height and --no-register exclude each other")
    # the detection defaults under the user's --set (DETECT_DEFAULTS: terms, pair_weights auto)
    opts = resolve_options(args.preset, {**DETECT_DEFAULTS, **dict(parse_override(o) for o in args.overrides)})
    refuse_overwrite(args.output, [args.btf] + ([args.height] if args.height else []))
    check_writable(args.output)
    check_suffix(args.output, (".exr",), "an OpenEXR texture")
    if args.tile < 1:
        raise ValueError(f"--tile must be >= 1, got {args.tile}")
    btf = open_fitted(args.btf, args.height)  # through the height map, if one is given
    region = tuple(args.region) if args.region else None
    if region is not None:
        x0, y0, w, h = region
        if w < 1 or h < 1 or x0 < 0 or y0 < 0 or x0 + w > btf.width or y0 + h > btf.height:
            raise ValueError(f"{args.btf}: region {region} outside the {btf.width} x {btf.height} image")
    check_fit_memory(opts, btf, region, args.tile)
    if not (args.height or args.no_register):  # the in-memory parallax estimate, of the whole BTF
        check_register_memory(btf, REGISTER_KNOBS)
    t0 = time.perf_counter()
    switched = []  # one line per detection: what was switched on and why
    on = []  # what was switched on, short
    if args.height:
        switched.append(f"registration: read through {args.height}")
        on.append("registration")
    elif not args.no_register:  # the parallax estimate, in memory; the source itself where it declines
        if not args.quiet:
            print(f"parallax estimate {args.btf} ...", file=sys.stderr, flush=True)
        btf_read = btf
        kw, select = registration_steps(REGISTER_KNOBS)
        btf, est = detect_parallax(btf, select=select, **kw)
        switched.append(describe_registration(est["model"], est["note"], float(np.median(est["height"]))))
        on += ["registration"] if btf is not btf_read else []
        if not args.quiet:
            print(switched[-1], file=sys.stderr)

    def progress(done, total):
        if not args.quiet:
            el = time.perf_counter() - t0
            print(f"\rfit {args.btf}: {done}/{total} texels, {el:.1f} s, "
                  f"{done / max(el, 1e-9):.0f} texels/s", end="", file=sys.stderr, flush=True)

    pooled, pool_s = None, None
    if needs_pool(opts):  # the state's pooled estimates first (term weights, view noise), from a subsample
        def pool_progress(done, total):
            if not args.quiet:
                print(f"\rpooled estimates {args.btf}: {done}/{total} texels of the subsample, "
                      f"{time.perf_counter() - t0:.1f} s", end="", file=sys.stderr, flush=True)

        pooled = pool_state(btf, opts, progress=pool_progress)
        pool_s = time.perf_counter() - t0
        if not args.quiet:
            print(file=sys.stderr)
            print(describe_pool(pooled), file=sys.stderr)
        switched += describe_auto(pooled)
        fitted = resolve_auto(opts, pooled)
        on += [f"terms {fitted['terms']}"] if opts["terms"] == "auto" and fitted["terms"] != "none" else []
        on += ["view-noise pairs"] if opts["pair_weights"] == "auto" and fitted["pair_weights"] == "view_noise" else []
    params, timings = fit_btf(btf, opts, tile=args.tile, progress=progress, region=region, pooled=pooled)
    if not args.quiet:
        print(file=sys.stderr)
    # the options the tiles fitted (auto settings decided), the requested ones beside them
    attrs = {"pilefit.options": json.dumps(resolve_auto(opts, pooled), sort_keys=True, default=str),
             "pilefit.source": str(args.btf)}
    if resolve_auto(opts, pooled) is not opts:
        attrs["pilefit.options_requested"] = json.dumps(opts, sort_keys=True, default=str)
    if args.height:
        attrs["pilefit.height"] = str(args.height)
    if switched:
        attrs["pilefit.detected"] = " | ".join(switched)
    if pooled is not None:
        attrs["pilefit.pool"] = json.dumps(pooled, sort_keys=True)
    if not args.raw:  # the post-processing of the pipeline (section 4.3), for one state
        from ..post import POST_DEFAULTS, postprocess_states  # deferred: --raw fits skip SciPy's ndimage

        state = _state_of(args.btf, args.state)
        name = state or "state"
        done, reports = postprocess_states({name: params},
                                           {state: brushing_direction(state)} if state else None)
        params = done[name]
        attrs["pilefit.post"] = json.dumps(dict(POST_DEFAULTS, state=state), sort_keys=True)
        if not args.quiet:
            after = reports[name]["after"]["disagree_share"]
            print(f"post-processed ({'state ' + state if state else 'no brushing direction'}): "
                  f"{100 * after:.2f}% of neighbour tangent pairs disagree", file=sys.stderr)
    write_texture(args.output, params, attributes=attrs, bases="raw" if args.raw else "canonical")
    v = params["valid"] > 0
    med = float(np.median(params["psnr"][v])) if v.any() else float("nan")
    n_held, why = holdout_size(opts, len(btf.lights) * len(btf.views))
    held = params["psnr_holdout"][v & np.isfinite(params["psnr_holdout"])]
    if held.size:
        held_text = f"median held-out PSNR {float(np.median(held)):.2f} dB ({n_held} pairs per texel)"
    else:
        held_text = f"held-out PSNR not measured ({why or 'no valid texel'})"
    if "terms" in params:
        held_text += "; " + describe_terms(params["terms"], params["valid"])
    print(f"wrote {args.output}: {v.sum()}/{v.size} valid texels, median PSNR {med:.2f} dB, {held_text}, "
          + (f"pooled estimates {pool_s:.1f} s, " if pool_s is not None else "")
          + f"ndf {timings['ndf']:.1f} s, pairs {timings['pairs']:.1f} s, init {timings['init']:.1f} s, "
          f"fit {timings['fit']:.1f} s; switched on: {', '.join(on) or 'nothing'}")
    for line in switched:  # what the detection switched on and why, one line each
        print(f"  {line}")
    warning = validity_warning(params, str(args.btf))
    if warning:  # printed even with --quiet: the fit is not usable as it is
        print(warning, file=sys.stderr)
    return 0
