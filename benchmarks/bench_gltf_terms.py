"""Benchmark: how well the glTF export approximates a material WITH the light-transport terms.

Run: ``.venv/bin/python benchmarks/bench_gltf_terms.py [--size 16] [--seed 0]``

On ``size x size`` texels of the synthetic fabric's parameters
(:func:`pilefit.btf.synth.synthetic_params`) with per-texel masking ``s``, multiple-scattering
weight ``m`` and second-lobe weight ``w`` drawn uniformly (``--s-range``, ``--m-range``,
``--w-range``; ``0 0`` leaves a term out), the glTF material is fitted per texel
(:func:`pilefit.gltf.fit.fit_texture`, the export's settings: 384 pairs, 40 iterations, the 8-bit
decoding of the textures) and its error is measured over all 22,801 Dome 1 pairs, in dB
(``20 log10(max / RMSE)``, the fit PSNR's definition), against:

* A. the full material (eq. 5 with the terms), glTF fitted to the full material (what
  ``pilefit export --to gltf`` does now with a texture that has the terms);
* B. the full material, glTF fitted to eq. 5 alone (the terms ignored: the export before);
* C. eq. 5 alone, glTF fitted to eq. 5 alone (the export on a texture without terms);
* D. how far the full material itself is from eq. 5 (eq. 5 as an "approximation" of it).

Prints the median and 5th percentile of each.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=16)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--s-range", type=float, nargs=2, default=(0.3, 0.9))
    ap.add_argument("--m-range", type=float, nargs=2, default=(0.2, 0.8))
    ap.add_argument("--w-range", type=float, nargs=2, default=(0.0, 0.0))
    args = ap.parse_args(argv)

    from pilefit.btf.synth import synthetic_params
    from pilefit.gltf.export import decode_images, material_images
    from pilefit.gltf.fit import approximation_error, fit_texture
    from pilefit.params import flatten

    n = args.size
    p = synthetic_params(width=n, height=n, seed=args.seed)
    base = {k: np.asarray(p[k], dtype=np.float64) for k in ("kd", "ks", "basis", "sigma")}
    rng = np.random.default_rng([args.seed, 14])
    full = dict(base, masking=rng.uniform(*args.s_range, (n, n)), multiscatter=rng.uniform(*args.m_range, (n, n)))
    if args.w_range[1] > 0:
        full["lobe2"] = rng.uniform(*args.w_range, (n, n))
    decode = lambda th: decode_images(material_images(th))  # noqa: E731  (the export's 8-bit textures)

    t0 = time.time()
    res_full = fit_texture(full, decode=decode)  # A: target and reference with the terms
    res_plain = fit_texture(base, decode=decode)  # C: eq. 5 only
    flat_full, _ = flatten({k: full[k] for k in full})
    err_b, _ = approximation_error(flat_full, res_plain["theta"].reshape(n * n, -1))  # B
    # D: eq. 5 as an approximation of the full material: the error of values f_eq5 cos vs f_terms cos
    from pilefit.fit.core import psnr_rmse
    from pilefit.gltf.fit import all_pairs, eq5_values

    dirs, li, vi = all_pairs()
    flat_plain, _ = flatten(base)
    err_d = np.concatenate([psnr_rmse(eq5_values({k: v[s:s + 64] for k, v in flat_full.items()}, dirs[li], dirs[vi]),
                                      eq5_values({k: v[s:s + 64] for k, v in flat_plain.items()}, dirs[li], dirs[vi]))[0]
                            for s in range(0, n * n, 64)])
    secs = time.time() - t0
    rows = [("A full material, glTF fitted to it (export now)", res_full["error_db"].ravel()),
            ("B full material, glTF fitted to eq. 5 alone (terms ignored)", err_b),
            ("C eq. 5 alone, glTF fitted to eq. 5 alone (no terms)", res_plain["error_db"].ravel()),
            ("D full material vs eq. 5 itself", err_d)]
    print(f"{n} x {n} texels, s in {args.s_range}, m in {args.m_range}, w in {args.w_range}, seed {args.seed}; "
          f"{secs:.1f} s wall, load average {os.getloadavg()[0]:.1f}")
    for name, e in rows:
        print(f"{name:62s} median {np.median(e):6.2f} dB   5th pct {np.percentile(e, 5):6.2f} dB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
