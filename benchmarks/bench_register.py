"""Benchmark: parallax registration (:mod:`pilefit.parallax`) on synthetic data with a known shift.

Run: ``.venv/bin/python benchmarks/bench_register.py [--size 24] [--preset fast] [--amplitude 2] [--no-fit]
[--cases default,clean-rounded,clean-height,height,clean]``

One state (``center_right``) of the synthetic fabric, in five cases:

- ``default``: the default dataset's effects (:data:`DEFAULT_EFFECTS`: its ``parallax`` a global
  shift of round(0.5 tan theta_o) texels per view, shadowing, interreflection, noise, DFMF K = 64);
- ``clean-rounded``: the same rounded parallax on clean data (eq. 5 + 1 % noise, lossless);
- ``clean-height``, ``height``: the physical parallax effect ``height_field`` (heights
  ``amplitude / 4 .. amplitude`` texels plus the ``parallax`` plane offset) on clean data and
  with the default effects;
- ``clean``: clean data without any parallax (nothing to register).

Printed per case: the height error of :func:`estimate_height` against the truth (median / 90th
percentile absolute, texels), the model it chose and, for the rounded cases, how many views'
shifts it recovered to the whole texel; then the fit (:func:`pilefit.fit.fit_btf`, one tile) of the
data as they are, registered by the estimate, registered by the estimate without the per-view
refinement (``view_search=0``), registered by the truth, and -- for the rounded cases -- the same
parameters rendered without parallax (the floor any registration can reach); these rows register
the rendered values and compress the result (K of the case). The last row of the compressed cases
takes the pipeline's order instead: the rendered values compressed first (the measured file),
its height map estimated by the ``register`` stage (:func:`write_height_map`, borders clamped),
then the file fitted through it (:func:`pilefit.parallax.open_fitted`). Per row: median normal and tangent errors (degrees,
:func:`pilefit.diagnostics.parameter_errors`) and median fit PSNR
(dB). Last, the cost of the registration (estimate + resampling) per texel beside the fit's,
measured in the same run.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from pilefit.btf import read_btf
from pilefit.btf.dfmf_write import write_btf
from pilefit.btf.directions import dome1_directions
from pilefit.btf.synth import synthetic_params
from pilefit.btf.synth_height import height_map
from pilefit.btf.synth_render import CLEAN_EFFECTS, DEFAULT_EFFECTS, parallax_offsets, render_btf_values
from pilefit.diagnostics import parameter_errors
from pilefit.fit import fit_btf
from pilefit.fit.options import resolve_options
from pilefit.parallax import estimate_height, register_block, view_images, view_shifts, write_height_map
from pilefit.parallax import open_fitted

CASES = {
    "default": ("realistic defaults (rounded 0.5 texel parallax)", DEFAULT_EFFECTS, False),
    "clean-rounded": ("clean + rounded 0.5 texel parallax", dict(CLEAN_EFFECTS, parallax=0.5), False),
    "clean-height": ("clean, height field", CLEAN_EFFECTS, True),
    "height": ("realistic, height field + 0.5 offset", DEFAULT_EFFECTS, True),
    "clean": ("clean, no parallax", CLEAN_EFFECTS, False),
}
TIMES = {"register": [0.0, 0], "fit": [0.0, 0]}  # seconds, texels


def fit_errors(values, dirs, truth, opts, work, k=None):
    """Fit ``values`` (a DFMF file in ``work``, K = ``k`` or lossless): medians of normal, tangent, PSNR."""
    path = Path(work) / f"b{time.monotonic_ns()}.btf"
    write_btf(path, values, dirs, dirs, n_components=k)
    H, W = values.shape[:2]
    t0 = time.perf_counter()
    fit = fit_btf(read_btf(path), opts, tile=max(W, H))[0]
    TIMES["fit"][0] += time.perf_counter() - t0
    TIMES["fit"][1] += W * H
    e = parameter_errors(fit, truth)
    path.unlink()
    return (float(np.median(e["normal_deg"])), float(np.median(e["tangent_deg"])),
            float(np.median(fit["psnr"])))


def run_case(key, size, amplitude, preset, work, seed=0, fit=True):
    name, base, field = CASES[key]
    dirs = dome1_directions()
    p = synthetic_params(size, size, "center_right", seed)
    eff = dict(base, height_field={"amplitude": amplitude, "seed": seed}) if field else dict(base)
    t0 = time.perf_counter()
    vals, _ = render_btf_values(p, dirs, dirs, eff, seed=seed)
    vals = np.ascontiguousarray(vals)
    t_render = time.perf_counter() - t0
    true_h = (height_map(size, size, amplitude, seed, offset=eff["parallax"]) if field
              else np.full((size, size), eff["parallax"]))
    t0 = time.perf_counter()
    est = estimate_height(view_images(vals), dirs, mode="wrap")
    t_est = time.perf_counter() - t0
    t0 = time.perf_counter()
    reg = register_block(vals, dirs, est["height"], mode="wrap", view_offset=est["view_offset"])
    t_reg = time.perf_counter() - t0
    TIMES["register"][0] += t_est + t_reg
    TIMES["register"][1] += size * size
    err = np.abs(est["height"] - true_h)
    rounded = not field and eff["parallax"] > 0
    line = (f"{name}: {size}x{size} texels, true height {true_h.min():.2f}..{true_h.max():.2f} texels "
            f"(render {t_render:.1f} s); estimate {t_est:.2f} s + resampling {t_reg:.2f} s: model {est['model']}, "
            f"median |height error| {np.median(err):.3f} texels, p90 {np.percentile(err, 90):.3f}, "
            f"plane offset {est['offset']:.3f} (true mean {true_h.mean():.3f})")
    true_off = None
    if rounded:  # the synthesis shifts view v by these whole texels
        true_off = parallax_offsets(dirs, eff["parallax"]).astype(np.float64)
        got = est["height"].mean() * view_shifts(dirs) + est["view_offset"]
        exact = int(np.sum(np.abs(got - true_off).max(1) < 1e-6))
        line += f"; views with the exact whole-texel shift {exact}/{len(dirs)}"
    print(line + f"; {est['note']}", flush=True)
    if not fit:
        return
    opts = resolve_options(preset, {"threads": 1})
    rows = [("as measured", vals), ("registered (estimate)", reg)]
    if est["model"] != "none":
        e0 = estimate_height(view_images(vals), dirs, mode="wrap", view_search=0.0)
        rows.append(("registered (estimate without per-view refinement)",
                     register_block(vals, dirs, e0["height"], mode="wrap")))
    if field:
        rows.append(("registered (true h)", register_block(vals, dirs, true_h, mode="wrap")))
    elif rounded:
        rows.append(("registered (true h = 0.5, bilinear)", register_block(vals, dirs, true_h, mode="wrap")))
        rows.append(("registered (true whole-texel shifts)",
                     register_block(vals, dirs, np.zeros((size, size)), mode="wrap", view_offset=true_off)))
        nop, _ = render_btf_values(p, dirs, dirs, dict(eff, parallax=0.0), seed=seed)
        rows.append(("rendered without parallax (floor)", np.ascontiguousarray(nop)))
    print(f"| {name} | normal deg | tangent deg | fit PSNR dB |")
    print("|---|---|---|---|")
    for label, v in rows:
        n, t, ps = fit_errors(v, dirs, p, opts, work, eff["compression"])
        print(f"| {label} | {n:.2f} | {t:.2f} | {ps:.2f} |", flush=True)
    if eff["compression"] is not None and est["model"] != "none":
        # the pipeline's order: the data compressed first (as measured), the height map estimated
        # from the file (write_height_map: clamped borders) and the fit reading the file through it
        src = Path(work) / "measured.btf"
        write_btf(src, vals, dirs, dirs, n_components=eff["compression"])
        hpath = Path(work) / "height.exr"
        t0 = time.perf_counter()
        res = write_height_map(src, hpath)
        t_stage = time.perf_counter() - t0
        fit = fit_btf(open_fitted(src, hpath), opts, tile=size, region=(0, 0, size, size))[0]
        e = parameter_errors(fit, p)
        for f in (src, hpath):
            f.unlink()
        print(f"| registered from the compressed file (pipeline stage {t_stage:.1f} s; model {res['model']}) | "
              f"{np.median(e['normal_deg']):.2f} | {np.median(e['tangent_deg']):.2f} | "
              f"{np.median(fit['psnr']):.2f} |", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=24)
    ap.add_argument("--amplitude", type=float, default=2.0)
    ap.add_argument("--preset", default="fast")
    ap.add_argument("--no-fit", action="store_true", help="the height estimates only")
    ap.add_argument("--cases", default=",".join(CASES), help=f"comma-separated, of {', '.join(CASES)}")
    args = ap.parse_args(argv)
    cases = [c.strip() for c in args.cases.split(",") if c.strip()]
    bad = [c for c in cases if c not in CASES]
    if bad:
        ap.error(f"unknown cases {bad}; known: {', '.join(CASES)}")
    # compile the kernels first (numba's cache may be cold), so the timings are the work alone
    estimate_height(np.random.default_rng(0).random((len(dome1_directions()), 8, 8)), dome1_directions(), mode="wrap")
    with tempfile.TemporaryDirectory() as work:
        for c in cases:
            run_case(c, args.size, args.amplitude, args.preset, work, fit=not args.no_fit)
    (tr, nr), (tf, nf) = TIMES["register"], TIMES["fit"]
    if nr:
        msg = f"registration (estimate + resampling, all views): {1e3 * tr / nr:.3f} ms/texel"
        if nf:
            msg += f"; fit ({args.preset}, one thread): {1e3 * tf / nf:.3f} ms/texel; ratio {tr / nr / (tf / nf):.3f}"
        print(msg)


if __name__ == "__main__":
    main()
