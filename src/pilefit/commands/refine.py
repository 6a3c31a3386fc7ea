"""``pilefit refine IN.btf --fit FIT.exr --height HEIGHT.exr -o OUT.exr [--steps 6]``: the joint refinement.

With ``--height-out H.exr`` the height map is refined too: ``--height-steps`` steps of the
height alone (the fit held), then the ``--steps`` refine the height and the parameters together;
the refined map is written in the ``register`` stage's layout (``pilefit fit --height`` reads it),
and with ``-o`` the parameters of those joint steps.

Refines a fit of a compressed BTF with a pile height field jointly, every texel against the
file's coefficients of every rectified texel its views show it in (:func:`pilefit.fit.joint.refine_jointly`):
the fit texel by texel through the height map cannot undo the compression of the unregistered
views, this can. An experimental step after ``pilefit fit --height``: slow (about a minute per
step on 32 x 32 texels on 2 cores) and memory-hungry (the Jacobian, ``W H V K C 11`` float32
numbers), for crops and small states. It needs an accurate height map (better than 0.1 texel):
a result the joint model does not explain (coefficient residual above 3 %) is not written.
"""

from __future__ import annotations

import json
import sys


def register(sub):
    p = sub.add_parser("refine", help="refine a fit jointly against the file's coefficients (pile height field)",
                       description="Refine a fit of a compressed BTF whose pile stands above the plane: every "
                                   "texel's parameters at once against the file's coefficients of every rectified "
                                   "texel that shows it, through the height map. Writes an EXR texture in the "
                                   "fit's layout and, with --height-out, the height map refined with it.")
    p.add_argument("btf", help="input .btf (DFMF, linear colour model)")
    p.add_argument("--fit", required=True, metavar="FIT.exr", help="the fit to start from (pilefit fit --height)")
    p.add_argument("--height", required=True, metavar="HEIGHT.exr", help="the height map (pilefit register)")
    p.add_argument("-o", "--output", help="output .exr: the refined fit (this, --height-out or both)")
    p.add_argument("--height-out", metavar="H.exr",
                   help="refine the height map too and write it here (the register stage's layout)")
    p.add_argument("--height-steps", type=int, default=None,
                   help="with --height-out: steps of the height alone first, the fit held (default 20)")
    p.add_argument("--smoothness", type=float, default=None,
                   help="with --height-out: weight of the heights' smoothness (default 0: off; it pulls the "
                        "heights the data barely see toward their neighbours, and flattens fine pile too)")
    p.add_argument("--steps", type=int, default=6, help="Levenberg-Marquardt steps (default 6)")
    p.add_argument("--lsmr", type=int, default=40, help="LSMR iterations per step (default 40)")
    p.add_argument("--max-gib", type=float, default=8.0, help="largest Jacobian allowed, GiB (default 8)")
    p.add_argument("--force", action="store_true",
                   help="write the refined fit even where the joint model does not explain the file (a residual "
                        "above 3 %%: by default it is then not written)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=run)


def run(args):
    # deferred: the library loads when the command runs (pilefit --help and the parser stay fast)
    import numpy as np

    from ..btf import read_btf
    from ..fit.joint import MAX_RELATIVE_RESIDUAL, PEAK_PER_JACOBIAN, jacobian_bytes, refine_jointly
    from ..parallax import read_height_map, save_height_map
    from ..parallax.estimate import fit_plane
    from ..textures import read_texture, write_texture

    from ._guards import check_memory, check_suffix, check_writable, refuse_overwrite

    if not args.height_out and (args.height_steps is not None or args.smoothness is not None):
        raise ValueError("--height-steps and --smoothness refine the height map: they need --height-out")
    args.height_steps = 20 if args.height_steps is None else args.height_steps
    args.smoothness = 0.0 if args.smoothness is None else args.smoothness
    if args.steps < 0 or args.lsmr < 1 or not args.max_gib > 0 or args.height_steps < 0 or not args.smoothness >= 0:
        raise ValueError("--steps and --height-steps must be >= 0, --lsmr >= 1, --max-gib > 0 and --smoothness >= 0")
    outputs = [o for o in (args.output, args.height_out) if o]
    if not outputs:
        raise ValueError("nothing to write: give -o OUT.exr (the refined fit), --height-out H.exr or both")
    if args.output and args.output == args.height_out:
        raise ValueError(f"{args.output}: -o and --height-out must be different files")
    for o in outputs:
        refuse_overwrite(o, [args.btf, args.fit, args.height])
        check_writable(o)
        check_suffix(o, (".exr",), "an OpenEXR texture")
    btf = read_btf(args.btf)
    jac = jacobian_bytes(btf.width * btf.height, len(btf.views), len(btf.lights), max(btf.components),
                         len(btf.components))
    check_memory(int(PEAK_PER_JACOBIAN * jac), f"the joint refinement ({btf.width} x {btf.height} texels)")
    height, view_offset, hattrs = read_height_map(args.height, btf)
    height_in = height
    if np.any(view_offset != 0):
        # guard: the image formation here is a height field; per-view shifts (the whole-texel
        # model) are not one, and the fit through the map already reads those views exactly
        raise ValueError(f"{args.height}: the map shifts views by per-view offsets (model whole-texel); the joint "
                         "refinement models a pile height field only: fit through the map instead")
    fit = read_texture(args.fit)
    if fit["kd"].shape[:2] != (btf.height, btf.width):
        raise ValueError(f"{args.fit}: a {fit['kd'].shape[1]} x {fit['kd'].shape[0]} fit does not match {args.btf} "
                         f"({btf.width} x {btf.height} texels)")
    attrs = dict(fit.get("_attributes", {}))

    def progress(line):
        if not args.quiet:
            print(line, file=sys.stderr, flush=True)

    params = {k: v for k, v in fit.items() if not k.startswith("_")}
    common = dict(lsmr_iterations=args.lsmr, max_jacobian_bytes=int(args.max_gib * 2**30), progress=progress)
    hrep = None
    if args.height_out:
        # bounds: the input map's range widened by a texel each way, fixed for both stages
        bounds = (float(height.min()) - 1.0, float(height.max()) + 1.0)
        common.update(fit_height=True, height_bounds=bounds, height_smoothness=args.smoothness)
        if args.height_steps:
            _, hrep = refine_jointly(btf, height, params, iterations=args.height_steps, fit_params=False, **common)
            height = hrep["height"]
            progress(f"height alone: {len(hrep['accepted'])} steps, relative residual "
                     f"{hrep['relative_residual'][0]:.4f} -> {hrep['relative_residual'][-1]:.4f}")
    out, rep = refine_jointly(btf, height, params, iterations=args.steps, **common)
    if hrep is not None:  # the judge's figures span the stages
        rep["relative_residual"] = hrep["relative_residual"][:1] + rep["relative_residual"]
    # the judge: where the image formation (the height map) is right, the joint model explains the
    # file's coefficients to about 1 %; through a map 0.1 texel off the residual stays at 4 % or
    # more while the parameters leave the truth (the cost still falls, so it cannot judge)
    res = rep["relative_residual"]
    verdict = f"relative residual of the file's coefficients {res[0]:.4f} -> {res[-1]:.4f}"
    if args.output and res[-1] > MAX_RELATIVE_RESIDUAL and not args.force:
        raise ValueError(f"{args.output}: not written (nor anything else): {verdict}, above "
                         f"{MAX_RELATIVE_RESIDUAL:g}: the joint model does not explain the file through "
                         f"{args.height if not args.height_out else 'the refined height'} (a height map even 0.1 "
                         "texel off is enough; --height-out refines it); --force writes it anyway")
    record = {"steps": args.steps, "lsmr": args.lsmr, "cost": rep["cost"], "accepted": rep["accepted"],
              "height": str(args.height), "relative_residual": res}
    if args.height_out:
        record.update(height_steps=args.height_steps, smoothness=args.smoothness, height_out=str(args.height_out))
        info, hr = rep["height_information"], rep["height"]
        coef, plane = fit_plane(hr, np.ones(hr.shape, bool), np.ones(hr.shape))  # the register stage's plane
        src = "pilefit.register.source_"  # the input map's record of its BTF, kept
        est = {"height": hr, "relative": hr - plane, "confidence": info / max(float(info.max()), 1e-30),
               "offset": coef[0], "tilt": coef[1:], "model": "height", "view_offset": view_offset,
               "note": f"refined by pilefit refine from {args.height} and {args.fit} against the file's coefficients"}
        if "pilefit.register.views_used" in hattrs:
            est["views_used"] = hattrs["pilefit.register.views_used"]
        save_height_map(args.height_out, est, {k[len(src):]: v for k, v in hattrs.items() if k.startswith(src)},
                        extra={"pilefit.refine": json.dumps(record)})
        print(f"wrote {args.height_out}: median height {np.median(hr):.3f} texels "
              f"(the input's {np.median(height_in):.3f}), mean change {np.mean(np.abs(hr - height_in)):.3f}")
    if not args.output:
        print(verdict)
        return 0
    attrs.update({"pilefit.refine": json.dumps(record),
                  "pilefit.refine.note": "basis, sigma, ks and kd refined jointly; the diagnostic channels "
                                         "(psnr, rmse, stderr_*) and the term weights are the start's"})
    write_texture(args.output, out, attributes=attrs, bases="raw")
    c0, c1 = rep["cost"][0], rep["cost"][-1]
    print(f"wrote {args.output}: {sum(rep['accepted'])}/{len(rep['accepted'])} steps accepted, coefficient cost "
          f"{c0:.6g} -> {c1:.6g} ({100 * (1 - c1 / c0) if c0 > 0 else 0:.1f} % lower), {rep['seconds']:.1f} s; "
          f"bases raw (pilefit post aligns them); {verdict}")
    return 0
