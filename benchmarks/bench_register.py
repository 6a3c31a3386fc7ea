"""Benchmark: parallax registration (:mod:`pilefit.register`) on synthetic data with a known height.

Run: ``.venv/bin/python benchmarks/bench_register.py [--size 24] [--preset fast] [--amplitude 2] [--no-fit]``

One state (``center_right``) of the synthetic fabric is rendered with the physical parallax
effect ``height_field`` (heights ``amplitude / 4 .. amplitude`` texels plus the ``parallax``
plane offset), on clean data (eq. 5 + 1 % noise, lossless), with the realistic default
effects (DFMF K = 64); and without the height field: the default dataset's effects (its
``parallax`` a global shift of round(0.5 tan theta_o) texels; "true h" = 0.5) and clean data
without any parallax (nothing to register). Printed per case: the height error of :func:`estimate_height`
against the true map (median / 90th percentile absolute, texels) and the fit
(:func:`pilefit.fit.fit_block`) of the data as they are, after registration by the estimated
height, and after registration by the true height: median normal and tangent errors
(degrees, :func:`pilefit.diagnostics.parameter_errors`) and median fit PSNR (dB).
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
from pilefit.btf.synth_render import CLEAN_EFFECTS, DEFAULT_EFFECTS, render_btf_values
from pilefit.diagnostics import parameter_errors
from pilefit.fit import fit_block
from pilefit.fit.options import resolve_options
from pilefit.register import estimate_height, register_block, view_images


def fit_errors(values, dirs, truth, opts, work, k=None):
    """Fit ``values`` (a DFMF file in ``work``, K = ``k`` or lossless): medians of normal, tangent, PSNR."""
    path = Path(work) / f"b{time.monotonic_ns()}.btf"
    write_btf(path, values, dirs, dirs, n_components=k)
    H, W = values.shape[:2]
    fit = fit_block(read_btf(path), 0, 0, W, H, opts)
    e = parameter_errors(fit, truth)
    path.unlink()
    return (float(np.median(e["normal_deg"])), float(np.median(e["tangent_deg"])),
            float(np.median(fit["psnr"])))


def run_case(name, base, size, amplitude, preset, work, seed=0, fit=True):
    dirs = dome1_directions()
    p = synthetic_params(size, size, "center_right", seed)
    eff = dict(base, height_field={"amplitude": amplitude, "seed": seed}) if amplitude else dict(base)
    t0 = time.perf_counter()
    vals, _ = render_btf_values(p, dirs, dirs, eff, seed=seed)
    vals = np.ascontiguousarray(vals)
    t_render = time.perf_counter() - t0
    true_h = (height_map(size, size, amplitude, seed, offset=eff["parallax"]) if amplitude
              else np.full((size, size), eff["parallax"]))
    t0 = time.perf_counter()
    est = estimate_height(view_images(vals), dirs, mode="wrap")
    t_est = time.perf_counter() - t0
    err = np.abs(est["height"] - true_h)
    print(f"{name}: {size}x{size} texels, true height {true_h.min():.2f}..{true_h.max():.2f} texels "
          f"(render {t_render:.1f} s); estimate {t_est:.2f} s: median |error| {np.median(err):.3f} texels, "
          f"p90 {np.percentile(err, 90):.3f}, plane offset {est['offset']:.3f} (true mean {true_h.mean():.3f}), "
          f"tilt {est['tilt'][0]:+.4f} {est['tilt'][1]:+.4f}; {est['note']}")
    if not fit:
        return
    opts = resolve_options(preset, {"threads": 1})
    rows = [("as measured", vals),
            ("registered (estimated h)", register_block(vals, dirs, est["height"], mode="wrap")),
            ("registered (true h)", register_block(vals, dirs, true_h, mode="wrap"))]
    print(f"| {name} | normal deg | tangent deg | fit PSNR dB |")
    print("|---|---|---|---|")
    for label, v in rows:
        n, t, ps = fit_errors(v, dirs, p, opts, work, eff["compression"])
        print(f"| {label} | {n:.2f} | {t:.2f} | {ps:.2f} |")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=24)
    ap.add_argument("--amplitude", type=float, default=2.0)
    ap.add_argument("--preset", default="fast")
    ap.add_argument("--no-fit", action="store_true", help="the height estimates only")
    args = ap.parse_args(argv)
    kw = {"fit": not args.no_fit}
    with tempfile.TemporaryDirectory() as work:
        run_case("clean", CLEAN_EFFECTS, args.size, args.amplitude, args.preset, work, **kw)
        run_case("realistic", DEFAULT_EFFECTS, args.size, args.amplitude, args.preset, work, **kw)
        run_case("realistic defaults, no height field (rounded 0.5 texel parallax)", DEFAULT_EFFECTS, args.size,
                 0.0, args.preset, work, **kw)
        run_case("clean, no parallax", CLEAN_EFFECTS, args.size, 0.0, args.preset, work, **kw)


if __name__ == "__main__":
    main()
